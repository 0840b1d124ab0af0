"""Free cuts: a cut along any template polyline, by remeshing the sheet around it.

:func:`insert_polyline` makes the polyline a path of mesh edges (the triangles near it
remeshed by :func:`shelljax.outline.mesh_outline`, every old node kept);
:func:`free_cut` then runs the node-duplication cut of :mod:`shelljax.cut` along it
(``Scene.cut_polyline(points, snap=False)``). :func:`apply_cut_edges` cuts a scene
along node pairs chained into paths (crease-pattern cut lines use it too).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .elements.hinge import hinge_of_edges
from .errors import MeshError, SceneError
from .mesh import Sheet
from .outline import _polyline, _seg_distance, mesh_outline
from .values import Crease

__all__ = ["insert_polyline", "free_cut", "fold_line", "apply_cut_edges"]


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


def _remeshed(scene, points, what: str):
    """(scene on the sheet remeshed around ``points``, (k, 2) node pairs along them).

    Node ids are kept (fixed nodes, node drags and loads stay), surface-point drags are
    re-located by their rest position, creases inside the patch move to the new edges
    along them, and the template becomes the mesh (``template=None``).
    """
    old = scene.sheet
    if scene.rest_shape is not None:
        raise SceneError(
            f"{what} refused: it remeshes the sheet, and a scene curved at rest has no rest "
            "shape for new nodes; cut along mesh edges instead (Scene.cut, or "
            "cut_polyline with snap=True)"
        )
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
        raise SceneError(f"{what} refused: {e}") from None
    n = sheet.n_nodes
    keys = set((sheet.edges[:, 0] * n + sheet.edges[:, 1]).tolist())
    creases = []
    for c in scene.creases:
        if c.edge in moved:
            creases.extend(Crease(e, c.rest_angle, c.stiffness) for e in moved[c.edge])
        elif c.edge[0] * n + c.edge[1] in keys:
            creases.append(c)
    new = replace(scene, sheet=sheet, creases=tuple(creases), drags=tuple(drags), template=None)
    return new, line


def free_cut(scene, points, pins: str = "raise"):
    """The scene cut along a template polyline, remeshed so the cut follows it exactly.

    Implements ``Scene.cut_polyline(points, snap=False)``: :func:`insert_polyline`
    (see :func:`_remeshed` for what follows the remesh), then :meth:`Scene.cut` along
    the new edges. Raises :class:`~shelljax.scene.SceneError`.
    """
    new, line = _remeshed(scene, points, "free cut")
    if not len(line) or not (hinge_of_edges(new.sheet, line) >= 0).any():
        # along the border or off the sheet: cutting would only have remeshed it
        raise SceneError("free cut refused: it runs along no interior edge of the sheet")
    try:
        return apply_cut_edges(new, line, pins=pins)
    except MeshError as e:
        raise SceneError(f"free cut refused: {e}") from None


def fold_line(scene, points, rest_angle: float = 0.0, stiffness: float = 1.0):
    """The scene with a crease along a template polyline (p, 2), remeshed so the crease
    follows it exactly (``Scene.fold_line``).

    Every interior mesh edge along the polyline gets ``Crease(edge, rest_angle,
    stiffness)`` (rest_angle: the target fold angle θ̄ in radians, the hinge's sign:
    negative folds the two sides towards +z; stiffness: a factor on bending there, < 1
    a soft crease). Raises :class:`~shelljax.scene.SceneError`.
    """
    probe = Crease((0, 1), rest_angle, stiffness)  # the crease rules, before any work
    new, line = _remeshed(scene, points, "fold line")
    inner = line[hinge_of_edges(new.sheet, line) >= 0]
    if not len(inner):
        raise SceneError("fold line refused: it runs along no interior edge of the sheet")
    on = {tuple(map(int, e)) for e in inner}
    kept = tuple(c for c in new.creases if c.edge not in on)
    added = tuple(Crease(e, probe.rest_angle, probe.stiffness) for e in sorted(on))
    return replace(new, creases=kept + added)


def apply_cut_edges(scene, edges: np.ndarray, pins: str = "raise"):
    """Cut ``scene`` along the node pairs ``edges`` (k, 2), chained into paths.

    Paths are kept as rest positions and re-found after each cut (an earlier cut
    renames nodes where paths meet).
    """
    if not len(edges):
        return scene
    pos = scene.sheet.vertices
    for chain in _chains(np.asarray(edges)):
        pts = pos[chain]
        sheet = scene.sheet
        at = [np.flatnonzero((sheet.vertices == q).all(1)) for q in pts]
        path = None
        for start in at[0]:
            cur = [int(start)]
            for cand in at[1:]:
                nxt = [int(c) for c in cand if c in sheet.adjacency(cur[-1])]
                if not nxt:
                    break
                cur.append(nxt[0])
            if len(cur) == len(at):
                path = cur
                break
        if path is None:
            raise MeshError(f"cut line through {pts[:2].tolist()}... is no path of mesh edges")
        scene = scene.cut(path, pins=pins)
    return scene


def _chains(edges: np.ndarray) -> list[list[int]]:
    """Split an edge set into node paths: open chains between branch/end nodes, then loops."""
    nb: dict[int, set[int]] = {}
    for a, b in edges.tolist():
        nb.setdefault(a, set()).add(b)
        nb.setdefault(b, set()).add(a)
    used: set[tuple[int, int]] = set()
    out = []

    def walk(s, t):
        path = [s, t]
        used.add((min(s, t), max(s, t)))
        while len(nb[path[-1]]) == 2 and path[-1] != s:
            v = path[-1]
            nxt = [w for w in nb[v] if (min(v, w), max(v, w)) not in used]
            if not nxt:
                break
            used.add((min(v, nxt[0]), max(v, nxt[0])))
            path.append(nxt[0])
        return path

    for s in sorted(v for v in nb if len(nb[v]) != 2):
        for t in sorted(nb[s]):
            if (min(s, t), max(s, t)) not in used:
                out.append(walk(s, t))
    for s in sorted(nb):  # what is left are closed loops
        for t in sorted(nb[s]):
            if (min(s, t), max(s, t)) not in used:
                out.append(walk(s, t))
    return out
