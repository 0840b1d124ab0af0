"""Flat sheets: rest-shape triangle meshes, their topology, and meshio I/O.

A :class:`Sheet` is immutable. Its topology (edges, hinges, boundary loops, ordered
vertex adjacency) is derived lazily, once, from ``vertices`` and ``triangles``.

Conventions
-----------
* ``vertices``: (n, 2) float64 rest positions in the xy-plane.
* ``triangles``: (m, 3) int node ids, counter-clockwise in the rest plane.
* A hinge is an interior edge with its 4-node stencil ``(x0, x1, x2, x3)``:
  ``x0, x1`` on the edge, triangle ``(x0, x1, x2)`` and triangle ``(x1, x0, x3)``
  both counter-clockwise, so both rest normals point to +z.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from .errors import MeshError

__all__ = ["Sheet", "MeshError", "SurfacePoint"]


def _fmt(ids, limit: int = 10) -> str:
    ids = [int(i) for i in np.atleast_1d(ids)]
    s = ", ".join(map(str, ids[:limit]))
    return s + (f", ... ({len(ids)} in all)" if len(ids) > limit else "")


@dataclass(frozen=True)
class SurfacePoint:
    """A point on the sheet: triangle id and barycentric weights (sum 1)."""

    triangle: int
    weights: tuple[float, float, float]


@dataclass(frozen=True, eq=False)
class Sheet:
    """A flat triangle mesh in the xy-plane.

    Args:
        vertices: (n, 2) rest positions.
        triangles: (m, 3) node ids, counter-clockwise.
    Raises:
        MeshError: degenerate or inverted triangles, out-of-range ids, duplicate
            nodes, non-manifold edges or vertices (the message names them).
    """

    vertices: np.ndarray
    triangles: np.ndarray

    def __post_init__(self):
        v = np.asarray(self.vertices, dtype=np.float64)
        t = np.asarray(self.triangles)
        if v.ndim != 2 or v.shape[1] != 2:
            raise MeshError(f"vertices must have shape (n, 2), got {v.shape}")
        if t.ndim != 2 or t.shape[1] != 3:
            raise MeshError(f"triangles must have shape (m, 3), got {t.shape}")
        if not np.issubdtype(t.dtype, np.integer):
            if t.size and not np.all(np.equal(np.mod(t, 1), 0)):
                raise MeshError("triangle node ids must be integers")
        t = t.astype(np.int64)
        if len(t) == 0:
            raise MeshError("a sheet needs at least one triangle")
        if not np.all(np.isfinite(v)):
            raise MeshError(
                f"non-finite vertex coordinates at nodes {_fmt(np.where(~np.isfinite(v).all(1))[0])}"
            )
        bad = np.where((t < 0) | (t >= len(v)))[0]
        if len(bad):
            raise MeshError(
                f"triangles {_fmt(np.unique(bad))} reference unknown node ids (n={len(v)})"
            )
        rep = np.where((t[:, 0] == t[:, 1]) | (t[:, 1] == t[:, 2]) | (t[:, 0] == t[:, 2]))[0]
        if len(rep):
            raise MeshError(f"triangles {_fmt(rep)} repeat a node")
        v.setflags(write=False)
        t.setflags(write=False)
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "triangles", t)
        self._check_rest_shape()

    # ------------------------------------------------------------------ construction
    @classmethod
    def rectangle(
        cls,
        width: float = 2.1,
        height: float = 3.0,
        nx: int = 20,
        ny: int = 30,
        pattern: str = "regular",
        origin: tuple[float, float] = (0.0, 0.0),
    ) -> Sheet:
        """A ``width`` x ``height`` rectangle with ``nx`` x ``ny`` cells (A4 by default).

        Patterns: ``"regular"`` (every quad split along the same diagonal),
        ``"alternating"`` (diagonals alternate in a checkerboard), ``"equilateral"``
        (odd rows offset by half a cell; near-equilateral when ``ny ~ height / (width/nx * 0.866)``).
        """
        if nx < 1 or ny < 1:
            raise MeshError(f"nx and ny must be >= 1, got {nx}, {ny}")
        if not (width > 0 and height > 0):
            raise MeshError(f"width and height must be positive, got {width}, {height}")
        ox, oy = origin
        if pattern in ("regular", "alternating"):
            xs = np.linspace(0.0, width, nx + 1)
            ys = np.linspace(0.0, height, ny + 1)
            X, Y = np.meshgrid(xs, ys)
            verts = np.stack([X.ravel() + ox, Y.ravel() + oy], axis=1)
            i, j = np.meshgrid(np.arange(nx), np.arange(ny))
            i, j = i.ravel(), j.ravel()
            a = j * (nx + 1) + i
            b, c, d = a + 1, a + nx + 2, a + nx + 1  # quad a-b-c-d counter-clockwise
            if pattern == "regular":
                flip = np.zeros_like(a, dtype=bool)
            else:
                flip = (i + j) % 2 == 1
            t1 = np.where(flip[:, None], np.stack([a, b, d], 1), np.stack([a, b, c], 1))
            t2 = np.where(flip[:, None], np.stack([b, c, d], 1), np.stack([a, c, d], 1))
            tris = np.concatenate([t1, t2])
            return cls(verts, tris)
        if pattern == "equilateral":
            dx, dy = width / nx, height / ny
            rows = []
            verts = []
            for j in range(ny + 1):
                if j % 2 == 0:
                    xs = np.arange(nx + 1) * dx
                else:
                    xs = np.concatenate([[0.0], (np.arange(nx) + 0.5) * dx, [width]])
                start = len(verts)
                verts.extend((x + ox, j * dy + oy) for x in xs)
                rows.append((start, xs))
            tris = []
            for j in range(ny):
                (s0, x0), (s1, x1) = rows[j], rows[j + 1]
                p, q = 0, 0
                # sweep two sorted polylines, always advancing the one whose next node is leftmost
                while p < len(x0) - 1 or q < len(x1) - 1:
                    adv_bottom = q == len(x1) - 1 or (p < len(x0) - 1 and x0[p + 1] <= x1[q + 1])
                    if adv_bottom:
                        tris.append((s0 + p, s0 + p + 1, s1 + q))
                        p += 1
                    else:
                        tris.append((s0 + p, s1 + q + 1, s1 + q))
                        q += 1
            return cls(np.array(verts), np.array(tris))
        raise MeshError(
            f"unknown pattern {pattern!r}; use 'regular', 'alternating' or 'equilateral'"
        )

    @classmethod
    def from_outline(
        cls,
        outer,
        holes=(),
        edge_length: float | None = None,
        min_angle: float = 25.0,
        lines=(),
    ) -> Sheet:
        """A quality mesh of polygon ``outer`` (k, 2) with ``holes``; see :mod:`shelljax.outline`.

        Triangles have angles >= ``min_angle`` degrees and edges near ``edge_length``;
        every outline point is a node; ``lines`` (open polylines) become mesh edges.
        """
        from .outline import mesh_outline

        m = mesh_outline([outer, *holes], lines, edge_length, min_angle)
        return cls(m.vertices, m.triangles)

    @classmethod
    def from_svg(cls, source, **kw) -> Sheet:
        """The meshed sheet of an SVG crease pattern; see :func:`shelljax.svg.read_svg`."""
        from .svg import read_svg

        return read_svg(source, **kw).sheet

    # ------------------------------------------------------------------ validation
    def _check_rest_shape(self) -> None:
        v, t = self.vertices, self.triangles
        area = self.signed_areas
        scale = max(np.ptp(v[:, 0]), np.ptp(v[:, 1]), 1e-300) ** 2
        degenerate = np.where(np.abs(area) <= 1e-14 * scale)[0]
        if len(degenerate):
            raise MeshError(f"degenerate rest triangles (zero area): {_fmt(degenerate)}")
        inverted = np.where(area < 0)[0]
        if len(inverted):
            raise MeshError(f"inverted rest triangles (clockwise): {_fmt(inverted)}")
        used = np.unique(t)
        if len(used) != len(v):
            unused = np.setdiff1d(np.arange(len(v)), used)
            raise MeshError(f"nodes {_fmt(unused)} belong to no triangle")
        # duplicate nodes: distinct ids at the same rest position that share a piece
        # are a modelling error; after a cut, copies sit at the same place on different
        # sides, which is legal, so only nodes joined by an edge are compared
        e = self.edges
        d = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
        dup = np.where(d <= 1e-12 * np.sqrt(scale))[0]
        if len(dup):
            raise MeshError(f"duplicate nodes (zero-length edges) {_fmt(e[dup].ravel())}")
        counts = np.bincount(self._half_edge_to_edge, minlength=len(e))
        nonmanifold = np.where(counts > 2)[0]
        if len(nonmanifold):
            raise MeshError(
                f"non-manifold edges (in more than two triangles): {_fmt(nonmanifold)} "
                f"between nodes {_fmt(e[nonmanifold].ravel())}"
            )
        # two triangles on one edge must traverse it in opposite directions
        he = self._half_edges
        heid = self._half_edge_to_edge
        fwd = he[:, 0] < he[:, 1]
        s = np.bincount(heid, weights=np.where(fwd, 1, -1), minlength=len(e))
        folded = np.where((counts == 2) & (s != 0))[0]
        if len(folded):
            raise MeshError(f"inconsistently oriented triangles across edges {_fmt(folded)}")
        # every vertex fan must be a single disk or half-disk
        bad = [i for i, fan in enumerate(self._fans) if fan is None]
        if bad:
            raise MeshError(f"non-manifold vertices (several fans meet): {_fmt(bad)}")
        # coincident nodes not joined by an edge: legal for the boundary copies a cut
        # makes, but an interior node's fan covers a disk, so a second node on top of it
        # means overlapping triangles (e.g. an unmerged mesh), which is refused
        from scipy.spatial import cKDTree

        pairs = cKDTree(v).query_pairs(1e-12 * np.sqrt(scale), output_type="ndarray")
        if len(pairs):
            pairs = pairs[~self.boundary_nodes[pairs].all(axis=1)]
        if len(pairs):
            raise MeshError(
                f"duplicate nodes (same rest position, one of them interior): {_fmt(pairs.ravel())}"
            )

    # ------------------------------------------------------------------ geometry
    @property
    def n_nodes(self) -> int:
        return len(self.vertices)

    @property
    def n_triangles(self) -> int:
        return len(self.triangles)

    @cached_property
    def signed_areas(self) -> np.ndarray:
        """(m,) signed rest areas (positive for counter-clockwise triangles)."""
        p = self.vertices[self.triangles]
        a, b = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
        return 0.5 * (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])

    @property
    def areas(self) -> np.ndarray:
        """(m,) rest areas."""
        return np.abs(self.signed_areas)

    @cached_property
    def nodal_areas(self) -> np.ndarray:
        """(n,) lumped rest area per node (a third of each adjacent triangle)."""
        return np.bincount(self.triangles.ravel(), np.repeat(self.areas / 3.0, 3), self.n_nodes)

    @property
    def area(self) -> float:
        return float(self.areas.sum())

    # ------------------------------------------------------------------ topology
    @cached_property
    def _half_edges(self) -> np.ndarray:
        t = self.triangles
        return np.stack([t, np.roll(t, -1, axis=1)], axis=2).reshape(
            -1, 2
        )  # (3m, 2): t[k] -> t[k+1]

    @cached_property
    def _edge_data(self):
        he = self._half_edges
        key = np.minimum(he[:, 0], he[:, 1]) * self.n_nodes + np.maximum(he[:, 0], he[:, 1])
        uniq, inv = np.unique(key, return_inverse=True)
        edges = np.stack([uniq // self.n_nodes, uniq % self.n_nodes], axis=1)
        return edges, inv

    @property
    def edges(self) -> np.ndarray:
        """(E, 2) unique undirected edges, ``edges[:, 0] < edges[:, 1]``, sorted."""
        return self._edge_data[0]

    @property
    def _half_edge_to_edge(self) -> np.ndarray:
        return self._edge_data[1]

    @cached_property
    def edge_triangles(self) -> np.ndarray:
        """(E, 2) the triangles on each edge; -1 where the edge is on the boundary."""
        heid = self._half_edge_to_edge
        order = np.argsort(heid, kind="stable")
        tri = order // 3
        et = -np.ones((len(self.edges), 2), dtype=np.int64)
        sid = heid[order]
        first = np.r_[True, sid[1:] != sid[:-1]]
        et[sid[first], 0] = tri[first]
        et[sid[~first], 1] = tri[~first]
        return et

    @cached_property
    def _hinge_data(self):
        he = self._half_edges
        heid = self._half_edge_to_edge
        interior = np.where(self.edge_triangles[:, 1] >= 0)[0]
        # for each interior edge, pick the half-edge that runs from the smaller node id
        fwd = np.where(he[:, 0] < he[:, 1])[0]
        bwd = np.where(he[:, 0] > he[:, 1])[0]
        f_of_edge = -np.ones(len(self.edges), dtype=np.int64)
        b_of_edge = -np.ones(len(self.edges), dtype=np.int64)
        f_of_edge[heid[fwd]] = fwd
        b_of_edge[heid[bwd]] = bwd
        hf, hb = f_of_edge[interior], b_of_edge[interior]
        t = self.triangles
        x0, x1 = he[hf, 0], he[hf, 1]
        x2 = t[hf // 3, (hf % 3 + 2) % 3]
        x3 = t[hb // 3, (hb % 3 + 2) % 3]
        return np.stack([x0, x1, x2, x3], axis=1), interior

    @property
    def hinges(self) -> np.ndarray:
        """(h, 4) hinge stencils ``(x0, x1, x2, x3)``; triangles (x0,x1,x2), (x1,x0,x3) CCW."""
        return self._hinge_data[0]

    @property
    def hinge_edges(self) -> np.ndarray:
        """(h,) edge id of each hinge."""
        return self._hinge_data[1]

    @cached_property
    def boundary_half_edges(self) -> np.ndarray:
        """(b, 2) directed boundary edges, oriented as in their triangle (sheet on the left)."""
        counts = np.bincount(self._half_edge_to_edge, minlength=len(self.edges))
        return self._half_edges[counts[self._half_edge_to_edge] == 1]

    @cached_property
    def boundary_nodes(self) -> np.ndarray:
        """(n,) bool: node lies on the boundary."""
        mask = np.zeros(self.n_nodes, dtype=bool)
        mask[self.boundary_half_edges.ravel()] = True
        return mask

    @cached_property
    def boundary_loops(self) -> list[np.ndarray]:
        """Closed boundary loops as node-id arrays, each traversed with the sheet on its left."""
        nxt = {int(a): int(b) for a, b in self.boundary_half_edges}
        loops, seen = [], set()
        for start in sorted(nxt):
            if start in seen:
                continue
            loop, v = [], start
            while v not in seen:
                seen.add(v)
                loop.append(v)
                v = nxt[v]
            loops.append(np.array(loop, dtype=np.int64))
        return loops

    @cached_property
    def _fans(self) -> list:
        """Per node: its neighbours in counter-clockwise order and whether the fan is closed.

        ``None`` marks a non-manifold vertex (more than one fan).
        """
        t = self.triangles
        nxt: list[dict[int, int]] = [dict() for _ in range(self.n_nodes)]
        for a, b, c in t.tolist():
            nxt[a][b] = c
            nxt[b][c] = a
            nxt[c][a] = b
        fans = []
        for v in range(self.n_nodes):
            succ = nxt[v]
            if not succ:
                fans.append(None)
                continue
            preds = set(succ.values())
            starts = [a for a in succ if a not in preds]
            if len(starts) > 1:
                fans.append(None)
                continue
            closed = not starts
            cur = starts[0] if starts else min(succ)
            order = [cur]
            while cur in succ:
                cur = succ[cur]
                if closed and cur == order[0]:
                    break
                order.append(cur)
            if len(order) - (0 if closed else 1) != len(succ):
                fans.append(None)  # several disjoint closed fans
                continue
            fans.append((tuple(order), closed))
        return fans

    def adjacency(self, node: int) -> tuple[int, ...]:
        """Neighbours of ``node`` in counter-clockwise order (from the boundary, if on it)."""
        self._check_nodes([node])
        return self._fans[node][0]

    def components(self) -> np.ndarray:
        """(m,) connected-piece label per triangle (pieces joined through shared edges)."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        et = self.edge_triangles
        inner = et[et[:, 1] >= 0]
        m = self.n_triangles
        g = coo_matrix((np.ones(len(inner)), (inner[:, 0], inner[:, 1])), shape=(m, m))
        return connected_components(g, directed=False)[1]

    @property
    def n_components(self) -> int:
        return int(self.components().max()) + 1

    # ------------------------------------------------------------------ queries
    def _check_nodes(self, nodes) -> np.ndarray:
        nodes = np.asarray(nodes)
        if nodes.size and (not np.issubdtype(nodes.dtype, np.integer)):
            raise MeshError(f"node ids must be integers, got {nodes.dtype}")
        bad = nodes[(nodes < 0) | (nodes >= self.n_nodes)]
        if len(bad):
            raise MeshError(f"unknown node ids {_fmt(bad)} (sheet has {self.n_nodes} nodes)")
        return nodes.astype(np.int64)

    @cached_property
    def _locator(self):
        from scipy.spatial import cKDTree

        c = self.vertices[self.triangles].mean(axis=1)
        p = self.vertices[self.triangles]
        radius = np.linalg.norm(p - c[:, None], axis=2).max()
        return cKDTree(c), radius

    def locate(self, points, tol: float = 1e-9) -> list[SurfacePoint]:
        """Locate rest-plane points in the mesh.

        Args:
            points: (p, 2) template coordinates.
        Returns:
            one :class:`SurfacePoint` per point.
        Raises:
            MeshError: a point lies off the sheet (outside every triangle, or in a hole).
        """
        pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
        if pts.shape[-1] != 2 or not np.all(np.isfinite(pts)):
            raise MeshError(
                f"points must be finite (p, 2) template coordinates, got {pts.tolist()}"
            )
        tree, radius = self._locator
        out = []
        for q in pts:
            cand = tree.query_ball_point(q, radius * (1 + 1e-9))
            best, best_w = None, None
            for tid in cand:
                w = self._barycentric(tid, q)
                if best_w is None or w.min() > best_w.min():
                    best, best_w = tid, w
            if best is None or best_w.min() < -tol:
                raise MeshError(f"point {tuple(map(float, q))} is off the sheet")
            w = np.clip(best_w, 0.0, None)
            w = w / w.sum()
            out.append(SurfacePoint(int(best), tuple(float(x) for x in w)))
        return out

    def _barycentric(self, tid: int, q: np.ndarray) -> np.ndarray:
        a, b, c = self.vertices[self.triangles[tid]]
        T = np.array([b - a, c - a]).T
        l12 = np.linalg.solve(T, q - a)
        return np.array([1.0 - l12.sum(), l12[0], l12[1]])

    def point_position(self, sp: SurfacePoint, x: np.ndarray | None = None) -> np.ndarray:
        """Position of a surface point in ``x`` (n, 3) or, if None, in the rest plane (2,)."""
        X = self.vertices if x is None else np.asarray(x)
        return np.asarray(sp.weights) @ X[self.triangles[sp.triangle]]

    def flat_state(self, curvature: float = 0.05) -> np.ndarray:
        """(n, 3) the rest sheet lifted to 3D and bent slightly.

        The thesis starts from a slightly curved sheet so that Newton does not lock
        into the plane (flat states are saddle points for compressive loads). We use
        ``z = curvature/2 * ((x - cx)^2 + (y - cy)^2) / L`` with ``L`` the sheet's size,
        i.e. a shallow bowl whose depth is ``curvature * L / 8`` at the corners.
        """
        v = self.vertices
        c = 0.5 * (v.min(0) + v.max(0))
        L = float(max(np.ptp(v[:, 0]), np.ptp(v[:, 1])))
        z = 0.5 * curvature * ((v - c) ** 2).sum(1) / L
        return np.column_stack([v, z])

    # ------------------------------------------------------------------ I/O
    @classmethod
    def from_meshio(cls, mesh, tol: float = 1e-9) -> Sheet:
        """Build a sheet from a ``meshio.Mesh`` (or a file path) with triangle cells.

        The mesh must be flat in the xy-plane (|z| <= tol * size) — templates are flat.
        Clockwise triangles are re-oriented.
        """
        import meshio

        if isinstance(mesh, (str, Path)):
            mesh = meshio.read(mesh)
        tri = [c.data for c in mesh.cells if c.type == "triangle"]
        if not tri:
            raise MeshError("the mesh has no triangle cells")
        pts = np.asarray(mesh.points, dtype=np.float64)
        if pts.shape[1] == 3:
            size = max(np.ptp(pts[:, :2], axis=0).max(), 1e-300)
            off = np.where(~(np.abs(pts[:, 2]) <= tol * size))[0]  # NaN z is not flat either
            if len(off):
                raise MeshError(f"template mesh is not flat: nodes {_fmt(off)} have z != 0")
        t = np.concatenate(tri).astype(np.int64)
        bad = np.where(((t < 0) | (t >= len(pts))).any(axis=1))[0]
        if len(bad):  # checked here, before the re-orientation below indexes with them
            raise MeshError(f"triangles {_fmt(bad)} reference unknown node ids (n={len(pts)})")
        p = pts[:, :2]
        e1, e2 = p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]]
        cw = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0
        t[cw] = t[cw][:, [0, 2, 1]]
        return cls(p, t)

    def to_meshio(
        self,
        x: np.ndarray | None = None,
        cell_data: dict | None = None,
        point_data: dict | None = None,
    ):
        """A ``meshio.Mesh`` of the template (z = 0) or of the 3D state ``x`` (n, 3)."""
        import meshio

        pts = (
            np.column_stack([self.vertices, np.zeros(self.n_nodes)]) if x is None else np.asarray(x)
        )
        cd = {k: [np.asarray(v)] for k, v in (cell_data or {}).items()}
        return meshio.Mesh(
            pts, [("triangle", self.triangles)], point_data=point_data or {}, cell_data=cd
        )

    def write(
        self,
        path,
        x: np.ndarray | None = None,
        cell_data: dict | None = None,
        point_data: dict | None = None,
    ) -> Path:
        """Write the template (or state ``x``) with meshio; the format follows the suffix.

        Formats without cell data (OBJ, STL) drop it; PLY keeps point data only.
        """
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix in (".obj", ".stl"):
            cell_data = point_data = None
        elif suffix == ".ply":
            cell_data = None
        mesh = self.to_meshio(x, cell_data, point_data)
        path.parent.mkdir(parents=True, exist_ok=True)
        mesh.write(path)
        return path
