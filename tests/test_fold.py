"""FOLD export: keys, lengths, assignments consistent with the folded state, JSON round trip."""

import json
from pathlib import Path

import numpy as np
import pytest

import shelljax as sj
from shelljax.fold import (
    FoldError,
    edge_assignments,
    edge_fold_angles,
    fold_params,
    read_fold,
    to_fold,
    with_fold_fraction,
    write_fold,
)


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


# ---------------------------------------------------------------------- import
DATA = Path(__file__).parent / "data"

SQUARE_V = {
    "vertices_coords": [[0, 0], [1, 0], [1, 1], [0, 1]],
    "faces_vertices": [[0, 1, 2], [0, 2, 3]],
    "edges_vertices": [[0, 1], [1, 2], [2, 3], [3, 0], [0, 2]],
    "edges_assignment": ["B", "B", "B", "B", "V"],
    "edges_foldAngle": [0, 0, 0, 0, 120],
}


def crease_set(scene):
    return sorted((c.edge, c.rest_angle, c.stiffness) for c in scene.creases)


def test_read_fold_on_its_faces_signs_and_defaults():
    r = read_fold(SQUARE_V)
    s = r.scene
    np.testing.assert_array_equal(s.sheet.vertices, SQUARE_V["vertices_coords"])
    np.testing.assert_array_equal(s.sheet.triangles, SQUARE_V["faces_vertices"])
    (c,) = s.creases
    # FOLD valley (+120) is a negative hinge rest angle (wings towards +n), as to_fold writes
    assert c.edge == (0, 2) and c.rest_angle == pytest.approx(-np.deg2rad(120)) and c.stiffness == 1
    asg, ang = edge_assignments(s)
    k = s.sheet.edges.tolist().index([0, 2])
    assert asg[k] == "V" and np.rad2deg(ang[k]) == pytest.approx(120)
    assert r.x0 is None
    m = dict(SQUARE_V, edges_assignment=["B"] * 4 + ["M"], edges_foldAngle=None)
    assert read_fold(m).scene.creases[0].rest_angle == pytest.approx(np.pi)  # M, no angle: flat
    u = dict(SQUARE_V, edges_assignment=["B"] * 4 + ["U"])
    assert read_fold(u, free_stiffness=0.2).scene.creases == (sj.Crease((0, 2), 0.0, 0.2),)
    f = dict(SQUARE_V, edges_assignment=["B"] * 4 + ["F"])
    assert read_fold(f).scene.creases == ()
    half = read_fold(SQUARE_V, fold_fraction=0.5).scene.creases[0]
    assert half.rest_angle == pytest.approx(-np.deg2rad(60))


def test_round_trip_with_to_fold(tmp_path):
    scene = sj.Scene.rectangle(2.0, 1.0, 6, 3)
    hinge_edges = scene.sheet.edges[scene.sheet.hinge_edges]
    for k, (rest, st) in zip((2, 7, 11), ((-0.7, 0.3), (1.1, 1.0), (0.0, 0.05)), strict=True):
        scene = scene.crease(tuple(hinge_edges[k]), rest, st)
    scene = scene.add_pin(sj.Handle((0.2, 0.5), size=0.05), sj.Handle((1.8, 0.5), 0.3, 0.05, True))
    back = read_fold(write_fold(scene, tmp_path / "s.fold")).scene
    np.testing.assert_array_equal(back.sheet.vertices, scene.sheet.vertices)
    np.testing.assert_array_equal(back.sheet.triangles, scene.sheet.triangles)
    a, b = crease_set(scene), crease_set(back)
    assert [(e, s) for e, _, s in a] == [(e, s) for e, _, s in b]
    np.testing.assert_allclose([r for _, r, _ in a], [r for _, r, _ in b], atol=1e-10)
    assert back.pins == scene.pins
    # a folded state comes back as the start state
    _, x, _ = folded_sheet(0.8, 6, 3)
    r = read_fold(to_fold(scene, x))
    np.testing.assert_allclose(r.x0, x)


def test_polygon_faces_are_triangulated():
    d = {
        "vertices_coords": [[0, 0], [2, 0], [2, 2], [1, 1], [0, 2], [3, 0], [3, 2]],
        "faces_vertices": [[0, 1, 2, 3, 4], [1, 5, 6, 2]],  # a concave pentagon and a quad
        "edges_vertices": [[1, 2]],
        "edges_assignment": ["M"],
        "edges_foldAngle": [-90],
    }
    s = read_fold(d).scene
    assert s.sheet.n_triangles == 5 and s.sheet.area == pytest.approx(3.0 + 2.0)
    assert s.creases[0].edge == (1, 2) and s.creases[0].rest_angle == pytest.approx(np.pi / 2)


def test_remeshed_pattern_and_interpolated_folded_form():
    # folded form: the whole pattern turned rigidly (and lifted): x0 follows it exactly
    R = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    X = np.column_stack([SQUARE_V["vertices_coords"], np.zeros(4)]) @ R.T + [0, 0, 2]
    d = dict(
        SQUARE_V, file_frames=[{"frame_classes": ["foldedForm"], "vertices_coords": X.tolist()}]
    )
    r = read_fold(d, edge_length=0.1)
    v = r.scene.sheet.vertices
    assert r.scene.sheet.n_nodes > 100
    np.testing.assert_allclose(
        r.x0, np.column_stack([v, np.zeros(len(v))]) @ R.T + [0, 0, 2], atol=1e-12
    )
    # the diagonal's mesh edges are the creases
    for c in r.scene.creases:
        p = v[list(c.edge)]
        assert np.allclose(p[:, 0], p[:, 1]) and c.rest_angle == pytest.approx(-np.deg2rad(120))
    L = sum(np.linalg.norm(v[c.edge[0]] - v[c.edge[1]]) for c in r.scene.creases)
    assert L == pytest.approx(np.sqrt(2), rel=1e-12)


def test_cut_edges_are_opened():
    # a slit from the bottom edge's midpoint up to the centre, then a valley to the top
    d = {
        "vertices_coords": [[0, 0], [1, 0], [2, 0], [2, 2], [1, 2], [0, 2], [1, 1]],
        "edges_vertices": [[0, 1], [1, 2], [2, 3], [3, 4], [4, 5], [5, 0], [1, 6], [6, 4]],
        "edges_assignment": ["B"] * 6 + ["C", "V"],
        "edges_foldAngle": [0] * 6 + [0, 90],
    }
    s = read_fold(d, edge_length=0.25).scene
    sheet = s.sheet
    be = sheet.boundary_half_edges
    blen = np.linalg.norm(sheet.vertices[be[:, 0]] - sheet.vertices[be[:, 1]], axis=1).sum()
    assert blen == pytest.approx(8.0 + 2.0)  # the slit has two sides
    assert len(s.cuts) == 1 and s.creases


@pytest.mark.parametrize(
    "patch, msg",
    [
        ({"frame_classes": ["foldedForm"]}, "folded form"),
        ({"vertices_coords": [[0, 0, 0], [1, 0, 0], [1, 1, 0.5], [0, 1, 0]]}, "flat"),
        ({"edges_assignment": ["B"] * 4}, "5 edges"),
        ({"edges_assignment": ["B"] * 4 + ["X"]}, "unknown assignments"),
        ({"edges_foldAngle": [0, 0, 0, 0, -90]}, "wrong sign"),
        ({"edges_foldAngle": [0, 0, 0, 0, 270]}, r"\[-180, 180\]"),
        ({"faces_vertices": None}, "faces_vertices: missing"),
        ({"edges_vertices": [[0, 1], [1, 2], [2, 3], [3, 0], [0, 9]]}, "unknown vertex"),
    ],
)
def test_bad_fold_files_are_refused(patch, msg):
    with pytest.raises(FoldError, match=msg):
        read_fold(dict(SQUARE_V, **patch))


def test_fold_fraction_scales_rest_angles_and_is_differentiable():
    import jax

    from shelljax.elements.hinge import dihedral_angle

    scene = read_fold(SQUARE_V).scene  # 4 nodes, one hinge
    half = with_fold_fraction(scene, 0.5)
    assert half.creases[0].rest_angle == pytest.approx(0.5 * scene.creases[0].rest_angle)
    P = fold_params(scene, 0.25)
    np.testing.assert_allclose(P["rest_angle"], 0.25 * scene.default_params()["rest_angle"])
    stencil = scene.sheet.hinges[0]
    x0 = scene.initial_state()
    x0[stencil[2], 2] += 0.2

    def angle(f):
        x = sj.equilibrium(scene, fold_params(scene, f), x0=x0)
        return dihedral_angle(x[stencil])

    a, g = jax.value_and_grad(angle)(0.5)
    rest = scene.creases[0].rest_angle
    assert float(a) == pytest.approx(0.5 * rest, abs=1e-8)
    assert float(g) == pytest.approx(rest, rel=1e-6)


def test_valley_diagonal_folds_flat_onto_itself():
    """Contact-free, the halves fold exactly onto each other; with self-contact (the
    default) they come to rest on each other, as paper with a thickness does: the
    barrier between each triangle at the crease and the other's far corner stops the
    fold a few degrees before flat (the corners 0.054 apart, 5 d̂, on a 1.41 diagonal)."""
    folded = sj.read_fold(DATA / "diagonal.fold", edge_length=0.2).scene
    scene = folded.without_self_contact()
    res = sj.solve(scene, max_step=0.1)
    assert res.converged
    ang = edge_fold_angles(scene, res.x)
    key = {tuple(e): i for i, e in enumerate(scene.sheet.edges.tolist())}
    on = [key[c.edge] for c in scene.creases]
    np.testing.assert_allclose(np.rad2deg(ang[on]), 180.0, atol=1e-6)  # valley, flat
    off = np.setdiff1d(np.arange(len(ang)), on)
    assert np.abs(ang[off]).max() < 1e-6
    v = scene.sheet.vertices
    a, b = (int(np.flatnonzero((v == q).all(1))[0]) for q in ([1.0, 0.0], [0.0, 1.0]))
    assert np.linalg.norm(res.x[a] - res.x[b]) < 1e-6  # the two free corners meet
    rc = sj.solve(folded, max_step=0.1)
    assert rc.converged and rc.intersection_free and rc.stable, rc.summary()
    gap = np.linalg.norm(rc.x[a] - rc.x[b])
    assert folded.self_contact.dhat < gap < 0.1
    assert np.rad2deg(edge_fold_angles(folded, rc.x)[on]).min() > 170.0
