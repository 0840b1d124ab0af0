"""Differentiable static equilibrium: ``x* = equilibrium(scene, params)``.

The forward pass runs the host Newton solver (:func:`shelljax.newton.newton`, SciPy
sparse) on the element sets that :meth:`Scene.element_sets` builds from ``params``;
it is wired into JAX with :func:`jax.custom_vjp` and :func:`jax.pure_callback`, so
``jax.grad``, ``jax.vjp``, ``jax.jacrev`` and ``jax.jit`` of a loss all work.

Backward pass (implicit function theorem). At the equilibrium ``g(x*, θ) = ∇ₓE = 0``
on the free degrees of freedom, so ``dx*/dθ = -H⁻¹ ∂g/∂θ`` with ``H`` the **true**
(exact, not PSD-projected) Hessian at x*, fixed nodes eliminated. For a cotangent
``x̄`` (n, 3) the pass solves one sparse system ``H λ = x̄`` and returns
``θ̄ = -λᵀ ∂g/∂θ``, the mixed term obtained by ``jax.vjp`` of ``∇ₓE`` with respect
to ``params`` (no dense Jacobian is formed). The factorisation of ``H`` is cached per
equilibrium, so several backward passes at one x* (``jax.jacrev``, several losses)
factorise once.

Auxiliary unknowns (``"midedge_dof"``'s edge angles, :mod:`shelljax.model`): the
custom VJP is taken of the full state X* (n + a, 3), which the host solve returns
and :func:`equilibrium` cuts to x* (n, 3); H, λ and the mixed term are those of the
full system (a cotangent has zero auxiliary rows), which is the implicit derivative of
x* with the auxiliary unknowns eliminated.

Fixed nodes sit at their fixed positions and have zero sensitivity: their rows of
``H`` are identity and their entries of ``x̄`` are dropped.

Failures. A forward solve that does not converge raises :class:`EquilibriumError`
(never a silently wrong number). Called eagerly (``jax.grad(loss)(params)``) it is
raised as is; inside ``jax.jit`` JAX re-raises host exceptions as a
``JaxRuntimeError`` whose message contains ``EquilibriumError: ...``.

Singular and indefinite Hessians.

* Free rigid motions: a scene that is not anchored (no fixed nodes or drags, or a
  piece held only by pins) has an energy invariant under rigid motions, so ``H`` is
  singular in those directions and x* is defined only up to a rigid motion. The
  backward pass finds these free rigid motions from the scene's structure (per
  connected piece: none, one point or one line of anchors, i.e. fixed nodes and drag
  points), solves in their orthogonal complement and drops the cotangent's rigid
  component. This is exact for losses invariant under those rigid
  motions (distances, angles, shape measured relative to the piece itself); for
  other losses anchor the scene (:meth:`Scene.fix` or a drag).
* Other (non-rigid) singular directions, e.g. exactly at a buckling point, make the
  implicit derivative undefined: the backward solve then fails to reach its
  residual tolerance and raises :class:`EquilibriumError`. Close to a buckling point
  the derivative is large (it grows like 1/σ for the smallest eigenvalue σ); that is
  the true sensitivity, returned as is.
* An indefinite ``H`` means x* is a saddle (unstable equilibrium); Newton with a
  descent line search rarely stops there. The implicit derivative is still that of
  the saddle branch and is returned.
"""

from __future__ import annotations

import hashlib
import warnings
from collections import OrderedDict

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from .assembly import Assembler
from .errors import EquilibriumError, FactorizationError
from .linsolve import factorize
from .newton import check_options
from .values import Status, as_state

__all__ = [
    "equilibrium",
    "default_params",
    "EquilibriumError",
    "GradientAccuracyWarning",
    "total_energy",
    "last_result",
]

jax.config.update("jax_enable_x64", True)


class GradientAccuracyWarning(UserWarning):
    """The forward state is too far from equilibrium for an accurate implicit gradient."""


def default_params(scene) -> dict[str, np.ndarray]:
    """The scene's design parameters as a dict of float arrays (see :meth:`Scene.default_params`).

    Keys: ``rest`` (n, 2), ``lam``, ``mu``, ``kb``, ``kp``, ``kd``, ``density`` (scalars),
    ``g`` (3,), ``hinge_stiffness``, ``rest_angle`` (h,), ``drag_targets`` (d, 3),
    ``pin_centers`` (P, 2, 2), ``pin_angles`` (P, 2), ``forces`` (l, 3). Pass any subset
    to :func:`equilibrium`; missing keys take the scene's values.
    """
    return scene.default_params()


def total_energy(scene, x, params: dict):
    """Total energy of ``scene`` at x (n, 3) with design parameters ``params``; pure JAX.

    Differentiable in both x and ``params`` (this is the function whose mixed
    derivative the backward pass of :func:`equilibrium` contracts).
    """
    e = 0.0
    for s in scene.element_sets(params):
        e = e + jnp.sum(jax.vmap(s.energy)(s.local(x), s.params))
    return e


# ---------------------------------------------------------------------------- host side
_DEFAULTS = {"gtol": 1e-10, "rtol": 0.0, "hessian": "gauss-newton", "max_iter": 200}
_CACHE_SIZE = 4


def _digest(*arrays) -> bytes:
    h = hashlib.blake2b(digest_size=16)
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.digest()


class _Problem:
    """Host state for one model and parameter keys: forward solves, backward factorisations."""

    def __init__(self, model, keys: tuple[str, ...], options: dict):
        self.model = model
        self.scene = scene = model.scene
        self.keys = keys
        opts = {**_DEFAULTS, **options}
        self.polish = bool(opts.pop("polish", True))
        self.throw = bool(opts.pop("throw", True))
        # from the flat sheet: close pins and drags as Model.solve does (its own Hessian
        # treatment unless one is given), then solve and polish from the closed shape
        self.close = bool(opts.pop("close", False))
        # the closing's own options: its stages, restarts and fold stage, a Hessian
        # treatment only if given
        only = ("stages", "restarts", "fold_first")  # not Newton's
        self.close_options = {k: options[k] for k in (*only, "hessian") if k in options}
        for k in only:
            opts.pop(k, None)
        check_options(**opts)
        self.options = opts
        self.cache: OrderedDict[bytes, dict] = OrderedDict()
        self.n = model.assembler.n_nodes  # rows of the full state (nodes + auxiliary)
        self.last_result = None

        keys_ = keys

        def mixed(x, theta, lam):
            def grad_x(t):
                return jax.grad(total_energy, argnums=1)(scene, x, dict(zip(keys_, t, strict=True)))

            _, vjp = jax.vjp(grad_x, theta)
            return vjp(lam)[0]

        # scene is closed over (static); x, theta, lam are traced
        self.mixed = jax.jit(mixed)

    def _params(self, leaves) -> dict:
        return {k: np.asarray(v, dtype=np.float64) for k, v in zip(self.keys, leaves, strict=True)}

    def _model(self, leaves):
        params = self._params(leaves)
        for k, v in params.items():
            if not np.all(np.isfinite(v)):
                raise EquilibriumError(f"parameter {k!r} contains NaN or Inf")
        return self.model.with_params(params) if params else self.model

    def _remember(self, key: bytes, entry: dict) -> dict:
        self.cache[key] = entry
        self.cache.move_to_end(key)
        while len(self.cache) > _CACHE_SIZE:
            self.cache.popitem(last=False)
        return entry

    # ------------------------------------------------------------------ forward
    def forward(self, x0, *leaves) -> np.ndarray:
        m = self._model(leaves)
        x = m.place_fixed(np.asarray(x0, dtype=np.float64))
        opts = dict(self.options)
        gtol, rtol = opts.pop("gtol"), opts.pop("rtol")
        budget = opts.pop("max_iter")
        user_cb = opts.pop("callback", None)
        X0 = m.full_state(x)
        g_start = float(np.abs(m.assembler_at(X0).energy_gradient(X0)[1]).max())
        closed = 0  # iterations of the closing stages
        if self.close:
            pre_opts = {k: v for k, v in opts.items() if k != "hessian"}

            def bounded(it, xk, rec):  # max_iter bounds the closing's stages together
                return (user_cb is not None and bool(user_cb(it, xk, rec))) or it >= budget

            pre = m.solve(
                x,
                close=True,
                check=False,
                max_iter=budget,
                callback=bounded,
                **{**pre_opts, **self.close_options, "gtol": gtol, "rtol": rtol},
            )
            closed = pre.iterations
            budget -= closed
            if pre.status != Status.NON_FINITE:
                X0 = m.full_state(pre.x, pre.aux)

        def run(xs, rtol_, cb, left):
            return m._newton(
                m.assembler,
                m._contact,
                xs,
                {**opts, "gtol": gtol, "rtol": rtol_, "max_iter": left, "callback": cb},
            )

        if self.polish:
            # the line-searched solve gets near the solution (Gauss-Newton converges only
            # linearly: hand over early, at 1e-6 relative); plain exact Newton steps then
            # reach the tight tolerance the implicit derivative needs
            # (also at 1e4·gtol: near round-off the line search accepts noise-sized steps)
            def handover(it, xk, rec):
                if user_cb is not None and user_cb(it, xk, rec):
                    return True
                return rec["grad_norm"] <= 1e4 * gtol

            res = run(X0, max(rtol, 1e-6), handover, budget)
            if res.status != Status.NON_FINITE:
                res = _polish(m, res, gtol, opts.get("linear_solver", "auto"), budget)
            left = budget - res.iterations
            if not res.converged and res.status != Status.NON_FINITE and left > 0:
                # not yet in Newton's quadratic basin: continue the robust solve closer in
                it0 = res.iterations
                res = run(m.full_state(res.x, res.aux), 0.0, user_cb, left)
                res.iterations += it0
                if res.status != Status.NON_FINITE:
                    res = _polish(m, res, gtol, opts.get("linear_solver", "auto"), budget)
        else:
            res = run(X0, rtol, user_cb, budget)
        res.iterations += closed
        self.last_result = m.last_result = self.model.last_result = res
        if not res.converged and self.throw:
            raise EquilibriumError(
                f"equilibrium solve did not converge ({res.status}: {res.message}) after "
                f"{res.iterations} iterations, |g| = {res.grad_norm:.3g} > gtol = {gtol:.3g}; "
                "its derivative would be meaningless (loosen gtol, raise max_iter, set "
                "max_step, or start from a better x0)"
            )
        if res.grad_norm > max(1e-6 * g_start, 1e-7):
            warnings.warn(
                f"the forward state's residual |g| = {res.grad_norm:.3g} is "
                f"{res.grad_norm / max(g_start, 1e-300):.2g} of the start's: the implicit "
                "gradient assumes an equilibrium and is only as accurate as it (use a "
                "tighter gtol, e.g. the default 1e-10)",
                GradientAccuracyWarning,
                stacklevel=2,
            )
        xs = m.full_state(res.x, res.aux)  # (n + a, 3): equilibrium() cuts it to x*
        self._remember(_digest(xs, *leaves), {"model": m})
        return xs

    # ------------------------------------------------------------------ backward
    def _factor(self, xs, leaves) -> dict:
        key = _digest(xs, *leaves)
        entry = self.cache.get(key)
        if entry is None:
            entry = self._remember(key, {"model": self._model(leaves)})
        if "solve" not in entry:
            m = entry["model"]
            asm = m.assembler_at(xs)
            _, _, H = asm.evaluate(xs, "exact", eliminate=True)
            entry["H"], entry["fixed_dof"] = H, asm.fixed_dof
            entry["null"] = _rigid_null_space(m, asm, xs)
            diag = np.abs(H.diagonal()[~asm.fixed_dof])
            scale = float(diag.mean()) if diag.size and diag.mean() > 0 else 1.0
            # A tiny shift keeps the factorisation defined along rigid modes; iterative
            # refinement against the unshifted H removes its effect elsewhere (it must stay
            # below the softest bending eigenvalues, ~1e-11 of the membrane's, to converge).
            A = H.copy().tolil()
            A.setdiag(H.diagonal() + 1e-13 * scale)
            try:
                entry["solve"] = factorize(A.tocsr(), self.options.get("linear_solver", "auto"))
            except FactorizationError as e:
                raise EquilibriumError(
                    f"the Hessian at the equilibrium could not be factorised ({e}): "
                    "singular, e.g. at a buckling point"
                ) from None
        self.cache.move_to_end(key)
        return entry

    def backward(self, xs, ct, *leaves) -> np.ndarray:
        entry = self._factor(np.asarray(xs, np.float64), leaves)
        H, N, solve = entry["H"], entry["null"], entry["solve"]
        b = np.array(ct, dtype=np.float64).reshape(-1)
        b[entry["fixed_dof"]] = 0.0
        if not np.all(np.isfinite(b)):
            raise EquilibriumError("cotangent of the equilibrium contains NaN or Inf")
        bn = float(np.linalg.norm(b))
        if bn == 0.0:
            return np.zeros((self.n, 3))
        if N.shape[1]:
            rigid = N.T @ b
            if float(np.linalg.norm(rigid)) > 1e-6 * bn:
                raise EquilibriumError(
                    f"the loss changes under a free rigid motion of the scene ({N.shape[1]} "
                    "free: the equilibrium is defined only up to them), so its gradient is "
                    "meaningless; measure shape relative to the sheet itself (distances, "
                    "angles) or anchor the scene (Scene.fix or a drag)"
                )
            b -= N @ rigid
            bn = float(np.linalg.norm(b))
        # Iterative refinement against the unshifted H. Accepted when the residual is
        # tiny relative to x̄, or has stopped falling at round-off level: small relative
        # to x̄ (1e-6) and a normwise backward error |r|/(|H||λ| + |x̄|) <= 1e-12, which
        # is what a condition number of ~1e10 (membrane vs bending) leaves reachable.
        # A non-rigid singular direction keeps |r|/|x̄| of order one and is refused.
        Hn = entry.setdefault("Hnorm", float(abs(H).sum(axis=1).max()))
        lam = np.zeros_like(b)
        r = b.copy()
        rel, berr, ok = np.inf, np.inf, False
        for _ in range(30):
            lam += solve(r)
            if N.shape[1]:
                lam -= N @ (N.T @ lam)
            r = b - H @ lam
            rn = float(np.linalg.norm(r))
            rel_new = rn / bn
            berr = rn / (Hn * float(np.linalg.norm(lam)) + bn)
            stalled = rel_new > 0.5 * rel
            rel = min(rel, rel_new)
            if rel_new <= 1e-10 or (stalled and rel <= 1e-6 and berr <= 1e-12):
                ok = True
                break
        if not ok:
            raise EquilibriumError(
                f"backward solve H λ = x̄ at the equilibrium did not converge (relative "
                f"residual {rel:.2g}, backward error {berr:.2g}): the Hessian is singular "
                "in a non-rigid direction (e.g. exactly at a buckling point), so the "
                "derivative is undefined"
            )
        return lam.reshape(self.n, 3)


def _polish(m, res, gtol: float, linear_solver: str, budget: int, max_iter: int = 20):
    """Plain Newton steps with the exact Hessian from a converged ``res`` to ``gtol``.

    No line search: this close to the solution energy differences are round-off, so
    an Armijo test would reject good steps; a step is kept while it shrinks |g|. With
    contact each step is bounded by the contact step rule and the active pairs are
    re-detected. At most ``budget - res.iterations`` steps (the caller's max_iter).
    """
    n = m.n_nodes
    x = m.full_state(res.x, res.aux)  # with the auxiliary unknowns (if any)
    asm = m.assembler_at(x)
    _, g, H = asm.evaluate(x, "exact")
    gn = float(np.abs(g).max())
    it = 0
    steps = min(max_iter, max(budget - res.iterations, 0))
    diag = np.abs(H.diagonal()[~asm.fixed_dof])
    # far below the softest bending modes (a larger shift damps them: no quadratic steps)
    shift = 1e-13 * (float(diag.mean()) if diag.size and diag.mean() > 0 else 1.0)
    while gn > gtol and it < steps:
        A = H.copy()
        A.data[asm.diag_slots] += shift  # keeps free rigid modes well posed
        try:
            d = -factorize(A, linear_solver)(g.ravel()).reshape(-1, 3)
        except FactorizationError:
            break
        d *= m.step_limit(x, d)
        for alpha in (1.0, 0.5, 0.25, 0.125):  # backtrack on |g|, not on the energy
            xn = x + alpha * d
            asm_n = m.assembler_at(xn)
            _, gn_, Hn = asm_n.evaluate(xn, "exact")
            gnn = float(np.abs(gn_).max())
            if gnn < gn:
                break
        if not gnn < gn:
            break
        x, g, H, gn, asm, it = xn, gn_, Hn, gnn, asm_n, it + 1
    res.x, res.grad_norm = x[:n], gn
    if m.n_aux:
        res.aux = x[n:]
        m._warm = (res.x.copy(), res.aux.copy())
    res.iterations += it
    res.energy = asm.energy(x)
    res.converged = gn <= gtol
    res.status = Status.CONVERGED if res.converged else Status.MAX_ITERATIONS
    return res


_LINEAR_GRADS: dict = {}


def _linear_forces(sets, x: np.ndarray) -> np.ndarray:
    """(n, 3) the constant forces of the linear terms (loads, gravity): -∇E_lin."""
    from .elements import lift

    F = np.zeros_like(x)
    for s in sets:
        if s.linear:
            gfun = _LINEAR_GRADS.setdefault(s.energy, jax.grad(s.energy))
            g = lift(gfun, (0, 0), s.local(x), s.params)
            np.add.at(F, s.idx, -np.asarray(g))
    return F


def _rigid_null_space(model, asm: Assembler, x: np.ndarray) -> np.ndarray:
    """Orthonormal (3n, k) basis of the rigid motions that leave the energy at x unchanged.

    Decided from the scene, not from eigenvalues (stiffness contrasts of 1e7 between
    membrane and bending make any eigenvalue threshold unreliable): per connected piece
    (pieces coupled by any non-linear element, pins and contact pairs included), the
    anchors are its fixed nodes and drag points. With no anchor the 6 rigid motions are
    candidates; anchors at one point leave the 3 rotations about it; on one line the
    rotation about it; otherwise none. The constant forces of loads and gravity then
    keep only the motions that leave their work unchanged: a rotation about an axis
    parallel to every force on the piece (a pendulum swings, but turns freely about
    the vertical), a translation orthogonal to their sum.
    """
    n = asm.n_nodes
    key = asm._key
    G = sp.csr_matrix((np.ones(len(key)), (key // n, key % n)), shape=(n, n))
    ncomp, label = connected_components(G, directed=False)
    anchors: list[list[np.ndarray]] = [[] for _ in range(ncomp)]
    for node in np.flatnonzero(asm.fixed):
        anchors[label[node]].append(x[node])
    scene = model.scene
    n_real = model.n_nodes  # rows past it are auxiliary unknowns: rigid motions keep them
    if scene.drags:
        from .elements.spring import drag_stencil

        idx, w = drag_stencil(scene)
        for i, wi in zip(idx, w, strict=True):
            anchors[label[i[0]]].append(wi @ x[i])
    F = _linear_forces(model.sets, x)
    span = float(np.ptp(x[:n_real], axis=0).max()) or 1.0
    fscale = float(np.abs(F).max())
    modes = []
    for c in range(ncomp):
        nodes = np.flatnonzero((label == c) & ~asm.fixed)
        nodes = nodes[nodes < n_real]
        if len(nodes) == 0:
            continue
        rel = x[nodes]
        A = np.array(anchors[c]).reshape(-1, 3)
        Fc = F[nodes]
        loaded = fscale > 0 and float(np.abs(Fc).max()) > 1e-12 * fscale
        if len(A) == 0:
            p0, axes = rel.mean(0), np.eye(3)
            trans = np.eye(3)
            if loaded:  # translations t with (Σ F)·t = 0
                total = Fc.sum(0)
                if np.linalg.norm(total) > 1e-12 * fscale * len(nodes):
                    trans = np.linalg.svd(total[None])[2][1:]
            for t in trans:
                v = np.zeros((n, 3))
                v[nodes] = t
                modes.append(v.ravel())
        else:
            p0 = A[0]
            sv, V = np.linalg.svd(A - p0, full_matrices=True)[1:]
            rank = int(np.sum(sv > 1e-9 * span))
            axes = np.eye(3) if rank == 0 else (V[:1] if rank == 1 else np.zeros((0, 3)))
        if loaded and len(axes):
            # rotations about a keep every force's work iff the axis is parallel to
            # every force: the axes in span(axes) along the forces' common direction
            big = Fc[np.abs(Fc).max(1) > 1e-12 * fscale]
            u = big[0] / np.linalg.norm(big[0])
            common = np.allclose(np.cross(big, u), 0.0, atol=1e-9 * fscale)
            inside = np.linalg.norm(axes.T @ (axes @ u) - u) < 1e-9
            axes = u[None] if common and inside else np.zeros((0, 3))
        for ax in axes:  # rotations about axes through p0
            v = np.zeros((n, 3))
            v[nodes] = np.cross(ax, rel - p0)
            modes.append(v.ravel())
    if not modes:
        return np.zeros((3 * n, 0))
    Q, R = np.linalg.qr(np.stack(modes, axis=1))
    keep = np.abs(np.diag(R)) > 1e-10 * max(float(np.abs(np.diag(R)).max()), 1e-300)
    return Q[:, keep]


# ---------------------------------------------------------------------------- JAX side
def _is_concrete(leaves) -> bool:
    return not any(isinstance(v, jax.core.Tracer) for v in leaves)


def _call(fn, shape, *args):
    """``fn(*args)`` on the host: directly when all inputs are concrete (so its
    exceptions reach the caller unchanged), else through ``jax.pure_callback``."""
    if _is_concrete(args):
        return jnp.asarray(fn(*(np.asarray(a) for a in args)))
    return jax.pure_callback(
        fn, jax.ShapeDtypeStruct(shape, jnp.float64), *args, vmap_method="sequential"
    )


def _make(prob: _Problem):
    shape = (prob.n, 3)  # the full state (nodes + auxiliary unknowns)

    @jax.custom_vjp
    def eq(x0, leaves):
        return _call(prob.forward, shape, x0, *leaves)

    def fwd(x0, leaves):
        xs = _call(prob.forward, shape, x0, *leaves)
        return xs, (xs, leaves, x0)

    def bwd(res, ct):
        xs, leaves, x0 = res
        lam = _call(prob.backward, shape, xs, ct, *leaves)
        theta_bar = prob.mixed(xs, tuple(leaves), lam)
        return jnp.zeros_like(x0), tuple(-t for t in theta_bar)

    eq.defvjp(fwd, bwd)
    return eq


def _problem(model, keys, options):
    """(host problem, custom-vjp function), one per (model, keys, options), kept on the
    model (bounded), so loops reuse the jitted mixed-derivative kernel and the cached
    factorisations."""
    k = (keys, tuple(sorted((a, repr(b)) for a, b in options.items())))
    hit = model._problems.get(k)
    if hit is not None:
        model._problems.move_to_end(k)
        return hit
    prob = _Problem(model, keys, options)
    model._problems[k] = (prob, _make(prob))
    while len(model._problems) > 8:
        model._problems.popitem(last=False)
    return model._problems[k]


def equilibrium(scene, params: dict | None = None, x0=None, **solve_options) -> jax.Array:
    """Static equilibrium x* (n, 3) of ``scene`` with design parameters ``params``.

    Differentiable with respect to ``params`` by implicit differentiation (see the
    module docstring); works under ``jax.grad``, ``jax.vjp``, ``jax.jacrev`` and
    ``jax.jit``.

    Args:
        scene: a :class:`~shelljax.scene.Scene` (static: its topology, pins, fixed
            nodes are not differentiated).
        params: dict with any subset of :func:`default_params`' keys (missing keys
            take the scene's values); arrays or tracers of the same shapes.
        x0: (n, 3) start of the Newton solve (default :meth:`Scene.initial_state`);
            not differentiated. Warm-starting from the previous x* speeds up loops.
            From the default start pins and drags are closed in stages first, as
            :meth:`~shelljax.model.Model.solve` does (``close``, ``stages``,
            ``restarts``, ``fold_first``: its options; each stage bounded by
            ``max_iter``), so that ``equilibrium`` and
            ``solve`` reach the same shape (the tube: round, not a figure-eight).
        **solve_options: options of :func:`shelljax.newton.newton`. Defaults here:
            ``gtol=1e-10``, ``rtol=0``, ``hessian="gauss-newton"``, and
            ``polish=True`` (once the Gauss–Newton solve has reduced the gradient by
            1e-6, exact-Hessian Newton steps reach ``gtol`` quadratically; the
            derivative is only as accurate as x*: a forward residual above 1e-6 of the
            start's warns with :class:`GradientAccuracyWarning`), and ``throw=True``
            (``False``: a solve that does not converge returns its last iterate instead
            of raising; :func:`last_result` says how it ended). ``max_iter`` bounds all
            Newton iterations of the forward solve, polish included.

    Returns:
        x* (n, 3); fixed nodes at their fixed positions.

    Raises:
        EquilibriumError: the solve did not converge (with ``throw=True``), a parameter
            is not finite, the Hessian at x* is singular in a non-rigid direction, or
            the loss changes under a free rigid motion (backward pass). Under
            ``jax.jit`` JAX wraps it in a ``JaxRuntimeError`` naming it.
    """
    params = {} if params is None else dict(params)
    defaults = scene.default_params()
    unknown = sorted(set(params) - set(defaults))
    if unknown:
        raise KeyError(f"unknown design parameters {unknown}; known: {sorted(defaults)}")
    keys = tuple(sorted(params))
    leaves = []
    for k in keys:
        v = jnp.asarray(params[k], dtype=jnp.float64)
        if v.shape != np.shape(defaults[k]):
            raise ValueError(
                f"parameter {k!r} must have shape {np.shape(defaults[k])}, got {v.shape}"
            )
        leaves.append(v)
    model = scene.compile()
    close = solve_options.pop("close", None)
    if close is None:
        close = x0 is None and bool(scene.pins or scene.drags)
    if x0 is None:
        x0 = model.initial_state()
    elif not isinstance(x0, jax.core.Tracer):
        x0 = as_state(x0, scene.sheet.n_nodes, "x0")
    elif x0.shape != (scene.sheet.n_nodes, 3):
        raise ValueError(f"x0 must have shape ({scene.sheet.n_nodes}, 3), got {x0.shape}")
    x0 = jnp.asarray(x0, dtype=jnp.float64)
    _, eq = _problem(model, keys, {**solve_options, "close": close})
    return eq(x0, tuple(leaves))[: scene.sheet.n_nodes]


def last_result(scene):
    """The :class:`~shelljax.newton.Result` of the latest forward solve of ``scene``'s
    model (:attr:`shelljax.model.Model.last_result`), or None."""
    return scene.compile().last_result
