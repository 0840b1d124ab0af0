"""Host-side contact geometry (NumPy/SciPy; optionally the IPC Toolkit): distances,
broad phase, continuous collision detection (CCD) and triangle–triangle intersection.

Nothing here is differentiated. The distance functions are written once for an array
module ``xp`` (``numpy`` here, ``jax.numpy`` in :mod:`shelljax.elements.contact`'s
kernels), so the host and the kernels classify closest features identically.

* distances: :func:`pt_distance2` (point–triangle), :func:`ee_distance2`
  (segment–segment), each returning (squared distance, closest-feature case);
* broad phase: :func:`point_triangle_pairs`, :func:`edge_edge_pairs` (a grid hash of
  the primitives' boxes, :func:`box_pairs`, static or swept over a step, then exact
  distances), never returning pairs that share a node or are listed in
  :class:`Exclusions`;
* CCD: :func:`pt_toi`, :func:`ee_toi` (roots of the coplanarity cubic of linear
  trajectories), combined into the conservative line-search bound :func:`safe_step`;
* normals: :func:`triangle_normals` (the seams' mend, the pins' sides, the pictures);
* intersection: :func:`intersecting_triangle_pairs`, :func:`is_intersection_free`
  (orientation predicates with a float64 error filter and exact rational fallback).

The IPC Toolkit (``pip install ipctk``, the ``contact`` extra) is used where it is
installed and asked for (``backend="ipctk"`` / ``"auto"``); every function has its own
NumPy path, which is the reference the tests compare it with.
"""

from __future__ import annotations

from fractions import Fraction
from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

try:  # optional: the IPC Toolkit's broad phase, tight-inclusion CCD, intersection test
    import ipctk as _ipctk
except ImportError:  # pragma: no cover - depends on the environment
    _ipctk = None

__all__ = [
    "HAVE_IPCTK",
    "PT_CASES",
    "EE_CASES",
    "pt_distance2",
    "ee_distance2",
    "pt_distances",
    "ee_distances",
    "Exclusions",
    "mesh_edges",
    "triangle_normals",
    "box_pairs",
    "point_triangle_pairs",
    "edge_edge_pairs",
    "pt_toi",
    "ee_toi",
    "safe_step",
    "intersecting_triangle_pairs",
    "is_intersection_free",
]

#: whether the optional IPC Toolkit bindings are importable
HAVE_IPCTK = _ipctk is not None

#: point–triangle closest-feature cases, indexed by :func:`pt_distance2`'s case id
PT_CASES = ("face", "edge01", "edge12", "edge20", "vertex0", "vertex1", "vertex2")
#: segment–segment closest-feature cases, indexed by :func:`ee_distance2`'s case id:
#: both interiors (the lines), a vertex of one edge against the other's interior, or
#: two vertices (``a0_b1``: vertex 0 of edge a, vertex 1 of edge b)
EE_CASES = (
    "edge_edge",
    "a0_edge",
    "a1_edge",
    "edge_b0",
    "edge_b1",
    "a0_b0",
    "a0_b1",
    "a1_b0",
    "a1_b1",
)
#: the fraction of the first impact a bounded step goes (:func:`safe_step`)
STEP_FRACTION = 0.8
#: edges with sin²(angle) below this are treated as parallel when classifying
PARALLEL_SIN2 = 1e-10
# below it a denominator counts as 0 (a degenerate primitive, or the line case of exactly
# parallel edges, which the classification never selects): its square stays a normal
# float64, so autodiff's -num/den² through the unused branch is finite (0, not NaN)
_TINY = 1e-150


def _dot(u, v, xp=np):
    """Row-wise dot products of (..., 3) arrays."""
    if xp is np:
        # by components: NumPy's sum over a length-3 axis costs ~5x the products (the
        # same additions in the same order, so the same values)
        return u[..., 0] * v[..., 0] + u[..., 1] * v[..., 1] + u[..., 2] * v[..., 2]
    return xp.sum(u * v, axis=-1)


def _cross(u, v, xp=np):
    """Row-wise cross products of (..., 3) arrays."""
    if xp is np:  # by components: ~5x faster than np.cross on (P, 3) rows, same values
        u0, u1, u2, v0, v1, v2 = u[..., 0], u[..., 1], u[..., 2], v[..., 0], v[..., 1], v[..., 2]
        return np.stack([u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0], axis=-1)
    return xp.cross(u, v)


def _ratio(num, den, xp):
    """num / den where den > _TINY, else 0, with finite derivatives either way."""
    ok = den > _TINY
    return xp.where(ok, num / xp.where(ok, den, 1.0), 0.0)


def _line2(q, u, e, xp):
    """Squared distance of points q to the lines u + t e, all (..., 3)."""
    w = _cross(q - u, e, xp)
    return _ratio(_dot(w, w, xp), _dot(e, e, xp), xp)


def _plane2(q, u, v, xp):
    """Squared distance of q (relative to a point of the plane) to the plane spanned by
    u and v, all (..., 3): the face case of a point and a triangle, the lines' case of
    two edges."""
    n = _cross(u, v, xp)
    return _ratio(_dot(q, n, xp) ** 2, _dot(n, n, xp), xp)


# ---------------------------------------------------------------------------- distances
def pt_distance2(p, a, b, c, xp=np):
    """(squared distance, case id) of points p to triangles (a, b, c), all (..., 3).

    Ericson's region tests (Real-Time Collision Detection 5.1.5) pick the closest feature
    (:data:`PT_CASES`); each case is a squared distance with non-vanishing denominators
    for non-degenerate triangles.
    """
    ab, ac, ap = b - a, c - a, p - a
    bp, cp = p - b, p - c
    d1, d2 = _dot(ab, ap, xp), _dot(ac, ap, xp)
    d3, d4 = _dot(ab, bp, xp), _dot(ac, bp, xp)
    d5, d6 = _dot(ab, cp, xp), _dot(ac, cp, xp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    # the first of Ericson's tests that holds wins, so apply them from the last to the first
    case = xp.zeros(np.shape(d1), dtype=np.int32)
    case = xp.where((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), 2, case)  # edge bc
    case = xp.where((vb <= 0) & (d2 >= 0) & (d6 <= 0), 3, case)  # edge ca
    case = xp.where((d6 >= 0) & (d5 <= d6), 6, case)  # vertex c
    case = xp.where((vc <= 0) & (d1 >= 0) & (d3 <= 0), 1, case)  # edge ab
    case = xp.where((d3 >= 0) & (d4 <= d3), 5, case)  # vertex b
    case = xp.where((d1 <= 0) & (d2 <= 0), 4, case)  # vertex a
    cands = [
        _plane2(ap, ab, ac, xp),
        _line2(p, a, ab, xp),
        _line2(p, b, c - b, xp),
        _line2(p, c, a - c, xp),
        _dot(ap, ap, xp),
        _dot(bp, bp, xp),
        _dot(cp, cp, xp),
    ]
    s = cands[0]
    for k in range(1, 7):
        s = xp.where(case == k, cands[k], s)
    return s, case


def ee_distance2(a0, a1, b0, b1, xp=np):
    """(squared distance, case id) of segments a0a1 to b0b1, all (..., 3).

    The closest parameters (s on a, t on b) are found by clamping (Ericson 5.1.9) only
    to classify the closest features (:data:`EE_CASES`); the distance of each case is
    then a squared distance with a non-vanishing denominator: ``|u × v|²`` for the
    lines (used only when ``sin²∠ > PARALLEL_SIN2``), ``|u|²``/``|v|²`` for a vertex
    against an edge, none for two vertices. Nearly parallel edges are classified with
    s = 0 first (a vertex of a against b), as for parallel ones.
    """
    u, v, w = a1 - a0, b1 - b0, a0 - b0
    A, B, C = _dot(u, u, xp), _dot(u, v, xp), _dot(v, v, xp)
    D, E = _dot(u, w, xp), _dot(v, w, xp)
    den = A * C - B * B
    parallel = den <= PARALLEL_SIN2 * A * C
    # s: 0 interior, 1 at a0, 2 at a1 (same for t); first the unclamped line solution
    sN = xp.where(parallel, 0.0, B * E - C * D)
    sD = xp.where(parallel, 1.0, den)
    tN = xp.where(parallel, E, A * E - B * D)
    tD = xp.where(parallel, C, den)
    sflag = xp.where(parallel, 1, 0)
    lo = ~parallel & (sN <= 0)
    hi = ~parallel & ~lo & (sN >= sD)
    sflag = xp.where(lo, 1, xp.where(hi, 2, sflag))
    tN = xp.where(lo, E, xp.where(hi, E + B, tN))
    tD = xp.where(lo | hi, C, tD)
    # clamp t, re-solving s for the clamped end
    t_lo, t_hi = tN <= 0, tN >= tD
    tflag = xp.where(t_lo, 1, xp.where(t_hi, 2, 0))
    sn = xp.where(t_lo, -D, -D + B)  # s·A at the end t = 0 / t = 1
    s_re = xp.where(sn <= 0, 1, xp.where(sn >= A, 2, 0))
    sflag = xp.where(t_lo | t_hi, s_re, sflag)
    # case id from the two flags (see EE_CASES)
    table = np.array([[0, 3, 4], [1, 5, 6], [2, 7, 8]], np.int32)
    case = xp.asarray(table)[sflag, tflag]
    cands = [
        _plane2(w, u, v, xp),
        _line2(a0, b0, v, xp),
        _line2(a1, b0, v, xp),
        _line2(b0, a0, u, xp),
        _line2(b1, a0, u, xp),
        _dot(a0 - b0, a0 - b0, xp),
        _dot(a0 - b1, a0 - b1, xp),
        _dot(a1 - b0, a1 - b0, xp),
        _dot(a1 - b1, a1 - b1, xp),
    ]
    s = cands[0]
    for k in range(1, 9):
        s = xp.where(case == k, cands[k], s)
    return s, case


# ---------------------------------------------------------------------------- exclusions
def triangle_normals(P: np.ndarray) -> np.ndarray:
    """(m, 3) unit normals of triangles P (m, 3, 3) (corners in order; 0 for a
    degenerate triangle)."""
    c = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    return c / np.maximum(np.linalg.norm(c, axis=1, keepdims=True), 1e-300)


def mesh_edges(triangles: np.ndarray) -> np.ndarray:
    """(E, 2) unique undirected edges (smaller id first, sorted) of triangles (m, 3)."""
    t = np.asarray(triangles, np.int64).reshape(-1, 3)
    e = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    return np.unique(e, axis=0)


class Exclusions(NamedTuple):
    """Pairs left out of contact besides those sharing a node (a node and a triangle it
    is a corner of, two edges with a common endpoint: always excluded, IPC's rule):
    the solver's are the point–triangle and edge–edge pairs within d̂ at rest (a hinge's
    opposite corner on a mesh finer than d̂, parts of a curved rest shape), and of
    those touching at rest (a cut's two lips) the ones not yet released
    (:class:`shelljax.elements.contact.Lips`).

    Until 2026-12-22 every node's 1-ring neighbours were excluded as well: a hinge
    folded past flat then passed through its neighbours unseen (the animal head closed
    with contact from flat: 75 crossing triangle pairs, 73 of them within that rule), and
    before that the rest-close pairs were node pairs too, leaving a strip two cells wide
    beside every cut out of contact with the other side.
    """

    point_triangle: np.ndarray  # sorted keys node·m + triangle (m triangles)
    edge_edge: np.ndarray  # sorted keys a·E + b, a < b (E edges)

    @classmethod
    def none(cls) -> Exclusions:
        """Only the pairs sharing a node excluded."""
        return cls(np.zeros(0, np.int64), np.zeros(0, np.int64))


def _member(keys: np.ndarray, listed: np.ndarray) -> np.ndarray:
    """Whether each of ``keys`` (any shape) is in the sorted ``listed``."""
    if not len(listed) or not keys.size:
        return np.zeros(keys.shape, bool)
    pos = np.searchsorted(listed, keys).clip(0, len(listed) - 1)
    return listed[pos] == keys


# ---------------------------------------------------------------------------- broad phase
def box_pairs(lo_a, hi_a, lo_b=None, hi_b=None) -> np.ndarray:
    """(P, 2) index pairs [i, j] whose closed boxes [lo_a[i], hi_a[i]] and [lo_b[j],
    hi_b[j]] (each (N, 3)) overlap; without b, pairs i < j of a with itself. Unordered.

    Boxes up to twice the median size go through a ``cKDTree`` of their centres in the
    max-norm (radius: the largest such half-extents), so a few large boxes (nodes moving
    far in a step) do not widen every query; each large box is tested against all
    boxes directly.
    """
    same = lo_b is None
    if same:
        lo_b, hi_b = lo_a, hi_a
    na, nb = len(lo_a), len(lo_b)
    if not na or not nb:
        return np.zeros((0, 2), np.int64)
    ha, hb = 0.5 * (hi_a - lo_a), 0.5 * (hi_b - lo_b)
    ca, cb = lo_a + ha, lo_b + hb
    sa, sb = ha.max(1), hb.max(1)
    lim = 2.0 * float(np.median(np.concatenate([sa, sb])))
    small_a, small_b = np.flatnonzero(sa <= lim), np.flatnonzero(sb <= lim)
    found = []
    if len(small_a) and len(small_b):
        r = float(sa[small_a].max() + sb[small_b].max()) * (1 + 1e-12)
        ta = cKDTree(ca[small_a])
        if same:
            ij = ta.query_pairs(r, p=np.inf, output_type="ndarray").astype(np.int64)
            found.append(small_a[ij])
        else:
            m = ta.sparse_distance_matrix(cKDTree(cb[small_b]), r, p=np.inf, output_type="ndarray")
            found.append(np.stack([small_a[m["i"]], small_b[m["j"]]], axis=1).astype(np.int64))
    for big, lo1, hi1, lo2, hi2, flip in (
        (np.flatnonzero(sa > lim), lo_a, hi_a, lo_b, hi_b, False),
        (np.flatnonzero(sb > lim), lo_b, hi_b, lo_a, hi_a, True),
    ):
        if same and flip:
            break  # a is b: the big boxes of a met every box already
        for k in big:
            js = np.flatnonzero(np.all((lo1[k] <= hi2) & (lo2 <= hi1[k]), axis=1))
            pk = np.stack([np.full(len(js), k), js], axis=1)
            found.append(pk[:, ::-1] if flip else pk)
    if not found:
        return np.zeros((0, 2), np.int64)
    ij = np.concatenate(found)
    if len(found) > 1:  # a big box's pairs may repeat others
        if same:
            ij = np.sort(ij, axis=1)
            ij = ij[ij[:, 0] != ij[:, 1]]
        key = np.unique(ij[:, 0] * nb + ij[:, 1])
        ij = np.stack([key // nb, key % nb], axis=1)
    i, j = ij[:, 0], ij[:, 1]
    hit = _overlap_rows(lo_a, hi_a, lo_b, hi_b, i, j)
    return np.stack([i[hit], j[hit]], axis=1)


def _overlap_rows(lo_a, hi_a, lo_b, hi_b, i=slice(None), j=slice(None)) -> np.ndarray:
    """(P,) whether the closed boxes a[i] and b[j] overlap (lo, hi (N, 3); i, j (P,)
    indices, default every row of a and b, row by row)."""
    # one axis at a time on contiguous columns: gathering and comparing (P, 3) rows with
    # np.all(..., axis=1) costs ~5x as much
    lo_a, hi_a, lo_b, hi_b = (np.ascontiguousarray(z.T) for z in (lo_a, hi_a, lo_b, hi_b))
    hit = (lo_a[0][i] <= hi_b[0][j]) & (lo_b[0][j] <= hi_a[0][i])
    for k in range(1, len(lo_a)):
        hit &= (lo_a[k][i] <= hi_b[k][j]) & (lo_b[k][j] <= hi_a[k][i])
    return hit


def _swept_boxes(x, dx, prims, pad):
    """Boxes (lo, hi) (N, 3) of primitives (N, k) over the step x → x + dx, padded."""
    prims = np.asarray(prims)
    ends = [x] if dx is None else [x, x + dx]
    # corner by corner: NumPy's min/max over a short middle axis costs ~5x this
    lo = hi = ends[0][prims[:, 0]]
    for y in ends:
        for k in range(prims.shape[1]):
            c = y[prims[:, k]]
            lo, hi = np.minimum(lo, c), np.maximum(hi, c)
    return lo - pad, hi + pad


def _overlapping(x, dx, prims_a, prims_b, pad) -> np.ndarray:
    """(P,) whether each pair's primitives' boxes (node ids (P, k) and (P, l)), swept
    over x → x + dx and padded by pad / 2, overlap."""
    lo_a, hi_a = _swept_boxes(x, dx, prims_a, 0.5 * pad)
    lo_b, hi_b = _swept_boxes(x, dx, prims_b, 0.5 * pad)
    return _overlap_rows(lo_a, hi_a, lo_b, hi_b)


def pt_distances(x: np.ndarray, pairs: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Distances (P,) of node–triangle ``pairs`` (P, 2) [node, triangle] at x (n, 3)."""
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    abc = x[np.asarray(triangles, np.int64)[pairs[:, 1]]]
    s, _ = pt_distance2(x[pairs[:, 0]], *np.moveaxis(abc, 1, 0))
    return np.sqrt(np.maximum(s, 0.0))


def ee_distances(x: np.ndarray, pairs: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Distances (P,) of edge–edge ``pairs`` (P, 2) at x (n, 3)."""
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    a, b = np.asarray(edges, np.int64)[pairs[:, 0]], np.asarray(edges, np.int64)[pairs[:, 1]]
    s, _ = ee_distance2(x[a[:, 0]], x[a[:, 1]], x[b[:, 0]], x[b[:, 1]])
    return np.sqrt(np.maximum(s, 0.0))


def point_triangle_pairs(
    x: np.ndarray,
    triangles: np.ndarray,
    radius: float,
    excluded: Exclusions | None = None,
    nodes: np.ndarray | None = None,
    dx: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Node–triangle pairs closer than ``radius`` at x (n, 3), and their distances.

    Broad phase: :func:`box_pairs` on the nodes' and triangles' boxes padded by
    ``radius / 2``; narrow phase: exact distances. With ``dx`` (n, 3) the boxes are swept
    over the step x → x + dx and every pair that may come within ``radius`` on it is
    returned (with its distance at x, not filtered). A node is never paired with a
    triangle it is a corner of; ``excluded``: further pairs left out; ``nodes``: the
    nodes that may touch (default: every node of a triangle). Returns (pairs (P, 2)
    [node, triangle] sorted, distances (P,)).
    """
    x = np.asarray(x, float)
    tri = np.asarray(triangles, np.int64).reshape(-1, 3)
    if nodes is None:
        nodes = np.unique(tri)
    if len(tri) == 0 or len(nodes) == 0 or not radius >= 0:
        return np.zeros((0, 2), np.int64), np.zeros(0)
    near = box_pairs(
        *_swept_boxes(x, dx, nodes[:, None], 0.5 * radius),
        *_swept_boxes(x, dx, tri, 0.5 * radius),
    )
    i, t = nodes[near[:, 0]], near[:, 1]
    tt = tri[t]
    hit = (tt[:, 0] == i) | (tt[:, 1] == i) | (tt[:, 2] == i)
    if excluded is not None:
        hit |= _member(i * len(tri) + t, excluded.point_triangle)
    i, t = i[~hit], t[~hit]
    d = pt_distances(x, np.stack([i, t], axis=1), tri)
    keep = d < radius if dx is None else np.ones(len(d), bool)
    pairs = np.stack([i[keep], t[keep]], axis=1)
    order = np.lexsort((pairs[:, 1], pairs[:, 0]))
    return pairs[order], d[keep][order]


def edge_edge_pairs(
    x: np.ndarray,
    edges: np.ndarray,
    radius: float,
    excluded: Exclusions | None = None,
    dx: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Edge–edge pairs closer than ``radius`` at x (n, 3), and their distances.

    Broad phase: :func:`box_pairs` on the edges' boxes padded by ``radius / 2`` (swept
    over x → x + dx with ``dx``, as in :func:`point_triangle_pairs`); narrow phase:
    exact segment distances. ``edges`` (E, 2); edges sharing a node are never paired;
    ``excluded``: further pairs left out. Returns (pairs (P, 2) [edge, edge],
    first < second, sorted, distances (P,)).
    """
    x = np.asarray(x, float)
    e = np.asarray(edges, np.int64).reshape(-1, 2)
    if len(e) < 2 or not radius >= 0:
        return np.zeros((0, 2), np.int64), np.zeros(0)
    ij = box_pairs(*_swept_boxes(x, dx, e, 0.5 * radius))
    i, j = ij[:, 0], ij[:, 1]
    ei, ej = e[i], e[j]
    hit = (ei[:, 0] == ej[:, 0]) | (ei[:, 0] == ej[:, 1]) | (ei[:, 1] == ej[:, 0])
    hit |= ei[:, 1] == ej[:, 1]
    if excluded is not None:
        hit |= _member(np.minimum(i, j) * len(e) + np.maximum(i, j), excluded.edge_edge)
    i, j = i[~hit], j[~hit]
    d = ee_distances(x, np.stack([i, j], axis=1), e)
    keep = d < radius if dx is None else np.ones(len(d), bool)
    pairs = np.stack([i[keep], j[keep]], axis=1)
    order = np.lexsort((pairs[:, 1], pairs[:, 0]))
    return pairs[order], d[keep][order]


# ---------------------------------------------------------------------------- CCD
def _cubic_first_root(c: np.ndarray, hit) -> np.ndarray:
    """First t in [0, 1] of each cubic ``c0 + c1 t + c2 t² + c3 t³`` (c (4, P)) with
    ``hit(t, mask)`` true there (1 where none), never later than the root.

    Split into monotone pieces at the real roots of f' in (0, 1); each piece with a sign
    change is bisected (60 halvings) and its earlier bracket end kept, earliest piece
    first, so the first confirmed crossing wins.
    """
    P = c.shape[1]

    def f(t):
        return c[0] + t * (c[1] + t * (c[2] + t * c[3]))

    A, B, C = 3 * c[3], 2 * c[2], c[1]
    disc = B * B - 4 * A * C
    sq = np.sqrt(np.maximum(disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        r1 = np.where(np.abs(A) > 1e-300, (-B - sq) / (2 * A), -C / np.where(B == 0, 1.0, B))
        r2 = np.where(np.abs(A) > 1e-300, (-B + sq) / (2 * A), 2.0)
    ok = disc >= 0
    r1 = np.where(ok & np.isfinite(r1) & (r1 > 0) & (r1 < 1), r1, 1.0)
    r2 = np.where(ok & np.isfinite(r2) & (r2 > 0) & (r2 < 1), r2, 1.0)
    cuts = np.sort(np.stack([np.zeros(P), r1, r2, np.ones(P)]), axis=0)
    toi = np.ones(P)
    for k in range(3):
        lo, hi = cuts[k].copy(), cuts[k + 1].copy()
        flo, fhi = f(lo), f(hi)
        has = (flo * fhi <= 0) & (hi > lo) & (toi >= 1.0)
        if not has.any():
            continue
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            fm = f(mid)
            left = (flo * fm) <= 0
            hi = np.where(left, mid, hi)
            lo = np.where(left, lo, mid)
            flo = np.where(left, flo, fm)
        t = np.where(has, lo, 1.0)
        toi = np.where(has & hit(t, has), t, toi)
    return toi


def _coplanarity_cubic(P0, P1, E0, E1, F0, F1):
    """Coefficients (4, P) of ``(P0 + t P1)·((E0 + t E1) × (F0 + t F1))`` and the
    relative size of the constant term (for the reliability test)."""

    dot = _dot
    N0 = _cross(E0, F0)
    N1 = _cross(E0, F1) + _cross(E1, F0)
    N2 = _cross(E1, F1)
    c = np.stack([dot(P0, N0), dot(P0, N1) + dot(P1, N0), dot(P0, N2) + dot(P1, N1), dot(P1, N2)])
    scale = np.sqrt(dot(P0, P0)) * np.sqrt(dot(N0, N0))
    reliable = np.abs(c[0]) > 1e-8 * np.maximum(scale, 1e-300)
    return c, reliable


def pt_toi(x, dx, pairs, triangles, tol: float = 1e-3):
    """First time t in [0, 1] at which node p of each pair (node, triangle) crosses its
    moving triangle along ``x + t dx`` (1 if never), and whether that test is reliable.

    Exact CCD of linear trajectories (Provot): the roots of the coplanarity cubic
    ``(p - a)·((b - a) × (c - a))`` on [0, 1], each checked for the point lying in the
    triangle (barycentric coordinates within ``-tol``: a slightly enlarged triangle,
    conservative). Unreliable where p starts (nearly) in the triangle's plane.
    """
    p0, a0, b0, c0 = x[pairs[:, 0]], *np.moveaxis(x[triangles[pairs[:, 1]]], 1, 0)
    dp, da, db, dc = dx[pairs[:, 0]], *np.moveaxis(dx[triangles[pairs[:, 1]]], 1, 0)
    P0, P1 = p0 - a0, dp - da
    E0, F0 = b0 - a0, c0 - a0
    E1, F1 = db - da, dc - da
    c, reliable = _coplanarity_cubic(P0, P1, E0, E1, F0, F1)
    dot = _dot

    def inside(t, _):
        T = t[:, None]
        q, e, g = P0 + T * P1, E0 + T * E1, F0 + T * F1
        ee, eg, gg = dot(e, e), dot(e, g), dot(g, g)
        qe, qg = dot(q, e), dot(q, g)
        den = np.maximum(ee * gg - eg * eg, 1e-300)
        v = (gg * qe - eg * qg) / den
        w = (ee * qg - eg * qe) / den
        return (v >= -tol) & (w >= -tol) & (v + w <= 1 + tol)

    return _cubic_first_root(c, inside), reliable


def ee_toi(x, dx, pairs, edges, tol: float = 1e-3):
    """First time t in [0, 1] at which the two edges of each pair (edge, edge) cross
    along ``x + t dx`` (1 if never), and whether that test is reliable.

    The roots of the coplanarity cubic ``(b0 - a0)·((a1 - a0) × (b1 - b0))`` on [0, 1],
    each checked for the segments meeting there: their exact distance at t below
    ``tol`` times the longer edge (slightly thickened segments: conservative; this
    also decides parallel edges, whose cubic vanishes wherever they are parallel).
    Unreliable where the edges start (nearly) coplanar, e.g. both in one flat layer.
    """
    ea, eb = edges[pairs[:, 0]], edges[pairs[:, 1]]
    a0, a1, b0, b1 = x[ea[:, 0]], x[ea[:, 1]], x[eb[:, 0]], x[eb[:, 1]]
    da0, da1, db0, db1 = dx[ea[:, 0]], dx[ea[:, 1]], dx[eb[:, 0]], dx[eb[:, 1]]
    c, reliable = _coplanarity_cubic(b0 - a0, db0 - da0, a1 - a0, da1 - da0, b1 - b0, db1 - db0)

    def meet(t, mask):
        T = t[:, None]
        pa0, pa1, pb0, pb1 = a0 + T * da0, a1 + T * da1, b0 + T * db0, b1 + T * db1
        s, _ = ee_distance2(pa0, pa1, pb0, pb1)
        ua, ub = pa1 - pa0, pb1 - pb0
        L2 = np.maximum(_dot(ua, ua), _dot(ub, ub))
        return s <= tol * tol * L2

    return _cubic_first_root(c, meet), reliable


def _rel_speed(dx: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(P,) bound on how fast the distance of primitive a to primitive b can shrink.

    a (P, ka), b (P, kb) node ids. The distance is unchanged by a common translation
    and 1-Lipschitz in each primitive's largest corner motion (convex combinations),
    so relative to a's first node it shrinks at most by ``max_i |Δa_i - Δa_0| +
    max_j |Δb_j - Δa_0|`` per unit step: nodes moving together close no gap.
    """
    ref = dx[a[:, 0]][:, None]
    da, db = dx[a] - ref, dx[b] - ref
    ra = np.sqrt(_dot(da, da)).max(1)
    rb = np.sqrt(_dot(db, db)).max(1)
    return ra + rb


def safe_step(
    x: np.ndarray,
    dx: np.ndarray,
    *,
    ground: tuple[np.ndarray, float] | None = None,
    triangles: np.ndarray | None = None,
    excluded: Exclusions | None = None,
    nodes: np.ndarray | None = None,
    edges: np.ndarray | None = None,
    fraction: float = STEP_FRACTION,
    reach: float = np.inf,
    pad: float = 0.0,
    candidates: dict | None = None,
    pairs: tuple[np.ndarray, np.ndarray] | None = None,
    distances: tuple[np.ndarray, np.ndarray] | None = None,
) -> float:
    """Largest α in (0, 1] such that the step ``x + α dx`` provably crosses no contact.

    Ground (``ground = (free node ids, height)``): exact, per node
    ``α·(-dz) <= fraction·(z - height)``. Self-contact (``triangles``, ``excluded``;
    with ``edges`` also edge–edge): every node–triangle and edge–edge pair that could
    come within ``pad`` on the step (their boxes, swept over it and padded, overlap)
    gets the larger of two bounds, each sufficient:

    * Lipschitz: a pair at distance d closes by at most α times its relative corner
      speed (:func:`_rel_speed`); α keeps ``1 - fraction`` of d;
    * CCD: ``fraction`` times the first time of impact of the linear trajectories
      (:func:`pt_toi`, :func:`ee_toi`; not used for pairs that start coplanar).

    CCD runs only on the pairs whose Lipschitz bound is below the α found so far.
    ``reach`` caps α·max|dx| first (keeps the search local). A ``candidates`` dict
    receives the swept step (``"sweep"``, (n, 3)) and the pairs that may come within
    ``pad`` on it (``"pt"``, ``"ee"``): every pair within ``pad`` at any point of the
    step is among them (the solver's next active set is found there). ``pairs`` ((P, 2)
    node–triangle, (Q, 2) edge–edge): a superset of those pairs known to the caller (a
    Verlet list, :class:`~shelljax.elements.contact.ContactSolver`): the broad phase is
    skipped and they are the candidates; ``distances`` ((P,), (Q,)): theirs at x, where
    the caller has them (the solver computes the list's once an iterate).
    """
    x = np.asarray(x, float)
    dx = np.asarray(dx, float).reshape(x.shape)
    alpha = 1.0
    if ground is not None:
        free, h = ground
        down = -dx[free, 2]
        gap = x[free, 2] - h
        m = down > 0
        if m.any():
            alpha = min(alpha, float((fraction * gap[m] / down[m]).min()))
    if triangles is None or not len(triangles):
        return max(alpha, 0.0)
    speed = np.sqrt(_dot(dx, dx))
    vmax = float(speed.max())
    if not vmax > 0:
        return max(alpha, 0.0)
    alpha = min(alpha, reach / vmax)
    jobs = []
    # pairs whose boxes swept over the step stay apart cannot touch on it
    sweep = alpha * dx
    given = pairs
    if given is None:
        pairs, d = point_triangle_pairs(x, triangles, pad, excluded, nodes=nodes, dx=sweep)
    else:  # the listed pairs whose swept, padded boxes overlap (the broad phase's test)
        m = _overlapping(x, sweep, given[0][:, :1], triangles[given[0][:, 1]], pad)
        pairs = given[0][m]
        d = pt_distances(x, pairs, triangles) if distances is None else distances[0][m]
    if len(pairs):
        jobs.append(("pt", pairs, d, pairs[:, :1], triangles[pairs[:, 1]]))
    if candidates is not None:
        candidates.update(sweep=sweep, pt=pairs, ee=np.zeros((0, 2), np.int64))
    if edges is not None and len(edges):
        if given is None:
            epairs, ed = edge_edge_pairs(x, edges, pad, excluded, dx=sweep)
        else:
            e1 = given[1]
            m = _overlapping(x, sweep, edges[e1[:, 0]], edges[e1[:, 1]], pad)
            epairs = e1[m]
            ed = ee_distances(x, epairs, edges) if distances is None else distances[1][m]
        if candidates is not None:
            candidates["ee"] = epairs
        if len(epairs):
            jobs.append(("ee", epairs, ed, edges[epairs[:, 0]], edges[epairs[:, 1]]))
    for kind, pr, dist, a, b in jobs:
        closing = _rel_speed(dx, a, b)
        with np.errstate(divide="ignore"):
            lip = np.where(closing > 0, fraction * dist / closing, np.inf)
        need = lip < alpha  # only these can lower α
        if not need.any():
            continue
        sub = pr[need]
        if kind == "pt":
            toi, reliable = pt_toi(x, alpha * dx, sub, triangles)
        else:
            toi, reliable = ee_toi(x, alpha * dx, sub, edges)
        ccd = alpha * np.where(toi >= 1.0, 1.0, fraction * toi)  # 1: no impact
        ccd = np.where(reliable, ccd, 0.0)
        alpha = min(alpha, float(np.maximum(lip[need], ccd).min()))
    return max(alpha, 0.0)


# ---------------------------------------------------------------------------- intersection
_O3_ERR = 7.771561172376103e-16  # Shewchuk's o3derrboundA: (7 + 56ε)ε, ε = 2⁻⁵³
_O2_ERR = 3.330669073875473e-16  # ccwerrboundA: (3 + 16ε)ε


def _orient3d(a, b, c, d):
    """Sign (+1, 0, -1) of det[a - d, b - d, c - d] for (P, 3) float64 rows, exactly.

    A float64 evaluation with Shewchuk's static error bound decides almost all rows;
    the others are recomputed in exact rational arithmetic (``fractions.Fraction``
    holds every float64 exactly).
    """
    u, v, w = a - d, b - d, c - d
    det = (
        u[:, 0] * (v[:, 1] * w[:, 2] - v[:, 2] * w[:, 1])
        + u[:, 1] * (v[:, 2] * w[:, 0] - v[:, 0] * w[:, 2])
        + u[:, 2] * (v[:, 0] * w[:, 1] - v[:, 1] * w[:, 0])
    )
    au, av, aw = np.abs(u), np.abs(v), np.abs(w)
    perm = (
        au[:, 0] * (av[:, 1] * aw[:, 2] + av[:, 2] * aw[:, 1])
        + au[:, 1] * (av[:, 2] * aw[:, 0] + av[:, 0] * aw[:, 2])
        + au[:, 2] * (av[:, 0] * aw[:, 1] + av[:, 1] * aw[:, 0])
    )
    sign = np.sign(det).astype(np.int8)
    # perm = 0: every product has an exact zero factor (a zero difference is exact), so
    # det = 0 exactly; this keeps flat layers (equal z) out of the rational fallback
    unsure = np.flatnonzero((np.abs(det) <= _O3_ERR * perm) & (perm > 0))
    for k in unsure:
        U, V, W = (
            [Fraction(float(a[k, i])) - Fraction(float(d[k, i])) for i in range(3)],
            [Fraction(float(b[k, i])) - Fraction(float(d[k, i])) for i in range(3)],
            [Fraction(float(c[k, i])) - Fraction(float(d[k, i])) for i in range(3)],
        )
        ex = (
            U[0] * (V[1] * W[2] - V[2] * W[1])
            + U[1] * (V[2] * W[0] - V[0] * W[2])
            + U[2] * (V[0] * W[1] - V[1] * W[0])
        )
        sign[k] = (ex > 0) - (ex < 0)
    return sign


def _orient2d(a, b, c):
    """Sign of det[a - c, b - c] for (P, 2) rows, exactly (as :func:`_orient3d`)."""
    u, v = a - c, b - c
    det = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    perm = np.abs(u[:, 0] * v[:, 1]) + np.abs(u[:, 1] * v[:, 0])
    sign = np.sign(det).astype(np.int8)
    for k in np.flatnonzero((np.abs(det) <= _O2_ERR * perm) & (perm > 0)):
        U = [Fraction(float(a[k, i])) - Fraction(float(c[k, i])) for i in range(2)]
        V = [Fraction(float(b[k, i])) - Fraction(float(c[k, i])) for i in range(2)]
        ex = U[0] * V[1] - U[1] * V[0]
        sign[k] = (ex > 0) - (ex < 0)
    return sign


def _segment_crosses_triangle(p, q, a, b, c):
    """(P,) whether the open segment pq crosses the open triangle abc at one point:
    p and q strictly on opposite sides of its plane and the line pq strictly inside
    its three edges (all orientation signs strict)."""
    sp, sq = _orient3d(a, b, c, p), _orient3d(a, b, c, q)
    cross = sp * sq < 0
    out = np.zeros(len(p), bool)
    k = np.flatnonzero(cross)
    if not len(k):
        return out
    p, q, a, b, c = p[k], q[k], a[k], b[k], c[k]
    s1, s2, s3 = _orient3d(p, q, a, b), _orient3d(p, q, b, c), _orient3d(p, q, c, a)
    out[k] = (s1 != 0) & (s1 == s2) & (s2 == s3)
    return out


def _coplanar_overlap(A, B):
    """(P,) whether coplanar triangles A, B (P, 3, 3) have overlapping interiors: an edge
    of one properly crossing an edge of the other, or a vertex or the centroid of one
    strictly inside the other (dominant-axis projection, exact 2D orientations)."""
    n = np.cross(A[:, 1] - A[:, 0], A[:, 2] - A[:, 0])
    drop = np.abs(n).argmax(1)
    keep = np.array([[1, 2], [0, 2], [0, 1]])[drop]
    a2 = np.take_along_axis(A, keep[:, None, :], axis=2)  # (P, 3, 2)
    b2 = np.take_along_axis(B, keep[:, None, :], axis=2)
    hit = np.zeros(len(A), bool)
    for i in range(3):
        p, q = a2[:, i], a2[:, (i + 1) % 3]
        for j in range(3):
            r, s = b2[:, j], b2[:, (j + 1) % 3]
            o1, o2 = _orient2d(p, q, r), _orient2d(p, q, s)
            o3, o4 = _orient2d(r, s, p), _orient2d(r, s, q)
            hit |= (o1 * o2 < 0) & (o3 * o4 < 0)

    def strictly_inside(pt, T):
        o = [_orient2d(T[:, k], T[:, (k + 1) % 3], pt) for k in range(3)]
        return (o[0] != 0) & (o[0] == o[1]) & (o[1] == o[2])

    for i in range(3):
        hit |= strictly_inside(a2[:, i], b2) | strictly_inside(b2[:, i], a2)
    hit |= strictly_inside(a2.mean(1), b2) | strictly_inside(b2.mean(1), a2)
    return hit


def _triangle_candidates(x: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """(K, 2) triangle pairs (i < j) sharing no vertex whose bounding boxes overlap."""
    ij = box_pairs(*_swept_boxes(x, None, tri, 0.0))
    i, j = ij[:, 0], ij[:, 1]
    share = (tri[i][:, :, None] == tri[j][:, None, :]).any((1, 2))
    pairs = np.stack([i[~share], j[~share]], axis=1)
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]


def intersecting_triangle_pairs(x: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(k, 2) pairs (i < j, sorted) of triangles sharing no vertex that intersect.

    Two triangles intersect when an edge of one crosses the other's interior (the
    segment's ends strictly on both sides of the plane, the crossing strictly inside
    the three edges), or, for coplanar triangles, when their interiors overlap.
    Touching (a vertex or an edge on the other triangle, cut lips side by side) is not
    an intersection. Orientation signs are exact (float64 filter, rational fallback).
    x (n, 3), triangles (m, 3).
    """
    x = np.asarray(x, float)
    tri = np.asarray(triangles, np.int64).reshape(-1, 3)
    if x.ndim != 2 or x.shape[1] != 3 or not np.all(np.isfinite(x)):
        raise ValueError("x must be finite positions of shape (n, 3)")
    if len(tri) < 2:
        return np.zeros((0, 2), np.int64)
    cand = _triangle_candidates(x, tri)
    if not len(cand):
        return cand
    A, B = x[tri[cand[:, 0]]], x[tri[cand[:, 1]]]
    hit = np.zeros(len(cand), bool)
    for S, T in ((A, B), (B, A)):
        for e in range(3):
            p, q = S[:, e], S[:, (e + 1) % 3]
            hit |= _segment_crosses_triangle(p, q, T[:, 0], T[:, 1], T[:, 2])
    # coplanar pairs (every corner of B in A's plane)
    rest = np.flatnonzero(~hit)
    if len(rest):
        on = np.ones(len(rest), bool)
        for k in range(3):
            on &= _orient3d(A[rest, 0], A[rest, 1], A[rest, 2], B[rest, k]) == 0
        cop = rest[on]
        if len(cop):
            hit[cop] = _coplanar_overlap(A[cop], B[cop])
    return cand[hit]


def is_intersection_free(x: np.ndarray, triangles: np.ndarray, backend: str = "auto") -> bool:
    """Whether no two triangles sharing no vertex intersect (see
    :func:`intersecting_triangle_pairs`). ``backend``: ``"numpy"``, ``"ipctk"``
    (``ipctk.has_intersections``; ImportError without it) or ``"auto"`` (ipctk when
    installed)."""
    if backend not in ("auto", "numpy", "ipctk"):
        raise ValueError(f"unknown backend {backend!r}; use 'auto', 'numpy' or 'ipctk'")
    if backend == "ipctk" and _ipctk is None:
        raise ImportError("backend='ipctk' needs the IPC Toolkit: pip install ipctk")
    if backend == "numpy" or _ipctk is None:
        return not len(intersecting_triangle_pairs(x, triangles))
    x = np.asarray(x, float)
    tri = np.asarray(triangles, np.int64).reshape(-1, 3)
    if not np.all(np.isfinite(x)):
        raise ValueError("x must be finite positions of shape (n, 3)")
    mesh = _ipctk.CollisionMesh(
        np.asfortranarray(x),
        np.asfortranarray(mesh_edges(tri), np.int32),
        np.asfortranarray(tri, np.int32),
    )
    return not _ipctk.has_intersections(mesh, np.asfortranarray(x))
