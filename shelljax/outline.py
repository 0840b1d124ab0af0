"""Quality triangle meshes of any outline: polygons with holes and interior lines.

Our own mesher (MIT, no compiled dependency): a conforming Delaunay triangulation
(``scipy.spatial.Delaunay``) refined in the manner of Ruppert (1995) and Shewchuk
(2002):

1. The outline's loops and the interior lines (creases, cuts) are made a planar
   straight-line graph (:func:`planarize`: crossings and touching points become
   vertices). Input vertices are kept bit for bit.
2. The sheet is seeded with a hexagonal lattice of spacing ``edge_length`` away from
   the lines, and every line is split into pieces no longer than ``edge_length``.
3. Repeat: split every segment *encroached* by a vertex (one inside or on its
   diametral circle) until none is — then every segment is an edge of the Delaunay
   triangulation (Gabriel property), so no boundary recovery is needed; triangulate;
   for each triangle inside the sheet whose smallest angle is below ``min_angle`` or
   whose circumradius exceeds ``edge_length / sqrt(3)`` by 25 %, insert its
   circumcentre, or, where that would encroach a segment, split the segment instead.
   Segments that end on an input vertex are split on "concentric shells" (distances
   that are powers of two from the vertex), so refinement terminates near small
   angles between input lines.

Triangles whose smallest angle is an input angle between two constraint lines (a
corner sharper than ``min_angle``) cannot be improved and are left as they are; so,
as in Shewchuk's Triangle, are triangles whose shortest edge joins two shell points
around an input angle below 60° (splitting them would cascade into the corner), so
near such corners a few angles may fall below ``min_angle``. Outlines whose corners
and line crossings are all 60° or more get ``min_angle`` everywhere.

The inside of the sheet follows the even–odd rule over the loops: the outer outline
and its holes in any orientation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay, cKDTree

from .mesh import MeshError

__all__ = ["OutlineMesh", "planarize", "mesh_outline", "triangle_angles"]

_SIZE_SLACK = 1.25  # refine where the circumradius exceeds h/sqrt(3) by this factor


@dataclass(frozen=True)
class OutlineMesh:
    """Result of :func:`mesh_outline`.

    vertices: (n, 2); triangles: (m, 3) counter-clockwise; edges: (k, 2) mesh edges
    (sorted node pairs) that lie on an input loop or line; sources: (k,) index of that
    loop or line in ``loops + lines``.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    edges: np.ndarray
    sources: np.ndarray


def triangle_angles(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(m, 3) interior angles in degrees, angle k at corner k."""
    p = np.asarray(vertices, float)[np.asarray(triangles)]
    out = np.empty(p.shape[:2])
    for k in range(3):
        u = p[:, (k + 1) % 3] - p[:, k]
        w = p[:, (k + 2) % 3] - p[:, k]
        cr = u[:, 0] * w[:, 1] - u[:, 1] * w[:, 0]
        out[:, k] = np.degrees(np.arctan2(np.abs(cr), (u * w).sum(1)))
    return out


# ---------------------------------------------------------------------- planar graph
def _merge_points(p: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Points closer than tol merged into the first of them: (unique points, (n,) map)."""
    tree = cKDTree(p)
    rep = np.arange(len(p))
    for i, j in sorted(tree.query_pairs(tol)):
        ri, rj = rep[i], rep[j]
        while rep[ri] != ri:
            ri = rep[ri]
        while rep[rj] != rj:
            rj = rep[rj]
        if ri != rj:
            rep[max(ri, rj)] = min(ri, rj)
    for i in range(len(p)):
        r = i
        while rep[r] != r:
            r = rep[r]
        rep[i] = r
    keep = np.unique(rep)
    new = -np.ones(len(p), dtype=np.int64)
    new[keep] = np.arange(len(keep))
    return p[keep], new[rep]


def _cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def planarize(
    points: np.ndarray, segments: np.ndarray, labels: np.ndarray, tol: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A planar straight-line graph from possibly crossing segments.

    Args:
        points: (n, 2); segments: (s, 2) point ids; labels: (s,) a tag per segment;
        tol: points closer than this are one point, and a point this close to a
            segment splits it.
    Returns:
        (points (n', 2), segments (s', 2), labels (s',)): the input points first
        (merged ones dropped, the others unchanged), then the crossings; no two
        segments cross or overlap. Where segments overlap, the piece keeps the label
        of the earliest input segment.
    """
    p, idx = _merge_points(np.asarray(points, float), tol)
    seg = idx[np.asarray(segments, np.int64)]
    lab = np.asarray(labels)
    ok = seg[:, 0] != seg[:, 1]
    seg, lab = seg[ok], lab[ok]
    a, b = p[seg[:, 0]], p[seg[:, 1]]
    d = b - a
    L = np.linalg.norm(d, axis=1)
    # proper crossings (interiors intersect in one point)
    new = []
    for i in range(len(seg)):
        j = np.arange(i + 1, len(seg))
        den = _cross(d[i], d[j])
        good = np.abs(den) > 1e-12 * L[i] * L[j]
        den = np.where(good, den, 1.0)
        r = a[j] - a[i]
        t = _cross(r, d[j]) / den
        u = _cross(r, d[i]) / den
        ei, ej = tol / L[i], tol / L[j]
        hit = good & (t > ei) & (t < 1 - ei) & (u > ej) & (u < 1 - ej)
        if hit.any():
            new.append(a[i] + t[hit, None] * d[i])
    if new:
        q = np.concatenate(new)
        tree = cKDTree(p)
        dist, _ = tree.query(q)
        q = q[dist > tol]
        if len(q):
            q, _ = _merge_points(q, tol)
            p = np.concatenate([p, q])
    # split every segment at the points on it
    out, out_lab = [], []
    for s in range(len(seg)):
        i, j = seg[s]
        r = p - a[s]
        t = (r @ d[s]) / L[s] ** 2
        off = np.abs(_cross(d[s], r)) / L[s]
        on = (off <= tol) & (t * L[s] > tol) & ((1 - t) * L[s] > tol)
        on[[i, j]] = False
        ids = np.concatenate([[i], np.flatnonzero(on)[np.argsort(t[on])], [j]])
        out.append(np.stack([ids[:-1], ids[1:]], 1))
        out_lab.append(np.full(len(ids) - 1, s))
    seg2 = np.concatenate(out)
    src = np.concatenate(out_lab)
    key = np.sort(seg2, axis=1)
    _, first = np.unique(key[:, 0] * len(p) + key[:, 1], return_index=True)
    first = np.sort(first)  # earliest input segment wins
    return p, seg2[first], lab[src[first]]


# ---------------------------------------------------------------------- geometry helpers
def _inside(q: np.ndarray, la: np.ndarray, lb: np.ndarray) -> np.ndarray:
    """(k,) bool: q (k, 2) inside the loops with edges la -> lb (e, 2), even–odd rule."""
    inside = np.zeros(len(q), dtype=bool)
    for s in range(0, len(q), 2048):
        x = q[s : s + 2048, None, :]
        ya, yb = la[None, :, 1], lb[None, :, 1]
        straddle = (ya > x[..., 1]) != (yb > x[..., 1])
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = la[None, :, 0] + (x[..., 1] - ya) * (lb[None, :, 0] - la[None, :, 0]) / (yb - ya)
        inside[s : s + 2048] = (straddle & (xc > x[..., 0])).sum(1) % 2 == 1
    return inside


def _seg_distance(q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(k,) distance of points q (k, 2) from the nearest segment a -> b (s, 2)."""
    out = np.full(len(q), np.inf)
    d = b - a
    dd = np.maximum((d * d).sum(1), 1e-300)
    for s in range(0, len(q), 1024):
        r = q[s : s + 1024, None, :] - a[None]
        t = np.clip((r * d[None]).sum(2) / dd, 0.0, 1.0)
        out[s : s + 1024] = np.linalg.norm(r - t[..., None] * d[None], axis=2).min(1)
    return out


def _circumcenters(p: np.ndarray) -> np.ndarray:
    """(m, 2) circumcentres of triangles p (m, 3, 2)."""
    a = p[:, 0]
    b, c = p[:, 1] - a, p[:, 2] - a
    den = 2.0 * _cross(b, c)
    bb, cc = (b * b).sum(1), (c * c).sum(1)
    ux = (c[:, 1] * bb - b[:, 1] * cc) / den
    uy = (b[:, 0] * cc - c[:, 0] * bb) / den
    return a + np.stack([ux, uy], 1)


class _Refiner:
    """Mutable state of one refinement run (points, segments, their sources)."""

    def __init__(self, p, seg, src, n_input, h, min_angle, max_nodes):
        self.p = [p]
        self.n = len(p)
        self.seg, self.src = seg, src
        self.n_input = n_input  # ids below this are input vertices
        self.h, self.min_angle, self.max_nodes = h, min_angle, max_nodes
        self.apex = [np.full(len(p), -1, dtype=np.int64)]  # input vertex of a shell point

    def apexes(self) -> np.ndarray:
        if len(self.apex) > 1:
            self.apex = [np.concatenate(self.apex)]
        return self.apex[0]

    def points(self) -> np.ndarray:
        if len(self.p) > 1:
            self.p = [np.concatenate(self.p)]
        return self.p[0]

    def add(self, q: np.ndarray, apex: np.ndarray | None = None) -> np.ndarray:
        ids = np.arange(self.n, self.n + len(q))
        self.p.append(q)
        self.apex.append(np.full(len(q), -1, dtype=np.int64) if apex is None else apex)
        self.n += len(q)
        if self.n > self.max_nodes:
            raise MeshError(
                f"outline meshing needs more than max_nodes={self.max_nodes} nodes; "
                "raise edge_length or max_nodes, or check the outline for tiny features"
            )
        return ids

    def split(self, which: np.ndarray) -> None:
        """Split segments ``which`` (ids): midpoints, or concentric shells at input vertices."""
        if not len(which):
            return
        p = self.points()
        s = self.seg[which]
        a, b = p[s[:, 0]], p[s[:, 1]]
        L = np.linalg.norm(b - a, axis=1)
        ia, ib = s[:, 0] < self.n_input, s[:, 1] < self.n_input
        t = np.full(len(s), 0.5)
        shell = 2.0 ** np.round(np.log2(0.5 * L))
        one = ia ^ ib
        t = np.where(one & ia, shell / L, t)
        t = np.where(one & ib, 1.0 - shell / L, t)
        q = a + t[:, None] * (b - a)
        apex = np.where(one, np.where(ia, s[:, 0], s[:, 1]), -1)
        ids = self.add(q, apex)
        keep = np.ones(len(self.seg), dtype=bool)
        keep[which] = False
        self.seg = np.concatenate(
            [self.seg[keep], np.stack([s[:, 0], ids], 1), np.stack([ids, s[:, 1]], 1)]
        )
        self.src = np.concatenate([self.src[keep], self.src[which], self.src[which]])

    def encroached_by_points(self) -> np.ndarray:
        """Ids of segments with a vertex inside or on their diametral circle."""
        p = self.points()
        a, b = p[self.seg[:, 0]], p[self.seg[:, 1]]
        m, r = 0.5 * (a + b), 0.5 * np.linalg.norm(b - a, axis=1)
        hits = cKDTree(p).query_ball_point(m, r * (1 + 1e-9))
        return np.array(
            [i for i, hs in enumerate(hits) if len(set(hs) - set(self.seg[i].tolist()))],
            dtype=np.int64,
        )

    def encroached_by(self, q: np.ndarray) -> list[list[int]]:
        """Per point of q (k, 2): the segments whose diametral circle holds it."""
        p = self.points()
        a, b = p[self.seg[:, 0]], p[self.seg[:, 1]]
        m, r = 0.5 * (a + b), 0.5 * np.linalg.norm(b - a, axis=1)
        cand = cKDTree(m).query_ball_point(q, r.max() * (1 + 1e-9))
        out = []
        for k, cs in enumerate(cand):
            cs = np.asarray(cs, dtype=np.int64)
            out.append(cs[np.linalg.norm(q[k] - m[cs], axis=1) <= r[cs] * (1 + 1e-9)].tolist())
        return out


def mesh_outline(
    loops,
    lines=(),
    edge_length: float | None = None,
    min_angle: float = 25.0,
    max_nodes: int = 200_000,
    points=(),
) -> OutlineMesh:
    """Mesh the region inside ``loops`` (even–odd) with ``lines`` as mesh edges.

    Args:
        loops: closed polylines, each (k, 2) (the last point need not repeat the
            first): the outline and its holes, any orientation.
        lines: open polylines (k, 2) inside the sheet that must become mesh edges
            (creases, cut lines); pieces outside the sheet are dropped.
        edge_length: target edge length h (default: 1/20 of the bounding box's
            larger side).
        min_angle: smallest triangle angle in degrees (at most 34; corners sharper
            than it between input lines are kept as they are).
        max_nodes: refuse (MeshError) rather than make a mesh with more nodes.
        points: (q, 2) extra nodes to keep at their exact positions (inside the sheet).
    Returns:
        :class:`OutlineMesh`; every input vertex is a node, at its exact position.
    Raises:
        MeshError: bad input (fewer than 3 points, non-finite values, zero area).
    """
    loops = [_polyline(lp, f"loop {i}", closed=True) for i, lp in enumerate(loops)]
    lines = [_polyline(ln, f"line {i}", closed=False) for i, ln in enumerate(lines)]
    if not loops:
        raise MeshError("an outline needs at least one loop")
    if not (np.isfinite(min_angle) and 0 < min_angle <= 34):
        raise MeshError(f"min_angle must be in (0, 34] degrees, got {min_angle}")
    allp = np.concatenate(loops + lines)
    lo, hi = allp.min(0), allp.max(0)
    size = float(max(hi - lo))
    if not size > 0:
        raise MeshError("the outline has zero extent")
    if all(abs(_cross(lp, np.roll(lp, -1, 0)).sum()) <= 1e-12 * size**2 for lp in loops):
        raise MeshError("the outline encloses zero area")
    h = size / 20 if edge_length is None else float(edge_length)
    if not (np.isfinite(h) and h > 0):
        raise MeshError(f"edge_length must be finite and > 0, got {edge_length}")
    # refuse before seeding: the lattice alone would have this many nodes
    area = sum(abs(0.5 * _cross(lp, np.roll(lp, -1, 0)).sum()) for lp in loops)
    length = sum(np.linalg.norm(np.diff(pl, axis=0), axis=1).sum() for pl in loops + lines)
    if area / (0.5 * np.sqrt(3) * h * h) + length / h > max_nodes:
        raise MeshError(
            f"outline meshing needs more than max_nodes={max_nodes} nodes at edge_length={h:g}; "
            "raise edge_length or max_nodes"
        )
    tol = 1e-10 * size
    extra = np.asarray(points, float).reshape(-1, 2)
    if not np.all(np.isfinite(extra)):
        raise MeshError("points must be finite (q, 2) coordinates")
    # segments of loops and lines, tagged by polyline index; the points are listed
    # loops, extra points, lines, as a merge keeps the first of coincident points
    pts, segs, tags, off = [], [], [], 0
    for k, pl in enumerate(loops + lines):
        if k == len(loops):
            pts.append(extra)
            off += len(extra)
        n = len(pl)
        ids = np.arange(off, off + n)
        nxt = np.roll(ids, -1) if k < len(loops) else ids[1:]
        cur = ids if k < len(loops) else ids[:-1]
        pts.append(pl)
        segs.append(np.stack([cur, nxt], 1))
        tags.append(np.full(len(cur), k))
        off += n
    if not lines:
        pts.append(extra)
    p, seg, src = planarize(np.concatenate(pts), np.concatenate(segs), np.concatenate(tags), tol)
    # canonical order (points by x then y, segments by their sorted ends): the mesh
    # depends on the planar graph only, not on how the loops and lines were listed
    order = np.lexsort((p[:, 1], p[:, 0]))
    rank = np.empty(len(p), dtype=np.int64)
    rank[order] = np.arange(len(p))
    p, seg = p[order], np.sort(rank[seg], axis=1)
    so = np.lexsort((seg[:, 1], seg[:, 0]))
    seg, src = seg[so], src[so]
    is_loop = src < len(loops)
    deg = np.bincount(seg[is_loop].ravel(), minlength=len(p))
    bad = np.flatnonzero((deg != 0) & (deg != 2))
    if len(bad):
        raise MeshError(
            f"outline loops cross or touch themselves or each other at {p[bad[:5]].tolist()}"
        )
    la, lb = p[seg[is_loop, 0]], p[seg[is_loop, 1]]
    if not len(la):
        raise MeshError("the loops have no edges")
    # interior lines: keep the pieces inside the sheet
    mid = 0.5 * (p[seg[:, 0]] + p[seg[:, 1]])
    keep = is_loop | _inside(mid, la, lb)
    seg, src = seg[keep], src[keep]
    n_input = len(p)
    # initial split: pieces no longer than h
    a, b = p[seg[:, 0]], p[seg[:, 1]]
    k = np.maximum(1, np.ceil(np.linalg.norm(b - a, axis=1) / h - 1e-9).astype(int))
    new_p, new_s, new_src = [], [], []
    nid = n_input
    for s in range(len(seg)):
        t = np.arange(1, k[s]) / k[s]
        ids = np.concatenate([[seg[s, 0]], nid + np.arange(len(t)), [seg[s, 1]]])
        nid += len(t)
        new_p.append(a[s] + t[:, None] * (b[s] - a[s]))
        new_s.append(np.stack([ids[:-1], ids[1:]], 1))
        new_src.append(np.full(len(ids) - 1, src[s]))
    p = np.concatenate([p, *new_p])
    seg, src = np.concatenate(new_s), np.concatenate(new_src)
    # hexagonal lattice seeds inside, at least h/2 away from every segment
    dy = h * np.sqrt(3) / 2
    ys = np.arange(lo[1] + dy / 2, hi[1], dy)
    rows = []
    for j, y in enumerate(ys):
        xs = np.arange(lo[0] + (0.25 + 0.5 * (j % 2)) * h, hi[0], h)
        rows.append(np.column_stack([xs, np.full(len(xs), y)]))
    if rows:
        seeds = np.concatenate(rows)
        seeds = seeds[_inside(seeds, la, lb)]
        if len(seeds):
            seeds = seeds[_seg_distance(seeds, p[seg[:, 0]], p[seg[:, 1]]) > 0.5 * h]
        if len(seeds) and len(extra):  # kept nodes space the mesh there already
            seeds = seeds[cKDTree(extra).query(seeds)[0] > 0.75 * h]
        p = np.concatenate([p, seeds])
    ref = _Refiner(p, seg, src, n_input, h, min_angle, max_nodes)
    rmax = _SIZE_SLACK * h / np.sqrt(3)
    for _ in range(500):
        for _ in range(200):
            enc = ref.encroached_by_points()
            if not len(enc):
                break
            ref.split(enc)
        else:
            raise MeshError("segment splitting did not terminate (check the outline)")
        p = ref.points()
        tri = _delaunay(p)
        inside = _inside(p[tri].mean(1), la, lb)
        tri = tri[inside]
        bad, R = _bad_triangles(p, tri, ref, rmax)
        if not len(bad):
            break
        c = _circumcenters(p[tri[bad]])
        order = np.lexsort((-R[bad],))
        c, Rb = c[order], R[bad][order]
        enc = ref.encroached_by(c)
        to_split: set[int] = set()
        chosen = []
        taken = cKDTree(c).query_ball_point(c, 0.5 * Rb)
        blocked = np.zeros(len(c), dtype=bool)
        for i in range(len(c)):
            if blocked[i]:
                continue
            if enc[i]:
                to_split.update(enc[i])
            else:
                chosen.append(i)
            blocked[taken[i]] = True
        if chosen:
            q = c[chosen]
            q = q[_inside(q, la, lb)]
            if len(q):
                ref.add(q)
        ref.split(np.array(sorted(to_split), dtype=np.int64))
        if not chosen and not to_split:
            raise MeshError("refinement made no progress (check the outline)")
    else:
        raise MeshError("outline refinement did not converge")
    return _finish(ref.points(), tri, ref.seg, ref.src)


def _polyline(pl, what: str, closed: bool) -> np.ndarray:
    a = np.asarray(pl, dtype=float)
    if a.ndim != 2 or a.shape[1] != 2 or not np.all(np.isfinite(a)):
        raise MeshError(f"{what}: expected finite (k, 2) points, got shape {a.shape}")
    if closed and len(a) > 1 and np.array_equal(a[0], a[-1]):
        a = a[:-1]
    if len(a) < (3 if closed else 2):
        raise MeshError(f"{what}: needs at least {3 if closed else 2} points, got {len(a)}")
    return a


def _delaunay(p: np.ndarray) -> np.ndarray:
    d = Delaunay(p)
    if len(d.coplanar):
        raise MeshError(f"nodes {d.coplanar[:, 0].tolist()} were dropped by the triangulation")
    t = d.simplices.astype(np.int64)
    q = p[t]
    a2 = _cross(q[:, 1] - q[:, 0], q[:, 2] - q[:, 0])
    cw = a2 < 0
    t[cw] = t[cw][:, [0, 2, 1]]
    # Qhull joins collinear points on the convex hull (a straight outline edge split
    # into pieces) by zero-area slivers: they are outside the sheet
    scale = float(np.ptp(p, axis=0).max()) ** 2
    return t[np.abs(a2) > 1e-12 * scale]


def _bad_triangles(p, tri, ref: _Refiner, rmax: float):
    """Ids of triangles to refine and (m,) circumradii."""
    q = p[tri]
    L = np.stack(
        [np.linalg.norm(q[:, (k + 2) % 3] - q[:, (k + 1) % 3], axis=1) for k in range(3)], 1
    )
    area = 0.5 * np.abs(_cross(q[:, 1] - q[:, 0], q[:, 2] - q[:, 0]))
    R = L.prod(1) / (4 * area)
    ang = triangle_angles(p, tri)
    k = ang.argmin(1)
    amin = ang[np.arange(len(tri)), k]
    skinny = amin < ref.min_angle - 1e-9
    # a small angle between two input lines at an input vertex cannot be improved
    n = ref.n
    v = tri[np.arange(len(tri)), k]
    u, w = tri[np.arange(len(tri)), (k + 1) % 3], tri[np.arange(len(tri)), (k + 2) % 3]
    keys = np.sort(ref.seg, axis=1)
    keys = keys[:, 0] * n + keys[:, 1]
    e1 = np.minimum(v, u) * n + np.maximum(v, u)
    e2 = np.minimum(v, w) * n + np.maximum(v, w)
    exempt = (v < ref.n_input) & np.isin(e1, keys) & np.isin(e2, keys)
    # Shewchuk's "seditious" edges: the shortest edge joins two shell points at the same
    # distance from one input vertex on lines meeting there at under 60 degrees;
    # splitting such triangles would cascade towards the vertex forever
    ap = ref.apexes()
    same = (ap[u] >= 0) & (ap[u] == ap[w])
    if same.any():
        c = p[np.maximum(ap[u], 0)]
        du, dw = np.linalg.norm(p[u] - c, axis=1), np.linalg.norm(p[w] - c, axis=1)
        cu, cw = p[u] - c, p[w] - c
        at_apex = np.degrees(np.arctan2(np.abs(_cross(cu, cw)), (cu * cw).sum(1)))
        exempt |= same & (np.abs(du - dw) <= 1e-9 * du) & (at_apex < 60.0)
    bad = np.flatnonzero((skinny & ~exempt) | (R > rmax))
    return bad, R


def _finish(p, tri, seg, src) -> OutlineMesh:
    used = np.unique(tri)
    new = -np.ones(len(p), dtype=np.int64)
    new[used] = np.arange(len(used))
    t = new[tri]
    s = new[seg]
    s = s[(s >= 0).all(1)]
    src = src[(new[seg] >= 0).all(1)]
    s = np.sort(s, axis=1)
    n = len(used)
    he = np.sort(np.stack([t, np.roll(t, -1, 1)], 2).reshape(-1, 2), axis=1)
    ekeys = np.unique(he[:, 0] * n + he[:, 1])
    present = np.isin(s[:, 0] * n + s[:, 1], ekeys)
    if not present.all():
        raise MeshError(f"{int((~present).sum())} constraint segments are not mesh edges")
    order = np.lexsort((s[:, 1], s[:, 0]))
    return OutlineMesh(p[used], t, s[order], src[order])


# ---------------------------------------------------------------------- free cuts
def insert_polyline(sheet, points, creases=(), band: float = 1.5, min_angle: float = 25.0):
    """Make a template polyline a path of mesh edges by remeshing the sheet around it.

    The triangles within ``band`` median edge lengths of the polyline are remeshed by
    :func:`mesh_outline` with the polyline as a line (and the creases there as lines);
    every old node keeps its id and exact position (the ones inside the patch are kept
    as nodes of the new patch), new nodes are appended. Where refinement splits an edge
    on the patch's rim, the outside triangle on that edge is split into a fan from its
    opposite corner (one split side) or from a new node at its centroid (several).

    Args:
        sheet: a :class:`~shelljax.mesh.Sheet`; points: (p, 2) polyline, p >= 2;
        creases: node pairs (sorted) of crease edges, carried through the patch.
    Returns:
        (new sheet, (k, 2) node pairs on the polyline, {old crease edge: [new edges]}
        for the crease edges inside the patch).
    Raises:
        MeshError: the polyline misses the sheet, or the patch holds nodes at one
            position (an earlier cut: free cuts cannot cross cuts yet).
    """
    from .mesh import Sheet

    P = _polyline(points, "polyline", closed=False)
    v, t = sheet.vertices, sheet.triangles
    e = sheet.edges
    h = float(np.median(np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)))
    a, b = P[:-1], P[1:]
    rm = _seg_distance(v[t].mean(1), a, b) < band * h
    rm |= (_seg_distance(v, a, b)[t] < h).any(1)
    if not rm.any():
        raise MeshError("the polyline misses the sheet")
    for _ in range(20):  # grow the patch over pinched vertices (several fans meet there)
        used = np.unique(t[rm])
        new = -np.ones(len(v), dtype=np.int64)
        new[used] = np.arange(len(used))
        pinched = _pinched(new[t[rm]], len(used))
        if not pinched.any():
            break
        rm |= np.isin(t, used[pinched]).any(1)
    else:
        raise MeshError("could not find a manifold patch around the polyline")
    patch = Sheet(v[used], new[t[rm]])
    if len(np.unique(patch.vertices, axis=0)) < patch.n_nodes:
        raise MeshError("the polyline runs across an earlier cut (free cuts cannot cross cuts yet)")
    loops = [patch.vertices[lp] for lp in patch.boundary_loops]
    rim = np.zeros(patch.n_nodes, dtype=bool)
    rim[patch.boundary_half_edges.ravel()] = True
    inner_old = used[~rim]
    # crease edges strictly inside the patch become lines
    ce = used[patch.edges[patch.edge_triangles[:, 1] >= 0]]
    wanted = {tuple(int(x) for x in c) for c in creases}
    crease_lines = [c for c in ce if (int(c[0]), int(c[1])) in wanted]
    m = mesh_outline(
        loops,
        [P] + [v[c] for c in crease_lines],
        edge_length=h,
        min_angle=min_angle,
        points=v[inner_old],
    )
    # node ids: old nodes by exact position, new ones appended
    where = {tuple(q): int(i) for i, q in zip(used, v[used], strict=True)}
    ids = np.empty(len(m.vertices), dtype=np.int64)
    extra = []
    for k, q in enumerate(m.vertices):
        i = where.get(tuple(q))
        if i is None:
            i = len(v) + len(extra)
            extra.append(q)
        ids[k] = i
    if len(set(ids.tolist()) & set(used.tolist())) != len(used):
        raise MeshError("remeshing around the polyline lost nodes (a node lies on the polyline?)")
    verts = np.concatenate([v, np.array(extra).reshape(-1, 2)])
    # rim edges split by the patch mesh: re-triangulate the outside triangles on them
    keep = t[~rm]
    patch_edges = ids[m.edges]
    rim_src = m.sources < len(loops)
    hang = {}
    for (i, j), s in zip(patch_edges.tolist(), rim_src.tolist(), strict=True):
        if s:
            hang.setdefault(i, []).append(j)
            hang.setdefault(j, []).append(i)
    out, centres = [], []
    for tri in keep.tolist():
        sides = []
        for k in range(3):
            x, y = tri[k], tri[(k + 1) % 3]
            chain = _rim_chain(hang, verts, y, x)  # the patch runs y -> x on its side
            sides.append([x] + (chain[-2:0:-1] if chain is not None and len(chain) > 2 else []))
        split = [k for k in range(3) if len(sides[k]) > 1]
        if not split:
            out.append(tri)
        elif len(split) == 1:  # a fan from the opposite corner
            k = split[0]
            pts = sides[k] + [tri[(k + 1) % 3]]
            out.extend((pts[r], pts[r + 1], tri[(k + 2) % 3]) for r in range(len(pts) - 1))
        else:  # nodes on several sides: a fan from a new node at the centroid
            poly = [q for side in sides for q in side]
            c = len(verts) + len(centres)
            centres.append(verts[tri].mean(0))
            out.extend((poly[r], poly[(r + 1) % len(poly)], c) for r in range(len(poly)))
    if centres:
        verts = np.concatenate([verts, np.array(centres)])
    tris = np.concatenate([np.array(out, dtype=np.int64).reshape(-1, 3), ids[m.triangles]])
    new_sheet = Sheet(verts, tris)
    line = patch_edges[m.sources == len(loops)]
    creases = {}
    for k, c in enumerate(crease_lines):
        es = patch_edges[m.sources == len(loops) + 1 + k]
        creases[tuple(sorted(int(x) for x in c))] = [tuple(sorted(map(int, q))) for q in es]
    return new_sheet, np.sort(line, axis=1), creases


def _pinched(triangles: np.ndarray, n: int) -> np.ndarray:
    """(n,) bool: the node's triangles form more than one fan."""
    nxt: list[dict[int, int]] = [dict() for _ in range(n)]
    for a, b, c in np.asarray(triangles).tolist():
        nxt[a][b] = c
        nxt[b][c] = a
        nxt[c][a] = b
    out = np.zeros(n, dtype=bool)
    for v, succ in enumerate(nxt):
        starts = [x for x in succ if x not in set(succ.values())]
        if len(starts) > 1:
            out[v] = True
            continue
        first = cur = starts[0] if starts else next(iter(succ))
        steps = 0
        while cur in succ and steps <= len(succ):
            cur = succ[cur]
            steps += 1
            if cur == first:
                break
        out[v] = steps != len(succ)
    return out


def _rim_chain(hang: dict, verts: np.ndarray, a: int, b: int) -> list[int] | None:
    """The rim nodes from a to b along straight segment ab (a, ..., b), or None."""
    if a not in hang:
        return None
    d = verts[b] - verts[a]
    L2 = float(d @ d)
    chain, prev, cur = [a], None, a
    for _ in range(len(hang) + 1):
        if cur == b:
            return chain
        step = None
        for w in hang.get(cur, []):
            if w == prev:
                continue
            r = verts[w] - verts[a]
            tpar = float(r @ d) / L2
            off = abs(float(d[0] * r[1] - d[1] * r[0])) / np.sqrt(L2)
            if off <= 1e-9 * np.sqrt(L2) and 0 < tpar <= 1 + 1e-12:
                step = w
                break
        if step is None:
            return None
        prev, cur = cur, step
        chain.append(cur)
    return None


def free_cut(scene, points, pins: str = "raise"):
    """The scene cut along a template polyline, remeshed so the cut follows it exactly.

    Implements ``Scene.cut_polyline(points, snap=False)``: :func:`insert_polyline`,
    then :meth:`Scene.cut` along the new edges. Node ids are kept (fixed nodes, node
    drags and loads stay), surface-point drags are re-located by their rest position,
    creases inside the patch move to the new edges along them, and the scene's
    template becomes its mesh (``template=None``: scene files store the mesh).
    Raises :class:`~shelljax.scene.SceneError`.
    """
    from .fold import _apply_cuts
    from .scene import Crease, SceneError

    old = scene.sheet
    try:
        sheet, line, moved = insert_polyline(old, points, [c.edge for c in scene.creases])
        drags = []
        for d in scene.drags:
            if isinstance(d.point, int):
                drags.append(d)
            else:
                (sp,) = sheet.locate(old.point_position(d.point)[None])
                drags.append(type(d)(sp, d.target, d.permanent))
    except MeshError as e:
        raise SceneError(f"free cut refused: {e}") from None
    n = sheet.n_nodes
    keys = set((sheet.edges[:, 0] * n + sheet.edges[:, 1]).tolist())
    creases = []
    for c in scene.creases:
        if c.edge in moved:
            creases.extend(Crease(e, c.rest_angle, c.stiffness) for e in moved[c.edge])
        elif c.edge[0] * n + c.edge[1] in keys:
            creases.append(c)
    new = scene._with(sheet=sheet, creases=tuple(creases), drags=tuple(drags), template=None)
    try:
        return _apply_cuts(new, line, pins=pins)
    except MeshError as e:
        raise SceneError(f"free cut refused: {e}") from None
