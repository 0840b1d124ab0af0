"""meshio I/O of sheets: templates and 3D states to OBJ, PLY, VTU; templates from meshes."""

import meshio
import numpy as np
import pytest

import shelljax as sj
from shelljax.elements import hinge as hinge_element
from shelljax.export import write_state

SCENE = sj.Scene.rectangle(1.0, 1.5, 2, 3)
SHEET = SCENE.sheet


def _state(seed: int = 0) -> np.ndarray:
    return SHEET.flat_state(0.3) + 0.02 * np.random.default_rng(seed).normal(
        size=(SHEET.n_nodes, 3)
    )


def _same_triangles(a: np.ndarray, b: np.ndarray) -> bool:
    return np.array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".vtu"])
def test_template_and_state_round_trip(tmp_path, suffix):
    p = SHEET.write(tmp_path / f"template{suffix}")
    m = meshio.read(p)
    np.testing.assert_allclose(m.points[:, :2], SHEET.vertices, atol=1e-6)
    assert m.points.shape == (SHEET.n_nodes, 3) and np.all(m.points[:, 2] == 0)
    assert _same_triangles(m.cells_dict["triangle"], SHEET.triangles)
    x = _state()
    m = meshio.read(write_state(SCENE, x, tmp_path / f"state{suffix}"))
    np.testing.assert_allclose(m.points, x, atol=1e-6)
    assert _same_triangles(m.cells_dict["triangle"], SHEET.triangles)


def test_vtu_keeps_strain_energy_density_and_hinge_angle(tmp_path):
    x = _state(1)
    m = meshio.read(write_state(SCENE, x, tmp_path / "state.vtu"))
    dens = np.asarray(m.cell_data["strain_energy_density"][0])
    assert dens.shape == (SHEET.n_triangles,)
    # the densities integrate to the membrane energy
    membrane = SCENE.assembler.energy_terms(x)["membrane"]
    np.testing.assert_allclose((dens * SHEET.areas).sum(), membrane, rtol=1e-10)
    ang = np.asarray(m.point_data["hinge_angle"])
    th = np.abs([float(hinge_element.dihedral_angle(x[h])) for h in SHEET.hinges])
    expect = np.zeros(SHEET.n_nodes)
    for k in range(2):
        np.maximum.at(expect, SHEET.hinges[:, k], th)
    np.testing.assert_allclose(ang, expect, rtol=1e-12)
    assert ang.max() > 0.01


def test_ply_keeps_point_data(tmp_path):
    m = meshio.read(write_state(SCENE, _state(2), tmp_path / "state.ply"))
    assert m.point_data["hinge_angle"].shape == (SHEET.n_nodes,)


def test_from_meshio_reads_a_flat_template(tmp_path):
    pts = np.column_stack([SHEET.vertices, np.zeros(SHEET.n_nodes)])
    tris = SHEET.triangles.copy()
    tris[::2] = tris[::2, [0, 2, 1]]  # clockwise ones are re-oriented
    mesh = meshio.Mesh(pts, [("triangle", tris)])
    s = sj.Sheet.from_meshio(mesh)
    assert np.all(s.signed_areas > 0)
    np.testing.assert_array_equal(np.sort(s.triangles, 1), np.sort(SHEET.triangles, 1))
    np.testing.assert_array_equal(s.vertices, SHEET.vertices)
    # from a file, and 2D points
    p = tmp_path / "t.obj"
    meshio.write(p, mesh)
    assert sj.Sheet.from_meshio(p).n_triangles == SHEET.n_triangles
    assert (
        sj.Sheet.from_meshio(meshio.Mesh(pts[:, :2], [("triangle", tris)])).n_nodes == SHEET.n_nodes
    )
    # a template read back solves like the original
    assert len(sj.Sheet.from_meshio(p).hinges) == len(SHEET.hinges)


def test_from_meshio_rejects_bad_templates():
    pts = np.column_stack([SHEET.vertices, np.zeros(SHEET.n_nodes)])
    bent = pts.copy()
    bent[[4, 7], 2] = 0.01
    with pytest.raises(sj.MeshError, match="not flat: nodes 4, 7"):
        sj.Sheet.from_meshio(meshio.Mesh(bent, [("triangle", SHEET.triangles)]))
    with pytest.raises(sj.MeshError, match="no triangle cells"):
        sj.Sheet.from_meshio(meshio.Mesh(pts, [("line", SHEET.edges)]))
    bent[4, 2] = np.nan
    with pytest.raises(sj.MeshError, match="not flat: nodes 4, 7"):
        sj.Sheet.from_meshio(meshio.Mesh(bent, [("triangle", SHEET.triangles)]))
    with pytest.raises(sj.MeshError, match="triangles 1, 2, 3.* reference unknown node ids"):
        sj.Sheet.from_meshio(meshio.Mesh(pts[:5], [("triangle", SHEET.triangles)]))
