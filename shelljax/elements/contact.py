"""Contact barriers (IPC-style): a ground plane and point–triangle self-contact.

Both use the smooth log barrier of Li et al. (IPC, 2020) on a distance d,

    b(d) = -(d - d̂)² log(d / d̂)   for 0 < d < d̂,   0 for d >= d̂,   +inf for d <= 0,

which is C² at the activation distance d̂ (b, b', b'' all vanish there), convex on
(0, d̂) and grows without bound as d -> 0. Each element scales it by ``k = κ·A``, the
stiffness κ times the rest nodal area A of its node (so that κ is a pressure scale
and the contact force does not depend on the mesh resolution).

Elements:

* ground: stencil ``(x0,)``, one free node; ``d = x0_z - height``.
* point–triangle: stencil ``(p, t0, t1, t2)``, a node and a triangle not incident to
  it; d is the exact Euclidean point–triangle distance. Its closest feature (face
  interior, one of the 3 edges, one of the 3 vertices) is classified inside the
  kernel from the positions (Ericson's region tests) and every case is a squared
  distance with non-vanishing denominators (|n|², |edge|²), so derivatives are finite
  for every non-degenerate triangle and d > 0 (no norm of a zero vector is taken;
  the square root is taken of a positive squared distance only).

Host-side helpers (NumPy/SciPy, not differentiated): :func:`point_triangle_pairs`
finds the node–triangle pairs closer than a radius with a ``cKDTree`` over nodes and
triangle centroids (bounding spheres), without excluded pairs (see
:func:`exclusion_keys`); :func:`safe_step` is the conservative line-search bound;
:class:`ContactSolver` ties both to :func:`shelljax.newton.newton`.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from scipy.spatial import cKDTree

__all__ = [
    "barrier",
    "ground_energy",
    "point_triangle_distance2",
    "point_triangle_energy",
    "point_triangle_pairs",
    "exclusion_keys",
    "safe_step",
    "ContactSolver",
    "FACE",
    "CASES",
]

FACE = 0
#: closest-feature case names, indexed by the case id of :func:`point_triangle_distance2`
CASES = ("face", "edge01", "edge12", "edge20", "vertex0", "vertex1", "vertex2")


# ---------------------------------------------------------------------------- energies
def barrier(d, dhat):
    """IPC log barrier ``-(d - d̂)² log(d/d̂)`` on (0, d̂); 0 beyond, +inf for d <= 0.

    Safe under autodiff: the log is only ever taken of a positive argument (the other
    branches see a stand-in value), so gradients are finite (zero) outside (0, d̂).
    """
    inside = (d > 0) & (d < dhat)
    ds = jnp.where(inside, d, 0.5 * dhat)
    b = -((ds - dhat) ** 2) * jnp.log(ds / dhat)
    return jnp.where(d >= dhat, 0.0, jnp.where(d > 0, b, jnp.inf))


def ground_energy(x, p):
    """``k·b(x0_z - height)``; x: (1, 3), p: ``k``, ``height``, ``dhat`` (scalars)."""
    return p["k"] * barrier(x[0, 2] - p["height"], p["dhat"])


def _dot(u, v, xp):
    return xp.sum(u * v, axis=-1)


def _pt_distance2(p, a, b, c, xp):
    """(squared distance, case id) of points p to triangles (a, b, c), all (..., 3).

    ``xp`` is ``jax.numpy`` (differentiable, in the kernels) or ``numpy`` (host).
    """
    ab, ac, ap = b - a, c - a, p - a
    bp, cp = p - b, p - c
    d1, d2 = _dot(ab, ap, xp), _dot(ac, ap, xp)
    d3, d4 = _dot(ab, bp, xp), _dot(ac, bp, xp)
    d5, d6 = _dot(ab, cp, xp), _dot(ac, cp, xp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    # Ericson, Real-Time Collision Detection 5.1.5: the first test that holds wins, so
    # apply them from the last to the first
    case = xp.zeros(np.shape(d1), dtype=np.int32)
    case = xp.where((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), 2, case)  # edge bc
    case = xp.where((vb <= 0) & (d2 >= 0) & (d6 <= 0), 3, case)  # edge ca
    case = xp.where((d6 >= 0) & (d5 <= d6), 6, case)  # vertex c
    case = xp.where((vc <= 0) & (d1 >= 0) & (d3 <= 0), 1, case)  # edge ab
    case = xp.where((d3 >= 0) & (d4 <= d3), 5, case)  # vertex b
    case = xp.where((d1 <= 0) & (d2 <= 0), 4, case)  # vertex a
    tiny = 1e-300  # only a degenerate (zero-area) triangle reaches it

    def line(q, u, e):  # squared distance of q to the line u + t e
        w = xp.cross(q - u, e)
        return _dot(w, w, xp) / xp.maximum(_dot(e, e, xp), tiny)

    n = xp.cross(ab, ac)
    face = _dot(ap, n, xp) ** 2 / xp.maximum(_dot(n, n, xp), tiny)
    cands = [
        face,
        line(p, a, ab),
        line(p, b, c - b),
        line(p, c, a - c),
        _dot(ap, ap, xp),
        _dot(bp, bp, xp),
        _dot(cp, cp, xp),
    ]
    s = cands[0]
    for k in range(1, 7):
        s = xp.where(case == k, cands[k], s)
    return s, case


def point_triangle_distance2(x):
    """(squared distance, closest-feature case id) of ``x = (p, t0, t1, t2)`` (4, 3).

    Case ids index :data:`CASES` (0 face interior, 1-3 edges t0t1, t1t2, t2t0, 4-6
    vertices t0, t1, t2). Differentiable in x (piecewise, C¹ across cases).
    """
    return _pt_distance2(x[0], x[1], x[2], x[3], jnp)


def point_triangle_energy(x, p):
    """``k·b(d)``, d the distance of node x[0] to triangle x[1:]; x: (4, 3).

    p: ``k`` (κ times the node's rest area), ``dhat`` (scalars).
    """
    s, _ = point_triangle_distance2(x)
    dhat = p["dhat"]
    # the square root only of a positive squared distance inside the active band
    inside = (s > 0) & (s < dhat * dhat)
    d = jnp.sqrt(jnp.where(inside, s, 0.25 * dhat * dhat))
    b = p["k"] * barrier(d, dhat)
    return jnp.where(s >= dhat * dhat, 0.0, jnp.where(s > 0, b, jnp.inf))


# ---------------------------------------------------------------------------- host side
def exclusion_keys(n_nodes: int, edges: np.ndarray, rest_close: np.ndarray | None = None):
    """Sorted int64 keys ``i·n + j`` of node pairs that never contact each other.

    A node i excludes itself and its 1-ring neighbours j (from ``edges`` (E, 2)); a
    triangle is excluded for node i if any of its corners is. This leaves the fold of
    a hinge to the bending energy (its opposite vertices come within d̂ of the other
    triangle when it folds flat). ``rest_close`` (P, 2) adds further node pairs (e.g.
    nodes that coincide in the template on both sides of a cut).
    """
    n = n_nodes
    e = np.asarray(edges, np.int64).reshape(-1, 2)
    i = np.concatenate([np.arange(n), e[:, 0], e[:, 1]])
    j = np.concatenate([np.arange(n), e[:, 1], e[:, 0]])
    if rest_close is not None and len(rest_close):
        rc = np.asarray(rest_close, np.int64).reshape(-1, 2)
        i = np.concatenate([i, rc[:, 0], rc[:, 1]])
        j = np.concatenate([j, rc[:, 1], rc[:, 0]])
    return np.unique(i * n + j)


def point_triangle_pairs(
    x: np.ndarray,
    triangles: np.ndarray,
    radius: float,
    excluded: np.ndarray,
    nodes: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Node–triangle pairs closer than ``radius`` at x (n, 3), and their distances.

    Broad phase: a ``cKDTree`` over the nodes and one over triangle centroids, queried
    with ``radius + max bounding-sphere radius``; narrow phase: exact distances.
    ``excluded``: keys from :func:`exclusion_keys`; ``nodes``: the nodes that may touch
    (default: every node of a triangle). Returns (pairs (P, 2) [node, triangle] sorted,
    distances (P,)).
    """
    x = np.asarray(x, float)
    tri = np.asarray(triangles, np.int64)
    n = len(x)
    if nodes is None:
        nodes = np.unique(tri)
    if len(tri) == 0 or len(nodes) == 0 or not radius > 0:
        return np.zeros((0, 2), np.int64), np.zeros(0)
    corners = x[tri]  # (m, 3, 3)
    cen = corners.mean(1)
    rho = np.sqrt(((corners - cen[:, None]) ** 2).sum(-1)).max(1)
    near = cKDTree(x[nodes]).sparse_distance_matrix(
        cKDTree(cen), radius + float(rho.max()), output_type="ndarray"
    )
    i, t = nodes[near["i"]].astype(np.int64), near["j"].astype(np.int64)
    keep = near["v"] - rho[t] < radius  # bounding sphere within reach
    i, t = i[keep], t[keep]
    keys = i[:, None] * n + tri[t]  # (P, 3)
    hit = np.isin(keys, excluded).any(1)
    i, t = i[~hit], t[~hit]
    s, _ = _pt_distance2(x[i], *np.moveaxis(x[tri[t]], 1, 0), np)
    d = np.sqrt(np.maximum(s, 0.0))
    keep = d < radius
    pairs = np.stack([i[keep], t[keep]], axis=1)
    order = np.lexsort((pairs[:, 1], pairs[:, 0]))
    return pairs[order], d[keep][order]


def _toi(x, dx, pairs, triangles, tol: float = 1e-3):
    """First time t in [0, 1] at which node p of each pair crosses its moving triangle
    along ``x + t dx`` (1 if never), and whether that test is reliable.

    Exact CCD of linear trajectories (Provot): the roots of the coplanarity cubic
    ``f(t) = (p - a)·((b - a) × (c - a))`` on [0, 1], found per monotone piece by
    bisection, each checked for the point lying in the triangle (barycentric
    coordinates within ``-tol``, i.e. a slightly enlarged triangle: conservative).
    Unreliable where p starts (nearly) in the triangle's plane (f(0) ≈ 0, e.g. pairs
    within one flat layer): there the caller uses the Lipschitz bound alone.
    """
    p0, a0, b0, c0 = x[pairs[:, 0]], *np.moveaxis(x[triangles[pairs[:, 1]]], 1, 0)
    dp, da, db, dc = dx[pairs[:, 0]], *np.moveaxis(dx[triangles[pairs[:, 1]]], 1, 0)
    P0, P1 = p0 - a0, dp - da
    E0, F0 = b0 - a0, c0 - a0
    E1, F1 = db - da, dc - da
    N0 = np.cross(E0, F0)
    N1 = np.cross(E0, F1) + np.cross(E1, F0)
    N2 = np.cross(E1, F1)

    def dot(u, v):
        return (u * v).sum(-1)

    c = np.stack([dot(P0, N0), dot(P0, N1) + dot(P1, N0), dot(P0, N2) + dot(P1, N1), dot(P1, N2)])
    scale = np.linalg.norm(P0, axis=1) * np.linalg.norm(N0, axis=1)
    reliable = np.abs(c[0]) > 1e-8 * np.maximum(scale, 1e-300)

    def f(t):
        return c[0] + t * (c[1] + t * (c[2] + t * c[3]))

    # monotone pieces of f on [0, 1]: split at the real roots of f' in (0, 1)
    A, B, C = 3 * c[3], 2 * c[2], c[1]
    disc = B * B - 4 * A * C
    sq = np.sqrt(np.maximum(disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        r1 = np.where(np.abs(A) > 1e-300, (-B - sq) / (2 * A), -C / np.where(B == 0, 1.0, B))
        r2 = np.where(np.abs(A) > 1e-300, (-B + sq) / (2 * A), 2.0)
    ok = disc >= 0
    r1 = np.where(ok & np.isfinite(r1) & (r1 > 0) & (r1 < 1), r1, 1.0)
    r2 = np.where(ok & np.isfinite(r2) & (r2 > 0) & (r2 < 1), r2, 1.0)
    cuts = np.sort(np.stack([np.zeros_like(r1), r1, r2, np.ones_like(r1)]), axis=0)
    toi = np.ones(len(pairs))
    for k in range(3):  # earliest piece first: the first confirmed impact wins
        lo, hi = cuts[k].copy(), cuts[k + 1].copy()
        flo, fhi = f(lo), f(hi)
        has = (flo * fhi <= 0) & (hi > lo) & (toi >= 1.0)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            fm = f(mid)
            left = (flo * fm) <= 0
            hi = np.where(left, mid, hi)
            lo = np.where(left, lo, mid)
            flo = np.where(left, flo, fm)
        t = np.where(has, lo, 1.0)  # the earlier end: never later than the root
        # is the point inside the triangle at t? (barycentric, enlarged by tol)
        T = t[:, None]
        q, e, g = P0 + T * P1, E0 + T * E1, F0 + T * F1
        ee, eg, gg = dot(e, e), dot(e, g), dot(g, g)
        qe, qg = dot(q, e), dot(q, g)
        den = np.maximum(ee * gg - eg * eg, 1e-300)
        v = (gg * qe - eg * qg) / den
        w = (ee * qg - eg * qe) / den
        inside = (v >= -tol) & (w >= -tol) & (v + w <= 1 + tol)
        toi = np.where(has & inside, t, toi)
    return toi, reliable


def safe_step(
    x: np.ndarray,
    dx: np.ndarray,
    *,
    ground: tuple[np.ndarray, float] | None = None,
    triangles: np.ndarray | None = None,
    excluded: np.ndarray | None = None,
    nodes: np.ndarray | None = None,
    fraction: float = 0.8,
    reach: float = np.inf,
) -> float:
    """Largest α in (0, 1] such that the step ``x + α dx`` provably crosses no contact.

    Ground (``ground = (free node ids, height)``): exact, per node
    ``α·(-dz) <= fraction·(z - height)``, so a gap never closes by more than
    ``fraction`` in one step. Self-contact (``triangles``, ``excluded``): every pair
    that could touch within the step (distance < 2α max|dx|, found with
    :func:`point_triangle_pairs`) gets the larger of two bounds, each sufficient:

    * Lipschitz: the distance is 1-Lipschitz in each corner, so a pair at distance d
      closes by at most ``α(|dx_p| + max_j |dx_tj|)``; α keeps ``1 - fraction`` of d;
    * CCD: ``fraction`` times the first time of impact of the linear trajectories
      (:func:`_toi`; not used for pairs that start in the triangle's plane).

    ``reach`` caps α·max|dx| first (keeps the search local). Edge–edge crossings
    are not checked.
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
    if triangles is not None and len(triangles):
        speed = np.sqrt((dx * dx).sum(1))
        vmax = float(speed.max())
        if vmax > 0:
            alpha = min(alpha, reach / vmax)
            pairs, d = point_triangle_pairs(x, triangles, 2.0 * alpha * vmax, excluded, nodes=nodes)
            if len(pairs):
                closing = speed[pairs[:, 0]] + speed[triangles[pairs[:, 1]]].max(1)
                with np.errstate(divide="ignore"):
                    lip = np.where(closing > 0, fraction * d / closing, np.inf)
                toi, reliable = _toi(x, alpha * dx, pairs, triangles)
                ccd = alpha * np.where(toi >= 1.0, 1.0, fraction * toi)  # 1: no impact
                ccd = np.where(reliable, ccd, 0.0)
                alpha = min(alpha, float(np.maximum(lip, ccd).min()))
    return max(alpha, 0.0)


class ContactSolver:
    """What :func:`shelljax.newton.newton` needs for a scene with contact.

    * :meth:`assembler` (x): the base assembler plus the point–triangle pairs active at
      x (distance < ``(1 + margin)·d̂``); rebuilt only when that pair set changes
      (padded to capacity buckets, so the kernels recompile only when a bucket is
      crossed);
    * :meth:`step_limit` (x, dx): the conservative step bound of :func:`safe_step`;
    * :meth:`check` (x): raise ``ValueError`` if x already touches or penetrates.

    Args:
        scene: the :class:`~shelljax.scene.Scene` (its ``ground`` / ``self_contact``).
        base: the assembler of the scene's other terms (the ground set included).
        margin: pairs up to ``(1 + margin)·d̂`` enter the set, so that a step rarely
            brings an untracked pair into the active band.
    """

    def __init__(self, scene, base, margin: float = 1.0):
        from .. import assembly

        self._assembly = assembly
        self.base = base
        sheet = scene.sheet
        fixed = scene.fixed_mask
        self.free = np.flatnonzero(~fixed)
        self.ground = scene.ground
        self.self_contact = scene.self_contact
        self.triangles = np.asarray(sheet.triangles, np.int64)
        self.n_pairs = 0
        self._key = b""
        self._asm = base
        if self.self_contact is not None:
            sc = self.self_contact
            self.dhat = sc.dhat
            self.radius = (1.0 + margin) * sc.dhat
            self.k = sc.stiffness * sheet.nodal_areas
            # pairs already within d̂ in the flat template (the two lips of a cut) are
            # not in contact with each other
            rest = np.column_stack([sheet.vertices, np.zeros(sheet.n_nodes)])
            close, _ = point_triangle_pairs(
                rest, self.triangles, sc.dhat, exclusion_keys(sheet.n_nodes, sheet.edges)
            )
            extra = np.concatenate(
                [np.repeat(close[:, :1], 3, 1)[..., None], self.triangles[close[:, 1]][..., None]],
                axis=2,
            ).reshape(-1, 2)
            self.excluded = exclusion_keys(sheet.n_nodes, sheet.edges, extra)
            self.nodes = np.unique(self.triangles)
            lengths = np.linalg.norm(np.diff(rest[sheet.edges], axis=1)[:, 0], axis=1)
            self.reach = 2.0 * float(lengths.mean()) + 4.0 * sc.dhat
            self.fixed = fixed

    def _pairs(self, x, radius):
        """(pairs (P, 2), distances (P,)) within radius, pairs of fixed nodes only left out."""
        pairs, d = point_triangle_pairs(x, self.triangles, radius, self.excluded, nodes=self.nodes)
        moving = ~(self.fixed[pairs[:, 0]] & self.fixed[self.triangles[pairs[:, 1]]].all(1))
        return pairs[moving], d[moving]

    def assembler(self, x):
        """The assembler for the contact set at x (the same object while it is unchanged)."""
        if self.self_contact is None:
            return self.base
        pairs, _ = self._pairs(x, self.radius)
        key = pairs.tobytes()
        if key == self._key:
            return self._asm
        self._key, self.n_pairs = key, len(pairs)
        if not len(pairs):
            self._asm = self.base
            return self._asm
        a = self._assembly
        es = a.ElementSet(
            "self_contact",
            point_triangle_energy,
            np.concatenate([pairs[:, :1], self.triangles[pairs[:, 1]]], axis=1),
            {"k": self.k[pairs[:, 0]], "dhat": np.full(len(pairs), self.dhat)},
            translation_invariant=True,
        )
        b = self.base
        self._asm = a.Assembler(b.n_nodes, list(b.sets) + [es], fixed=b.fixed, dtype=b.dtype)
        return self._asm

    def step_limit(self, x, dx) -> float:
        """Largest safe fraction α in (0, 1] of the step dx (see :func:`safe_step`)."""
        g = None if self.ground is None else (self.free, self.ground.height)
        sc = self.self_contact is not None
        return safe_step(
            x,
            dx,
            ground=g,
            triangles=self.triangles if sc else None,
            excluded=self.excluded if sc else None,
            nodes=self.nodes if sc else None,
            reach=self.reach if sc else np.inf,
        )

    def check(self, x) -> None:
        """Raise ``ValueError`` if x (n, 3) is not strictly feasible (a gap <= 0)."""
        if self.ground is not None and len(self.free):
            z = np.asarray(x)[self.free, 2] - self.ground.height
            if z.min() <= 0:
                i = self.free[int(np.argmin(z))]
                raise ValueError(
                    f"node {i} is at or below the ground (z = {x[i, 2]:.6g} <= "
                    f"{self.ground.height:.6g}); start above it"
                )
        if self.self_contact is not None:
            pairs, d = self._pairs(x, self.dhat)
            if len(pairs) and d.min() <= 0:
                p, t = pairs[int(np.argmin(d))]
                raise ValueError(f"node {p} touches triangle {t} at the start (distance 0)")
