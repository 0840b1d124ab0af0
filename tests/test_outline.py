"""Outline meshing: quality, exact area and boundary, lines as edges, determinism, refusals."""

import numpy as np
import pytest

import shelljax as sj
from shelljax.mesh import MeshError
from shelljax.outline import mesh_outline, planarize, triangle_angles

SQUARE = np.array([(0, 0), (1, 0), (1, 1), (0, 1)], float)
L_SHAPE = np.array([(0, 0), (2, 0), (2, 1), (1, 1), (1, 2), (0, 2)], float)  # a concave corner
HOLE = np.array([(0.3, 0.3), (0.3, 0.6), (0.6, 0.6), (0.6, 0.3)], float)


def shoelace(p):
    p = np.asarray(p, float)
    return 0.5 * abs(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]))


def circle(r, k, phase=0.0):
    t = np.linspace(0, 2 * np.pi, k, endpoint=False) + phase
    return np.column_stack([r * np.cos(t), r * np.sin(t)])


def star(k=5, r_in=0.5):
    t = np.linspace(0, 2 * np.pi, 2 * k, endpoint=False)
    r = np.where(np.arange(2 * k) % 2 == 0, 1.0, r_in)
    return np.column_stack([r * np.cos(t), r * np.sin(t)])


def edge_lengths(sheet):
    e = sheet.edges
    return np.linalg.norm(sheet.vertices[e[:, 0]] - sheet.vertices[e[:, 1]], axis=1)


CASES = {
    "square": (SQUARE, ()),
    "L with a hole": (L_SHAPE, (HOLE,)),
    "annulus": (circle(1.0, 48), (circle(0.35, 24, 0.1),)),
    "star": (star(), ()),
    "two holes": (2 * SQUARE, (HOLE, HOLE + [0.8, 0.9])),
}


@pytest.mark.parametrize("name", CASES)
def test_quality_area_boundary_and_orientation(name):
    outer, holes = CASES[name]
    h = 0.08
    sheet = sj.Sheet.from_outline(outer, holes, edge_length=h)  # Sheet validates orientation
    assert triangle_angles(sheet.vertices, sheet.triangles).min() >= 25.0
    area = shoelace(outer) - sum(shoelace(q) for q in holes)
    assert abs(sheet.area - area) <= 1e-9 * area
    assert np.all(sheet.signed_areas > 0)
    # every outline point is a node, bit for bit, and on the boundary
    for poly in (outer, *holes):
        for q in np.asarray(poly, float):
            hit = np.flatnonzero((sheet.vertices == q).all(1))
            assert len(hit) == 1 and sheet.boundary_nodes[hit[0]]
    # one boundary loop per polygon, with the polygon's perimeter
    assert len(sheet.boundary_loops) == 1 + len(holes)

    def perimeter(p):
        return np.linalg.norm(p - np.roll(p, -1, 0), axis=1).sum()

    be = sheet.boundary_half_edges
    blen = np.linalg.norm(sheet.vertices[be[:, 0]] - sheet.vertices[be[:, 1]], axis=1).sum()
    want = sum(perimeter(np.asarray(p, float)) for p in (outer, *holes))
    assert blen == pytest.approx(want, rel=1e-12)
    # sizes near h
    L = edge_lengths(sheet)
    assert 0.8 * h <= np.median(L) <= 1.2 * h and L.max() <= 1.6 * h


def test_lines_become_edges_and_crossings_nodes():
    lines = [[(0, 0), (1, 1)], [(1, 0), (0, 1)], [(0, 0.5), (1, 0.5)], [(0.25, 0.25), (0.25, 0.75)]]
    m = mesh_outline([SQUARE], lines, edge_length=0.1)
    sheet = sj.Sheet(m.vertices, m.triangles)
    assert triangle_angles(m.vertices, m.triangles).min() >= 25.0
    assert np.any((m.vertices == [0.5, 0.5]).all(1))  # the crossing of both diagonals
    edges = {tuple(e) for e in sheet.edges.tolist()}
    for k, ln in enumerate(lines, start=1):  # source 0 is the loop
        mine = m.edges[m.sources == k]
        assert all(tuple(e) in edges for e in mine.tolist())
        a, b = np.asarray(ln, float)
        d = b - a
        for e in mine:  # every piece lies on the line and they cover it exactly
            for q in m.vertices[e]:
                assert abs(d[0] * (q - a)[1] - d[1] * (q - a)[0]) <= 1e-12
        length = np.linalg.norm(m.vertices[mine[:, 0]] - m.vertices[mine[:, 1]], axis=1).sum()
        assert length == pytest.approx(np.linalg.norm(d), rel=1e-12)
        assert not sheet.boundary_nodes[mine].all()  # interior lines are interior edges
    loop_edges = m.edges[m.sources == 0]
    assert len(loop_edges) == len(sheet.boundary_half_edges)


def test_same_planar_graph_same_mesh():
    lines = [[(0, 0), (1, 1)], [(0.5, 0.0), (0.5, 1.0)]]
    a = mesh_outline([SQUARE], lines, 0.1)
    # loops reversed and rotated, lines reversed and listed in the other order
    b = mesh_outline([np.roll(SQUARE[::-1], 1, axis=0)], [ln[::-1] for ln in lines[::-1]], 0.1)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.triangles, b.triangles)
    np.testing.assert_array_equal(a.edges, b.edges)


def test_small_input_angle_terminates_and_spares_only_that_corner():
    lines = [[(0, 0), (1, 0.15)]]  # 8.5 degrees to the bottom edge at the origin
    m = mesh_outline([SQUARE], lines, 0.07)
    ang = triangle_angles(m.vertices, m.triangles)
    worse = np.flatnonzero(ang.min(1) < 25.0)
    assert len(worse)
    # only triangles in the sharp wedge, close to its apex
    near = np.linalg.norm(m.vertices[m.triangles[worse]], axis=2).min(1)
    assert near.max() < 0.07
    assert ang.min() >= np.degrees(np.arctan(0.15)) - 0.5


def test_coarse_edge_length_and_default():
    s = sj.Sheet.from_outline(SQUARE, edge_length=10.0)
    assert s.area == pytest.approx(1.0, abs=1e-12)
    assert triangle_angles(s.vertices, s.triangles).min() >= 25.0
    d = sj.Sheet.from_outline(SQUARE)  # default: a 20th of the size
    assert 0.04 <= np.median(edge_lengths(d)) <= 0.06


def test_random_star_shaped_polygons():
    rng = np.random.default_rng(3)
    for _ in range(5):
        k = 10
        t = np.sort(rng.uniform(0, 2 * np.pi, k))
        r = rng.uniform(0.8, 1.0, k)
        p = np.column_stack([r * np.cos(t), r * np.sin(t)])
        s = sj.Sheet.from_outline(p, edge_length=0.1)
        assert abs(s.area - shoelace(p)) <= 1e-9
        ang = triangle_angles(s.vertices, s.triangles)
        # a random polygon may have a corner below 25 degrees: only there may angles be smaller
        corner = triangle_angles(p, np.array([[i - 1, i, (i + 1) % k] for i in range(k)]))[:, 1]
        assert ang.min() >= min(25.0, corner.min() - 1e-9)


def test_planarize_splits_crossings_and_touches():
    pts = np.array([(0, 0), (2, 0), (1, -1), (1, 1), (1, 0.0 + 0.0), (3, 0)], float)
    seg = np.array([(0, 1), (2, 3), (1, 5), (4, 3)])
    p, s, lab = planarize(pts, seg, np.arange(4), 1e-12)
    # (1, 0) is an input point on segments 0 and 1 (the touch and the crossing coincide)
    assert len(p) == 6
    key = {tuple(sorted(e)) for e in s.tolist()}
    assert len(key) == len(s)
    assert {(0, 4), (1, 4), (2, 4), (3, 4), (1, 5)} == key
    assert lab[[tuple(sorted(e)) for e in s.tolist()].index((3, 4))] == 1  # overlap: first wins


@pytest.mark.parametrize(
    "outer, kw, msg",
    [
        ([(0, 0), (1, 0)], {}, "at least 3"),
        ([(0, 0), (1, 0), (np.nan, 1)], {}, "finite"),
        (SQUARE, {"edge_length": -1.0}, "edge_length"),
        (SQUARE, {"min_angle": 40.0}, "min_angle"),
        ([(1, 1)] * 4, {}, "zero extent"),
        ([(0, 0), (1, 0), (2, 0)], {}, "zero area"),
    ],
)
def test_bad_input_is_refused(outer, kw, msg):
    with pytest.raises(MeshError, match=msg):
        sj.Sheet.from_outline(outer, **kw)


def test_crossing_or_touching_loops_are_refused():
    with pytest.raises(MeshError, match="cross or touch"):
        sj.Sheet.from_outline(SQUARE, [HOLE + [0.5, 0.0]])  # the hole pokes out
    with pytest.raises(MeshError, match="cross or touch"):
        sj.Sheet.from_outline([(0, 0), (2, 2), (2, 0), (0, 1)])  # a bow tie
    with pytest.raises(MeshError, match="cross or touch"):
        sj.Sheet.from_outline(SQUARE, [[(0, 0), (0.3, 0.1), (0.1, 0.3)]])  # hole on a corner


def test_lines_leaving_the_sheet_are_clipped():
    m = mesh_outline([SQUARE], [[(0.5, 0.5), (1.5, 0.5)], [(2, 2), (3, 3)]], 0.1)
    s = sj.Sheet(m.vertices, m.triangles)
    assert s.area == pytest.approx(1.0, abs=1e-12) and np.all(m.vertices <= 1.0)
    inner = m.edges[m.sources == 1]
    length = np.linalg.norm(m.vertices[inner[:, 0]] - m.vertices[inner[:, 1]], axis=1).sum()
    assert length == pytest.approx(0.5, rel=1e-12) and not np.any(m.sources == 2)


def test_max_nodes_refuses():
    with pytest.raises(MeshError, match="max_nodes"):
        mesh_outline([SQUARE], edge_length=0.01, max_nodes=500)


# ---------------------------------------------------------------------- free cuts
def boundary_length(sheet):
    be = sheet.boundary_half_edges
    return np.linalg.norm(sheet.vertices[be[:, 0]] - sheet.vertices[be[:, 1]], axis=1).sum()


def piece_areas(sheet):
    lab = sheet.components()
    return np.sort(np.bincount(lab, weights=sheet.areas))


def test_free_slit_follows_the_polyline_and_keeps_node_ids():
    scene = sj.Scene.rectangle(2.0, 2.0, 10, 10).fix([0, 5])
    pts = [(0.0, 0.37), (0.71, 0.93), (1.23, 1.1)]  # off the grid, from the border inwards
    cut = scene.cut_polyline(pts, snap=False)
    old, new = scene.sheet, cut.sheet
    np.testing.assert_array_equal(new.vertices[: old.n_nodes], old.vertices)  # ids and places
    assert cut.fixed == scene.fixed and cut.template is None and len(cut.cuts) == 1
    assert new.area == pytest.approx(4.0, abs=1e-12)
    L = np.linalg.norm(np.diff(np.asarray(pts), axis=0), axis=1).sum()
    assert boundary_length(new) == pytest.approx(8.0 + 2 * L, rel=1e-12)
    for q in pts[1:-1]:  # an inner vertex of the polyline: a node and its copy
        assert ((new.vertices == q).all(1)).sum() == 2
    assert ((new.vertices == pts[-1]).all(1)).sum() == 1  # the slit's tip
    assert triangle_angles(new.vertices, new.triangles).min() > 10.0
    assert np.isfinite(cut.assembler.energy(cut.initial_state()))
    assert scene.sheet is old  # the scene is unchanged


def test_free_closed_loop_cuts_out_the_polygon():
    loop = [(0.3, 0.3), (1.7, 0.4), (1.2, 1.6), (0.3, 0.3)]
    cut = sj.Scene.rectangle(2.0, 2.0, 10, 10).cut_polyline(loop, snap=False)
    inner = shoelace(loop[:-1])
    np.testing.assert_allclose(piece_areas(cut.sheet), [inner, 4.0 - inner], rtol=1e-12)


def test_free_cut_across_the_sheet_clips_at_the_border_and_moves_creases():
    scene = sj.Scene.rectangle(2.0, 2.0, 10, 10)
    s = scene.sheet
    vert = [tuple(e) for e in s.edges.tolist() if np.allclose(s.vertices[e, 0], 1.0)]
    for e in vert:
        if s.edge_triangles[s.edges.tolist().index(list(e)), 1] >= 0:
            scene = scene.crease(e, -0.4, 0.5)
    cut = scene.cut_polyline([(-0.1, 0.35), (2.1, 0.79)], snap=False)  # y = 0.37 + 0.2 x
    np.testing.assert_allclose(piece_areas(cut.sheet), [0.74 + 0.4, 4.0 - 1.14], rtol=1e-12)
    v = cut.sheet.vertices
    on_line = [c for c in cut.creases if np.allclose(v[list(c.edge), 0], 1.0)]
    assert len(on_line) == len(cut.creases)
    assert {(c.rest_angle, c.stiffness) for c in on_line} == {(-0.4, 0.5)}
    # the crease line x = 1 (all its edges are interior) is still covered on both sides
    length = sum(abs(v[c.edge[0], 1] - v[c.edge[1], 1]) for c in on_line)
    assert length == pytest.approx(2.0, rel=1e-12)
    assert np.isclose(v, [1.0, 0.57], atol=1e-12).all(1).sum() == 2  # the crossing, both sides


def test_free_cut_refusals_leave_the_scene_unchanged():
    scene = sj.Scene.rectangle(2.0, 2.0, 10, 10)
    with pytest.raises(sj.SceneError, match="misses the sheet"):
        scene.cut_polyline([(5.0, 5.0), (6.0, 6.0)], snap=False)
    for border in ([(-0.2, -1e-3), (2.2, -1e-3)], [(0.0, 0.0), (2.0, 0.0)]):
        # just off the sheet, and along its border: nothing would be cut
        with pytest.raises(sj.SceneError, match="no interior edge"):
            scene.cut_polyline(border, snap=False)
    once = scene.cut([55, 56, 57, 58, 59, 60])  # a straight cut along y = 1, border to border
    with pytest.raises(sj.SceneError, match="earlier cut"):
        once.cut_polyline([(1.03, 0.5), (1.03, 1.5)], snap=False)
    pinned = scene.add_pin(sj.Handle((1.0, 1.0), size=0.1), sj.Handle((0.3, 1.7), size=0.1))
    with pytest.raises(sj.SceneError, match="pin"):
        pinned.cut_polyline([(0.0, 1.01), (2.0, 0.99)], snap=False)
    kept = pinned.cut_polyline([(0.0, 0.31), (2.0, 0.43)], snap=False)
    assert kept.pins == pinned.pins
