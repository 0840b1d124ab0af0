"""Cutting a sheet along a path of mesh edges (thesis section 3.3), and snapping polylines.

:func:`cut_sheet` is pure: it returns a new :class:`~shelljax.mesh.Sheet` whose triangle
array has the same rows in the same order, with some corners renamed to *copies* of
path nodes. Copies get new ids ``n, n+1, ...`` (``n`` = node count before the cut) and
sit at the original's rest position; originals keep their ids. Hinges, edges, boundary
loops and the ordered adjacency lists are derived by ``Sheet`` from the triangles, so
"deleting the hinges on the path" and "reconnecting adjacency lists" follow from
renaming the corners correctly.

The renaming rule (one rule for every case of the thesis' figures 4 and 5): the
*cut edges* are the path's edges that are still interior (an edge already on the
boundary is not cut again). For every node on a cut edge, its fan of triangles (in
counter-clockwise order) is split into *regions* at the cut edges. The region holding
the lowest triangle id keeps the original node; every other region gets one copy.
This reproduces the thesis' case analysis:

* interior node inside the path: closed fan, two cut edges -> 2 regions, 1 copy;
* interior endpoint: closed fan, one cut edge -> 1 region, no copy (the slit's tip);
* boundary node: open fan, ``c`` cut edges -> ``c + 1`` regions, ``c`` copies (0..2).
  A path neighbour on the boundary that is one step away *along* the boundary shares a
  boundary edge with the node, which is not cut (no copy); a boundary neighbour that is
  not adjacent along the boundary shares an interior edge, which is cut (figure 5);
* a closed loop (first node == last node) is a path without endpoints.

A path may also step between two distinct nodes at the same rest position (copies
made by an earlier cut): that step crosses the existing cut at that node, so a new
cut can run through an old one.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from . import pins as _pins
from .errors import MeshError, SceneError
from .mesh import Sheet, _fmt
from .values import as_state

__all__ = [
    "CutInfo",
    "cut_scene",
    "cut_sheet",
    "remap_edge",
    "replay_cuts",
    "snap_polyline",
    "transfer_state",
]


@dataclass(frozen=True, eq=False)
class CutInfo:
    """What :func:`cut_sheet` did.

    Attributes:
        path: the validated node path.
        closed: the path is a closed loop.
        cut_edges: (c, 2) node pairs (ids before the cut, sorted) that were opened.
        copies: (k,) original id of each new node ``n + i``.
        n_before: ``n``, the node count before the cut.
    """

    path: tuple[int, ...]
    closed: bool
    cut_edges: np.ndarray
    copies: np.ndarray
    n_before: int

    @property
    def n_copies(self) -> int:
        return len(self.copies)

    @property
    def origin(self) -> np.ndarray:
        """(n + k,) the node id before the cut of every node after it."""
        return np.concatenate([np.arange(self.n_before), self.copies]).astype(np.int64)


def _scale(sheet: Sheet) -> float:
    v = sheet.vertices
    return max(float(np.ptp(v[:, 0])), float(np.ptp(v[:, 1])), 1e-300)


def _edge_ids(sheet: Sheet, a, b) -> np.ndarray:
    """Edge id of each node pair (a[i], b[i]); -1 where the nodes share no edge."""
    n = sheet.n_nodes
    e = sheet.edges
    keys = e[:, 0] * n + e[:, 1]
    a, b = np.asarray(a, dtype=np.int64), np.asarray(b, dtype=np.int64)
    q = np.minimum(a, b) * n + np.maximum(a, b)
    i = np.clip(np.searchsorted(keys, q), 0, len(keys) - 1)
    return np.where(keys[i] == q, i, -1)


def _validate(sheet: Sheet, path) -> tuple[np.ndarray, bool, np.ndarray]:
    """Check a node path; return (nodes, closed, edge id of each step or -1 for a jump)."""
    p = np.asarray(path)
    if p.ndim != 1 or len(p) < 2:
        raise MeshError(f"a cut path is a list of at least two node ids, got {path!r}")
    if p.dtype == bool or not np.issubdtype(p.dtype, np.integer):
        raise MeshError(f"cut path node ids must be integers, got {path!r}")
    p = sheet._check_nodes(p)
    closed = bool(p[0] == p[-1])
    body = p[:-1] if closed else p
    if closed and len(body) < 3:
        raise MeshError(f"a closed cut loop needs at least three distinct nodes, got {p.tolist()}")
    ids, counts = np.unique(body, return_counts=True)
    if np.any(counts > 1):
        raise MeshError(
            f"cut path repeats nodes {_fmt(ids[counts > 1])} "
            "(only a closed loop may repeat its first node, as its last)"
        )
    steps = _edge_ids(sheet, p[:-1], p[1:])
    for k in np.where(steps < 0)[0]:
        a, b = int(p[k]), int(p[k + 1])
        d = np.linalg.norm(sheet.vertices[a] - sheet.vertices[b])
        if d > 1e-12 * _scale(sheet):  # coincident nodes: a step across an earlier cut
            raise MeshError(
                f"cut path steps from node {a} to node {b}, which share no edge "
                f"(position {k} of the path)"
            )
    return p, closed, steps


def _tri_of_half_edge(sheet: Sheet):
    """Function (v, u) -> the triangle holding the directed edge v -> u."""
    n = sheet.n_nodes
    he = sheet._half_edges
    hk = he[:, 0] * n + he[:, 1]
    order = np.argsort(hk)
    hks = hk[order]

    def tri(v: int, u: int) -> int:
        return int(order[np.searchsorted(hks, v * n + u)] // 3)

    return tri


def _regions(sheet: Sheet, v: int, is_cut, tri_of) -> list[list[int]]:
    """Triangles around ``v`` grouped into the regions separated by cut edges.

    ``is_cut(v, u)`` says whether edge (v, u) is cut. Regions are sorted by their
    lowest triangle id.
    """
    fan, closed = sheet._fans[v]
    k = len(fan) if closed else len(fan) - 1  # triangles in the fan
    tris = [tri_of(v, fan[i]) for i in range(k)]  # tris[i] lies between fan[i] and fan[i+1]
    cut = [is_cut(v, fan[i]) for i in range(k)]  # edge fan[i] separates tris[i-1] | tris[i]
    at = [i for i in range(k) if cut[i] and (closed or i > 0)]
    if len(at) < (2 if closed else 1):
        return [tris]
    start = at[0] if closed else 0
    regions: list[list[int]] = []
    for j in range(k):
        i = (start + j) % k
        if j == 0 or (cut[i] and (closed or i > 0)):
            regions.append([])
        regions[-1].append(tris[i])
    return sorted(regions, key=min)


def cut_sheet(sheet: Sheet, path: Sequence[int]) -> tuple[Sheet, CutInfo]:
    """Cut ``sheet`` along a path of mesh edges.

    Args:
        sheet: the sheet to cut (unchanged).
        path: node ids ``[n0, n1, ...]``; consecutive nodes share an edge (or are
            copies at the same rest position, i.e. the step crosses an earlier cut);
            no node repeats, except a closed loop with ``n0`` as its last entry.
    Returns:
        ``(new_sheet, info)``: the cut sheet, with copies appended as nodes
        ``n, n+1, ...`` and triangles in the same order, and a :class:`CutInfo`.
        A path that runs only along boundary edges changes nothing (same sheet back).
    Raises:
        MeshError: the path is invalid, or it is a single interior edge between two
            interior nodes (its two triangles would stay joined: a slit needs two
            edges, or one end on the boundary).
    """
    nodes, closed, steps = _validate(sheet, path)
    et = sheet.edge_triangles
    cut_ids = np.unique(steps[steps >= 0])
    cut_ids = cut_ids[et[cut_ids, 1] >= 0]  # boundary edges are not cut again
    edges = sheet.edges[cut_ids]
    info_path = tuple(int(v) for v in nodes)
    if len(cut_ids) == 0:
        empty = CutInfo(info_path, closed, edges, np.zeros(0, np.int64), sheet.n_nodes)
        return sheet, empty

    n = sheet.n_nodes
    cut_keys = set((edges[:, 0] * n + edges[:, 1]).tolist())

    def is_cut(v: int, u: int) -> bool:
        return min(v, u) * n + max(v, u) in cut_keys

    tri_of = _tri_of_half_edge(sheet)
    old = sheet.triangles
    new = np.array(old)
    copies: list[int] = []
    on_cut = set(edges.ravel().tolist())
    for v in dict.fromkeys(int(u) for u in nodes):  # path order; a loop's end once
        if v not in on_cut:
            continue
        for region in _regions(sheet, v, is_cut, tri_of)[1:]:
            c = n + len(copies)
            copies.append(v)
            for t in region:
                new[t, old[t] == v] = c

    # every cut edge must come apart: its two triangles may not still share both ends
    for e, (a, b) in zip(cut_ids, edges, strict=True):
        t0, t1 = et[e]
        s0 = {int(new[t0][old[t0] == a][0]), int(new[t0][old[t0] == b][0])}
        s1 = {int(new[t1][old[t1] == a][0]), int(new[t1][old[t1] == b][0])}
        if s0 == s1:
            raise MeshError(
                f"cutting edge ({a}, {b}) alone opens nothing: both ends are interior "
                "endpoints of the cut (a slit needs at least two edges, or one end on "
                "the boundary)"
            )
    verts = np.concatenate([sheet.vertices, sheet.vertices[copies]])
    cut = Sheet(verts, new)
    return cut, CutInfo(info_path, closed, edges, np.array(copies, dtype=np.int64), n)


def replay_cuts(sheet: Sheet, cuts: Sequence[Sequence[int]]) -> Sheet:
    """Apply a cut history (node paths, each on the sheet left by the previous) in order."""
    for c in cuts:
        sheet = cut_sheet(sheet, c)[0]
    return sheet


def transfer_state(before: Sheet, after: Sheet, x) -> np.ndarray:
    """Carry a state over a cut: (n, 3) positions on ``before`` -> (n + k, 3) on ``after``.

    ``after`` must come from ``before`` by cuts (same triangle order, copies appended);
    every copy starts where its original is, so a solve after an edit can warm-start
    from the equilibrium before it.
    """
    try:
        x = as_state(x, before.n_nodes)
    except ValueError as e:
        raise MeshError(str(e)) from None
    if after.n_triangles != before.n_triangles or after.n_nodes < before.n_nodes:
        raise MeshError("the second sheet does not come from the first by cuts")
    origin = np.full(after.n_nodes, -1, dtype=np.int64)
    origin[after.triangles.ravel()] = before.triangles.ravel()
    if np.any(origin[: before.n_nodes] != np.arange(before.n_nodes)) or np.any(
        origin[after.triangles] != before.triangles
    ):
        raise MeshError("the second sheet does not come from the first by cuts")
    return x[origin]


def remap_edge(before: Sheet, after: Sheet, edge) -> tuple[int, int] | None:
    """The interior edge of ``after`` that was edge ``(a, b)`` of ``before``.

    ``after`` must come from ``before`` by :func:`cut_sheet` (same triangle order).
    Returns the sorted node pair, or ``None`` if ``(a, b)`` was no interior edge or
    the cut opened it.
    """
    a, b = (int(v) for v in edge)
    e = int(_edge_ids(before, [a], [b])[0])
    if e < 0:
        return None
    t0, t1 = before.edge_triangles[e]
    if t1 < 0:
        return None
    told = before.triangles[t0]
    tnew = after.triangles[t0]
    a2, b2 = int(tnew[told == a][0]), int(tnew[told == b][0])
    e2 = int(_edge_ids(after, [a2], [b2])[0])
    if e2 < 0 or after.edge_triangles[e2, 1] < 0:
        return None
    return (min(a2, b2), max(a2, b2))


def node_path(sheet: Sheet, waypoints: Sequence[int]) -> list[int]:
    """Shortest edge path (in the rest mesh, by edge length) through the given node ids.

    Raises:
        MeshError: unknown node ids, or waypoints in different pieces of the sheet.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    nodes = [int(n) for n in sheet._check_nodes(np.asarray(waypoints, dtype=np.int64))]
    if len(nodes) < 2:
        return nodes
    e = sheet.edges
    w = np.linalg.norm(sheet.vertices[e[:, 0]] - sheet.vertices[e[:, 1]], axis=1)
    n = sheet.n_nodes
    G = coo_matrix((w, (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    path = [nodes[0]]
    for a, b in zip(nodes[:-1], nodes[1:], strict=True):
        if a == b:
            continue
        _, pred = dijkstra(G, directed=False, indices=a, return_predecessors=True)
        if pred[b] < 0:
            raise MeshError(f"nodes {a} and {b} are not connected by the sheet")
        seg, v = [], b
        while v != a:
            seg.append(int(v))
            v = int(pred[v])
        path.extend(reversed(seg))
    return path


def snap_polyline(
    sheet: Sheet,
    points,
    penalty: float = 4.0,
    tol: float | None = None,
) -> tuple[int, ...]:
    """Snap a template-coordinate polyline to a node path along mesh edges.

    Rule: each polyline vertex snaps to its nearest node (among coincident copies,
    whichever the path reaches first). Consecutive snapped nodes are joined by the
    cheapest mesh-edge path (Dijkstra) with edge cost ``|e| (1 + penalty · d / h)``,
    ``d`` the distance of the edge's midpoint from the straight polyline segment and
    ``h`` the median edge length: short paths that hug the segment. Steps between
    coincident copies cost nothing, so a polyline may cross an earlier cut. Nodes
    already on the path are avoided, so the result never repeats a node. If the last
    vertex snaps to the first node, the path is a closed loop.

    Args:
        sheet: the sheet.
        points: (p, 2) polyline vertices, p >= 2.
        penalty: weight of the distance from the segment (0: plain shortest paths).
        tol: how far a vertex may lie off the sheet (default: half the median edge
            length, so a user can start a cut just outside the border).
    Returns:
        the node path, ready for :func:`cut_sheet`.
    Raises:
        MeshError: malformed points, a vertex off the sheet, two vertices that no
            edge path joins without repeating a node, or all vertices snapping to one node.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra
    from scipy.spatial import cKDTree

    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2 or not np.all(np.isfinite(pts)):
        raise MeshError(f"a polyline is (p, 2) finite template points, p >= 2, got {points!r}")
    if not (np.isfinite(penalty) and penalty >= 0):
        raise MeshError(f"penalty must be finite and >= 0, got {penalty}")
    V = sheet.vertices
    e = sheet.edges
    elen = np.linalg.norm(V[e[:, 1]] - V[e[:, 0]], axis=1)
    h = float(np.median(elen))
    tol = 0.5 * h if tol is None else float(tol)
    tree = cKDTree(V)
    for q in pts:
        try:
            sheet.locate(q[None])
        except MeshError:
            if tree.query(q)[0] > tol:
                raise MeshError(
                    f"polyline vertex {tuple(map(float, q))} is off the sheet"
                ) from None
    eps = 1e-12 * _scale(sheet)
    # copies at one rest position are joined by (almost) free "jump" edges; a tiny
    # positive weight because csgraph treats explicit zeros as missing edges
    pairs = np.array(sorted(tree.query_pairs(eps)), dtype=np.int64).reshape(-1, 2)
    rows = np.concatenate([e[:, 0], e[:, 1], pairs[:, 0], pairs[:, 1]])
    cols = np.concatenate([e[:, 1], e[:, 0], pairs[:, 1], pairs[:, 0]])
    wj = np.full(2 * len(pairs), 1e-12 * h)
    mid = 0.5 * (V[e[:, 0]] + V[e[:, 1]])
    n = sheet.n_nodes
    snapped = [int(tree.query(q)[1]) for q in pts]
    coincident = [np.array(tree.query_ball_point(V[s], eps), dtype=np.int64) for s in snapped]
    path: list[int] = []
    current = coincident[0]  # where the path may start: any copy at the first vertex
    for k in range(1, len(pts)):
        targets = coincident[k]
        common = np.intersect1d(current, targets)
        if len(common):
            current = current if path else common
            continue
        closing = k == len(pts) - 1 and len(path) > 2 and path[0] in targets
        if closing:
            targets = np.array([path[0]])  # close the loop on the node it started from
        a, b = pts[k - 1], pts[k]
        w = elen * (1.0 + penalty * _segment_distance(mid, a, b) / h)
        # nodes already on the path are off limits (a cut path may not repeat a node),
        # except the one it continues from and, when closing a loop, the first
        ok = np.ones(n, dtype=bool)
        ok[path] = False
        ok[current] = True
        ok[targets] |= closing
        use = ok[rows] & ok[cols]
        vals = np.concatenate([w, w, wj])[use]
        G = coo_matrix((vals, (rows[use], cols[use])), shape=(n, n)).tocsr()
        dist, pred, _ = dijkstra(G, indices=current, return_predecessors=True, min_only=True)
        best = int(targets[np.argmin(dist[targets])])
        if not np.isfinite(dist[best]):
            raise MeshError(
                f"no edge path joins polyline vertices {tuple(map(float, a))} and "
                f"{tuple(map(float, b))} without repeating a node: they lie on separate "
                "pieces, or the polyline turns back on itself"
            )
        seg = [best]
        while pred[seg[-1]] >= 0:
            seg.append(int(pred[seg[-1]]))
        if path:
            seg.pop()  # the source, already the path's last node
        path.extend(reversed(seg))
        current = np.array([best])
    if len(path) < 2:
        raise MeshError("the polyline snaps to a single node; draw it longer")
    return tuple(path)


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(k,) distance of points p (k, 2) from segment a-b."""
    ab = b - a
    L2 = float(ab @ ab)
    s = np.zeros(len(p)) if L2 == 0 else np.clip((p - a) @ ab / L2, 0.0, 1.0)
    return np.linalg.norm(p - (a + s[:, None] * ab), axis=1)


PIN_POLICIES = ("raise", "drop")


def cut_scene(scene, path=None, polyline=None, pins: str = "raise"):
    """The scene cut along ``path`` (node ids) or ``polyline`` ((p, 2) template points).

    Implements :meth:`Scene.cut` and :meth:`Scene.cut_polyline`. Node-referencing
    state follows the originals (fixed nodes, node drags, loads keep their ids, which
    stay on the region holding the lowest triangle id); surface-point drags follow
    their triangle (triangle ids do not change); creases move to the renamed edge, and
    creases on opened edges are dropped. Pins are stored by handle parameters and
    re-located on the cut sheet, each corner on the side of its handle's centre.

    Args:
        pins: what to do with a pin whose handle the cut would straddle: ``"raise"``
            (default) refuses the cut, ``"drop"`` removes such pins with a warning.
    Raises:
        SceneError: invalid path or polyline, or (``pins="raise"``) a pin handle
            straddling the cut; the scene is unchanged.
    """
    if pins not in PIN_POLICIES:
        raise SceneError(f"pins must be one of {PIN_POLICIES}, got {pins!r}")
    old = scene.sheet
    try:
        if polyline is not None:
            path = snap_polyline(old, polyline)
        new, info = cut_sheet(old, path)
    except MeshError as e:
        raise SceneError(f"cut refused: {e}") from None
    if new is old:
        return scene
    keep, dropped = [], []
    for i, p in enumerate(scene.pins):
        try:
            for h in (p.a, p.b):
                _pins.locate_handle(new, h)
            keep.append(p)
        except MeshError as e:
            if pins == "raise":
                raise SceneError(
                    f"cut refused: it would split pin {i}: {e}; move or delete the pin "
                    "first, or cut with pins='drop'"
                ) from None
            dropped.append(i)
    if dropped:
        warnings.warn(f"the cut dropped pins {dropped}: their handles straddle it", stacklevel=3)
    creases = []
    for c in scene.creases:
        e = remap_edge(old, new, c.edge)
        if e is not None:
            creases.append(type(c)(e, c.rest_angle, c.stiffness))
    # the history holds node paths (a polyline's snapped path), enough to replay the cut
    rest = scene.rest_shape
    if rest is not None:  # every copy rests where its original does
        rest = tuple(rest[i] for i in info.origin.tolist())
    return replace(
        scene,
        sheet=new,
        rest_shape=rest,
        pins=tuple(keep),
        creases=tuple(creases),
        cuts=tuple(scene.cuts) + (info.path,),
    )
