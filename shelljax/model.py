"""The compiled model of a scene: the one place where a scene's physics is built.

A :class:`~shelljax.scene.Scene` is an immutable design value. :meth:`Scene.compile`
(:func:`compile_scene`) turns it into a :class:`Model`: the element sets of every term
it uses (:data:`shelljax.elements.TERMS`), the assembler with its fixed sparsity
pattern and compiled kernels, the contact machinery (ground and self-contact, with
the step bound that keeps iterates feasible) and the fixed-node elimination. Every
entry point — :func:`~shelljax.newton.solve`, :func:`~shelljax.newton.step`,
:func:`~shelljax.adjoint.equilibrium`, the editor — simulates a scene through its
model, so none of them can forget a term.

Auxiliary unknowns. A term may need unknowns that are no node positions (the
``"midedge_dof"`` bending model: one director angle per edge). They are *auxiliary
nodes* after the sheet's n nodes (:func:`shelljax.elements.aux_nodes`), so the
assembler, Newton and the adjoint work on one state X (n + a, 3) with every existing
mechanism (pattern, kernels, fixed-node elimination, shifts); the model adds them to a
user's x (n, 3) on the way in (:meth:`Model.full_state`: the latest solve's values when
x is its result, else 0) and drops them on the way out (``Result.x`` is (n, 3),
``Result.aux`` the (a, 3) rest), and :meth:`Model.energy` / :meth:`Model.gradient` of an
x alone minimise over them first. A scene without such a term has a = 0: nothing of
this runs.

Models are cached in :data:`MODELS`, an explicit bounded LRU keyed by the scene's
*content* (never by object identity): a scene equal in content to a cached one gets
the same model, and one that differs only in continuous values (a drag target moved,
a material constant, a pin rotated within its triangles) gets a copy of the cached
model with new element parameters (:meth:`Model.with_params`), which reuses the
sparsity pattern, the kernels and the linear solvers' symbolic analysis.
"""

from __future__ import annotations

import dataclasses
import hashlib
import threading
from collections import OrderedDict

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import elements
from .assembly import Assembler, ElementSet
from .contact_geometry import intersecting_triangle_pairs
from .elements import spring
from .elements.contact import ContactSolver
from .newton import Result, _int_option, check_options, new_factorizers, newton
from .settle import COINCIDENT_DEGREES
from .values import as_state

__all__ = ["Model", "compile_scene", "check_closing", "ModelCache", "MODELS", "structure_key"]


def _digest(h, *items) -> None:
    for a in items:
        if isinstance(a, np.ndarray):
            a = np.ascontiguousarray(a)
            h.update(f"{a.dtype}{a.shape}".encode())
            h.update(a.tobytes())
        else:
            h.update(repr(a).encode())
            h.update(b"\0")


def _stencils(scene) -> list[tuple[elements.Term, np.ndarray]]:
    out = []
    for t in elements.TERMS:
        idx = t.stencil(scene)
        if idx is not None and len(idx):
            out.append((t, np.asarray(idx, dtype=np.int64)))
    return out


def structure_key(scene, stencils=None) -> bytes:
    """Digest of what fixes a model's pattern and kernels: node count, every used term's
    stencils, the fixed mask and the contact configuration."""
    h = hashlib.blake2b(digest_size=20)
    _digest(h, scene.sheet.n_nodes, scene.sheet.triangles, scene.fixed_mask)
    for t, idx in _stencils(scene) if stencils is None else stencils:
        _digest(h, t.name, t.energy, idx)
        if t.scalars is not None:
            _digest(h, np.asarray(t.scalars(scene), dtype=np.int64))
    _digest(h, scene.ground, scene.self_contact)
    return h.digest()


#: how many times a closing with self-contact (:meth:`Model.close_free_first`) that ends
#: at a saddle is moved off it along its unstable mode and solved again
SADDLE_ESCAPES = 2
#: the closing in order (:meth:`Model._seams_in_order`'s last resort) stops after this
#: many times the contact-free closing's iterations (at least 100): a cube's net needs
#: 264 after a closing of 258; the animal head's, before the mend reached its overlap
#: band, ran 2,738 without converging (benchmarks/RESULTS.md, 2026-12-25 (fourth))
ORDER_CLOSING_BUDGET = 2
#: ... and its shape is kept where the contact phase from it ends within this many times
#: the energy of the contact-free solve in order: a cube's net 1.2x (E 0.000699 against
#: 0.000587); a three-pin tube with a pin moved 0.2 off its seam's line was crumpled,
#: 4.6x (E 3.35 against 0.72; from its crossing closing 0.30: tests/test_sweep.py's
#: variant, tests/test_contact_solve.py)
ORDER_ENERGY = 2.0

#: scene fields that hold values a model depends on (beyond the design parameters)
VALUE_FIELDS = (
    "material",
    "pins",
    "drags",
    "loads",
    "creases",
    "fixed",
    "extras",
    "moments",
)


def _values_key(scene, params: dict) -> bytes:
    h = hashlib.blake2b(digest_size=20)
    for k in sorted(params):
        _digest(h, k, np.asarray(params[k], dtype=np.float64))
    for f in VALUE_FIELDS:
        _digest(h, f, getattr(scene, f))
    return h.digest()


class _Shared:
    """What models of one structure share: linear-solver factorizers and their lock, and
    the latest solve's auxiliary unknowns (a warm start valid for every model of the
    structure: :meth:`Model.full_state` uses it only where x is that solve's result)."""

    def __init__(self):
        self.lock = threading.RLock()  # a factorisation must not serve two solves at once
        self.factorizers: dict[str, dict] = {}
        self.warm = None  # (x (n, 3), aux (a, 3)) of the latest solve

    def factorizers_for(self, linear_solver: str) -> dict:
        f = self.factorizers.get(linear_solver)
        if f is None:
            f = self.factorizers[linear_solver] = new_factorizers(linear_solver)
        return f


def check_closing(*, stages: int = 5, restarts: int = 0) -> None:
    """Raise ``ValueError`` naming a bad closing option of :meth:`Model.solve` (its own,
    not Newton's: :func:`~shelljax.newton.check_options`)."""
    _int_option(stages, "stages", 1)
    _int_option(restarts, "restarts", 0)


class Model:
    """A scene's simulated model (see the module docstring). Build with :meth:`Scene.compile`.

    Attributes:
        scene: the scene it simulates.
        params: its design parameters (:meth:`Scene.default_params`), NumPy arrays.
        sets: the element sets of its static terms.
        assembler: their :class:`~shelljax.assembly.Assembler` (pattern, kernels,
            fixed-node elimination).
        contact: the :class:`~shelljax.elements.contact.ContactSolver` when the scene
            has a ground or self-contact, else None (nothing of contact runs).
        last_result: the :class:`~shelljax.newton.Result` of the latest solve on it.
    """

    def __init__(self, scene, params: dict | None = None, *, _base: Model | None = None):
        self.scene = scene
        self.params = scene.default_params() if params is None else params
        self.last_result: Result | None = None
        self._step_cache = None
        self._problems: OrderedDict = OrderedDict()
        self._aux_asm = None
        self._free_model: Model | None = None  # the contact-free model (close_free_first)
        if _base is None:
            self.structure = structure_key(scene)
            self.sets = scene.element_sets(self.params)
            self.n_aux = elements.aux_nodes(scene)
            fixed = np.concatenate([scene.fixed_mask, np.zeros(self.n_aux, bool)])
            self.assembler = Assembler(self.n_nodes + self.n_aux, self.sets, fixed=fixed)
            self._shared = _Shared()
        else:
            self.n_aux = _base.n_aux
            self.structure = _base.structure
            self._shared = _base._shared
            asm = _base.assembler
            changed = {
                k
                for k, v in self.params.items()
                if k not in _base.params or not np.array_equal(v, _base.params[k])
            }
            sets = []
            for es in _base.sets:
                term = next(t for t in elements.TERMS if t.name == es.name)
                if changed & set(term.reads) or any(
                    getattr(scene, f) != getattr(_base.scene, f) for f in term.fields
                ):
                    new = term.build(scene, self.params, np)
                    asm = asm.with_params(es.name, new.params)
                    sets.append(new)
                else:
                    sets.append(es)
            self.sets, self.assembler = sets, asm
        self.contact = ContactSolver(scene, self.assembler) if scene.has_contact else None
        # what Newton sees of the contact: the node rows of the state only
        self._contact = None
        if self.contact is not None:
            self._contact = _NodeRows(self.contact, self.n_nodes) if self.n_aux else self.contact
        self._fixed_nodes = np.array([n for n, _ in scene.fixed], dtype=np.int64)
        self._fixed_pos = np.array([p for _, p in scene.fixed], dtype=float).reshape(-1, 3)

    # ------------------------------------------------------------------ structure
    @property
    def _warm(self):
        return self._shared.warm

    @_warm.setter
    def _warm(self, value) -> None:
        self._shared.warm = value

    @property
    def n_nodes(self) -> int:
        return self.scene.sheet.n_nodes

    def with_params(self, params: dict) -> Model:
        """A model of the same scene with some design parameters replaced (NumPy values).

        Reuses the pattern, the kernels and the solvers' analysis; only the terms that
        read a changed parameter rebuild their element parameters.
        """
        defaults = self.params
        unknown = sorted(set(params) - set(defaults))
        if unknown:
            raise KeyError(f"unknown design parameters {unknown}; known: {sorted(defaults)}")
        P = dict(defaults)
        for k, v in params.items():
            v = np.asarray(v, dtype=np.float64)
            if v.shape != np.shape(defaults[k]):
                raise ValueError(
                    f"parameter {k!r} must have shape {np.shape(defaults[k])}, got {v.shape}"
                )
            if not np.all(np.isfinite(v)):
                raise ValueError(f"parameter {k!r} contains NaN or Inf")
            P[k] = v
        return Model(self.scene, P, _base=self)

    def _rebind(self, scene, params: dict) -> Model:
        """A model of ``scene`` (same structure as this one's) with its own values."""
        return Model(scene, params, _base=self)

    # ------------------------------------------------------------------ evaluation
    def full_state(self, x, aux=None) -> np.ndarray:
        """The assembler's state X (n + a, 3) for x (n, 3): x with the auxiliary unknowns.

        ``aux`` (a, 3) when given; else the latest solve's when x is its result, else 0
        (for ``"midedge_dof"``: the directors at the faces' average normals). Without
        auxiliary unknowns (a = 0): x itself.
        """
        x = np.asarray(x, dtype=np.float64)
        if not self.n_aux or len(x) == self.n_nodes + self.n_aux:
            return x
        x = as_state(x, self.n_nodes)
        if aux is None:
            w = self._warm
            aux = w[1] if w is not None and np.array_equal(w[0], x) else np.zeros((self.n_aux, 3))
        return np.concatenate([x, np.asarray(aux, dtype=np.float64).reshape(self.n_aux, 3)])

    def relaxed_state(self, x) -> np.ndarray:
        """X (n + a, 3): x (n, 3) with the auxiliary unknowns minimising the energy there.

        A Newton solve in them alone (every node held); x itself without them.
        """
        X = self.full_state(x)
        if not self.n_aux:
            return X
        if self._aux_asm is None:
            # same pattern and kernels, every node held: only the auxiliary rows are free
            fixed = np.concatenate([np.ones(self.n_nodes, bool), np.zeros(self.n_aux, bool)])
            self._aux_asm = Assembler(self.assembler.n_nodes, self.sets, fixed=fixed)
        res = newton(self._aux_asm, X, hessian="exact", gtol=1e-13, rtol=1e-12)
        return res.x

    def assembler_at(self, x) -> Assembler:
        """The assembler at state x (n, 3) or X (n + a, 3): the static terms plus the
        contact pairs active there."""
        if self.contact is None:
            return self.assembler
        x = as_state(np.asarray(x)[: self.n_nodes], self.n_nodes)
        return self.contact.assembler(x, release=False)

    def energy(self, x) -> float:
        """Total energy at x (n, 3), contact included (auxiliary unknowns minimised)."""
        X = self.relaxed_state(as_state(x, self.n_nodes))
        return self.assembler_at(X).energy(X)

    def gradient(self, x, eliminate: bool = False) -> np.ndarray:
        """(n, 3) gradient at x; fixed nodes' entries zeroed if ``eliminate``.

        With auxiliary unknowns: of the energy minimised over them (the envelope
        theorem: the partial gradient at their minimiser).
        """
        X = self.relaxed_state(as_state(x, self.n_nodes))
        return self.assembler_at(X).energy_gradient(X, eliminate=eliminate)[1][: self.n_nodes]

    def hessian(self, x, mode: str = "exact", eliminate: bool = False):
        """(3n, 3n) ``scipy.sparse.csr_matrix`` Hessian at x.

        With auxiliary unknowns: of the energy minimised over them, the Schur complement
        ``Hxx - Hxa Haa⁻¹ Hax`` of the full Hessian (dense in the coupled nodes: meant
        for small scenes and diagnostics; solvers use the sparse full system).
        """
        X = self.relaxed_state(as_state(x, self.n_nodes))
        H = self.assembler_at(X).hessian(X, mode, eliminate)
        if not self.n_aux:
            return H
        k = 3 * self.n_nodes
        H = H.tocsc()
        Haa = H[k:, k:]
        # unused components of the last auxiliary node are empty rows: a tiny shift
        shift = 1e-14 * max(float(abs(Haa.diagonal()).max()), 1e-300)
        lu = spla.splu((Haa + shift * sp.identity(Haa.shape[0])).tocsc())
        Hax = H[k:, :k].toarray()
        S = H[:k, :k].toarray() - H[:k, k:] @ lu.solve(Hax)
        return sp.csr_matrix(0.5 * (S + S.T))

    def initial_state(self) -> np.ndarray:
        """(n, 3) the scene's default start (:meth:`Scene.initial_state`)."""
        return self.scene.initial_state()

    def place_fixed(self, x) -> np.ndarray:
        """A copy of x (n, 3) with the fixed nodes at their positions."""
        x = as_state(x, self.n_nodes, "x0").copy()
        if len(self._fixed_nodes):
            x[self._fixed_nodes] = self._fixed_pos
        return x

    # ------------------------------------------------------------------ solvers
    def solve(
        self,
        x0=None,
        *,
        close: bool | None = None,
        stages: int = 5,
        stage_gtol: float = 1e-3,
        check: bool = True,
        free_first: bool = True,
        fold_first: bool = True,
        restarts: int = 0,
        **options,
    ) -> Result:
        """Static equilibrium from x0 (default :meth:`initial_state`); see :func:`newton`.

        Args:
            x0: (n, 3) start; fixed nodes are placed at their positions. With contact,
                every Newton step is bounded so that no iterate crosses a contact; x0
                must then be above a ground (``ValueError`` otherwise); pairs touching
                at x0 are held out of contact until apart, like a cut's lips.
            close: close pins and drags in stages (:meth:`close`), the way hands close
                paper. Default (None): when starting from the flat sheet (x0 None) and
                the scene has pins or drags. From the flat sheet a plain solve lets the
                pins pull glued points together at once and lands in whatever minimum
                its first steps reach (the tube: a self-crossing figure-eight at 2.6x
                the round tube's energy); closing reaches the natural shape.
            stages, stage_gtol: of :meth:`close`.
            free_first: when closing a scene with self-contact, close the contact-free
                scene first (its pins closing to the glue gap d̂) and settle with contact from its
                result when that is intersection-free (:meth:`close_free_first`;
                False: closed with contact throughout). Closed with contact throughout, strip
                ends that must pass each other on the way to their glued overlap stop on
                each other (the crown: 1780 iterations, energy 247, against 21 contact
                iterations after the contact-free closing).
            fold_first: when closing a scene with folds (creases with a rest angle),
                let the creases fold the sheet first, the pins and drags slack
                (:meth:`close`; False: the pins close from x0 at once).
            check: report on the result whether it is intersection-free
                (``Result.intersection_free``) and a stable minimum
                (``Result.min_eigenvalue``, ``Result.stable``); see :meth:`check`.
            restarts: when a closing (``close``) ends in a state that passes through itself
                or is not a stable minimum, close again from the start plus a smooth
                height field (:func:`~shelljax.settle.perturbed_start`, seeds 1, 2, …:
                another buckling direction), up to ``restarts`` times; the first
                intersection-free stable result is kept, else the lowest in energy. A
                closing path can be chaotic: the animal head's, from starts 1e-9 apart,
                reaches its shape (E 1.7211) from about half of them (11 of 21) and a
                self-crossing one (1.8-5.3) from the rest; with 2 restarts 7 of 10
                starts end intersection-free (benchmarks/RESULTS.md). The result's iterations,
                time and history (records with ``restart``: 0, 1, ...) are those of
                every try. Only converged closings are tried again (one stopped by the
                callback or ``max_iter`` is not). Off (0) by default: a design that
                cannot close intersection-free (the thesis' three-pin tube) would pay
                every try. With self-contact the tries are of the contact-free phase
                (:meth:`close_free_first`).
            options: of :func:`~shelljax.newton.newton`; ``max_iter`` bounds each stage.
        """
        check_closing(stages=stages, restarts=restarts)
        if close is None:
            close = x0 is None and bool(self.scene.pins or self.scene.drags)
        x = self.place_fixed(self.initial_state() if x0 is None else x0)
        if close:
            res = self._closed(x, restarts, stages=stages, stage_gtol=stage_gtol,
                               free_first=free_first, fold_first=fold_first,
                               **options)  # fmt: skip
        else:
            res = self._newton(self.assembler, self._contact, x, options)
        if check and res.status != "non_finite" and res.intersection_free is None:
            self.check(res)
        self.last_result = res
        return res

    def _closed(self, x, restarts: int, **options) -> Result:
        """:meth:`close` from x (n, 3), again from seeded perturbations of x while the
        result passes through itself or is unstable (``restarts`` tries at most). With
        self-contact (and ``free_first``) the restarts are of the contact-free phase
        (:meth:`close_free_first`): a try that crosses itself costs a contact-free
        closing, not the contact closing from flat that follows it."""
        if options.get("free_first", True) and self.scene.self_contact is not None:
            options.pop("free_first", None)
            return self.close_free_first(x, restarts=restarts, **options)
        res = self.close(x, **options)[0]
        if not restarts or not res.status.converged:
            return res  # (a try stopped by the callback or max_iter is not tried again)
        from .settle import perturbed_start

        tries, good = [res], []
        while res.status.converged:
            self.check(res)
            # (a crossing along glued seams only is left to the result's flag: the contact
            # phase that follows a contact-free closing starts from it either way)
            good.append(res.stable and (res.intersection_free or res.seams_cross))
            if good[-1] or len(tries) > restarts:
                break
            k = len(tries)
            start = perturbed_start(self.scene, k, base=x)  # a bowl, cylinder or saddle
            res = self.close(start, **options)[0]
            tries.append(res)
        done = [r for r in tries if r.status.converged]
        ok = [r for r, g in zip(tries, good, strict=False) if g]  # (a last try unconverged)
        best = ok[0] if ok else min(done, key=lambda r: r.energy)
        if len(tries) > 1:
            best.history = [{**rec, "restart": k} for k, r in enumerate(tries) for rec in r.history]
            best.iterations = sum(r.iterations for r in tries)
            best.time = sum(r.time for r in tries)
        return best

    def close(
        self,
        x0,
        *,
        stages: int = 5,
        stage_gtol: float = 1e-3,
        free_first: bool = True,
        fold_first: bool = True,
        **options,
    ) -> tuple[Result, list[Result]]:
        """Solve closing the pins (and drags) in ``stages`` solves.

        Stage k gives every pin spring the rest length ``s·gap(x0) + (1 - s)·rest`` (rest:
        the scene's, 0 or d̂ with self-contact) and every drag the
        target ``goal + s·(start - goal)``, ``s = 1 - k/stages``, and starts from the
        previous stage's shape; stages before the last stop at ``|g| <= stage_gtol``.
        The last stage (s = 0) is the scene itself; a callback that returns True stops
        the solve, later stages included. Unless given, ``switch_patience`` is
        30 in the stages (see :func:`~shelljax.newton.newton`). Measured from the flat sheet
        (``benchmarks/RESULTS.md``): the tube round (0.1385, the cylinder start's
        energy) instead of the figure-eight (0.365), the animal head 1.721 instead of
        1.742, a tube glued along its short edges 0.068 instead of 0.184 (self-crossing);
        the boat, the crown and a cone reach the same minimum either way.

        A scene with folds (creases with a rest angle, e.g. :meth:`Scene.fold_line`) is
        folded first: a stage with the pins and drags slack (stiffness 0) lets the
        creases fold the sheet from x0, and the pins close from that shape (its records
        have ``stage`` -1; ``fold_first`` False leaves it out). Without it a net's pins,
        far stiffer than its creases, pull the glued points straight together and
        crumple the sheet (a cube's net).

        With self-contact and ``free_first`` the scene is closed by
        :meth:`close_free_first` instead (contact-free, then contact).

        Returns:
            (the final result, with the iterations and history of every stage; every
            stage's own result: with ``free_first`` and self-contact, the final result
            alone).
        """
        check_closing(stages=stages)
        if free_first and self.scene.self_contact is not None:
            res = self.close_free_first(
                x0, stages=stages, stage_gtol=stage_gtol, fold_first=fold_first, **options
            )
            return res, [res]
        x = self.place_fixed(x0)
        P = self.params
        pins = next((s for s in self.sets if s.name == "pin"), None)
        drags = next((s for s in self.sets if s.name == "drag"), None)
        # each stage starts near its equilibrium, where exact steps pay: after 30 capped
        # Gauss-Newton iterations try them (a sheared tube pin crawled past 200 otherwise)
        if stages > 1:
            options = {"switch_patience": 30, **options}
        options = dict(options)
        user_cb = options.pop("callback", None)
        done = [0]  # iterations of the earlier stages: the callback counts on across stages
        stopped = [False]  # a callback that stops the solve stops the later stages too

        def callback(it, xk, rec, stage):
            stopped[0] = bool(user_cb(done[0] + it, xk, {**rec, "stage": stage}))
            return stopped[0]

        def staged(k: int, last: bool = False) -> dict:
            """Newton options of stage k (records' ``stage``): the scene's own tolerance
            for the last, ``stage_gtol`` before it."""
            opts = dict(options) if last else dict(options, gtol=stage_gtol, rtol=0.0)
            if user_cb is not None:
                opts["callback"] = lambda it, xk, rec: callback(it, xk, rec, k)
            return opts

        results: list[Result] = []
        labels: list[int] = []
        folds = any(c.rest_angle for c in self.scene.creases)
        if fold_first and folds and (pins is not None or drags is not None):
            # fold first, then glue (as hands make a net): the creases fold the sheet with
            # the pins and drags slack; closed from flat at once, pins 100 000x stiffer
            # than the creases pull the glued points straight together and crumple the
            # sheet instead (a cube's net: E 25, not converged after 511 iterations;
            # folded first, a cube, E 0.0015, benchmarks/RESULTS.md)
            slack = {"kp": 0.0} if pins is not None else {}
            if drags is not None:
                slack["kd"] = 0.0
            m = self.with_params(slack)
            r = m._newton(m.assembler, m._contact, x, staged(-1))
            done[0] += r.iterations
            results.append(r)
            labels.append(-1)
            if r.status == "non_finite" or stopped[0]:
                return _joined(results, labels=labels), results
            x = r.x
        gap = np.zeros(0)
        if pins is not None:
            d = np.einsum("ek,ekc->ec", np.asarray(pins.params["w"]), x[pins.idx])
            gap = np.linalg.norm(d, axis=1)
            rest = np.asarray(P["pin_rest"])  # the scene's own (0, or d̂ with self-contact)
        if drags is not None:
            start = np.einsum("ek,ekc->ec", np.asarray(drags.params["w"]), x[drags.idx])
            goal = np.asarray(P["drag_targets"])
        if pins is None and drags is None:
            stages = 1
        for k in range(1, stages + 1):
            s = 1.0 - k / stages
            change = {}
            if pins is not None:
                change["pin_rest"] = s * gap + (1.0 - s) * rest
            if drags is not None:
                change["drag_targets"] = goal + s * (start - goal)
            m = self.with_params(change) if s > 0 else self
            r = m._newton(m.assembler, m._contact, x, staged(k - 1, last=k == stages))
            done[0] += r.iterations
            results.append(r)
            labels.append(k - 1)
            if r.status == "non_finite" or stopped[0]:
                break
            x = r.x
        return _joined(results, labels=labels), results

    def close_free_first(
        self,
        x0,
        *,
        stages: int = 5,
        stage_gtol: float = 1e-3,
        restarts: int = 0,
        fold_first: bool = True,
        **options,
    ) -> Result:
        """With self-contact: close the contact-free scene, then settle with contact.

        Phase 1 is :meth:`close` on ``scene.with_self_contact(False)`` (the thesis' model,
        its pins closing to the glue gap d̂ at which this model rests them, not to 0: the
        glued layers meet from the side they come from, d̂ apart; a ground, if any, kept);
        phase 2 is Newton on this model (the barrier on) from phase 1's shape when that shape is free of
        transversal crossings (the pairs it leaves touching held until apart), else
        :meth:`close` with contact from x0. The result is an equilibrium of this model either way; its iterations and
        history are those of both phases (records have ``phase``: 0 contact-free, 1 with
        contact; phase-1 records with a ``stage`` are the fallback's closing) and the
        callback counts on across both (a callback that stops phase 1 ends the solve
        there). ``restarts``: phase 1 is closed again from perturbed starts while it
        crosses itself or is unstable (:meth:`solve`'s option; records have ``restart``),
        the contact closing from x0 only when every try crosses. A result at a saddle
        is moved off it along its unstable mode and solved on (:data:`SADDLE_ESCAPES`
        times at most); the result's checks (:meth:`check`) are made here then, also
        for ``solve(check=False)``. Measured (docs/contact.md, 2026-12-24): tube
        76 + 11 iterations, crown 210 + 9, boat 139 + 12, animal head 982 + 8 (three of
        its four tries crossed; closed to 0: 67 + 13, 249 + 22, 143 + 28, 384 + 23).

        Where phase 1's glued layers cross (an X at each seam's glue line), each seam is
        put in one order before phase 2 (:meth:`_seams_in_order`; records with
        ``order``, in phase 0): since 2026-12-25 every packaged design settles
        intersection-free (the tube 93 + 12 iterations, the crown 233 + 8, the boat
        245 + 22, the animal head 1047 + 88, a cube's net 522 + 11); where that cannot
        be done phase 2 starts from phase 1's shape as before.
        """
        from .settle import self_intersections

        check_closing(stages=stages, restarts=restarts)
        if self.scene.self_contact is None:
            return self._closed(
                x0, restarts, stages=stages, stage_gtol=stage_gtol, fold_first=fold_first, **options
            )
        x0 = self.place_fixed(x0)
        if self._free_model is None:
            # kept: compiling a new scene object locates its pins anew (the tube: ~70 ms)
            free = self.scene.with_self_contact(False).compile()
            if "pin_rest" in free.params:
                # its pins close to the glue gap this model rests them at (d̂), not to 0:
                # the layers then meet from the side they came from, d̂ apart, and the
                # contact phase starts near its minimum instead of pushing coincident
                # layers apart (boat 28 → 12 contact iterations, lower energies)
                free = free.with_params({"pin_rest": self.params["pin_rest"]})
            self._free_model = free
        free = self._free_model
        user_cb = options.pop("callback", None)
        opts1 = dict(options)
        stopped = [False]
        if user_cb is not None:

            def cb1(it, xk, rec):
                stopped[0] = bool(user_cb(it, xk, {**rec, "phase": 0}))
                return stopped[0]

            opts1["callback"] = cb1
        r1 = free._closed(
            x0, restarts, stages=stages, stage_gtol=stage_gtol, fold_first=fold_first, **opts1
        )
        if stopped[0]:  # the callback stopped the solve: no contact phase
            r1.history = [{**rec, "phase": 0} for rec in r1.history]
            return r1
        ok = r1.status != "non_finite"
        closed, bound = r1, None  # the closing itself; an energy bound on the ordered start
        if ok:
            closing = dict(stages=stages, stage_gtol=stage_gtol, fold_first=fold_first)
            ordered, bound = self._seams_in_order(
                free, r1, options, opts1.get("callback"), x0=x0, closing=closing
            )
            if ordered is not None:
                r1 = ordered
            if stopped[0]:  # stopped while putting the seams in order: no contact phase
                r1.history = [{**rec, "phase": 0} for rec in r1.history]
                return r1

        def startable(r) -> bool:
            """Whether the contact phase may start from r's state."""
            # (crossings of glued layers are left out here: the contact phase holds their
            # touching pairs until apart, and the result check reports them)
            crossing = self_intersections(
                free.scene, r.x, glued="seams", min_angle=COINCIDENT_DEGREES
            )
            if len(crossing):
                return False
            try:
                self.contact.check(r.x)  # layers on each other: held until apart
            except ValueError:
                return False
            return True

        ok = ok and startable(r1)

        def counted_on(done: int) -> dict:
            """Newton options whose callback counts on after ``done`` iterations."""
            if user_cb is None:
                return dict(options)

            def cb(it, xk, rec):
                return user_cb(done + it, xk, {**rec, "phase": 1})

            return {**options, "callback": cb}

        opts2 = counted_on(r1.iterations)
        if ok:
            r2 = self._newton(self.assembler, self._contact, r1.x, opts2, aux=r1.aux)
            if bound is not None and r2.status.converged and not r2.energy <= bound:
                # the closing in order crumpled the design (a tab pulled across the sheet
                # far from where the contact-free closing put it): its contact phase
                # counted as one more ordering try, the contact phase from the closing
                tried = dataclasses.replace(r2, history=[{**h, "phase": 0} for h in r2.history])
                last = max(h["order"] for h in r1.history if "order" in h)
                here = dataclasses.replace(closed, history=[], iterations=0, time=0.0)
                r1 = _joined([r1, tried, here], key="order", labels=[None, last + 1, None])
                ok = startable(r1)
                opts2 = counted_on(r1.iterations)
                if ok:
                    r2 = self._newton(self.assembler, self._contact, r1.x, opts2, aux=r1.aux)
        if not ok:  # it passed through itself (or touches): close with contact from x0 instead
            r2 = self.close(
                x0, stages=stages, stage_gtol=stage_gtol, free_first=False, fold_first=fold_first,
                **opts2,
            )[0]  # fmt: skip
        r2 = _joined([r1, r2], key="phase", labels=[0, 1])
        for escape in range(SADDLE_ESCAPES + 1):
            # a saddle (a sheet pressed in its own plane from an exactly flat start: the
            # closing never leaves the plane) is left along its unstable mode; the result
            # check this needs is the one solve reports (made here once)
            if not r2.status.converged:
                break
            st = self._check(r2)
            if st.stable or escape == SADDLE_ESCAPES:
                break
            x = self._off_saddle(r2.x, st.mode)
            r3 = self._newton(
                self.assembler, self._contact, x, counted_on(r2.iterations), aux=r2.aux
            )
            r2 = _joined([r2, r3], key="phase", labels=[None, 1])
        return r2

    def _seams_in_order(
        self,
        free: Model,
        r1: Result,
        options: dict,
        callback=None,
        *,
        x0: np.ndarray | None = None,
        closing: dict | None = None,
    ) -> tuple[Result | None, float | None]:
        """(The contact-free closing ``r1`` (of ``free``) with each glued seam's layers in
        one order and apart, for the contact phase to start from, or None where glued
        layers cross nowhere; a bound on the energy of the contact phase from it, or
        None). Where it cannot be done, r1's state with the solves' history (the
        contact phase then starts from the closing, as before).

        Closed contact-free, a seam's two layers meet in an X at the glue line (each
        free end goes straight, outside the other's curved body), which contact then
        holds. Here each seam gets a side: the a-layer above or below the b-layer
        (where its layers cross, the side of lower energy, both solved; else the side
        its pins are on), the pins hold their corners d̂ over the other layer on that
        side (``pin_offset``) and the free model is solved from r1; what still crosses
        (free flaps' corners) is moved apart (:func:`~shelljax.settle.untangle_seams`).

        Where that mend cannot finish (flaps that meet another seam's flap at a corner: a
        cube's net), the pins with those sides close from ``x0``
        with contact on (:meth:`close` with ``closing``'s stages, its fold stage
        included): each layer arrives on its side, and the contact phase starts from
        that intersection-free shape, which is kept where it ends within
        :data:`ORDER_ENERGY` times the energy of the contact-free solve in order (the bound
        returned; else the closing crumpled the design, and the contact phase starts
        from r1, see :meth:`close_free_first`).
        """
        from .elements.pin import corner_heights
        from .pins import glued_regions, glued_seams
        from .settle import untangle_seams

        es = next((s for s in self.sets if s.name == "pin"), None)
        gap = float(np.max(self.params["pin_rest"])) if es is not None else 0.0
        T = np.asarray(self.scene.sheet.triangles)
        if not gap > 0 or not len(crossing := intersecting_triangle_pairs(r1.x, T)):
            return None, None
        label, rev = glued_seams(self.scene.sheet, self.scene.pins)
        h, aligned = corner_heights(es, r1.x)
        conv = np.repeat(np.where(rev, -1.0, 1.0), 3) * np.where(np.repeat(rev, 3), aligned, 1.0)
        corners = np.repeat(label, 3)
        regions = glued_regions(self.scene.sheet, self.scene.pins)
        crossed = set()
        for i, (na, nb) in enumerate(regions):
            t, u = crossing.T
            if np.any((na[t] & nb[u]) | (nb[t] & na[u])):
                crossed.add(int(label[i]))
        if not crossed:  # (crossings of unglued layers only: nothing to put in order)
            return None, None
        results, seen, stopped = [r1], {}, [False]

        def ordered(model: Model, sides: np.ndarray) -> tuple[Model, dict]:
            """``model`` with the pins' corners held d̂ over the other layer on their
            ``sides`` (±1; 0: the pin as it is), and Newton options whose records have
            ``order`` (0, 1, …) and whose callback counts on."""
            on = sides != 0
            m = model.with_params({
                "pin_rest": np.where(on, 0.0, gap), "pin_offset": sides * gap
            })  # fmt: skip
            opts = dict(options)
            if callback is not None:
                done, k = sum(r.iterations for r in results), len(results) - 1

                def cb(it, xk, rec):
                    stopped[0] = bool(callback(done + it, xk, {**rec, "order": k}))
                    return stopped[0]

                opts["callback"] = cb
            return m, opts

        def solved(sides: np.ndarray) -> Result:
            """The free model from r1 with the pins on their ``sides`` (see ordered)."""
            if sides.tobytes() in seen:  # (a seam's better order is the whole answer)
                return seen[sides.tobytes()]
            m, opts = ordered(free, sides)
            r = m._newton(m.assembler, m._contact, r1.x, opts)  # (a ground, if any)
            results.append(r)
            seen[sides.tobytes()] = r
            return r

        def closed_in_order(sides: np.ndarray) -> Result | None:
            """This model (contact on) closed from x0 with the pins on their ``sides``,
            or None where that does not end converged and intersection-free within
            :data:`ORDER_CLOSING_BUDGET` times the contact-free closing's iterations."""
            if x0 is None:
                return None
            m, opts = ordered(self, sides)
            budget = ORDER_CLOSING_BUDGET * max(r1.iterations, 100)
            inner = opts.get("callback")

            def bounded(it, xk, rec):  # (the user's stop, or the budget spent)
                return (inner is not None and bool(inner(it, xk, rec))) or it >= budget

            opts["callback"] = bounded
            r = m.close(x0, free_first=False, **(closing or {}), **opts)[0]
            results.append(r)
            if stopped[0] or not r.status.converged or len(intersecting_triangle_pairs(r.x, T)):
                return None
            return r

        def joined() -> Result:
            return _joined(results, key="order", labels=[None, *range(len(results) - 1)])

        def as_was() -> Result:
            """r1's state with the history, iterations and time of the solves tried: the
            contact phase starts from the closing, and the callback's count goes on."""
            results.append(dataclasses.replace(r1, history=[], iterations=0, time=0.0))
            return _joined(results, key="order", labels=[None, *range(len(results) - 2), None])

        sides = np.zeros(len(h))
        for g in np.unique(label):
            on = corners == g
            if int(g) in crossed:  # the order of lower energy
                tried = {}
                for sg in (1.0, -1.0):
                    tried[sg] = solved(np.where(on, sg * conv, 0.0))
                    if stopped[0]:
                        return joined(), None
                ok = {sg: r.energy for sg, r in tried.items() if r.status.converged}
                if not ok:
                    return as_was(), None
                sides[on] = min(ok, key=ok.get) * conv[on]
            else:  # the side its corners are on
                sides[on] = (1.0 if np.sum(conv[on] * h[on]) >= 0 else -1.0) * conv[on]
        r = solved(sides)
        if stopped[0]:
            return joined(), None
        if not r.status.converged:
            return as_was(), None
        # (the chosen solve last, whose state the contact phase takes)
        results[:] = [q for q in results if q is not r] + [r]
        x = untangle_seams(self.scene, r.x, sides, 0.5 * gap)
        if x is not None:
            try:
                self.contact.check(x)  # (moved through a ground)
            except ValueError:
                x = None
        if x is None:
            rc = closed_in_order(sides)
            if stopped[0]:
                return joined(), None
            return (as_was(), None) if rc is None else (joined(), ORDER_ENERGY * r.energy)
        out = joined()
        out.x = x
        return out, None

    def ramp_moments(
        self, x0=None, *, steps: int = 8, check: bool = True, **options
    ) -> tuple[Result, list[Result]]:
        """Solve with the moment loads ramped up in ``steps`` stages, for large rotations.

        Stage k applies ``k/steps`` of every moment and starts from the previous stage's
        shape; before each stage every moment element's reference angle moves to its
        current rotation, so the end may turn through any number of half turns (one
        stage must turn it less than half a turn: :mod:`.elements.moment`). Without
        moments this is :meth:`solve`. The result's energy is on the last stage's branch
        of the moment potential (it differs from :meth:`energy` by multiples of
        ``2π·magnitude`` once the end has turned past half a turn).

        Args:
            x0: (n, 3) start (default :meth:`initial_state`).
            steps: number of stages (>= 1).
            check: as in :meth:`solve`.
            options: of :func:`~shelljax.newton.newton`, for every stage
                (``switch_patience`` is 3 unless given).
        Returns:
            (the final result, with the iterations and history of every stage; every
            stage's own result).
        """
        from .elements.base import lift
        from .elements.moment import angle

        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
            raise ValueError(f"steps must be an integer >= 1, got {steps!r}")
        x = self.place_fixed(self.initial_state() if x0 is None else x0)
        if not any(s.name == "moment" for s in self.sets):
            res = self.solve(x, close=False, check=check, **options)
            return res, [res]
        full = np.asarray(self.params["moment_magnitudes"])
        ref = np.asarray(self.params["moment_reference"])
        # large rotations: Gauss-Newton steps (no geometric stiffness) crawl; try the
        # exact Hessian early (the roll-up of a strip: 50 instead of 60 iterations a stage)
        options = {"switch_patience": 3, **options}
        results: list[Result] = []
        for k in range(1, steps + 1):
            m = self.with_params({"moment_magnitudes": full * k / steps, "moment_reference": ref})
            r = m._newton(m.assembler, m._contact, x, dict(options))
            results.append(r)
            if r.status == "non_finite":
                break
            x = r.x
            ms = next(s for s in m.sets if s.name == "moment")
            ref = lift(angle, (0, 0), x[ms.idx], ms.params)  # the end's unwrapped rotation
        final = _joined(results)
        if check and final.status != "non_finite":
            m.check(final)
        self.last_result = final
        return final, results

    def check(self, res: Result) -> Result:
        """Fill in ``res.intersection_free`` (and ``seams_cross``), ``res.min_eigenvalue``
        and ``res.stable``.

        Intersections: an independent triangle–triangle test on the state (not the
        contact barrier's bookkeeping); glued layers at a pin's handles, which the
        contact-free model's springs pull onto each other, are not counted where they
        cross at round-off level only (:data:`~shelljax.settle.GLUED_ROUNDOFF`), and
        without self-contact neither are layers lying on each other (planes less than 2°
        apart). Until 2026-12-18 this was 30°, which let a tab glued at three points
        pass while its layers crossed at 15-38° between them (1-3 mm deep); until
        2026-12-25 every crossing around the pins was left out, which passed the
        designs' glued seams crossing 0.5-3 d̂ deep. Stability: the smallest
        eigenvalue of the exact Hessian on the free degrees of freedom with the exact
        rigid zero modes removed (:func:`shelljax.settle.stability`), relative to the
        Hessian's scale; ``stable`` unless it is below ``-1e-9``.
        """
        self._check(res)
        return res

    def _check(self, res: Result):
        """:meth:`check`, returning the :class:`~shelljax.settle.Stability` found."""
        from .settle import checked_crossings

        # without self-contact glued layers coincide (cross at round-off level): only
        # crossings of planes more than 2° apart count there
        angle = 0.0 if self.scene.self_contact is not None else COINCIDENT_DEGREES
        counted, outside = checked_crossings(self.scene, res.x, angle)
        res.intersection_free = not len(counted)
        res.seams_cross = bool(len(counted)) and not len(outside)
        st = self._stability(res.x, res.aux)
        res.min_eigenvalue = st.min_eigenvalue / st.scale
        res.stable = st.stable
        return st

    def _stability(self, x, aux=None):
        """:func:`shelljax.settle.stability` of this model at x (n, 3) (its auxiliary
        unknowns ``aux`` added)."""
        from .settle import stability

        X = self.full_state(x, aux)
        fixed = np.asarray(self.assembler.fixed, bool)
        return stability(self.assembler_at(X), X, fixed, aux=self.n_aux)

    def _off_saddle(self, x, mode) -> np.ndarray:
        """x (n, 3) moved along a saddle's unstable mode (n, 3) by a tenth of the mean
        rest edge at the node moving most (less where contact bounds the step)."""
        v = np.asarray(mode, float)[: len(x)]
        v = v * (0.1 * self.scene.rest_edge_length / max(float(np.abs(v).max()), 1e-300))
        alpha = 1.0 if self.contact is None else self.contact.step_limit(x, v)
        return x + alpha * v

    def _newton(self, asm, contact, x, options, aux=None) -> Result:
        """Newton on ``asm`` from x (n, 3) (auxiliary unknowns added: :meth:`full_state`,
        or ``aux``); the result's x is (n, 3), its ``aux`` the rest (kept as the next warm
        start). With self-contact the exact Hessian is made positive definite
        (``definite``, unless given): its saddles, a node resting on another layer's
        edge, are then not where Newton stops."""
        opts = {"definite": self.scene.self_contact is not None, **options}
        check_options(**opts)
        facs = self._shared.factorizers_for(opts.get("linear_solver", "auto"))
        n = self.n_nodes
        if self.n_aux:
            x = self.full_state(x, aux)
            cb = opts.get("callback")
            if cb is not None:
                opts["callback"] = lambda it, xk, rec: cb(it, xk[:n], rec)
        with self._shared.lock:
            res = newton(asm, x, contact=contact, factorizers=facs, **opts)
        if self.n_aux:
            res.x, res.aux = res.x[:n], res.x[n:]
            self._warm = (res.x.copy(), res.aux.copy())
        return res

    def step_limit(self, X, D) -> float:
        """The contact step bound (1.0 without contact) of a step D from X, either
        (n, 3) or with the auxiliary rows (n + a, 3)."""
        if self.contact is None:
            return 1.0
        n = self.n_nodes
        return self.contact.step_limit(np.asarray(X)[:n], np.asarray(D)[:n])

    def step(self, x, v, dt: float, **options) -> tuple[np.ndarray, np.ndarray, Result]:
        """One implicit-Euler step with lumped mass (density × nodal area).

        Minimises ``E(x') + 1/(2dt²) (x' - x̂)ᵀ M (x' - x̂)``, ``x̂ = x + dt v``, with
        Newton; returns ``(x', v' = (x' - x)/dt, result)``. With contact Newton starts
        from x (feasible) instead of x̂ and never steps through a contact.
        """
        if isinstance(dt, bool) or not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive finite number, got {dt!r}")
        n = self.n_nodes
        x = as_state(x, n)
        v = as_state(v, n, "v")
        xhat = x + dt * v
        mass = self.params["density"] * self.scene.rest_nodal_areas
        params = {"w": np.ones((n, 1)), "target": xhat, "k": mass / dt**2}
        if self._step_cache is None:
            # one inertia assembler per model (pattern built once); each step swaps targets
            inertia = ElementSet(
                "inertia", spring.energy, np.arange(n)[:, None], params, spring.residual
            )
            asm = Assembler(
                self.assembler.n_nodes, self.sets + [inertia], fixed=self.assembler.fixed
            )
            self._step_cache = asm
        else:
            asm = self._step_cache.with_params("inertia", params)
        # the auxiliary unknowns start from the current state's (x: the last step's result)
        aux = self.full_state(x)[n:] if self.n_aux else None
        if self.contact is not None:
            contact = self.contact.rebased(asm)  # its exclusions and lips
            if self.n_aux:
                contact = _NodeRows(contact, n)
            res = self._newton(asm, contact, self.place_fixed(x), options, aux)
        else:
            res = self._newton(asm, None, self.place_fixed(xhat), options, aux)
        self.last_result = res
        return res.x, (res.x - x) / dt, res


class _NodeRows:
    """A :class:`ContactSolver` seen through the node rows of a state (n + a, 3):
    contact knows nodes only; auxiliary rows neither touch nor bound a step."""

    def __init__(self, contact, n: int):
        self.inner, self.n = contact, n

    @property
    def n_pairs(self) -> int:
        return self.inner.n_pairs

    def assembler(self, x):
        return self.inner.assembler(np.asarray(x)[: self.n])

    def step_limit(self, x, d) -> float:
        return self.inner.step_limit(np.asarray(x)[: self.n], np.asarray(d)[: self.n])

    def check(self, x) -> None:
        self.inner.check(np.asarray(x)[: self.n])


def _joined(results: list[Result], key: str = "stage", labels=None) -> Result:
    """The last of consecutive results, with the iterations, history and time of all:
    the records of ``results[k]`` get ``key: labels[k]`` (default k; a label None leaves
    them as they are) and times counted on from the results before."""
    final = results[-1]
    if len(results) > 1:
        labels = range(len(results)) if labels is None else labels
        t = 0.0
        history = []
        for label, r in zip(labels, results, strict=True):
            tag = {} if label is None else {key: label}
            for rec in r.history:
                history.append({**rec, **tag, "time": rec["time"] + t})
            t += r.time
        final.history, final.time = history, t
        final.iterations = sum(r.iterations for r in results)
    return final


class ModelCache:
    """Bounded LRU of compiled models keyed by scene content (structure + values)."""

    def __init__(self, maxsize: int = 8):
        self.maxsize = maxsize
        self._models: OrderedDict[tuple[bytes, bytes], Model] = OrderedDict()
        self._lock = threading.Lock()
        self.builds = 0  # models built from scratch (pattern + kernels)
        self.rebinds = 0  # models derived from a cached one of the same structure

    def __len__(self) -> int:
        return len(self._models)

    def clear(self) -> None:
        with self._lock:
            self._models.clear()

    def get(self, scene) -> Model:
        stencils = _stencils(scene)
        skey = structure_key(scene, stencils)
        params = scene.default_params()
        vkey = _values_key(scene, params)
        with self._lock:
            m = self._models.get((skey, vkey))
            if m is not None:
                self._models.move_to_end((skey, vkey))
                return m
            base = next((b for (s, _), b in reversed(self._models.items()) if s == skey), None)
        if base is not None:
            m = base._rebind(scene, params)
            self.rebinds += 1
        else:
            m = Model(scene, params)
            self.builds += 1
        with self._lock:
            self._models[(skey, vkey)] = m
            while len(self._models) > self.maxsize:
                self._models.popitem(last=False)
        return m


#: the process's model cache (:meth:`Scene.compile` draws from it)
MODELS = ModelCache()


def compile_scene(scene) -> Model:
    """The compiled :class:`Model` of ``scene`` (from :data:`MODELS`)."""
    return MODELS.get(scene)
