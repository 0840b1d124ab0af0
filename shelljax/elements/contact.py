"""Contact barriers (IPC-style): a ground plane, point–triangle and edge–edge self-contact.

All use the smooth log barrier of Li et al. (IPC, 2020) on a distance d,

    b(d) = -(d - d̂)² log(d / d̂)   for 0 < d < d̂,   0 for d >= d̂,   +inf for d <= 0,

which is C² at the activation distance d̂ (b, b', b'' all vanish there), convex on
(0, d̂) and grows without bound as d -> 0. Each element scales it by ``k = κ·A``, the
stiffness κ times a rest area A (the node's for point–triangle, the mean of the two
edges' for edge–edge), so that κ is a pressure scale and the contact force does not
depend on the mesh resolution.

Elements:

* ground: stencil ``(x0,)``, one free node; ``d = x0_z - height``.
* point–triangle: stencil ``(p, t0, t1, t2)``, a node and a triangle not incident to
  it; d is the exact Euclidean point–triangle distance.
* edge–edge: stencil ``(a0, a1, b0, b1)``, two edges sharing no node; d the exact
  segment–segment distance, the barrier multiplied by IPC's mollifier
  ``m(|a × b|², ε_x)`` that takes it smoothly to 0 for (nearly) parallel edges, where
  the segment distance is not smooth (and point–triangle pairs hold the contact).

The closest features are classified inside the kernels from the positions
(:mod:`shelljax.contact_geometry`: Ericson's region tests and clamped segment
parameters); every case is a squared distance with non-vanishing denominators, and the
square root is taken of a positive squared distance only, so derivatives are finite
for non-degenerate primitives and d > 0. For derivatives, each case is also an energy
of its own over a reordered stencil (:data:`PT_PIECES`, :data:`EE_PIECES`): a solver
classifies the pairs on the host and differentiates each through its case's piece
(:class:`~shelljax.assembly.Cases`), a third of the cost of differentiating every case
and selecting one; energies are evaluated whole.

The host side (broad phase, CCD, intersection test) is :mod:`shelljax.contact_geometry`;
:class:`ContactSolver` ties it to :func:`shelljax.newton.newton`.
"""

from __future__ import annotations

import copy
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from .. import contact_geometry as geo
from ..assembly import Cases
from ..contact_geometry import (
    EE_CASES,
    PT_CASES,
    STEP_FRACTION,
    Exclusions,
    edge_edge_pairs,
    ee_distances,
    point_triangle_pairs,
    pt_distances,
    safe_step,
)
from ..restshape import triangle_areas

__all__ = [
    "barrier",
    "ground_energy",
    "point_triangle_distance2",
    "point_triangle_energy",
    "point_triangle_active",
    "edge_edge_active",
    "edge_edge_distance2",
    "edge_edge_mollifier",
    "edge_edge_energy",
    "point_triangle_pairs",
    "edge_edge_pairs",
    "safe_step",
    "ContactSolver",
    "FACE",
    "CASES",
    "EE_CASES",
    "MOLLIFIER_EPS",
    "PT_PIECES",
    "EE_PIECES",
]

FACE = 0
#: point–triangle closest-feature case names, indexed by the case id of
#: :func:`point_triangle_distance2`
CASES = PT_CASES
#: the edge–edge mollifier threshold is ``MOLLIFIER_EPS·|a_rest|²·|b_rest|²`` (IPC)
MOLLIFIER_EPS = 1e-3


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


def _barrier_of_squared(s, k, dhat):
    """``k·b(√s)``: 0 for s >= d̂², +inf for s <= 0; √ only of s inside the band."""
    inside = (s > 0) & (s < dhat * dhat)
    d = jnp.sqrt(jnp.where(inside, s, 0.25 * dhat * dhat))
    b = k * barrier(d, dhat)
    return jnp.where(s >= dhat * dhat, 0.0, jnp.where(s > 0, b, jnp.inf))


def point_triangle_distance2(x):
    """(squared distance, closest-feature case id) of ``x = (p, t0, t1, t2)`` (4, 3).

    Case ids index :data:`CASES` (0 face interior, 1-3 edges t0t1, t1t2, t2t0, 4-6
    vertices t0, t1, t2). Differentiable in x (piecewise, C¹ across cases).
    """
    return geo.pt_distance2(x[0], x[1], x[2], x[3], jnp)


def point_triangle_energy(x, p):
    """``k·b(d)``, d the distance of node x[0] to triangle x[1:]; x: (4, 3).

    p: ``k`` (κ times the node's rest area), ``dhat`` (scalars).
    """
    s, _ = point_triangle_distance2(x)
    return _barrier_of_squared(s, p["k"], p["dhat"])


def point_triangle_active(x, p):
    """Whether the pair ``x = (p, t0, t1, t2)`` (4, 3) is inside the barrier's band
    (elsewhere its energy and all derivatives vanish)."""
    return point_triangle_distance2(x)[0] < p["dhat"] ** 2


def edge_edge_distance2(x):
    """(squared distance, case id) of segments ``x = (a0, a1, b0, b1)`` (4, 3).

    Case ids index :data:`EE_CASES` (0 the two interiors, 1-4 a vertex against the other
    edge, 5-8 two vertices). Differentiable in x (piecewise, C¹ across cases away from
    parallel edges).
    """
    return geo.ee_distance2(x[0], x[1], x[2], x[3], jnp)


def edge_edge_mollifier(x, eps_x):
    """IPC's mollifier ``m(c) = (2 - c/ε)c/ε`` for ``c = |a × b|² < ε``, 1 beyond; x (4, 3).

    C¹ in c (m(ε) = 1, m'(ε) = 0) and 0 for parallel edges, where the segment distance
    has a kink between its parallel and crossing classifications.
    """
    c = jnp.cross(x[1] - x[0], x[3] - x[2])
    c2 = jnp.sum(c * c)
    r = c2 / eps_x
    return jnp.where(r < 1.0, (2.0 - r) * r, 1.0)


def _mollified(x, s, p):
    """``k·m·b(√s)`` of the edges x (4, 3) at squared distance s (+inf at s <= 0)."""
    b = _barrier_of_squared(s, p["k"], p["dhat"])
    m = edge_edge_mollifier(x, p["eps_x"])
    return jnp.where(jnp.isfinite(b), m * jnp.where(jnp.isfinite(b), b, 0.0), b)


def edge_edge_energy(x, p):
    """``k·m(|a × b|², ε_x)·b(d)``, d the distance of edges x[0]x[1] and x[2]x[3]; x (4, 3).

    p: ``k`` (κ times the edges' mean rest area), ``dhat``, ``eps_x`` (the mollifier
    threshold, ``MOLLIFIER_EPS·|a_rest|²·|b_rest|²``), scalars. +inf at d <= 0 even
    for parallel edges (a touching step is rejected, never taken as free).
    """
    return _mollified(x, edge_edge_distance2(x)[0], p)


def edge_edge_active(x, p):
    """Whether the edges ``x = (a0, a1, b0, b1)`` (4, 3) are inside the barrier's band
    (parallel ones there have zero energy, not a zero Hessian: the mollifier's)."""
    return edge_edge_distance2(x)[0] < p["dhat"] ** 2


# ---------------------------------------------------------------------------- pieces
# Each case of the two distances, as its own energy over a reordered stencil: a kernel
# of the whole energy evaluates and differentiates every case, then selects one (the
# edge–edge Hessian of a 64-pair chunk 0.75 ms; a piece's 0.25-0.3 ms)
def _pt_face_energy(x, p):
    """Point–triangle barrier where the closest feature is the face; x = (p, t0, t1, t2)
    (4, 3), p as in :func:`point_triangle_energy`."""
    s = geo._plane2(x[0] - x[1], x[2] - x[1], x[3] - x[1], jnp)
    return _barrier_of_squared(s, p["k"], p["dhat"])


def _pt_edge_energy(x, p):
    """Point–triangle barrier where the closest feature is the edge x[1]x[2];
    x = (p, e0, e1, the third corner) (4, 3)."""
    return _barrier_of_squared(geo._line2(x[0], x[1], x[2] - x[1], jnp), p["k"], p["dhat"])


def _pt_vertex_energy(x, p):
    """Point–triangle barrier where the closest feature is the corner x[1];
    x = (p, the corner, the other two) (4, 3)."""
    d = x[0] - x[1]
    return _barrier_of_squared(geo._dot(d, d, jnp), p["k"], p["dhat"])


def _ee_lines_energy(x, p):
    """Edge–edge barrier (mollified as :func:`edge_edge_energy`) where the closest points
    are interior to both edges; x = (a0, a1, b0, b1) (4, 3)."""
    return _mollified(x, geo._plane2(x[0] - x[2], x[1] - x[0], x[3] - x[2], jnp), p)


def _ee_point_edge_energy(x, p):
    """Edge–edge barrier where a vertex is closest to the other edge's interior;
    x = (the vertex, the other end of its edge, the other edge's two ends) (4, 3)."""
    return _mollified(x, geo._line2(x[0], x[2], x[3] - x[2], jnp), p)


def _ee_points_energy(x, p):
    """Edge–edge barrier where two vertices are closest; x = (a vertex, the other end of
    its edge, the other vertex, the other end of its edge) (4, 3)."""
    d = x[0] - x[2]
    return _mollified(x, geo._dot(d, d, jnp), p)


def _classify_pt(xl, p):
    """(case (m,), active (m,)) of node–triangle stencils xl (m, 4, 3), on the host."""
    s, case = geo.pt_distance2(xl[:, 0], xl[:, 1], xl[:, 2], xl[:, 3])
    return case, s < p["dhat"] ** 2


def _classify_ee(xl, p):
    """(case (m,), active (m,)) of edge–edge stencils xl (m, 4, 3), on the host."""
    s, case = geo.ee_distance2(xl[:, 0], xl[:, 1], xl[:, 2], xl[:, 3])
    return case, s < p["dhat"] ** 2


#: the point–triangle energy by piece (:data:`PT_CASES`: the face, an edge, a corner)
PT_PIECES = Cases(
    _classify_pt,
    (_pt_face_energy, _pt_edge_energy, _pt_vertex_energy),
    (0, 1, 1, 1, 2, 2, 2),
    ((0, 1, 2, 3), (0, 1, 2, 3), (0, 2, 3, 1), (0, 3, 1, 2))
    + ((0, 1, 2, 3), (0, 2, 3, 1), (0, 3, 1, 2)),
)
#: the edge–edge energy by piece (:data:`EE_CASES`: the lines, a vertex and an edge, two
#: vertices)
EE_PIECES = Cases(
    _classify_ee,
    (_ee_lines_energy, _ee_point_edge_energy, _ee_points_energy),
    (0, 1, 1, 1, 1, 2, 2, 2, 2),
    ((0, 1, 2, 3), (0, 1, 2, 3), (1, 0, 2, 3), (2, 3, 0, 1), (3, 2, 0, 1))
    + ((0, 1, 2, 3), (0, 1, 3, 2), (1, 0, 2, 3), (1, 0, 3, 2)),
)


# ---------------------------------------------------------------------------- solver side
LIP_TOUCH = 1e-9  # pairs closer than this times the mean edge at rest touch there (lips)
# a lip over the other's interior is let in from this fraction of d̂: a barrier there is
# finite (its energy a jump of κA·d̂²·6.9 at most), lips that slide over each other within
# d̂ (never apart by d̂) no longer pass through (the animal head from flat), and a lip
# pressed onto the other rests above it (a stiff drag: at 0.009 d̂; d̂/100 missed that)
LIP_OVER = 1e-3


class Lips:
    """The point–triangle and edge–edge pairs that touch at rest: a cut's two lips
    (distance 0 there, where no barrier can act), and whatever else of the template
    lies on itself. Each is held out of contact until it is first apart by more than
    d̂ (its barrier zero when it is let in), or over the other's interior (a node over
    the triangle's face, edges closest between their ends) and apart by more than
    ``LIP_OVER·d̂``, then in contact like any other pair, until a state where it
    touches again (a solve from the flat sheet) holds it anew.

    Mutable, and the only contact state that lasts between solves: the model keeps
    one, so that the stages of a closing, the adjoint's polish, implicit-Euler steps and
    the editor's frames see the lips that have opened. A lip that passes through the
    other near where they meet (closest to its twin's corner or edges, or closer than
    ``LIP_OVER·d̂``) still does (docs/contact.md).

    Args:
        point_triangle: (P,) keys node·m + triangle of the pairs (m triangles).
        edge_edge: (Q,) keys a·E + b (a < b, E edges).
    """

    def __init__(self, point_triangle: np.ndarray, edge_edge: np.ndarray):
        self.point_triangle = np.asarray(point_triangle, np.int64)
        self.edge_edge = np.asarray(edge_edge, np.int64)
        self.held_pt = np.ones(len(self.point_triangle), bool)
        self.held_ee = np.ones(len(self.edge_edge), bool)
        self.version = 0  # counts the changes (solvers sharing these rebuild on a new one)

    def held(self, masks=None) -> tuple[np.ndarray, np.ndarray]:
        """The (point–triangle, edge–edge) keys held out of contact now (sorted), or
        under ``masks`` (from :meth:`held_at`)."""
        pt, ee = (self.held_pt, self.held_ee) if masks is None else masks
        return self.point_triangle[pt], self.edge_edge[ee]

    def update(self, x, triangles, edges, dhat: float, touch: float) -> bool:
        """Release the pairs at x (n, 3) apart by more than ``dhat``, or over each
        other's interior (a node over the triangle's face, two edges closest between
        their ends) and apart by more than ``LIP_OVER·dhat``; hold those closer than
        ``touch``. Whether anything changed."""
        new = self.held_at(x, triangles, edges, dhat, touch)
        changed = bool((new[0] != self.held_pt).any() or (new[1] != self.held_ee).any())
        self.held_pt, self.held_ee = new
        self.version += changed
        return changed

    def hold(self, point_triangle: np.ndarray, edge_edge: np.ndarray) -> bool:
        """Hold the pairs with these keys (as in the constructor) too: pairs that touch
        at a solve's start but not at rest (a tube started as a closed cylinder, its
        seam's two rows on each other), where no barrier can act. Whether anything
        changed."""
        changed = False
        for kind, new in (("pt", point_triangle), ("ee", edge_edge)):
            keys = self.point_triangle if kind == "pt" else self.edge_edge
            held = self.held_pt if kind == "pt" else self.held_ee
            new = np.asarray(new, np.int64)
            add = np.setdiff1d(new, keys)
            old = np.isin(keys, new)
            if not len(add) and held[old].all():
                continue
            changed = True
            keys = np.concatenate([keys, add])
            order = np.argsort(keys, kind="stable")
            held = np.concatenate([held | old, np.ones(len(add), bool)])[order]
            if kind == "pt":
                self.point_triangle, self.held_pt = keys[order], held
            else:
                self.edge_edge, self.held_ee = keys[order], held
        self.version += changed
        return changed

    def held_at(self, x, triangles, edges, dhat: float, touch: float):
        """The (point–triangle, edge–edge) held masks :meth:`update` would leave at x,
        without changing anything (an energy looked at)."""
        out = []
        for keys, held, prims, dist2 in (
            (self.point_triangle, self.held_pt, triangles, _pt_pairs_distance2),
            (self.edge_edge, self.held_ee, edges, _ee_pairs_distance2),
        ):
            if not len(keys):
                out.append(held.copy())
                continue
            s, case = dist2(x, keys // len(prims), keys % len(prims), prims)
            d = np.sqrt(np.maximum(s, 0.0))
            free = (d > dhat) | ((case == 0) & (d > LIP_OVER * dhat))  # case 0: interiors
            out.append(np.where(free, False, np.where(d <= touch, True, held)))
        return out[0], out[1]


def _pt_pairs_distance2(x, node, tri, triangles):
    return geo.pt_distance2(x[node], *np.moveaxis(x[triangles[tri]], 1, 0))


def _ee_pairs_distance2(x, i, j, edges):
    a, b = edges[i], edges[j]
    return geo.ee_distance2(x[a[:, 0]], x[a[:, 1]], x[b[:, 0]], x[b[:, 1]])


class _Verlet(NamedTuple):
    """A Verlet list: the contact pairs closer than ``reach`` (pad + skin) at x_ref."""

    x_ref: np.ndarray  # (n, 3)
    skin: float
    pt: np.ndarray  # (P, 2) node, triangle
    ee: np.ndarray  # (Q, 2) edge, edge
    reach: float


class ContactSolver:
    """What :func:`shelljax.newton.newton` needs for a scene with contact.

    * :meth:`assembler` (x): the base assembler plus the point–triangle set
      ``"self_contact"`` and the edge–edge set ``"edge_contact"`` active at x (distance
      < ``(1 + margin)·d̂``); rebuilt only when a pair set changes (padded to capacity
      buckets, so the kernels recompile only when a bucket is crossed);
    * :meth:`step_limit` (x, dx): the conservative step bound of :func:`safe_step`
      (both CCDs);
    * :meth:`check` (x): raise ``ValueError`` if x already touches or penetrates.

    Args:
        scene: the :class:`~shelljax.scene.Scene` (its ``ground`` / ``self_contact``).
        base: the assembler of the scene's other terms (the ground set included).
        margin: pairs up to ``(1 + margin)·d̂`` enter the set, so that a step rarely
            brings an untracked pair into the active band.
        edge_edge: include edge–edge pairs (default True; False gives the point–triangle
            model alone, e.g. to show what it misses).

    :meth:`rebased` gives the same solver over another base (an implicit-Euler step's
    inertia term added): exclusions and :class:`Lips` shared, nothing recomputed.
    """

    def __init__(self, scene, base, margin: float = 1.0, edge_edge: bool = True):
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
        self.n_pt = self.n_ee = 0
        self._key = b""
        self._asm = base
        self._cand = None
        self._list: _Verlet | None = None
        # (x, the list, its pt and ee pairs' distances at x): computed once an iterate,
        # for the pairs found there and the next step's bound
        self._dist: tuple | None = None
        self.lips = None
        if self.self_contact is None:
            return
        sc = self.self_contact
        self.dhat = sc.dhat
        self.radius = (1.0 + margin) * sc.dhat
        self.k = sc.stiffness * scene.rest_nodal_areas
        self.edges = np.asarray(sheet.edges, np.int64) if edge_edge else None
        # pairs already within d̂ at rest (a hinge's opposite corner on a mesh finer than
        # d̂; parts of a curved rest shape) are not in contact with each other: those
        # pairs exactly (Exclusions); pairs sharing a node never are. Those touching at
        # rest (a cut's two lips) are held out only until they have been apart (Lips)
        rest = np.asarray(scene.rest_positions)
        close, dpt = point_triangle_pairs(rest, self.triangles, sc.dhat)
        m = len(self.triangles)
        h = scene.rest_edge_length
        touch = LIP_TOUCH * h
        pt_keys = close[:, 0] * m + close[:, 1]
        ee_keys = np.zeros(0, np.int64)
        ee_lip = np.zeros(0, np.int64)
        if edge_edge:
            e = self.edges
            eclose, ded = edge_edge_pairs(rest, e, sc.dhat)
            ee_all = eclose.min(1) * len(e) + eclose.max(1)
            ee_keys, ee_lip = np.unique(ee_all[ded > touch]), np.unique(ee_all[ded <= touch])
            et = np.asarray(sheet.edge_triangles)
            areas = triangle_areas(rest, self.triangles)
            area3 = np.where(et >= 0, areas[np.maximum(et, 0)], 0.0).sum(1) / 3.0
            self.k_edge = sc.stiffness * area3
            self.len2_rest = ((rest[e[:, 1]] - rest[e[:, 0]]) ** 2).sum(1)
        self._static = Exclusions(np.unique(pt_keys[dpt > touch]), ee_keys)
        self.lips = Lips(np.unique(pt_keys[dpt <= touch]), ee_lip)
        self._touch = touch
        self._lip_edges = self.edges if edge_edge else np.zeros((0, 2), np.int64)
        self._lips_version, self._excluded = -1, None
        self.nodes = np.unique(self.triangles)
        self.reach = 2.0 * h + 4.0 * sc.dhat
        # a quarter edge: a sheet's own neighbours (a hinge's opposite corner ~0.7 edge
        # away in its plane) stay out of the list; a whole edge put ~20 pairs a node in it
        self.skin = 0.25 * h
        self._pad = self.radius * (1.0 + 2e-7)
        self.fixed = fixed

    def rebased(self, base) -> ContactSolver:
        """This solver over the assembler ``base`` instead (its pair sets rebuilt on
        it), sharing the exclusions and the :class:`Lips`."""
        new = copy.copy(self)
        new.base = base
        new._forget()
        new.n_pairs = new.n_pt = new.n_ee = 0
        return new

    def _forget(self) -> None:
        """Drop what a solve leaves for its next iterates (the Verlet list, the last
        step's candidates, the pairs' assembler and pattern): a new solve starts afresh."""
        self._list = self._cand = self._dist = None
        self._key, self._asm = b"", self.base

    @property
    def excluded(self) -> Exclusions:
        """The pairs left out now: the rest-close ones and the lips still held."""
        self._sync()
        return self._excluded

    def _sync(self) -> None:
        """Rebuild the exclusions if the lips changed (here or by a solver sharing
        them), dropping the lists found under the old ones."""
        if self._lips_version != self.lips.version:
            self._excluded = self._with_held(self.lips.held())
            self._lips_version = self.lips.version
            self._list = self._cand = None

    def _with_held(self, held) -> Exclusions:
        return Exclusions(
            np.union1d(self._static.point_triangle, held[0]),
            np.union1d(self._static.edge_edge, held[1]),
        )

    def _observed(self, x) -> Exclusions | None:
        """The exclusions with the lips :class:`Lips` would release at x (None: the
        present ones), the lips left as they are."""
        masks = self.lips.held_at(x, self.triangles, self._lip_edges, self.dhat, self._touch)
        if (masks[0] == self.lips.held_pt).all() and (masks[1] == self.lips.held_ee).all():
            return None
        return self._with_held(self.lips.held(masks))

    def _update_lips(self, x) -> None:
        """Release the lips apart (or over each other) at x, hold those touching again."""
        self.lips.update(x, self.triangles, self._lip_edges, self.dhat, self._touch)
        self._sync()

    def _pairs(self, x, radius, excluded: Exclusions | None = None):
        """((pt pairs (P, 2), distances), (ee pairs (Q, 2), distances)) within radius;
        pairs whose nodes are all fixed left out; ``excluded``: other exclusions than
        the solver's own.

        Where the Verlet list covers x (the usual case) it holds every such pair: the
        distances of all its pairs are computed there, once, and the bound of the step
        from x reuses them (:meth:`_list_distances`); else, at an iterate on the last
        bounded step, its swept candidates hold them; only then does a broad phase run.
        """
        no = np.zeros((0, 2), np.int64)
        self._sync()  # before the step's candidates are trusted
        cand = dist = None
        if excluded is None:
            cand = self._from_list(x, radius)
            if cand is not None:  # (their distances serve the next step's bound too)
                dist = self._list_distances(x)
            elif radius == self.radius:
                cand = self._from_step(x)
        excluded = self._excluded if excluded is None else excluded
        if cand is not None:
            pt, ee = cand
            d = pt_distances(x, pt, self.triangles) if dist is None else dist[0]
            pt, d = pt[d < radius], d[d < radius]
        else:
            pt, d = point_triangle_pairs(x, self.triangles, radius, excluded, nodes=self.nodes)
        moving = ~(self.fixed[pt[:, 0]] & self.fixed[self.triangles[pt[:, 1]]].all(1))
        out = [(pt[moving], d[moving])]
        if self.edges is None:
            return out[0], (no, np.zeros(0))
        if cand is not None:
            ed = ee_distances(x, ee, self.edges) if dist is None else dist[1]
            ee, ed = ee[ed < radius], ed[ed < radius]
        else:
            ee, ed = edge_edge_pairs(x, self.edges, radius, excluded)
        moving = ~self.fixed[self.edges[ee].reshape(-1, 4)].all(1)
        return out[0], (ee[moving], ed[moving])

    def _from_step(self, x):
        """The last step bound's (pt, ee) candidates if x lies in its swept boxes."""
        if self._cand is None:
            return None
        x0, c = self._cand
        if x0.shape != x.shape:
            return None
        tol = 1e-7 * self.radius  # the candidates were padded by this much more
        lo = np.minimum(x0, x0 + c["sweep"]) - tol
        hi = np.maximum(x0, x0 + c["sweep"]) + tol
        if not np.all((x >= lo) & (x <= hi)):
            return None
        return c["pt"], c["ee"]

    def _from_list(self, x, radius: float):
        """The Verlet list's (pt, ee) pairs if they hold every pair within ``radius`` at
        x: each node within ``(reach - radius) / 2`` of where the list was built, for the
        list's reach (pairs closer than it there)."""
        lst = self._list
        if lst is None or lst.x_ref.shape != x.shape:
            return None
        d = x - lst.x_ref
        if float(geo._dot(d, d).max()) > (0.5 * (lst.reach - radius)) ** 2:
            return None
        return lst.pt, lst.ee

    def _list_distances(self, x) -> tuple[np.ndarray, np.ndarray]:
        """The distances at x of the Verlet list's pairs (pt (P,), ee (Q,)), computed once
        an iterate: the pairs found at x and the bound of the step from x share them."""
        lst, held = self._list, self._dist
        if held is not None and held[1] is lst and np.array_equal(held[0], x):
            return held[2], held[3]
        dpt = pt_distances(x, lst.pt, self.triangles)
        dee = ee_distances(x, lst.ee, self.edges) if self.edges is not None else np.zeros(0)
        self._dist = (np.array(x, float), lst, dpt, dee)
        return dpt, dee

    def _build_list(self, x, pad: float, skin: float) -> None:
        """The Verlet list at x: every pair closer than ``pad + skin`` (see :meth:`_listed`)."""
        pt, _ = point_triangle_pairs(x, self.triangles, pad + skin, self.excluded, nodes=self.nodes)
        ee = np.zeros((0, 2), np.int64)
        if self.edges is not None:
            ee, _ = edge_edge_pairs(x, self.edges, pad + skin, self.excluded)
        self._list = _Verlet(x.copy(), skin, pt, ee, pad + skin)

    def assembler(self, x, release: bool = True):
        """The assembler for the contact sets at x (the same object while they are
        unchanged); with ``release`` (Newton's accepted iterates) the :class:`Lips` are
        updated at x first, without (an energy looked at) those they would release at
        x are in contact too, the lips left as they are."""
        if self.self_contact is None:
            return self.base
        x = np.asarray(x, float)
        if release:
            self._update_lips(x)
        (pt, _), (ee, _) = self._pairs(x, self.radius, None if release else self._observed(x))
        key = pt.tobytes() + b"|" + ee.tobytes()
        if key == self._key:
            return self._asm
        self._key, self.n_pt, self.n_ee = key, len(pt), len(ee)
        self.n_pairs = len(pt) + len(ee)
        a = self._assembly
        sets = []
        if len(pt):
            sets.append(
                a.ElementSet(
                    "self_contact",
                    point_triangle_energy,
                    np.concatenate([pt[:, :1], self.triangles[pt[:, 1]]], axis=1),
                    {"k": self.k[pt[:, 0]], "dhat": np.full(len(pt), self.dhat)},
                    translation_invariant=True,
                    active=point_triangle_active,
                    cases=PT_PIECES,
                )
            )
        if len(ee):
            i, j = ee[:, 0], ee[:, 1]
            sets.append(
                a.ElementSet(
                    "edge_contact",
                    edge_edge_energy,
                    np.concatenate([self.edges[i], self.edges[j]], axis=1),
                    {
                        "k": 0.5 * (self.k_edge[i] + self.k_edge[j]),
                        "dhat": np.full(len(ee), self.dhat),
                        "eps_x": MOLLIFIER_EPS * self.len2_rest[i] * self.len2_rest[j],
                    },
                    translation_invariant=True,
                    active=edge_edge_active,
                    cases=EE_PIECES,
                )
            )
        if not sets:
            self._asm = self.base
            return self._asm
        b = self.base
        # the scene's terms keep their assembler; the pairs are evaluated apart, by
        # kernels that do not depend on how many there are
        self._asm = a.Combined(
            b, sets, like=self._asm if isinstance(self._asm, a.Combined) else None
        )
        return self._asm

    def _listed(self, x, dx, pad: float):
        """(the Verlet list's (pt, ee) pairs, the fraction of the step x → x + dx they
        cover, whether that is all of it after safe_step's reach cap), the list rebuilt
        at x when it covers too little of it (a skin of up to half an edge then).

        A list built at x_ref holds the pairs closer than ``pad + skin`` there; while no
        node is farther than ``skin / 2`` from x_ref, no other pair comes within ``pad``
        (each side moves at most skin/2). Over a Newton tail the nodes hardly move: one
        broad phase serves many steps. A long step is covered up to the fraction that
        keeps every node within skin/2 of x_ref (the triangle inequality).
        """
        x = np.asarray(x, float)
        dx = np.asarray(dx, float).reshape(x.shape)
        vmax = float(np.sqrt(geo._dot(dx, dx)).max())
        cap = min(1.0, self.reach / vmax) if vmax > 0 else 1.0  # safe_step's reach cap
        lst = self._list
        if lst is not None and lst.x_ref.shape == x.shape:
            x_ref, skin = lst.x_ref, lst.skin
            d0, d1 = x - x_ref, x + cap * dx - x_ref
            if float(np.maximum(geo._dot(d0, d0), geo._dot(d1, d1)).max()) <= 0.25 * skin**2:
                return lst.pt, lst.ee, cap, True  # the whole step (a segment in the balls)
            far = float(np.sqrt(geo._dot(d0, d0).max()))
            if far < 0.25 * skin:  # a useful part of it
                return lst.pt, lst.ee, (0.5 * skin - far) / vmax, False
        # up to half an edge: a longer step is covered in part (step_limit)
        skin = min(max(self.skin, 2.5 * cap * vmax), 2.0 * self.skin)
        self._build_list(x, pad, skin)
        part = min(cap, 0.5 * skin / vmax) if vmax > 0 else cap
        return self._list.pt, self._list.ee, part, part >= cap

    def step_limit(self, x, dx) -> float:
        """Largest safe fraction α in (0, 1] of the step dx (see :func:`safe_step`).

        With self-contact the pairs come from the Verlet list (:meth:`_listed`). Where it
        covers only a part α_list of a long step, the bound found on that part stands
        when it is below ``STEP_FRACTION·α_list``: the pair that sets it meets its
        partner inside the part, so no pair outside the list sets a lower one (but for
        the swept bound's Lipschitz fallback on far pairs that start coplanar, which is
        merely conservative), and the part is free of crossings; else the whole step is
        bounded by the swept broad phase. In an edit of glued layers most steps are
        cut well inside their first part (pairs of the two layers come within 1e-5 of
        each other there), so the sheet-wide swept broad phase is rarely needed.
        """
        g = None if self.ground is None else (self.free, self.ground.height)
        sc = self.self_contact is not None
        if sc:
            self._sync()  # before the Verlet list is trusted
        cand = {} if sc else None
        # pairs that may come within the active radius (plus the tolerance of
        # _from_step) on the step: the next iterate's active set is among them
        pad = self._pad if sc else 0.0
        kw = dict(
            ground=g,
            triangles=self.triangles if sc else None,
            excluded=self.excluded if sc else None,
            nodes=self.nodes if sc else None,
            edges=self.edges if sc else None,
            pad=pad,
        )
        listed = self._listed(x, dx, pad) if sc else None
        if listed is None:
            alpha = safe_step(x, dx, reach=self.reach if sc else np.inf, candidates=cand, **kw)
        else:
            pt, ee, part, whole = listed
            vmax = float(np.sqrt(geo._dot(dx, dx)).max())
            dist = self._list_distances(x)
            alpha = safe_step(
                x, dx, reach=part * vmax, candidates=cand, pairs=(pt, ee), distances=dist, **kw
            )
            if not whole and not alpha < STEP_FRACTION * part:
                cand = {}
                alpha = safe_step(x, dx, reach=self.reach, candidates=cand, **kw)
        self._cand = (np.array(x, float), cand) if cand else None
        return alpha

    def check(self, x, hold: bool = True) -> None:
        """Make x (n, 3) a start: raise ``ValueError`` if it is not strictly feasible
        (a node at or below the ground). Pairs touching at x (closer than
        ``LIP_TOUCH`` times the mean rest edge: a tube started as a closed cylinder, its
        seam's rows on each other) are held out of contact like a cut's lips
        (:meth:`Lips.hold`) until apart; with ``hold`` False they raise ``ValueError``
        instead.

        What earlier solves left is forgotten first (the Verlet list, the last step's
        candidates, the pairs' pattern kept from set to set): a solve then takes the
        same steps, to the last bit, whatever this process solved before (a sweep's
        worker, a notebook, the editor); the lips, which are the design's state, stay.
        """
        self._forget()
        x = np.asarray(x, float)
        if self.ground is not None and len(self.free):
            z = x[self.free, 2] - self.ground.height
            if z.min() <= 0:
                i = self.free[int(np.argmin(z))]
                raise ValueError(
                    f"node {i} is at or below the ground (z = {x[i, 2]:.6g} <= "
                    f"{self.ground.height:.6g}); start above it"
                )
        if self.self_contact is not None:
            self._update_lips(x)
            # one broad phase for the start's pairs (touching, within d̂, the first
            # active set) and the first step bound's: the Verlet list at x, with the
            # skin _listed gives a long step
            self._build_list(x, self._pad, 2.0 * self.skin)
            if hold:
                (pt, d), (ee, ed) = self._pairs(x, self._touch)
                touch_pt, touch_ee = pt[d <= self._touch], ee[ed <= self._touch]
                if len(touch_pt) or len(touch_ee):
                    m, ne = len(self.triangles), len(self._lip_edges)
                    ee_keys = touch_ee.min(1) * ne + touch_ee.max(1)
                    self.lips.hold(touch_pt[:, 0] * m + touch_pt[:, 1], ee_keys)
                    self._sync()
            (pt, d), (ee, ed) = self._pairs(x, self.dhat)
            if len(pt) and d.min() <= 0:
                p, t = pt[int(np.argmin(d))]
                raise ValueError(f"node {p} touches triangle {t} at the start (distance 0)")
            if len(ee) and ed.min() <= 0:
                i, j = ee[int(np.argmin(ed))]
                raise ValueError(f"edge {i} touches edge {j} at the start (distance 0)")
