"""Pictures, meshes with data (OBJ, PLY, STL, VTU) and ParaView time series."""

import xml.etree.ElementTree as ET

import meshio
import numpy as np
import pytest

import shelljax as sj
from shelljax import export


def small_scene():
    return sj.Scene.rectangle(1.0, 1.5, nx=3, ny=4)


def stretched(scene, fx=1.1, angle=0.4):
    """The flat sheet stretched by fx along x, then rotated about the y axis."""
    v = scene.sheet.vertices
    x = np.column_stack([fx * v[:, 0], v[:, 1], np.zeros(len(v))])
    c, s = np.cos(angle), np.sin(angle)
    R = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return x @ R.T


def rolled(scene):
    v = scene.sheet.vertices
    R = 1.0 / np.pi
    phi = v[:, 0] / R
    return np.column_stack([R * np.sin(phi), v[:, 1], R - R * np.cos(phi)])


def test_principal_stretches_of_uniform_stretch_and_rigid_motion():
    scene = small_scene()
    cell, point = export.element_fields(scene, stretched(scene, 1.1))
    np.testing.assert_allclose(cell["stretch_max"], 1.1, rtol=1e-12)
    np.testing.assert_allclose(cell["stretch_min"], 1.0, rtol=1e-12)
    # E = diag(0.105, 0): density = λ/2 tr² + μ |E|²
    e = 0.5 * 0.5 * 0.105**2 + 750.0 * 0.105**2
    np.testing.assert_allclose(cell["strain_energy_density"], e, rtol=1e-10)
    lo, hi = export.principal_stretches(scene, stretched(scene, 1.0, angle=1.3))
    np.testing.assert_allclose([lo, hi], 1.0, atol=1e-12)
    assert point["hinge_angle"].shape == (scene.sheet.n_nodes,)


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".stl", ".vtu"])
def test_write_state_formats_keep_geometry_and_data(tmp_path, suffix):
    scene = small_scene()
    x = rolled(scene)
    p = export.write_state(scene, x, tmp_path / f"s{suffix}")
    m = meshio.read(p)
    tri = np.concatenate([c.data for c in m.cells if c.type == "triangle"])
    assert len(tri) == scene.sheet.n_triangles
    if suffix == ".stl":  # STL stores unshared float32 corners: compare the triangles
        got = np.sort(m.points[tri].reshape(-1, 3), axis=0)
        want = np.sort(x[scene.sheet.triangles].reshape(-1, 3), axis=0)
        np.testing.assert_allclose(got, want, atol=1e-6)
    else:
        np.testing.assert_allclose(m.points, x, atol=1e-6)
        np.testing.assert_array_equal(tri, scene.sheet.triangles)
    if suffix == ".vtu":
        for k in ("strain_energy_density", "stretch_max", "stretch_min"):
            assert m.cell_data[k][0].shape == (scene.sheet.n_triangles,)
    if suffix in (".vtu", ".ply"):
        np.testing.assert_allclose(
            m.point_data["hinge_angle"], export.element_fields(scene, x)[1]["hinge_angle"]
        )


def test_write_series_writes_a_paraview_collection(tmp_path):
    scene = small_scene()
    states = [stretched(scene, 1.0 + 0.05 * k) for k in range(3)]
    pvd = export.write_series(scene, states, [0.0, 0.1, 0.25], tmp_path / "run" / "sheet")
    assert pvd == tmp_path / "run" / "sheet.pvd"
    ds = ET.parse(pvd).getroot().findall("./Collection/DataSet")
    assert [float(d.get("timestep")) for d in ds] == [0.0, 0.1, 0.25]
    for d, x in zip(ds, states, strict=True):
        m = meshio.read(pvd.parent / d.get("file"))
        np.testing.assert_allclose(m.points, x)
    with pytest.raises(ValueError, match="one time per state"):
        export.write_series(scene, states, [0.0, 1.0], tmp_path / "bad")
    with pytest.raises(ValueError, match="increasing"):
        export.write_series(scene, states, [0.0, 1.0, 1.0], tmp_path / "bad")
    assert not list(tmp_path.glob("bad*"))


def test_state_recorder_keeps_every_kth_iterate_and_never_stops_the_solve():
    scene = small_scene()
    rec = export.StateRecorder(every=2)
    xs = [stretched(scene, 1.0 + 0.01 * k) for k in range(6)]
    # Newton calls callback(iteration, x, record) with iterations 1, 2, ...
    assert not any(rec(k + 1, x, {"energy": 0.0}) for k, x in enumerate(xs))
    assert rec.iterations == [1, 2, 4, 6]
    xs[1][0, 0] = 99.0  # the recorder keeps copies, not the solver's buffers
    assert rec.states[1][0, 0] != 99.0
    np.testing.assert_allclose(rec.states[-1], xs[-1])
    with pytest.raises(ValueError, match="every"):
        export.StateRecorder(every=0)


def png_size(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


@pytest.mark.parametrize("color_by", [None, "strain", "stretch"])
def test_side_by_side_pictures(tmp_path, color_by):
    import matplotlib.image as mpimg

    scene = small_scene().add_pin(sj.Handle((0.1, 0.7)), sj.Handle((0.9, 0.7)))
    x = rolled(scene) * np.array([1.0, 1.05, 1.0])
    p = export.side_by_side(scene, x, tmp_path / "a.png", title="t", color_by=color_by, dpi=30)
    w, h = png_size(p)
    assert h == 165 and w == (345 if color_by else 330)
    img = mpimg.imread(p)[..., :3]
    right = img[:, w // 2 :]
    assert right.std() > 0.05  # the 3D panel shows something
    if color_by is None:
        # paper colours only: no saturated pixels
        assert np.max(right.max(-1) - right.min(-1)) < 0.35


def test_multiview_and_bad_options(tmp_path):
    scene = small_scene()
    x = rolled(scene)
    p = export.multiview(scene, x, tmp_path / "m.png", views=6, dpi=20)
    assert png_size(p) == (272, 136)  # 4 columns x 2 rows of 3.4 in
    with pytest.raises(ValueError, match="color_by"):
        export.side_by_side(scene, x, tmp_path / "b.png", color_by="heat")
    with pytest.raises(ValueError, match="views"):
        export.multiview(scene, x, tmp_path / "b.png", views=0)
    with pytest.raises(ValueError, match="shape"):
        export.multiview(scene, x[:-1], tmp_path / "b.png")
    with pytest.raises(ValueError, match="NaN or Inf"):
        export.write_state(scene, np.full_like(x, np.nan), tmp_path / "b.vtu")
    assert not list(tmp_path.glob("b.*"))
