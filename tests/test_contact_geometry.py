"""Host-side contact geometry: edge–edge pairs, edge–edge CCD, the step bound with
edge–edge pairs (a crossing point–triangle CCD misses), and the exact triangle–triangle
intersection check, against brute force and (when installed) the IPC Toolkit."""

from fractions import Fraction

import numpy as np
import pytest

import shelljax as sj
from shelljax import contact_geometry as geo


def test_edge_edge_pairs_find_every_pair_sharing_no_node():
    sheet = sj.Sheet.rectangle(1.0, 1.0, 4, 4)
    x = sheet.flat_state(0.0)
    e = sheet.edges
    ex = geo.Exclusions.none()
    pairs, d = geo.edge_edge_pairs(x, e, 10.0, ex)
    want = {
        (i, j) for i in range(len(e)) for j in range(i + 1, len(e)) if not (set(e[j]) & set(e[i]))
    }
    assert {tuple(p) for p in pairs.tolist()} == want
    assert np.all(pairs[:, 0] < pairs[:, 1])
    s, _ = geo.ee_distance2(*(x[e[pairs[:, k]][:, m]] for k in (0, 1) for m in (0, 1)))
    np.testing.assert_allclose(d, np.sqrt(s))
    near, dn = geo.edge_edge_pairs(x, e, 0.5, ex)
    assert (
        len(near)
        and dn.max() < 0.5
        and len(near) < len(want)
        and set(map(tuple, near.tolist())) <= want
    )


def _cross_scene():
    """Two triangles: T1 (0, 1, 2) flat, a sliver along the x axis; T2 (3, 4, 5) in the
    plane x = 0.5 above it, its lower edge 3-4 along y at z = 0.2, wider than T1."""
    x = np.array(
        [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.3, -0.05, 0.0],
            [0.5, -0.5, 0.2],
            [0.5, 0.5, 0.2],
            [0.5, 0.0, 1.0],
        ]
    )
    tris = np.array([[0, 1, 2], [3, 4, 5]])
    edges = geo.mesh_edges(tris)
    return x, tris, edges, geo.Exclusions.none()


def test_edge_edge_ccd_time_of_impact():
    x, tris, edges, _ = _cross_scene()
    dx = np.zeros_like(x)
    dx[3:, 2] = -0.4  # the lower edge of T2 crosses edge 0-1 at t = 0.5
    ia = int(np.flatnonzero((edges == [0, 1]).all(1))[0])
    ib = int(np.flatnonzero((edges == [3, 4]).all(1))[0])
    toi, reliable = geo.ee_toi(x, dx, np.array([[ia, ib]]), edges)
    assert reliable[0] and toi[0] == pytest.approx(0.5, abs=1e-12) and toi[0] <= 0.5
    sideways = np.zeros_like(x)
    sideways[3:, 0] = 2.0  # slides past in its plane's normal direction, above: no impact
    toi, _ = geo.ee_toi(x, sideways, np.array([[ia, ib]]), edges)
    assert toi[0] == 1.0


def test_step_bound_catches_an_edge_crossing_point_triangle_misses():
    x, tris, edges, ex = _cross_scene()
    dx = np.zeros_like(x)
    dx[3:, 2] = -0.4
    kw = dict(triangles=tris, excluded=ex, nodes=np.arange(6))
    pt_only = geo.safe_step(x, dx, **kw)
    assert pt_only == 1.0  # no node passes through a triangle: PT CCD sees nothing
    # ...but the step intersects the triangles
    assert len(geo.intersecting_triangle_pairs(x + dx, tris)) == 1
    a = geo.safe_step(x, dx, edges=edges, **kw)
    assert a == pytest.approx(0.8 * 0.5, rel=1e-9)
    assert geo.is_intersection_free(x + a * dx, tris, backend="numpy")


def test_intersection_check_cases():
    base = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])

    def check(other):
        x = np.vstack([base, other])
        return len(geo.intersecting_triangle_pairs(x, np.array([[0, 1, 2], [3, 4, 5]])))

    assert check([[0.2, 0.2, -0.5], [0.3, 0.2, 0.5], [0.2, 0.3, 0.5]]) == 1  # pierces it
    assert check([[0.2, 0.2, 0.1], [0.3, 0.2, 0.5], [0.2, 0.3, 0.5]]) == 0  # above it
    assert check([[0.2, 0.2, 0.0], [0.3, 0.2, 0.5], [0.2, 0.3, 0.5]]) == 0  # vertex touches
    assert check([[0.2, 0.2, 0.0], [0.3, 0.2, 0.0], [0.2, 0.3, 0.7]]) == 0  # edge lies on it
    assert check([[0.1, 0.1, 0.0], [0.6, 0.1, 0.0], [0.1, 0.6, 0.0]]) == 1  # coplanar inside
    assert check([[0.2, 0.2, 0.0], [1.2, 0.2, 0.0], [0.2, 1.2, 0.0]]) == 1  # coplanar overlap
    assert check([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0]]) == 0  # cut lips side by side
    assert check([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]) == 1  # coincident copies
    # triangles sharing a vertex are never reported, even folded through each other
    x = np.vstack([base, [[0.3, 0.3, -0.5], [0.3, 0.3, 0.5]]])
    assert len(geo.intersecting_triangle_pairs(x, np.array([[0, 1, 2], [0, 3, 4]]))) == 0


def test_orientation_is_exact_where_float_rounding_decides():
    rng = np.random.default_rng(3)
    a, b, c = rng.normal(size=(3, 3))
    # points within a few ulps of the plane of a, b, c: the float64 determinant's sign is
    # unreliable there; the filtered predicate must match exact rational arithmetic
    n = np.cross(b - a, c - a)
    d = a + 0.3 * (b - a) + 0.4 * (c - a) + np.outer(np.arange(-3, 4) * 1e-17, n)
    want = []
    for p in d:
        U = [Fraction(float(a[i])) - Fraction(float(p[i])) for i in range(3)]
        V = [Fraction(float(b[i])) - Fraction(float(p[i])) for i in range(3)]
        W = [Fraction(float(c[i])) - Fraction(float(p[i])) for i in range(3)]
        det = (
            U[0] * (V[1] * W[2] - V[2] * W[1])
            + U[1] * (V[2] * W[0] - V[0] * W[2])
            + U[2] * (V[0] * W[1] - V[1] * W[0])
        )
        want.append((det > 0) - (det < 0))
    k = len(d)
    got = geo._orient3d(np.tile(a, (k, 1)), np.tile(b, (k, 1)), np.tile(c, (k, 1)), d)
    assert got.tolist() == want and len(set(want)) >= 2


def _crumpled(seed):
    """A 6x6 sheet with random vertical noise folded over itself: self-intersecting."""
    sheet = sj.Sheet.rectangle(1.0, 1.0, 6, 6)
    x = sheet.flat_state(0.0)
    rng = np.random.default_rng(seed)
    y = x[:, 1]
    x[:, 1] = np.where(y > 0.5, 1.0 - y, y)  # the top half flipped onto the bottom half
    x[:, 2] = np.where(y > 0.5, 0.02, 0.0) + 0.05 * rng.normal(size=len(x))
    return x, sheet.triangles


def test_intersection_check_against_brute_force_pairs():
    x, tri = _crumpled(0)
    got = {tuple(p) for p in geo.intersecting_triangle_pairs(x, tri).tolist()}
    assert got  # the noisy layers cross
    brute = set()  # every pair, no broad phase
    m = len(tri)
    I, J = np.triu_indices(m, 1)
    share = (tri[I][:, :, None] == tri[J][:, None, :]).any((1, 2))
    I, J = I[~share], J[~share]
    A, B = x[tri[I]], x[tri[J]]
    hit = np.zeros(len(I), bool)
    for S, T in ((A, B), (B, A)):
        for e in range(3):
            hit |= geo._segment_crosses_triangle(
                S[:, e], S[:, (e + 1) % 3], T[:, 0], T[:, 1], T[:, 2]
            )
    brute = {(int(i), int(j)) for i, j in zip(I[hit], J[hit], strict=True)}
    assert got == brute
    assert not geo.is_intersection_free(x, tri, backend="numpy")
    flat = sj.Sheet.rectangle(1.0, 1.0, 6, 6).flat_state(0.1)
    assert geo.is_intersection_free(flat, tri, backend="numpy")


def test_bad_input_and_backend_are_refused():
    x, tri = _crumpled(1)
    bad = x.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        geo.intersecting_triangle_pairs(bad, tri)
    with pytest.raises(ValueError, match="backend"):
        geo.is_intersection_free(x, tri, backend="cgal")


@pytest.mark.skipif(not geo.HAVE_IPCTK, reason="ipctk (optional) is not installed")
def test_ipctk_agrees_with_the_numpy_fallback():
    import ipctk

    for seed in range(4):
        x, tri = _crumpled(seed)
        for y in (x, x * [1, 1, 0.01]):  # crossing layers, and squashed nearly flat
            assert geo.is_intersection_free(y, tri, backend="ipctk") == geo.is_intersection_free(
                y, tri, backend="numpy"
            )
    # step bounds: ours is conservative against tight-inclusion CCD on the same step
    x, tris, edges, ex = _cross_scene()
    dx = np.zeros_like(x)
    dx[3:, 2] = -0.4
    mesh = ipctk.CollisionMesh(
        np.asfortranarray(x), np.asfortranarray(edges, np.int32), np.asfortranarray(tris, np.int32)
    )
    t_ipc = ipctk.compute_collision_free_stepsize(
        mesh, np.asfortranarray(x), np.asfortranarray(x + dx)
    )
    ours = geo.safe_step(x, dx, triangles=tris, excluded=ex, nodes=np.arange(6), edges=edges)
    assert 0 < ours <= t_ipc < 0.5 + 1e-9


@pytest.mark.parametrize("seed", range(4))
def test_box_pairs_equal_brute_force_with_huge_and_degenerate_boxes(seed):
    rng = np.random.default_rng(seed)
    lo = rng.uniform(-1, 1, (300, 3))
    size = rng.exponential(0.05, (300, 3))
    size[:3] = 5.0  # boxes far larger than the rest coarsen the grid
    size[3:10] = 0.0  # points
    hi = lo + size
    lo2, hi2 = lo[:120] + 0.03, hi[:120] + 0.03

    def brute(la, ha, lb, hb):
        ov = np.all((la[:, None] <= hb[None]) & (lb[None] <= ha[:, None]), axis=2)
        return np.argwhere(ov)

    def sort(p):
        return p[np.lexsort((p[:, 1], p[:, 0]))]

    got = sort(geo.box_pairs(lo, hi))
    want = brute(lo, hi, lo, hi)
    want = want[want[:, 0] < want[:, 1]]
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(sort(geo.box_pairs(lo, hi, lo2, hi2)), brute(lo, hi, lo2, hi2))
    # boxes of one size: the tree alone
    lo3 = lo[10:]
    one = brute(lo3, lo3 + 0.05, lo3, lo3 + 0.05)
    np.testing.assert_array_equal(sort(geo.box_pairs(lo3, lo3 + 0.05)), one[one[:, 0] < one[:, 1]])
    assert geo.box_pairs(lo[:0], hi[:0], lo2, hi2).shape == (0, 2)


def test_host_dot_and_cross_by_components_equal_numpys_reductions(rng):
    """The host geometry's dot and cross products, written by components for speed, are
    NumPy's own values bit for bit (the same products and additions in the same order),
    on rows of any leading shape, and the JAX path is unchanged."""
    import jax.numpy as jnp

    for shape in ((1000, 3), (7, 4, 3)):
        u, v = rng.normal(size=shape), rng.normal(size=shape) * 1e3
        np.testing.assert_array_equal(geo._dot(u, v), np.sum(u * v, axis=-1))
        np.testing.assert_array_equal(geo._cross(u, v), np.cross(u, v))
        np.testing.assert_allclose(geo._cross(u, v, jnp), np.cross(u, v), rtol=1e-15, atol=1e-12)


def test_triangle_normals_are_unit_oriented_by_corner_order_and_zero_when_degenerate():
    P = np.array(
        [
            [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 3.0, 0.0]],  # counter-clockwise in z
            [[0.0, 0.0, 0.0], [0.0, 3.0, 0.0], [2.0, 0.0, 0.0]],  # the same, turned over
            [[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [2.0, 2.0, 2.0]],  # collinear
        ]
    )
    n = geo.triangle_normals(P)
    np.testing.assert_array_equal(n, [[0, 0, 1], [0, 0, -1], [0, 0, 0]])
    assert np.all(np.isfinite(n))
