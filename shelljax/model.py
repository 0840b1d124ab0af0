"""The compiled model of a scene: the one place where a scene's physics is built.

A :class:`~shelljax.scene.Scene` is an immutable design value. :meth:`Scene.compile`
(:func:`compile_scene`) turns it into a :class:`Model`: the element sets of every term
it uses (:data:`shelljax.elements.TERMS`), the assembler with its fixed sparsity
pattern and compiled kernels, the contact machinery (ground and self-contact, with
the step bound that keeps iterates feasible) and the fixed-node elimination. Every
entry point — :func:`~shelljax.newton.solve`, :func:`~shelljax.newton.step`,
:func:`~shelljax.adjoint.equilibrium`, the editor — simulates a scene through its
model, so none of them can forget a term.

Models are cached in :data:`MODELS`, an explicit bounded LRU keyed by the scene's
*content* (never by object identity): a scene equal in content to a cached one gets
the same model, and one that differs only in continuous values (a drag target moved,
a material constant, a pin rotated within its triangles) gets a copy of the cached
model with new element parameters (:meth:`Model.with_params`), which reuses the
sparsity pattern, the kernels and the linear solvers' symbolic analysis.
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict

import numpy as np

from . import elements
from .assembly import Assembler, ElementSet
from .elements import spring
from .elements.contact import ContactSolver
from .newton import Result, check_options, new_factorizers, newton
from .values import as_state

__all__ = ["Model", "compile_scene", "ModelCache", "MODELS", "structure_key"]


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
    _digest(h, scene.ground, scene.self_contact)
    return h.digest()


#: planes closer than this (degrees) are layers lying on each other in the result check
COINCIDENT_DEGREES = 2.0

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
    """What models of one structure share: linear-solver factorizers and their lock."""

    def __init__(self):
        self.lock = threading.RLock()  # a factorisation must not serve two solves at once
        self.factorizers: dict[str, dict] = {}

    def factorizers_for(self, linear_solver: str) -> dict:
        f = self.factorizers.get(linear_solver)
        if f is None:
            f = self.factorizers[linear_solver] = new_factorizers(linear_solver)
        return f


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
        if _base is None:
            self.structure = structure_key(scene)
            self.sets = scene.element_sets(self.params)
            self.assembler = Assembler(scene.sheet.n_nodes, self.sets, fixed=scene.fixed_mask)
            self._shared = _Shared()
        else:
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
        self._fixed_nodes = np.array([n for n, _ in scene.fixed], dtype=np.int64)
        self._fixed_pos = np.array([p for _, p in scene.fixed], dtype=float).reshape(-1, 3)

    # ------------------------------------------------------------------ structure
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
    def assembler_at(self, x) -> Assembler:
        """The assembler at state x (n, 3): the static terms plus the contact pairs active there."""
        if self.contact is None:
            return self.assembler
        return self.contact.assembler(as_state(x, self.n_nodes))

    def energy(self, x) -> float:
        """Total energy at x (n, 3), contact included."""
        x = as_state(x, self.n_nodes)
        return self.assembler_at(x).energy(x)

    def gradient(self, x, eliminate: bool = False) -> np.ndarray:
        """(n, 3) gradient at x; fixed nodes' entries zeroed if ``eliminate``."""
        x = as_state(x, self.n_nodes)
        return self.assembler_at(x).energy_gradient(x, eliminate=eliminate)[1]

    def hessian(self, x, mode: str = "exact", eliminate: bool = False):
        """(3n, 3n) ``scipy.sparse.csr_matrix`` Hessian at x."""
        x = as_state(x, self.n_nodes)
        return self.assembler_at(x).hessian(x, mode, eliminate)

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
        **options,
    ) -> Result:
        """Static equilibrium from x0 (default :meth:`initial_state`); see :func:`newton`.

        Args:
            x0: (n, 3) start; fixed nodes are placed at their positions. With contact,
                every Newton step is bounded so that no iterate crosses a contact; x0
                must then be strictly feasible (``ValueError`` otherwise).
            close: close pins and drags in stages (:meth:`close`), the way hands close
                paper. Default (None): when starting from the flat sheet (x0 None) and
                the scene has pins or drags. From the flat sheet a plain solve lets the
                pins pull glued points together at once and lands in whatever minimum
                its first steps reach (the tube: a self-crossing figure-eight at 2.6x
                the round tube's energy); closing reaches the natural shape.
            stages, stage_gtol: of :meth:`close`.
            check: report on the result whether it is intersection-free
                (``Result.intersection_free``) and a stable minimum
                (``Result.min_eigenvalue``, ``Result.stable``); see :meth:`check`.
            options: of :func:`~shelljax.newton.newton`; ``max_iter`` bounds each stage.
        """
        if close is None:
            close = x0 is None and bool(self.scene.pins or self.scene.drags)
        x = self.place_fixed(self.initial_state() if x0 is None else x0)
        if close:
            res = self.close(x, stages=stages, stage_gtol=stage_gtol, **options)[0]
        else:
            res = self._newton(self.assembler, self.contact, x, options)
        if check and res.status != "non_finite":
            self.check(res)
        self.last_result = res
        return res

    def close(
        self, x0, *, stages: int = 5, stage_gtol: float = 1e-3, **options
    ) -> tuple[Result, list[Result]]:
        """Solve closing the pins (and drags) in ``stages`` solves.

        Stage k gives every pin spring the rest length ``s·gap(x0) + (1 - s)·rest`` (rest:
        the scene's, 0 or d̂ with self-contact) and every drag the
        target ``goal + s·(start - goal)``, ``s = 1 - k/stages``, and starts from the
        previous stage's shape; stages before the last stop at ``|g| <= stage_gtol``.
        The last stage (s = 0) is the scene itself. Unless given, ``switch_patience`` is
        30 in the stages (see :func:`~shelljax.newton.newton`). Measured from the flat sheet
        (``benchmarks/RESULTS.md``): the tube round (0.1385, the cylinder start's
        energy) instead of the figure-eight (0.365), the animal head 1.721 instead of
        1.742, a tube glued along its short edges 0.068 instead of 0.184 (self-crossing);
        the boat, the crown and a cone reach the same minimum either way.

        Returns:
            (the final result, with the iterations and history of every stage; every
            stage's own result).
        """
        if isinstance(stages, bool) or not isinstance(stages, int) or stages < 1:
            raise ValueError(f"stages must be an integer >= 1, got {stages!r}")
        x = self.place_fixed(x0)
        P = self.params
        pins = next((s for s in self.sets if s.name == "pin"), None)
        drags = next((s for s in self.sets if s.name == "drag"), None)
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
        # each stage starts near its equilibrium, where exact steps pay: after 30 capped
        # Gauss-Newton iterations try them (a sheared tube pin crawled past 200 otherwise)
        if stages > 1:
            options = {"switch_patience": 30, **options}
        options = dict(options)
        user_cb = options.pop("callback", None)
        done = [0]  # iterations of the earlier stages: the callback counts on across stages

        def callback(it, xk, rec, stage):
            return user_cb(done[0] + it, xk, {**rec, "stage": stage})

        results: list[Result] = []
        for k in range(1, stages + 1):
            s = 1.0 - k / stages
            change = {}
            if pins is not None:
                change["pin_rest"] = s * gap + (1.0 - s) * rest
            if drags is not None:
                change["drag_targets"] = goal + s * (start - goal)
            m = self.with_params(change) if s > 0 else self
            opts = dict(options)
            if k < stages:
                opts.update(gtol=stage_gtol, rtol=0.0)
            if user_cb is not None:
                opts["callback"] = lambda it, xk, rec, k=k: callback(it, xk, rec, k - 1)
            r = m._newton(m.assembler, m.contact, x, opts)
            done[0] += r.iterations
            results.append(r)
            if r.status == "non_finite":
                break
            x = r.x
        return _joined(results), results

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
            r = m._newton(m.assembler, m.contact, x, dict(options))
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
        """Fill in ``res.intersection_free``, ``res.min_eigenvalue`` and ``res.stable``.

        Intersections: an independent triangle–triangle test on the state (not the
        contact barrier's bookkeeping); glued layers at a pin's handles, which its
        springs pull onto each other, are not counted, and without self-contact
        neither are layers lying on each other (planes less than 2° apart: glued layers
        coincide and cross at round-off level). Until 2026-12-18 this was 30°, which
        let a tab glued at three points pass while its layers crossed at 15-38° between
        them (1-3 mm deep). Stability: the smallest
        eigenvalue of the exact Hessian on the free degrees of freedom with the exact
        rigid zero modes removed (:func:`shelljax.settle.stability`), relative to the
        Hessian's scale; ``stable`` unless it is below ``-1e-9``.
        """
        from .settle import self_intersections, stability

        x = res.x
        # without self-contact glued layers coincide (cross at round-off level): every
        # crossing of planes more than 2° apart counts there
        angle = 0.0 if self.scene.self_contact is not None else COINCIDENT_DEGREES
        res.intersection_free = not len(self_intersections(self.scene, x, min_angle=angle))
        st = stability(self.assembler_at(x), x, self.scene.fixed_mask)
        res.min_eigenvalue = st.min_eigenvalue / st.scale
        res.stable = st.stable
        return res

    def _newton(self, asm, contact, x, options) -> Result:
        check_options(**options)
        opts = dict(options)
        facs = self._shared.factorizers_for(opts.get("linear_solver", "auto"))
        with self._shared.lock:
            return newton(asm, x, contact=contact, factorizers=facs, **opts)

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
            asm = Assembler(n, self.sets + [inertia], fixed=self.scene.fixed_mask)
            self._step_cache = asm
        else:
            asm = self._step_cache.with_params("inertia", params)
        if self.contact is not None:
            contact = ContactSolver(self.scene, asm)
            res = self._newton(asm, contact, self.place_fixed(x), options)
        else:
            res = self._newton(asm, None, self.place_fixed(xhat), options)
        self.last_result = res
        return res.x, (res.x - x) / dt, res


def _joined(results: list[Result]) -> Result:
    """The last of staged results, with the iterations, history and time of every stage."""
    final = results[-1]
    if len(results) > 1:
        t = 0.0
        history = []
        for k, r in enumerate(results):
            for rec in r.history:
                history.append({**rec, "stage": k, "time": rec["time"] + t})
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
