"""Sheets: rectangle patterns, derived topology, rest-shape checks, point location."""

import numpy as np
import pytest

from shelljax import MeshError, Sheet

PATTERNS = ("regular", "alternating", "equilateral")


def _expected_counts(pattern: str, nx: int, ny: int) -> tuple[int, int]:
    """(nodes, triangles) of a rectangle; equilateral odd rows carry one extra node."""
    if pattern == "equilateral":
        odd = ny // 2 + (ny % 2)  # rows 1, 3, ...
        return (ny + 1) * (nx + 1) + odd, ny * (2 * nx + 1)
    return (nx + 1) * (ny + 1), 2 * nx * ny


@pytest.mark.parametrize("pattern", PATTERNS)
@pytest.mark.parametrize("nx,ny", [(1, 1), (3, 2), (4, 5)])
def test_rectangle_is_a_valid_disk(pattern, nx, ny):
    s = Sheet.rectangle(2.1, 3.0, nx, ny, pattern)
    n, m = _expected_counts(pattern, nx, ny)
    assert (s.n_nodes, s.n_triangles) == (n, m)
    assert np.all(s.signed_areas > 0)
    np.testing.assert_allclose(s.area, 2.1 * 3.0, rtol=1e-12)
    np.testing.assert_allclose(s.nodal_areas.sum(), s.area, rtol=1e-12)
    E = len(s.edges)
    assert n - E + m == 1  # Euler characteristic of a disk
    boundary = int((s.edge_triangles[:, 1] < 0).sum())
    assert len(s.hinges) == E - boundary  # hinges are exactly the interior edges
    assert len(s.boundary_loops) == 1
    loop = s.boundary_loops[0]
    assert len(loop) == boundary == len(np.unique(loop))
    # the loop runs counter-clockwise around the sheet (positive shoelace area)
    p = s.vertices[loop]
    shoelace = 0.5 * np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])
    np.testing.assert_allclose(shoelace, s.area, rtol=1e-12)
    assert s.boundary_nodes.sum() == boundary
    assert s.n_components == 1


def test_patterns_differ_and_alternate():
    reg, alt = (Sheet.rectangle(1.0, 1.0, 4, 4, p) for p in ("regular", "alternating"))
    key = lambda s: {tuple(sorted(t)) for t in s.triangles.tolist()}
    assert key(reg) != key(alt)
    # regular: every quad has the same diagonal direction (a -> c); alternating: both
    d = lambda s: {np.sign(np.prod(np.diff(s.vertices[e], axis=0))) for e in s.edges}
    assert d(reg) == {0.0, 1.0} and d(alt) == {-1.0, 0.0, 1.0}
    eq = Sheet.rectangle(1.0, 0.866, 4, 4, "equilateral")
    lengths = np.linalg.norm(np.diff(eq.vertices[eq.edges], axis=1)[:, 0], axis=1)
    inner = eq.edges[~eq.boundary_nodes[eq.edges].any(1)]
    li = np.linalg.norm(np.diff(eq.vertices[inner], axis=1)[:, 0], axis=1)
    np.testing.assert_allclose(li, 0.25, rtol=2e-3)  # interior triangles near-equilateral
    assert lengths.min() > 0.1


@pytest.mark.parametrize("pattern", PATTERNS)
def test_hinge_orientation(pattern):
    s = Sheet.rectangle(1.0, 1.5, 3, 4, pattern)
    tris = {tuple(np.roll(t, -k)) for t in s.triangles.tolist() for k in range(3)}
    v = s.vertices
    for h in s.hinges.tolist():
        x0, x1, x2, x3 = h
        assert (x0, x1, x2) in tris and (x1, x0, x3) in tris  # both CCW triangles of the sheet
        for a, b, c in ((x0, x1, x2), (x1, x0, x3)):
            u, w = v[b] - v[a], v[c] - v[a]
            assert u[0] * w[1] - u[1] * w[0] > 0
    e = s.edges[s.hinge_edges]
    np.testing.assert_array_equal(np.sort(s.hinges[:, :2], axis=1), e)


@pytest.mark.parametrize("pattern", PATTERNS)
def test_adjacency_is_ordered_counter_clockwise(pattern):
    s = Sheet.rectangle(1.0, 1.0, 3, 3, pattern)
    tris = {tuple(np.roll(t, -k)) for t in s.triangles.tolist() for k in range(3)}
    for v in range(s.n_nodes):
        adj = s.adjacency(v)
        neighbours = {int(b) for e in s.edges if v in e for b in e if b != v}
        assert set(adj) == neighbours and len(adj) == len(neighbours)
        pairs = list(zip(adj[:-1], adj[1:], strict=True))
        if not s.boundary_nodes[v]:
            pairs.append((adj[-1], adj[0]))  # closed fan
        else:
            # an open fan starts and ends on boundary neighbours
            assert s.boundary_nodes[adj[0]] and s.boundary_nodes[adj[-1]]
        for a, b in pairs:
            assert (v, a, b) in tris  # consecutive neighbours span a CCW triangle


def _tri_sheet(verts, tris):
    return Sheet(np.asarray(verts, float), np.asarray(tris))


SQUARE = [[0, 0], [1, 0], [1, 1], [0, 1]]


def test_cut_copies_on_the_boundary_are_legal():
    # two squares side by side whose shared side is split (a cut): nodes 1/4 and 2/5 coincide
    v = [[0, 0], [1, 0], [1, 1], [0, 1], [1, 0], [1, 1], [2, 0], [2, 1]]
    s = _tri_sheet(v, [[0, 1, 2], [0, 2, 3], [4, 6, 7], [4, 7, 5]])
    assert s.n_components == 2 and len(s.boundary_loops) == 2


def test_valid_small_sheet_and_topology():
    s = _tri_sheet(SQUARE, [[0, 1, 2], [0, 2, 3]])
    assert s.hinges.tolist() == [[0, 2, 3, 1]]
    assert s.adjacency(0) == (1, 2, 3)
    assert s.boundary_loops[0].tolist() == [0, 1, 2, 3]


@pytest.mark.parametrize(
    "verts,tris,match",
    [
        ([[0, 0], [1, 0], [2, 0], [0, 1]], [[0, 1, 2], [0, 1, 3]], r"degenerate.*\b0\b"),
        (SQUARE, [[0, 1, 2], [0, 3, 2]], r"inverted.*\b1\b"),
        (SQUARE, [[0, 1, 2], [0, 2, 4]], r"triangles 1 reference unknown node ids"),
        (SQUARE, [[0, 1, 1], [0, 2, 3]], r"triangles 0 repeat a node"),
        (
            # an unmerged extra triangle whose corner 9 sits on interior node 4
            [[x, y] for y in (0, 0.5, 1) for x in (0, 0.5, 1)] + [[0.5, 0.5], [2, 0], [2, 1]],
            [[0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4], [3, 4, 7], [3, 7, 6]]
            + [[4, 5, 8], [4, 8, 7], [9, 10, 11]],
            r"duplicate nodes.*4, 9",
        ),
        (
            [[0, 0], [1, 0], [0, 1], [1e-14, 0]],  # the same triangle twice, unmerged
            [[0, 1, 2], [3, 1, 2]],
            r"inconsistently oriented triangles across edges 2",
        ),
        (
            [[0, 0], [1, 0], [0.5, 1], [0.5, -1], [0.6, 0.4]],
            [[0, 1, 2], [1, 0, 3], [0, 1, 4]],
            r"non-manifold edges.*between nodes 0, 1",
        ),
        (
            [[0, 0], [1, 0], [0, 1], [-1, 0], [0, -1]],
            [[0, 1, 2], [0, 3, 4]],
            r"non-manifold vertices.*\b0\b",
        ),
        (SQUARE + [[5, 5]], [[0, 1, 2], [0, 2, 3]], r"nodes 4 belong to no triangle"),
        ([[0, 0], [1, 0], [np.nan, 1]], [[0, 1, 2]], r"non-finite.*\b2\b"),
    ],
    ids=[
        "degenerate",
        "inverted",
        "unknown_id",
        "repeated",
        "duplicate",
        "overlap",
        "nonmanifold_edge",
        "nonmanifold_vertex",
        "unused",
        "nan",
    ],
)
def test_rest_shape_checks_name_the_elements(verts, tris, match):
    with pytest.raises(MeshError, match=match):
        _tri_sheet(verts, tris)


def test_bad_shapes_and_patterns():
    with pytest.raises(MeshError, match="shape"):
        Sheet(np.zeros((3, 3)), np.array([[0, 1, 2]]))
    with pytest.raises(MeshError, match="unknown pattern 'hex'"):
        Sheet.rectangle(pattern="hex")
    with pytest.raises(MeshError, match="nx and ny"):
        Sheet.rectangle(nx=0)
    with pytest.raises(MeshError, match="unknown node ids 99"):
        Sheet.rectangle(1, 1, 1, 1).adjacency(99)


def test_sheet_is_immutable():
    s = Sheet.rectangle(1, 1, 2, 2)
    with pytest.raises(ValueError):
        s.vertices[0, 0] = 5.0
    with pytest.raises(AttributeError):
        s.vertices = np.zeros((9, 2))


def test_locate(rng):
    s = Sheet.rectangle(2.1, 3.0, 5, 7, "alternating")
    pts = rng.uniform([0, 0], [2.1, 3.0], size=(20, 2))
    pts = np.vstack([pts, s.vertices[[0, 7, 20]], [[2.1, 3.0], [1.05, 0.0]]])
    for q, sp in zip(pts, s.locate(pts), strict=True):
        w = np.asarray(sp.weights)
        assert np.all(w >= 0) and w.sum() == pytest.approx(1.0)
        np.testing.assert_allclose(s.point_position(sp), q, atol=1e-12)
        x3 = s.flat_state(0.0)
        np.testing.assert_allclose(s.point_position(sp, x3)[:2], q, atol=1e-12)
    for off in ([-0.01, 1.0], [1.0, 3.001], [5.0, 5.0]):
        with pytest.raises(MeshError, match="off the sheet"):
            s.locate([off])
    with pytest.raises(MeshError, match="finite"):
        s.locate([[np.nan, 0.0]])


def test_locate_refuses_points_in_a_hole():
    # a 3x3 grid of unit squares with the middle one removed
    full = Sheet.rectangle(3.0, 3.0, 3, 3)
    centroids = full.vertices[full.triangles].mean(1)
    keep = ~((centroids > 1).all(1) & (centroids < 2).all(1))
    s = Sheet(full.vertices, full.triangles[keep])
    assert len(s.boundary_loops) == 2
    assert len(s.vertices) - len(s.edges) + s.n_triangles == 0  # annulus
    with pytest.raises(MeshError, match="off the sheet"):
        s.locate([[1.5, 1.5]])
    assert s.locate([[0.5, 1.5]])[0].triangle >= 0


def test_flat_state_is_a_shallow_bowl():
    s = Sheet.rectangle(2.0, 2.0, 4, 4)
    x = s.flat_state(0.05)
    np.testing.assert_array_equal(x[:, :2], s.vertices)
    assert x[:, 2].min() == 0.0 and x[:, 2].max() == pytest.approx(0.05 * 2.0 / 8 * 2)
    assert np.all(s.flat_state(0.0)[:, 2] == 0)
