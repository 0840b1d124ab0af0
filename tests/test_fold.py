"""FOLD export: keys, lengths, assignments consistent with the folded state, JSON round trip."""

import json

import numpy as np
import pytest

import shelljax as sj
from shelljax.fold import edge_assignments, edge_fold_angles, to_fold, write_fold


def folded_sheet(phi: float, nx: int = 4, ny: int = 2):
    """A 2 x 1 sheet folded by phi along x = 1: the right half turns up (towards +z)."""
    scene = sj.Scene.rectangle(2.0, 1.0, nx, ny)
    v = scene.sheet.vertices
    x = np.column_stack([v, np.zeros(len(v))])
    r = v[:, 0] > 1.0 + 1e-12
    d = v[r, 0] - 1.0
    x[r, 0] = 1.0 + d * np.cos(phi)
    x[r, 2] = d * np.sin(phi)
    on_line = np.all(np.isclose(v[scene.sheet.edges, 0], 1.0), axis=1)
    return scene, x, on_line


@pytest.mark.parametrize("phi", [0.9, -0.9])
def test_fold_angle_sign_is_valley_positive_seen_from_printed_side(phi):
    scene, x, on_line = folded_sheet(phi)
    ang = edge_fold_angles(scene, x)
    # wings up (phi > 0) is a valley seen from +z: FOLD's positive angle
    np.testing.assert_allclose(ang[on_line], phi, atol=1e-12)
    np.testing.assert_allclose(ang[~on_line], 0.0, atol=1e-12)
    asg, a = edge_assignments(scene, x)
    assert set(asg[on_line]) == {"V" if phi > 0 else "M"}
    boundary = scene.sheet.edge_triangles[:, 1] < 0
    assert set(asg[boundary]) == {"B"}
    assert set(asg[~on_line & ~boundary]) == {"F"}
    np.testing.assert_allclose(a[on_line], phi)


def test_below_threshold_is_flat_and_crease_rest_angle_without_state():
    scene, x, on_line = folded_sheet(0.2)
    asg, a = edge_assignments(scene, x, threshold=0.3)
    assert "M" not in asg and "V" not in asg and np.all(a == 0)
    e = scene.sheet.edges[np.where(on_line)[0][0]]
    s = scene.crease(tuple(e), rest_angle=-0.5)  # θ̄ < 0: wings towards +n: valley
    asg, a = edge_assignments(s)
    k = np.where(on_line)[0][0]
    assert asg[k] == "V" and a[k] == pytest.approx(0.5)
    s0 = scene.crease(tuple(e), stiffness=0.1)  # a fold line with no direction
    assert edge_assignments(s0)[0][k] == "U"


def test_to_fold_is_valid_and_round_trips(tmp_path):
    scene, x, on_line = folded_sheet(1.2)
    scene = scene.add_pin(sj.Handle((0.2, 0.5), size=0.05), sj.Handle((1.8, 0.5), size=0.05))
    f = to_fold(scene, x)
    sheet = scene.sheet
    assert f["file_spec"] == 1.1 and f["file_creator"].startswith("shelljax")
    assert f["frame_classes"] == ["creasePattern"]
    assert len(f["vertices_coords"]) == sheet.n_nodes and len(f["vertices_coords"][0]) == 2
    assert len(f["faces_vertices"]) == sheet.n_triangles
    E = len(sheet.edges)
    for k in ("edges_vertices", "edges_faces", "edges_assignment", "edges_foldAngle"):
        assert len(f[k]) == E, k
    asg = np.array(f["edges_assignment"])
    ang = np.array(f["edges_foldAngle"])
    assert set(asg) <= set("BMVFU")
    assert np.all(ang[asg == "V"] > 0) and np.all(ang[asg == "M"] < 0)
    assert np.all(ang[np.isin(asg, ["B", "F", "U"])] == 0)
    np.testing.assert_allclose(ang[on_line], np.rad2deg(1.2))
    # [left, right] faces per edge: left traverses the edge a -> b counter-clockwise
    for (a, b), fs, kind in zip(f["edges_vertices"], f["edges_faces"], asg, strict=True):
        assert len(fs) == 2 and (None in fs) == (kind == "B")
        for side, t in zip((0, 1), fs, strict=True):
            if t is None:
                continue
            tri = f["faces_vertices"][t]
            k = tri.index(a)
            assert (tri[(k + 1) % 3] == b) == (side == 0)
    (frame,) = f["file_frames"]
    assert frame["frame_classes"] == ["foldedForm"] and frame["frame_parent"] == 0
    assert frame["frame_inherit"] is True
    np.testing.assert_allclose(frame["vertices_coords"], x)
    assert f["shelljax:pins"][0]["b"]["center"] == [1.8, 0.5]
    p = write_fold(scene, tmp_path / "sheet.fold", x)
    assert json.loads(p.read_text()) == json.loads(json.dumps(f))
    assert "file_frames" not in to_fold(scene)


def test_bad_state_is_refused_and_nothing_is_written(tmp_path):
    scene, x, _ = folded_sheet(0.5)
    with pytest.raises(ValueError, match="shape"):
        write_fold(scene, tmp_path / "a.fold", x[:-1])
    bad = x.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN or Inf"):
        write_fold(scene, tmp_path / "a.fold", bad)
    with pytest.raises(ValueError, match="threshold"):
        edge_assignments(scene, x, threshold=-1.0)
    assert list(tmp_path.iterdir()) == []


def test_two_piece_sheet_has_boundary_on_both_outlines():
    a = sj.Sheet.rectangle(1.0, 1.0, 2, 2)
    b = sj.Sheet.rectangle(1.0, 1.0, 2, 2, origin=(2.0, 0.0))
    sheet = sj.Sheet(
        np.vstack([a.vertices, b.vertices]), np.vstack([a.triangles, b.triangles + a.n_nodes])
    )
    f = to_fold(sj.Scene(sheet))
    assert np.array(f["edges_assignment"]).tolist().count("B") == 16
    assert "boundary" in f["frame_attributes"]
