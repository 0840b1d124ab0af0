"""Reaching the natural shape from the flat sheet: closing pins, stability, intersections.

A plain Newton solve from the flat sheet lets the zero-length pin springs pull glued
points together at once (the tube's two edges start 1.94 apart: a force of ~190 per
spring on a sheet whose bending stiffness is 8e-4). The sheet then crumples into
whatever minimum the capped steps reach first; the tube lands in a figure-eight whose
cross-section passes through itself (energy 0.365 against 0.1385 for the round tube).

:func:`close_pins` closes pins the way hands close paper: each pin spring gets a rest
length equal to its gap at the start (:mod:`shelljax.elements.pin`, ``rest``) scaled by
s = 1 → 0 over a few stages, one Newton solve per stage from the previous stage's
shape; drag targets move along from the dragged points to their targets. The last
stage (s = 0) is the design itself, so the result is an equilibrium of the unchanged
scene. A sheet compressed a little at a time buckles into its lowest mode (an arc) and
rolls up, instead of into the mode the first huge step happens to hit. Measured from
the flat start (5 stages against the plain solve): the tube 0.1385 (round, the
cylinder start's energy) against 0.365 (figure-eight); a tube glued along its short
edges 0.0682 (= cylinder start) against 0.184 (self-crossing); the animal head 1.721
against 1.742 (no crossing left); a Möbius strip 0.0461 against 0.0565; crown, boat and
a cone the same minimum. What did not help (tube): starts perturbed from the flat
sheet (all figure-eights, 0.365-0.373), a damped implicit-Euler settling phase before
Newton (1.29-2.18, crumpled), and self-contact without closing (a crawl: 200
iterations, energy 11.4).

:func:`stability` is the smallest eigenvalue of the exact Hessian on the free degrees
of freedom with the scene's exact rigid zero modes projected out: negative at a saddle
(a compressed strip solved from exactly flat stays flat), positive at a minimum. The
tube's figure-eight is a stable minimum (0.0055): only the intersection check tells it
from the round tube.

:func:`self_intersections` lists pairs of triangles that cross (a check for results).

:func:`settle` is the recommended entry point: pins closed in stages, then the result
checked (stability and intersections), reported in a :class:`Settled`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .contact_geometry import intersecting_triangle_pairs, triangle_normals
from .newton import Result
from .pins import glued_pairs, glued_regions

__all__ = [
    "COINCIDENT_DEGREES",
    "GLUED_ROUNDOFF",
    "Settled",
    "Stability",
    "checked_crossings",
    "close_pins",
    "crossing_depths",
    "perturbed_start",
    "pin_gaps",
    "rigid_modes",
    "self_intersections",
    "settle",
    "stability",
    "untangle_seams",
]


# ---------------------------------------------------------------------------- pins


def pin_gaps(asm, x: np.ndarray) -> np.ndarray:
    """(3P,) distance between the two corners of each pin spring at x (n, 3)."""
    ps = next((s for s in asm.sets if s.name == "pin"), None)
    if ps is None:
        return np.zeros(0)
    x = np.asarray(x, float)
    d = np.einsum("ek,ekc->ec", np.asarray(ps.params["w"]), x[np.asarray(ps.idx)])
    return np.linalg.norm(d - np.asarray(ps.params["target"]), axis=1)


def close_pins(
    scene, x0: np.ndarray | None = None, *, stages: int = 5, stage_gtol: float = 1e-3, **options
) -> tuple[Result, list[Result]]:
    """Solve ``scene`` closing its pins and drags in ``stages`` solves (rest length s·gap,
    drag targets moved from the dragged points' start positions); the scene's model's
    :meth:`~shelljax.model.Model.close`, which a plain ``solve(scene)`` from the flat
    sheet uses (with self-contact: contact-free first, then contact). Returns (final
    result, every stage's result; with self-contact the final result alone)."""
    m = scene.compile()
    x = m.initial_state() if x0 is None else x0
    return m.close(x, stages=stages, stage_gtol=stage_gtol, **options)


# ---------------------------------------------------------------------------- stability


def rigid_modes(x: np.ndarray) -> np.ndarray:
    """(3n, 6) orthonormal infinitesimal rigid motions at x (n, 3): 3 translations, 3 rotations."""
    x = np.asarray(x, float)
    n = len(x)
    c = x - x.mean(0)
    R = np.zeros((n, 3, 6))
    for i in range(3):
        R[:, i, i] = 1.0
        e = np.zeros(3)
        e[i] = 1.0
        R[:, :, 3 + i] = np.cross(e, c)
    q, s, _ = np.linalg.svd(R.reshape(3 * n, 6), full_matrices=False)
    return q[:, s > 1e-12 * s[0]]


@dataclass
class Stability:
    """Result of :func:`stability`.

    Attributes:
        min_eigenvalue: smallest eigenvalue of the free Hessian, rigid zero modes removed.
        eigenvalues: (k,) the lowest eigenvalues found (ascending).
        n_rigid: number of rigid zero modes removed.
        scale: mean |diagonal| of the free Hessian (eigenvalues are relative to it).
        stable: ``min_eigenvalue > -tol·scale``.
        mode: (n, 3) eigenvector of ``min_eigenvalue`` (zero on fixed nodes).
        time: seconds.
    """

    min_eigenvalue: float
    eigenvalues: np.ndarray
    n_rigid: int
    scale: float
    stable: bool
    mode: np.ndarray = field(repr=False)
    time: float = 0.0


#: free DOFs up to which :func:`stability` takes the dense eigendecomposition (a few ms;
#: ARPACK's shift-invert Lanczos failed to converge on a 3x3 sheet with random cuts)
DENSE_MAX = 600


def _nearest_zero(Hf: sp.csc_matrix, kk: int, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """(values, vectors) of at least one of the ``kk`` eigenpairs of Hf nearest ``sigma``.

    Dense for small matrices; else ARPACK in shift-invert mode, retried with a larger
    Krylov space, then the pairs it did converge, then the dense decomposition.
    """
    m = Hf.shape[0]
    if kk < 1 or m <= DENSE_MAX:
        return _lowest(Hf, kk)
    err = None
    for ncv in (None, min(m, max(4 * kk + 1, 60))):
        try:
            return spla.eigsh(Hf, k=kk, sigma=sigma, which="LM", ncv=ncv, maxiter=50 * m)
        except spla.ArpackNoConvergence as e:
            err = e
    if len(err.eigenvalues):
        return err.eigenvalues, err.eigenvectors
    return _lowest(Hf, kk)  # large, but it answers


def _lowest(Hf: sp.csc_matrix, kk: int) -> tuple[np.ndarray, np.ndarray]:
    """The max(kk, 1) lowest eigenpairs of Hf, dense (as many as ARPACK would give:
    the rigid-mode removal keeps kk minus the rigid ones)."""
    w, U = np.linalg.eigh(Hf.toarray())
    kk = max(kk, 1)
    return w[:kk], U[:, :kk]


def stability(
    asm_or_hessian,
    x: np.ndarray,
    fixed: np.ndarray | None = None,
    *,
    k: int = 6,
    tol: float = 1e-9,
    aux: int = 0,
) -> Stability:
    """Smallest eigenvalue of the Hessian at x on the free DOFs, rigid zero modes removed.

    Args:
        asm_or_hessian: an :class:`~shelljax.assembly.Assembler` (its exact Hessian at
            x and its fixed nodes are used) or a (3n, 3n) sparse Hessian.
        x: (n, 3) state.
        fixed: (n,) bool mask of fixed nodes (default: the assembler's; none for a matrix).
        k: how many of the eigenvalues nearest zero to compute (shift-invert Lanczos).
        tol: ``stable`` is ``min_eigenvalue > -tol·scale``.
        aux: the last ``aux`` rows of x are auxiliary unknowns (:mod:`shelljax.model`),
            not points: rigid motions leave them unchanged.

    Rigid modes are decided from the matrix: the rigid motions that keep the fixed
    nodes in place and that the Hessian maps to (numerically) zero are removed by
    projection (a free sheet: all 6; drags, a ground or fixed nodes break some or all).
    Eigenvalues come from ARPACK in shift-invert mode about a small negative shift (a
    SuperLU factorisation of H + δI), then a Rayleigh–Ritz step on the complement of
    the rigid modes. A negative eigenvalue is reported when it is among the ``k`` nearest
    zero (increase ``k`` if a solve's energy says otherwise).
    """
    t0 = time.perf_counter()
    x = np.asarray(x, float)
    n = len(x)
    if sp.issparse(asm_or_hessian):
        H = sp.csr_matrix(asm_or_hessian, dtype=float)
        fixed = np.zeros(n, bool) if fixed is None else np.asarray(fixed, bool)
    else:
        H = asm_or_hessian.hessian(x, "exact", eliminate=False)
        if fixed is None:
            fixed = np.asarray(asm_or_hessian.fixed_dof).reshape(n, 3).all(1)
    if H.shape != (3 * n, 3 * n):
        raise ValueError(f"Hessian must be ({3 * n}, {3 * n}), got {H.shape}")
    free = np.repeat(~np.asarray(fixed, bool), 3)
    Hf = H[free][:, free].tocsc()
    m = Hf.shape[0]
    if m == 0:
        raise ValueError("no free degrees of freedom")
    diag = np.abs(Hf.diagonal())
    scale = float(diag.mean()) if diag.mean() > 0 else 1.0
    # admissible rigid motions: those vanishing on the fixed DOFs
    R = rigid_modes(x[: n - aux])
    if aux:
        R = np.concatenate([R, np.zeros((3 * aux, R.shape[1]))])
    if (~free).any():
        _, s, vt = np.linalg.svd(R[~free], full_matrices=True)
        rank = int((s > 1e-10 * max(s.max(), 1.0)).sum()) if len(s) else 0
        R = R @ vt[rank:].T
    Q = R[free]
    if Q.shape[1]:
        Q, _ = np.linalg.qr(Q)
        M = Q.T @ (Hf @ Q)
        mu, V = np.linalg.eigh(0.5 * (M + M.T))
        Q = Q @ V
        res = np.linalg.norm(Hf @ Q - Q * mu, axis=0)
        null = (np.abs(mu) <= 1e-7 * scale) & (res <= 1e-6 * scale)
        Q = Q[:, null]
    nr = Q.shape[1]
    kk = min(k + nr, m - 1)
    vals, vecs = _nearest_zero(Hf, kk, -1e-8 * scale)
    # Rayleigh-Ritz on the part of the found space orthogonal to the rigid zero modes
    if nr:
        vecs = vecs - Q @ (Q.T @ vecs)
    W, s, _ = np.linalg.svd(vecs, full_matrices=False)
    W = W[:, s > 1e-6 * s.max()][:, : max(kk - nr, 1)]
    theta, Y = np.linalg.eigh(W.T @ (Hf @ W))
    mode = np.zeros(3 * n)
    mode[free] = W @ Y[:, 0]
    lam = float(theta[0])
    return Stability(
        min_eigenvalue=lam,
        eigenvalues=np.asarray(theta),
        n_rigid=nr,
        scale=scale,
        stable=bool(lam > -tol * scale),
        mode=mode.reshape(n, 3),
        time=time.perf_counter() - t0,
    )


# ---------------------------------------------------------------------------- intersections
#: planes closer than this (degrees) are layers lying on each other, not crossing, in the
#: result checks of :meth:`Model.solve <shelljax.model.Model.solve>` and :func:`settle`
#: without self-contact (glued layers coincide at round-off level there)
COINCIDENT_DEGREES = 2.0


#: a crossing of layers a pin glues is at round-off level (layers coinciding, as the
#: contact-free model's pins pull them) when neither triangle reaches through the other's
#: plane by more than this fraction of the mean rest edge
GLUED_ROUNDOFF = 1e-6


def crossing_depths(x: np.ndarray, triangles: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """(k,) how deep each crossing pair of triangles (k, 2) goes at x (n, 3): the larger,
    over the two triangles, of how far the fewer-sided part of one reaches through the
    other's plane (0 for triangles that only touch it)."""
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    P = np.asarray(x, float)[np.asarray(triangles, np.int64)]
    depth = np.zeros(len(pairs))
    for a, b in ((0, 1), (1, 0)):
        A, B = P[pairs[:, a]], P[pairs[:, b]]
        n = np.cross(B[:, 1] - B[:, 0], B[:, 2] - B[:, 0])
        n /= np.maximum(np.linalg.norm(n, axis=1), 1e-300)[:, None]
        s = np.einsum("pkc,pc->pk", A - B[:, :1], n)
        depth = np.maximum(depth, np.minimum(s.max(1), -s.min(1)).clip(0.0))
    return depth


def self_intersections(
    scene, x: np.ndarray, *, glued: str = "roundoff", min_angle: float = 0.0
) -> np.ndarray:
    """(k, 2) pairs of triangles (sharing no node) that cross each other at x (n, 3).

    The test is :func:`shelljax.contact_geometry.intersecting_triangle_pairs` (exact
    orientation signs); on top of it, ``min_angle`` (degrees) leaves out crossings of
    triangles whose planes are less than this apart, i.e. layers lying on each other
    (glued overlaps without contact coincide and cross at round-off level), keeping
    transversal penetrations.

    ``glued``: which crossings of the layers a pin glues (triangles around its two
    handles, :func:`shelljax.pins.glued_regions`) are left out: ``"roundoff"`` (the
    result checks) those at round-off depth only (:data:`GLUED_ROUNDOFF`, by
    :func:`crossing_depths`: the contact-free model pulls the glued points onto each
    other); ``"none"`` none; ``"seams"`` all of them (a closing's path test: the contact
    phase holds such touching pairs out until apart). Until 2026-12-25 the result checks
    left out every crossing there, which passed every design with contact while its
    glued layers crossed along the seams 0.5-3 d̂ deep (benchmarks/RESULTS.md).
    """
    if glued not in ("roundoff", "none", "seams"):
        raise ValueError(f"glued must be 'roundoff', 'none' or 'seams', got {glued!r}")
    pairs, seam, shallow = _classified(scene, x, min_angle, depths=glued == "roundoff")
    drop = {"none": np.zeros(len(pairs), bool), "seams": seam, "roundoff": seam & shallow}
    return pairs[~drop[glued]]


def checked_crossings(scene, x: np.ndarray, min_angle: float = 0.0):
    """(the crossing pairs the result checks count, of them those outside glued seams):
    :func:`self_intersections` with ``glued="roundoff"`` and ``"seams"``, from one
    triangle–triangle test."""
    pairs, seam, shallow = _classified(scene, x, min_angle, depths=True)
    return pairs[~(seam & shallow)], pairs[~seam]


def _classified(scene, x, min_angle: float, depths: bool):
    """(k, 2) crossing pairs at x (planes at least ``min_angle`` apart), whether each is of
    layers a pin glues, and (with ``depths``) whether such a one crosses at round-off
    depth only (else False)."""
    T = np.asarray(scene.sheet.triangles)
    P = np.asarray(x, float)[T]
    pairs = np.asarray(intersecting_triangle_pairs(x, T), np.int64).reshape(-1, 2)
    if min_angle > 0 and len(pairs):
        nrm = triangle_normals(P)
        c = np.abs(np.einsum("ij,ij->i", nrm[pairs[:, 0]], nrm[pairs[:, 1]]))
        pairs = pairs[c < np.cos(np.radians(min_angle))]
    seam = np.zeros(len(pairs), bool)
    if len(pairs):
        for na, nb in glued_regions(scene.sheet, scene.pins):
            seam |= (na[pairs[:, 0]] & nb[pairs[:, 1]]) | (nb[pairs[:, 0]] & na[pairs[:, 1]])
    shallow = np.zeros(len(pairs), bool)
    if depths and seam.any():
        tol = GLUED_ROUNDOFF * scene.rest_edge_length
        shallow[seam] = crossing_depths(x, T, pairs[seam]) <= tol
    return pairs, seam, shallow


def untangle_seams(scene, x: np.ndarray, sides: np.ndarray, gap: float, rounds: int = 20):
    """x (n, 3) with the glued layers that cross each other moved apart, or None.

    ``sides`` (3P,): per pin corner, the side (±1, along the b-layer's normal) its
    a-layer is to be on (the sign of the pin energy's ``offset``). For each crossing
    pair of triangles of layers a pin glues, the nodes of each that are on the wrong
    side of the other's plane are moved along that normal to ``gap`` on the right side
    (a triangle whose move would shift a fixed node, or lower one under a ground's
    ``gap`` or lower one already under it, is left as it is: a node on the table may
    rise); repeated while crossings remain (``rounds`` at most). A pair's pin is the one
    whose handles' regions hold it, else the one whose glue map takes one triangle onto
    the other (:func:`~shelljax.pins.glued_pairs`). None when a crossing is not of glued
    layers or some remain: the caller keeps its state.
    """
    T = np.asarray(scene.sheet.triangles)
    side = np.asarray(sides, float)[::3]
    fixed = np.asarray(scene.fixed_mask, bool)
    floor = -np.inf if scene.ground is None else scene.ground.height + gap
    x = np.array(x, float)
    for _ in range(rounds):
        pairs = np.asarray(intersecting_triangle_pairs(x, T), np.int64).reshape(-1, 2)
        if not len(pairs):
            return x
        for i, a, b in glued_pairs(scene.sheet, scene.pins, pairs):
            if i < 0:
                return None
            na, nb = triangle_normals(x[T[[a, b]]])
            sa = side[i]  # a on this side of b along nb; b on this side of a along na:
            sb = -sa * np.sign(np.dot(na, nb) or 1.0)
            moves = []
            for tri, other, n, sg in ((a, b, nb, sa), (b, a, na, sb)):
                h = sg * (x[T[tri]] - x[T[other][0]]) @ n
                need = np.where(h < 0, gap - h, 0.0)
                # lowered under the floor (or lowered at all when already under it:
                # a node on the table may still rise)
                z = x[T[tri], 2]
                through = z + need * sg * n[2] < np.minimum(z, floor)
                if not np.any((fixed[T[tri]] | through) & (need > 0)):
                    moves.append((T[tri], need[:, None] * sg * n))
            for nodes, move in moves:  # (both planes judged before either moves)
                x[nodes] += move
    return x if not len(intersecting_triangle_pairs(x, T)) else None


# ---------------------------------------------------------------------------- settle


@dataclass
class Settled:
    """Result of :func:`settle`.

    Attributes:
        x: (n, 3) final state (an equilibrium of the scene itself).
        result: the final Newton :class:`~shelljax.newton.Result`.
        stages: every stage's result of the chosen start.
        energy: final energy.
        iterations: Newton iterations over all stages (of all starts).
        time: seconds over everything, checks included.
        stability: :class:`Stability` at x, or None when not checked.
        intersections: (k, 2) transversally crossing triangle pairs at x (None: not checked).
        start: which start won (0: the given or default start).
    """

    x: np.ndarray
    result: Result
    stages: list[Result]
    energy: float
    iterations: int
    time: float
    stability: Stability | None = None
    intersections: np.ndarray | None = None
    start: int = 0

    @property
    def converged(self) -> bool:
        return self.result.converged

    @property
    def ok(self) -> bool:
        """Converged, and (where checked) stable and free of self-intersections."""
        return (
            self.converged
            and (self.stability is None or self.stability.stable)
            and (self.intersections is None or len(self.intersections) == 0)
        )

    def summary(self) -> str:
        parts = [
            f"{'converged' if self.converged else 'NOT converged'} ({self.result.status})",
            f"energy {self.energy:.6g}",
            f"{self.iterations} iterations in {len(self.stages)} stages",
        ]
        if self.stability is not None:
            parts.append(
                f"min eigenvalue {self.stability.min_eigenvalue:.3g} "
                f"({'stable' if self.stability.stable else 'SADDLE'})"
            )
        if self.intersections is not None:
            parts.append(f"{len(self.intersections)} self-intersections")
        return ", ".join(parts) + f", {self.time:.2f} s"


def perturbed_start(scene, seed: int, amplitude: float = 0.05, base=None) -> np.ndarray:
    """(n, 3) ``base`` (default ``scene.initial_state()``) plus a random smooth quadratic
    height field, fixed nodes at their positions.

    The height is ``amplitude/2·(a x'² + b y'² + c x'y')/L`` with ``(a, b, c)`` standard
    normal (x', y' centred template coordinates, L the sheet size): the default bowl's
    size, in a random mix of bowl, cylinder and saddle, which picks a different buckling
    direction per seed.
    """
    x = scene.initial_state() if base is None else np.array(base, dtype=float)
    v = scene.sheet.vertices
    c = v - 0.5 * (v.min(0) + v.max(0))
    L = float(np.ptp(v, axis=0).max())
    a, b, k = np.random.default_rng(seed).normal(size=3)
    x[:, 2] += 0.5 * amplitude * (a * c[:, 0] ** 2 + b * c[:, 1] ** 2 + k * c[:, 0] * c[:, 1]) / L
    for n, p in scene.fixed:
        x[n] = p
    return x


def settle(
    scene,
    x0: np.ndarray | None = None,
    *,
    stages: int = 5,
    starts: int = 1,
    check: bool = True,
    min_angle: float = COINCIDENT_DEGREES,
    **options,
) -> Settled:
    """Equilibrium of ``scene`` reached by closing its pins in stages, then checked.

    Args:
        scene: the design (with contact: contact-aware, and intersections counted at
            any angle since layers cannot lie on each other).
        x0: (n, 3) start (default ``scene.initial_state()``).
        stages: closing stages (:func:`close_pins`; 1 is the plain solve).
        starts: number of starts: the given one and ``starts - 1`` perturbed ones
            (:func:`perturbed_start`, seeds 1, 2, …); the lowest-energy result that is
            converged, stable and intersection-free wins, else the lowest-energy one
            of those crossing only along glued seams, else the lowest-energy one.
        check: compute :func:`stability` and :func:`self_intersections` at the result
            (needed to choose among several starts).
        min_angle: intersections between nearly parallel glued layers (planes less than
            this many degrees apart) are left out when the scene has no self-contact
            (default: :meth:`Model.solve <shelljax.model.Model.solve>`'s rule; until
            2026-12-22 it was 30°, which passed the layers of a tab glued at three points
            crossing at 15-38° between the pins).
        options: :func:`~shelljax.newton.newton` options (e.g. ``max_step``).
    """
    t0 = time.perf_counter()
    if starts < 1:
        raise ValueError(f"starts must be >= 1, got {starts}")
    angle = 0.0 if scene.self_contact is not None else min_angle
    best, best_key, total = None, None, 0
    for k in range(starts):
        xs = x0 if k == 0 else perturbed_start(scene, k, base=x0)
        res, sts = close_pins(scene, xs, stages=stages, **options)
        total += sum(r.iterations for r in sts)
        stab = inter = None
        apart = False  # no crossings outside glued seams (they cross from every start)
        if check and res.status != "non_finite":
            stab = stability(scene.contact_assembler(res.x), res.x, scene.fixed_mask)
            inter, outside = checked_crossings(scene, res.x, angle)
            apart = not len(outside)
        cand = Settled(res.x, res, sts, res.energy, 0, 0.0, stab, inter, k)
        key = (cand.ok, apart and cand.converged and stab.stable, -cand.energy)
        if best is None or key > best_key:
            best, best_key = cand, key
    best.iterations = total
    best.time = time.perf_counter() - t0
    return best
