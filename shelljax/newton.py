"""Newton's method for static equilibrium, and implicit-Euler time steps.

Each iteration assembles ``(E, g, H)``, factorises ``H + τI`` and takes a backtracked
step along ``d = -(H + τI)⁻¹ g``. The Hessian treatment ``hessian=`` is one of

* ``"hybrid"`` (default): Gauss–Newton (``2JᵀJ`` per element, PSD) while steps are cut
  by the line search or by ``max_step``, then the exact Hessian once ``switch_after``
  consecutive full uncapped steps show the local regime, or once Gauss–Newton's energy
  has stopped moving (``switch_stall``; back to Gauss–Newton if an exact step fails).
  GN alone finds the smooth shapes from the flat start but has a linear tail; exact
  alone falls into crumpled minima from the flat start. Measured
  from the flat start with ``max_step=0.1`` (``benchmarks/RESULTS.md``): tube 45 vs 118
  (GN) iterations, boat 53 vs 140, crown 94 vs 86 with 40 % less CPU; same minima as GN,
  and a quadratic tail. Where every step stays capped (the animal head) it never
  switches and equals GN; ``"exact"`` converged faster there.
* ``"gauss-newton"``: cheapest per iteration (no second derivatives of the energy).
* ``"project"``: per-element PSD projection of the exact Hessian (an eigendecomposition
  per element: ~4x the cost of ``"exact"``, and slow to converge here).
* ``"exact"``: quadratic convergence near a minimum.

The shift τ is adaptive: a floor ``τ₀ = 1e-9·mean(diag H)`` keeps free rigid-body
modes well posed; when a factorisation fails (a Cholesky backend meeting an
indefinite matrix) or ``d`` is not a descent direction τ grows tenfold (from the
floor to 1e-6, or :data:`DEFINITE_FIRST_SHIFT` under ``definite``), and it
shrinks tenfold after each accepted step. One :class:`~shelljax.linsolve.Factorizer`
per kind (Cholesky for the PSD treatments, symmetric-indefinite for the exact Hessian),
kept per thread for the latest sparsity pattern, reuses the symbolic analysis across
iterations, shift retries and consecutive solves on one pattern.

A solve never returns NaN silently: :class:`Result` says whether it converged and
why it stopped.
"""

from __future__ import annotations

import numbers
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .errors import FactorizationError
from .linsolve import Factorizer, available_backends
from .values import Status, as_state

__all__ = ["Result", "Status", "solve", "step", "newton", "STATUS", "NEWTON_HESSIANS"]

NEWTON_HESSIANS = ("gauss-newton", "project", "exact", "hybrid")
#: GN iterations over which ``switch_stall`` measures the energy's decrease
STALL_RUN = 6
#: under ``definite``, ``"hybrid"`` goes back to Gauss–Newton where the exact Hessian
#: needs a larger relative shift than this
EXACT_SHIFT_MAX = 1e-3
#: under ``definite``, this many consecutive Gauss–Newton steps cut by the line search make
#: ``"hybrid"`` take the exact Hessian whatever shift it needs
CUT_RUN = 4

#: under ``definite``, the relative shift tried after the floor's Cholesky failed (1e-6
#: otherwise): each failed try costs a factorisation, and on the editor's edits of the
#: glued tube (25 pin moves and rotations) shifts of 1e-6 and 1e-5 hardly ever made the
#: matrix definite: the same minima (energies equal to 1e-15), 524 against 525
#: iterations, 269 against 331 failed factorisations (benchmarks/RESULTS.md)
DEFINITE_FIRST_SHIFT = 1e-4

#: status name -> what it means (the messages of :class:`Status`)
STATUS = {s.value: s.message for s in Status}


@dataclass
class Result:
    """Outcome of a solve.

    Attributes:
        x: (n, 3) final positions (the last finite iterate).
        converged: whether the tolerance was met.
        status: a :class:`Status` (compares equal to its string) saying why it stopped.
        iterations: Newton iterations taken.
        energy, grad_norm: at x (max-norm over free degrees of freedom).
        history: per iteration: energy, grad_norm, step (line-search α), shift (τ),
            time (s since start).
        intersection_free: whether no two non-adjacent triangles of x intersect (an
            independent check, not the barrier's bookkeeping); None if not checked.
        seams_cross: where x crosses itself, whether only along glued seams (layers a
            pin glues, :func:`shelljax.pins.glued_regions`: the closing leaves a seam's
            free ends crossed at the glue line, benchmarks/RESULTS.md 2026-12-25
            (second)); None if not checked.
        min_eigenvalue: smallest eigenvalue of the Hessian on the free degrees of
            freedom (free rigid motions removed), relative to the Hessian's scale
            (< 0: a saddle); None if not checked.
        stable: ``min_eigenvalue >= -tolerance``; None if not checked.
        aux: (a, 3) the model's auxiliary unknowns at x (``"midedge_dof"``'s edge
            angles, see :mod:`shelljax.model`); None for scenes without them.
    """

    x: np.ndarray
    converged: bool
    status: Status
    iterations: int
    energy: float
    grad_norm: float
    history: list[dict] = field(default_factory=list)
    time: float = 0.0
    intersection_free: bool | None = None
    seams_cross: bool | None = None
    min_eigenvalue: float | None = None
    stable: bool | None = None
    aux: np.ndarray | None = None

    @property
    def message(self) -> str:
        return Status(self.status).message

    def summary(self) -> str:
        extra = ""
        if self.intersection_free is not None:
            extra += ", intersection-free" if self.intersection_free else ", SELF-INTERSECTING"
            if self.seams_cross:
                extra += " (along glued seams only)"
        if self.stable is not None:
            extra += ", stable" if self.stable else ", UNSTABLE (saddle)"
        return (
            f"{'converged' if self.converged else 'NOT converged'} ({self.status}) in "
            f"{self.iterations} iterations: energy {self.energy:.6g}, |g| {self.grad_norm:.3g}, "
            f"{self.time:.2f} s{extra}"
        )


def new_factorizers(linear_solver: str) -> dict:
    """{spd: Factorizer} for a sequence of Newton solves on one sparsity pattern.

    PSD treatments (Gauss-Newton, projection) factorise by Cholesky without iterative
    refinement (PARDISO mtype 2: at 60x90 43 vs 76 ms factorisation, 8 vs 26 ms solve);
    the exact Hessian symmetric-indefinite (mtype -2, or LU) with refinement, which the
    round-off tail on nearly singular systems needs.
    """
    return {
        True: Factorizer(linear_solver, spd=True, refine=0),
        False: Factorizer(linear_solver, spd=False),
        # ``definite``: every matrix checked positive definite (SuperLU by its pivots:
        # unchecked, it factorises the indefinite contact Hessians of the PSD modes too)
        "definite": Factorizer(linear_solver, definite=True),
        "definite_psd": Factorizer(linear_solver, refine=0, definite=True),
    }


def _int_option(v, name: str, minimum: int) -> int:
    if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {v!r}")
    return int(v)


def _float_option(v, name: str, *, positive: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, numbers.Real) or not np.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {v!r}")
    if v < 0 or (positive and v == 0):
        raise ValueError(f"{name} must be {'> 0' if positive else '>= 0'}, got {v!r}")
    return float(v)


def check_options(
    *,
    hessian: str = "hybrid",
    gtol: float = 1e-9,
    rtol: float = 1e-9,
    max_iter: int = 200,
    linear_solver: str = "auto",
    max_step: float | None = None,
    callback: Callable | None = None,
    switch_after: int = 2,
    stall_window: int = 30,
    switch_patience: int = 0,
    switch_stall: float = 1e-4,
    lag: int = 0,
    definite: bool = False,
    **unknown,
) -> None:
    """Raise ``ValueError`` naming the first bad solver option (see :func:`newton`)."""
    if unknown:
        raise ValueError(f"unknown solver options {sorted(unknown)}")
    if hessian not in NEWTON_HESSIANS:
        raise ValueError(f"unknown Hessian treatment {hessian!r}; use one of {NEWTON_HESSIANS}")
    _float_option(gtol, "gtol")
    _float_option(rtol, "rtol")
    _int_option(max_iter, "max_iter", 0)
    _int_option(switch_after, "switch_after", 1)
    _int_option(stall_window, "stall_window", 0)
    _int_option(switch_patience, "switch_patience", 0)
    _float_option(switch_stall, "switch_stall")
    _int_option(lag, "lag", 0)
    if not isinstance(definite, bool):
        raise ValueError(f"definite must be True or False, got {definite!r}")
    if max_step is not None:
        _float_option(max_step, "max_step", positive=True)
    if linear_solver != "auto" and linear_solver not in available_backends():
        raise ValueError(
            f"unknown linear solver {linear_solver!r}; available: {['auto', *available_backends()]}"
        )
    if callback is not None and not callable(callback):
        raise ValueError(f"callback must be callable, got {callback!r}")


def _dot(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.multiply(a, b).sum())


def _at_roundoff(gn: float, slope: float, e: float, tol: float, g0: float) -> bool:
    """Whether a solve that can no longer decrease its energy sits at round-off: the
    gradient within 1e3 of the tolerance, or the whole predicted decrease of the last
    step (``-slope``) below the energy's round-off with the gradient down 1e4 from the
    start (its floor depends on the linear solver: ~1e-9 here with PARDISO or SuperLU)."""
    return gn <= 1e3 * tol or (-slope <= 1e-11 * max(abs(e), 1.0) and gn <= 1e-4 * g0)


def _direction(
    facs, H, g, free, tau_rel, tau_floor, use_cholesky, mode, definite=False, tau_max=1e8
):
    """Newton direction ``-(H + τ·mean|diag H|)⁻¹ g``, raising τ until it descends
    (with ``definite``: until ``H + τ·mean|diag H|`` is positive definite).

    Returns ``(d (3n,), factor or None, tau_rel, use_cholesky)``; ``factor`` is None when
    no shift gave a descent direction (``d`` is then diagonally scaled steepest descent).
    """
    diag = H.diagonal()
    dscale = float(np.mean(np.abs(diag[free]))) if free.any() else 1.0
    dscale = dscale if dscale > 0 and np.isfinite(dscale) else 1.0
    tau_rel = max(tau_rel, tau_floor)
    gf = g.ravel()
    while tau_rel <= tau_max:
        spd = use_cholesky and mode != "exact"
        key = ("definite" if mode == "exact" else "definite_psd") if definite else spd
        try:
            factor = facs[key](H, tau_rel * dscale)
            d = -factor(gf)
        except FactorizationError:
            if spd and not definite:
                # a Cholesky that fails on a PSD treatment's matrix met round-off (seen:
                # PARDISO's zero pivot on a 240x360 sheet even at τ = 1e-6): use the
                # indefinite factorisation for the rest of the solve, same shift
                use_cholesky = False
                continue
        else:
            # elementwise sums, not BLAS dot: waking BLAS threads right after PARDISO's
            # measured 6 ms per 16k-vector dot on the 2 shared cores
            if _dot(gf, d) < -1e-14 * np.sqrt(_dot(gf, gf) * _dot(d, d)):
                return d, factor, tau_rel, use_cholesky
        tau_rel = max(10.0 * tau_rel, DEFINITE_FIRST_SHIFT if definite else 1e-6)
    return -gf / dscale, None, tau_rel, use_cholesky  # steepest descent, diagonally scaled


def newton(
    asm,
    x0: np.ndarray,
    *,
    hessian: str = "hybrid",
    gtol: float = 1e-9,
    rtol: float = 1e-9,
    max_iter: int = 200,
    linear_solver: str = "auto",
    max_step: float | None = None,
    callback=None,
    verbose: bool = False,
    switch_after: int = 2,
    stall_window: int = 30,
    switch_patience: int = 0,
    switch_stall: float = 1e-4,
    definite: bool = False,
    contact=None,
    factorizers: dict | None = None,
    lag: int = 0,
) -> Result:
    """Minimise an :class:`~shelljax.assembly.Assembler`'s energy from x0 (n, 3).

    Converged when ``max|g| <= gtol + rtol·max|g(x0)|`` over free degrees of freedom.
    ``callback(iteration, x, record)`` is called after every iteration; a True return
    stops the solve (status ``max_iterations``). ``hessian`` is one of
    :data:`NEWTON_HESSIANS` (see the module docstring); ``switch_after`` is the number
    of consecutive full, uncapped Gauss–Newton steps after which ``"hybrid"`` switches
    to the exact Hessian. Each history record names the treatment used (``hessian``).
    ``switch_patience`` (0: off): ``"hybrid"`` also tries the exact Hessian after that
    many consecutive Gauss–Newton iterations (doubling after each fall-back). Measured
    with 60 (docs/solver.md): the animal head in 178 instead of 775 iterations at a lower
    energy, stiff pins (kp 1e6) in 83 instead of > 800; but the crown and a kp 1e4 sheet
    end in other, higher-energy minima, so it is off by default. ``switch_stall`` (0:
    off): ``"hybrid"`` also switches once the energy's decrease over the last
    :data:`STALL_RUN` Gauss–Newton iterations is at most that fraction of its decrease
    since x0: near a minimum GN's line search can cut every step for hundreds of
    iterations (a pin moved on the 14x20 tube: 165 iterations, 77 with it, same
    minimum), and an energy that no longer moves means the shape is found, so the exact
    Hessian only polishes it.
    A solve whose energy and best gradient norm both stop improving for
    ``stall_window`` iterations (0: never) ends as ``converged_roundoff`` when it is at
    round-off (the gradient within 1e3 of the tolerance, or down 1e4 from the start with
    the last step's predicted decrease below the energy's round-off), else as
    ``stalled`` (not converged).

    ``definite``: every Newton matrix is made positive definite (modified Newton): the
    exact Hessian is factorised by Cholesky and, in every mode, a failed Cholesky grows
    the shift (instead of an indefinite factorisation whose direction is kept whenever
    it descends; contact pairs bring indefinite exact Hessians into the Gauss–Newton
    modes too). Newton then does not converge to a saddle. Self-contact has them where a
    node rests on another layer's edge (the barrier's ``b′∇²d`` along the edge): an 8x12
    tube with contact ended at a minimum eigenvalue of −2.0 of the Hessian's scale, E
    0.1585, and is stable at 0.1509 with it; on for a scene with self-contact
    (:class:`~shelljax.model.Model`). With ``"hybrid"``, an exact Hessian that needs a
    relative shift above :data:`EXACT_SHIFT_MAX` is not used: the iteration goes back to
    Gauss–Newton, where contact Hessians are projected to their PSD parts
    (:class:`~shelljax.assembly.Combined`), until twice as many full steps as before
    show the local regime again; but after :data:`CUT_RUN` Gauss–Newton steps cut by the
    line search in a row the exact Hessian is taken whatever its shift (Gauss–Newton's
    model is poor there). Measured on the designs' contact phases (2026-12-22): the boat
    84 → 25 iterations, the crown 30 → 22, the tube 17 → 13, the animal head 69 → 22
    (:data:`CUT_RUN` 2: the boat 45, the animal 20; 3: 33, 23; 5: 25, 28). Off
    elsewhere: from the flat sheet it led the animal head into another minimum (E 3.74
    against 1.72).

    ``contact``: a :class:`~shelljax.elements.contact.ContactSolver` (or anything with
    its ``assembler(x)``, ``step_limit(x, d)`` and ``check(x)``): the assembler is
    taken from it at every accepted iterate (the contact set re-detected) and each
    Newton step is scaled by its conservative step bound before the line search, so no
    trial point crosses a contact. x0 must then be above a ground (``ValueError``); its
    touching pairs are held out of contact until apart (``check``). Where it has a
    ``base`` assembler (the scene's other terms), their evaluation at a new iterate is
    dispatched before the pairs are found there (:meth:`Assembler.dispatch`).
    Without it nothing of this runs.

    ``factorizers``: from :func:`new_factorizers`, to keep PARDISO's symbolic analysis
    across solves on one pattern (a :class:`~shelljax.model.Model` passes its own);
    default: new ones for this solve.

    ``lag`` (0: off): a lagged factorisation. After a Cholesky factorisation (the PSD
    treatments) up to ``lag`` further iterations step along ``-F⁻¹g`` with that factor F
    (chord steps: still descent directions, F being positive definite), assembling only
    energy and gradient; the next iteration factorises anew when the lag is used up, the
    step was cut by the line search, or a chord step did not halve the gradient norm. Cheaper
    frames for interactive drags, whose Hessian changes little from frame to frame;
    each record says whether it ``"factorised"``. Not with the exact Hessian (the
    hybrid's tail factorises every iteration) nor with contact (its assembler changes
    at every iterate). Raises ``ValueError`` on bad options or x0.
    """
    t0 = time.perf_counter()
    check_options(
        hessian=hessian,
        gtol=gtol,
        rtol=rtol,
        max_iter=max_iter,
        linear_solver=linear_solver,
        max_step=max_step,
        callback=callback,
        switch_after=switch_after,
        stall_window=stall_window,
        switch_patience=switch_patience,
        switch_stall=switch_stall,
        lag=lag,
        definite=definite,
    )
    x = as_state(x0, asm.n_nodes, "x0").copy()
    if contact is not None:
        contact.check(x)
        asm = contact.assembler(x)
    history: list[dict] = []
    tau_rel = 0.0
    # Cholesky for the PSD treatments, symmetric-indefinite for the exact Hessian (see
    # new_factorizers). An indefinite direction is kept when it descends; a failed
    # factorisation or an ascent direction grows the shift.
    facs = new_factorizers(linear_solver) if factorizers is None else factorizers
    use_cholesky = True
    # "hybrid": Gauss-Newton while steps are cut (far from a minimum), the exact
    # Hessian once `switch_after` consecutive full, uncapped steps show the local regime
    mode = "gauss-newton" if hessian == "hybrid" else hessian
    local_steps = 0
    exact_after = switch_after  # full GN steps before the exact Hessian (see definite)
    cut_run, uncapped = 0, False  # consecutive cut GN steps; exact tried whatever its shift
    gn_run, patience = 0, switch_patience  # consecutive GN iterations; when to try exact
    gn_energies: list[float] = []  # the energies of the current run of GN iterations
    # the lagged factor (lag > 0), the iterations it has served, whether the next uses it;
    # a solve may start with the factor of the previous solve on this pattern (the next
    # frame of a drag: a new target, a Hessian that hardly changed)
    chord, chord_age = None, 0
    if lag and contact is None and mode != "exact" and not definite:
        chord, chord_age = facs[True].latest(3 * asm.n_nodes), facs[True].lag_age
    use_chord = chord is not None and chord_age < lag
    if use_chord:
        (e, g), H = asm.energy_gradient(x), None
    else:
        e, g, H = asm.evaluate(x, mode)
    tau_floor = 1e-9
    e_start = float(e)
    g0 = float(np.abs(g).max())
    tol = gtol + rtol * g0
    status = Status.MAX_ITERATIONS
    it = 0
    best_g, best_at = g0, 0
    for it in range(max_iter + 1):
        gn = float(np.abs(g).max())
        if not (np.isfinite(e) and np.isfinite(gn)):
            status = Status.NON_FINITE
            break
        if gn <= tol:
            status = Status.CONVERGED
            break
        if it == max_iter:
            break
        d = None
        if use_chord:
            try:
                d = -chord(g.ravel())
                chord_age += 1
            except FactorizationError:  # replaced by a newer factorisation: factorise anew
                d = None
        factorised = d is None
        if factorised:
            if H is None:  # the previous iteration assembled no Hessian (a chord step)
                e, g, H = asm.evaluate(x, mode)
            # under definite the hybrid's exact Hessian is tried up to EXACT_SHIFT_MAX only
            capped_exact = definite and hessian == "hybrid" and mode == "exact" and not uncapped
            d, factor, tau_rel, use_cholesky = _direction(
                facs, H, g, ~asm.fixed_dof, tau_rel, tau_floor, use_cholesky, mode, definite,
                EXACT_SHIFT_MAX if capped_exact else 1e8,
            )  # fmt: skip
            if capped_exact and factor is None:
                # the exact Hessian is far from definite here (contact: the barrier's
                # b′∇²d at small gaps): its shifted step is a short gradient step, while
                # the Gauss–Newton matrix with PSD-projected contact needs no shift. The
                # next try waits twice as many full steps (it cost an evaluation and ~5
                # failed factorisations; the tube alternated GN and failed exact tries)
                mode, local_steps, gn_run, gn_energies = "gauss-newton", 0, 0, []
                exact_after *= 2
                e, g, H = asm.evaluate(x, mode)
                tau_rel = tau_floor
                d, factor, tau_rel, use_cholesky = _direction(
                    facs, H, g, ~asm.fixed_dof, tau_rel, tau_floor, use_cholesky, mode, definite
                )
            spd = factor is not None and use_cholesky and mode != "exact"
            chord, chord_age = (
                (factor if lag and spd and contact is None and not definite else None),
                0,
            )
        gf = g.ravel()
        d = d.reshape(-1, 3)
        capped = False
        if max_step is not None:
            dmax = float(np.sqrt((d * d).sum(1)).max())
            if dmax > max_step:
                d *= max_step / dmax
                capped = True
        if contact is not None:
            # scale d itself (not just the first trial): every point the line search and
            # the round-off fallback below try is then on the safe segment
            limit = contact.step_limit(x, d)
            if limit < 1.0:
                d *= limit
                capped = True
        slope = _dot(gf, d.ravel())
        alpha, accepted = 1.0, False
        # A predicted decrease below the energy's round-off makes Armijo's test noise (it
        # then accepts or rejects tiny steps at random and the tail crawls): judge the
        # full step by the gradient norm instead
        pre = None  # an evaluation at the accepted point, reused by the next iteration
        if -slope <= 64 * np.finfo(float).eps * max(abs(e), 1.0):
            pre = (asm, mode, *asm.evaluate(x + d, mode))
            if np.isfinite(pre[2]) and np.abs(pre[3]).max() < gn:
                xn, en, accepted = x + d, pre[2], True
            else:
                pre = None
        if not accepted:
            for _ in range(40):
                xn = x + alpha * d
                en = asm.energy(xn)
                if np.isfinite(en) and en <= e + 1e-4 * alpha * slope:
                    accepted = True
                    break
                alpha *= 0.5
        if not accepted:
            # At round-off level a decrease is not measurable: accept the full step if
            # the gradient still shrinks, otherwise stop and say so.
            en, gn_new = asm.energy_gradient(x + d)
            if (
                np.isfinite(en)
                and abs(en - e) <= 1e-12 * max(abs(e), 1.0)
                and np.abs(gn_new).max() < gn
            ):
                xn, alpha, accepted = x + d, 1.0, True
            elif not factorised:  # the lagged factor no longer serves: factorise anew
                use_chord = False
                continue
            elif _at_roundoff(gn, slope, e, tol, g0):
                # going back to GN would only crawl
                status = Status.CONVERGED_ROUNDOFF
                break
            elif mode == "exact" and hessian == "hybrid":
                mode, local_steps = "gauss-newton", 0  # left the local regime: back to GN
                gn_run, patience, gn_energies = 0, 2 * patience, []
                e, g, H = asm.evaluate(x, mode)
                continue
            else:
                status = Status.LINE_SEARCH_FAILED
                break
        x = xn
        if hessian == "hybrid":
            local_steps = local_steps + 1 if (alpha == 1.0 and not capped) else 0
            gn_run = gn_run + 1 if mode == "gauss-newton" else 0
            cut_run = cut_run + 1 if (mode == "gauss-newton" and alpha < 1.0) else 0
            gn_energies = gn_energies[-(STALL_RUN - 1) :] + [float(en)] if gn_run else []
            # also try the exact Hessian after `patience` GN iterations: capped or cut
            # steps can keep GN crawling far from the flat start (stiff pins, the
            # animal head), where the exact Hessian no longer falls into crumpling
            # and once GN's energy has stopped moving: its line search may cut every
            # step near a minimum (a pin moved on the tube: E settled to 6 digits in 61
            # iterations, then 270 more cut steps), and there the exact step only polishes
            # (measured against the decrease so far, not |E|: a constant such as
            # gravity's potential must not make a moving shape look settled)
            stalled = (
                switch_stall > 0
                and len(gn_energies) == STALL_RUN
                and gn_energies[0] - gn_energies[-1] <= switch_stall * (e_start - gn_energies[-1])
            )
            # under definite, CUT_RUN GN steps cut by the line search in a row: its model is
            # poor here, and the exact Hessian is taken however large its shift (the animal
            # head's contact phase: 68 iterations, 59 of them cut GN steps; exact: 19)
            uncapped = definite and cut_run >= CUT_RUN
            if mode == "gauss-newton" and (
                local_steps >= exact_after
                or (patience and gn_run >= patience)
                or stalled
                or uncapped
            ):
                mode = "exact"
        # the next iteration steps with the lagged factor while it keeps full steps (and,
        # after a chord step, halves the gradient): only energy and gradient needed then
        use_chord = chord is not None and chord_age < lag and alpha == 1.0 and mode != "exact"
        pending = None
        if contact is not None:  # (no lagged factor with contact: a full evaluation follows)
            base = getattr(contact, "base", None)
            if pre is None and hasattr(base, "dispatch"):
                # the scene's terms start evaluating at x while the host finds the pairs
                pending = base.dispatch(x, mode)
            asm = contact.assembler(x)  # contact pairs re-detected at the new iterate
        if pre is not None and pre[0] is asm and pre[1] == mode:
            e, g, H = pre[2:]
        elif use_chord:
            e, g = asm.energy_gradient(x)
            H = None  # assembled by the next iteration if it factorises
            if not factorised and np.abs(g).max() > 0.5 * gn:
                use_chord = False
        else:
            e, g, H = (
                asm.evaluate(x, mode) if pending is None else asm.evaluate(x, mode, pending=pending)
            )
        rec = {
            "iteration": it + 1,
            "energy": float(e),
            "grad_norm": float(np.abs(g).max()),
            "step": alpha,
            "shift": tau_rel,
            "hessian": mode,
            "factorised": factorised,
            "time": time.perf_counter() - t0,
        }
        if contact is not None:
            rec["contact_pairs"] = contact.n_pairs
        history.append(rec)
        # Stall: over `stall_window` iterations neither a relative energy decrease above
        # round-off nor a halving of the best gradient norm (e.g. a linear GN tail at
        # round-off level, or a step cap against an indefinite well)
        if rec["grad_norm"] < 0.5 * best_g:
            best_g, best_at = rec["grad_norm"], it
        if (
            stall_window
            and it - best_at >= stall_window
            and history[-stall_window - 1]["energy"] - e <= 1e-12 * max(abs(e), 1.0)
        ):
            at_floor = _at_roundoff(rec["grad_norm"], slope, e, tol, g0)
            status = Status.CONVERGED_ROUNDOFF if at_floor else Status.STALLED
            break
        if verbose:
            print(
                f"  iter {it + 1:3d}  E={e:.8g}  |g|={rec['grad_norm']:.3e}  "
                f"alpha={alpha:.3g}  shift={tau_rel:.1e}",
                flush=True,
            )
        tau_rel = max(tau_rel / 10.0, tau_floor)
        if callback is not None and callback(it + 1, x, rec):
            break
    if lag:  # the next solve's first iterations may serve the rest of the lag
        facs[True].lag_age = chord_age if chord is not None else lag
    gn = float(np.abs(g).max())
    return Result(
        x=x,
        converged=status.converged,
        status=status,
        iterations=len(history),
        energy=float(e),
        grad_norm=gn,
        history=history,
        time=time.perf_counter() - t0,
    )


def solve(scene, x0: np.ndarray | None = None, **options) -> Result:
    """Static equilibrium of ``scene`` from x0 (default: :meth:`Scene.initial_state`).

    The scene's compiled model (:meth:`Scene.compile`) is solved: every term it has,
    contact included, the same way as :func:`step` and :func:`~shelljax.adjoint.equilibrium`.
    Options are those of :func:`newton` (see :meth:`shelljax.model.Model.solve`).
    """
    return scene.compile().solve(x0, **options)


def step(
    scene, x: np.ndarray, v: np.ndarray, dt: float, **options
) -> tuple[np.ndarray, np.ndarray, Result]:
    """One implicit-Euler step with lumped mass; see :meth:`shelljax.model.Model.step`."""
    return scene.compile().step(x, v, dt, **options)
