"""Scenes: immutable designs (sheet + cuts + pins + drags + loads + material + effects).

Every operation returns a new :class:`Scene`; keeping old scenes is undo. A scene
builds its element sets only for what it uses: no pins, no pin term; gravity only
when switched on.

The scene's continuous values live in a *design parameter* dict (see
:meth:`Scene.default_params`); :meth:`Scene.element_sets` maps such a dict to element
parameters with ``jax.numpy`` only, so the map can be differentiated (see
:mod:`shelljax.adjoint`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from functools import cached_property

import jax
import jax.numpy as jnp
import numpy as np

from . import pins as _pins
from .assembly import Assembler, ElementSet, capacity
from .elements import contact, gravity, hinge, load, membrane, midedge, pin, spring
from .mesh import MeshError, Sheet, SurfacePoint

__all__ = ["Material", "Scene", "Drag", "Load", "Crease", "Ground", "SelfContact", "SceneError"]

jax.config.update("jax_enable_x64", True)


class SceneError(ValueError):
    """An operation on a scene was refused; the scene is unchanged."""


BENDING_MODELS = ("hinge", "midedge")


@dataclass(frozen=True)
class Material:
    """Material constants (the thesis' values by default; units are the sheet's).

    lam, mu: Lamé parameters of the StVK membrane; kb: hinge bending stiffness;
    kp: pin spring stiffness; kd: drag spring stiffness; density: area density;
    g: gravity vector, used only when the scene turns gravity on.
    """

    lam: float = 0.5
    mu: float = 750.0
    kb: float = 0.0008
    kp: float = 100.0
    kd: float = 100.0
    density: float = 1.0
    g: tuple[float, float, float] = (0.0, 0.0, -9.81)

    def __post_init__(self):
        for name in ("lam", "mu", "kb", "kp", "kd", "density"):
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0:
                raise SceneError(f"material.{name} must be finite and >= 0, got {v}")
        g = tuple(float(v) for v in self.g)
        if len(g) != 3 or not all(np.isfinite(g)):
            raise SceneError(f"material.g must be 3 finite numbers, got {self.g}")
        object.__setattr__(self, "g", g)

    @classmethod
    def from_physical(cls, young, poisson, thickness, density, g=9.81, **kw) -> Material:
        """Material from SI constants; see :func:`shelljax.materials.from_physical`."""
        from .materials import from_physical

        return from_physical(young, poisson, thickness, density, g, **kw)

    @classmethod
    def paper_80gsm(cls, **kw) -> Material:
        """80 g/m² office paper; see :func:`shelljax.materials.paper_80gsm`."""
        from .materials import paper_80gsm

        return paper_80gsm(**kw)

    @classmethod
    def cardstock_250gsm(cls, **kw) -> Material:
        """250 g/m² card; see :func:`shelljax.materials.cardstock_250gsm`."""
        from .materials import cardstock_250gsm

        return cardstock_250gsm(**kw)


@dataclass(frozen=True)
class Drag:
    """Zero-length spring from a node (int) or a surface point to a 3D target.

    ``permanent`` marks the thesis' CTRL-drag (kept after release).
    """

    point: int | SurfacePoint
    target: tuple[float, float, float]
    permanent: bool = False


@dataclass(frozen=True)
class Load:
    """Constant force ``vector`` (3,) on each of ``nodes``."""

    nodes: tuple[int, ...]
    vector: tuple[float, float, float]


@dataclass(frozen=True)
class Crease:
    """Per-edge bending override: rest angle θ̄ (radians) and stiffness factor."""

    edge: tuple[int, int]
    rest_angle: float = 0.0
    stiffness: float = 1.0

    def __post_init__(self):
        if not (
            np.isfinite(self.rest_angle) and np.isfinite(self.stiffness) and self.stiffness >= 0
        ):
            raise SceneError("crease rest angle must be finite and stiffness >= 0")


def _finite(v, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise SceneError(f"{what} must be a number, got {v!r}")
    if not np.isfinite(v):
        raise SceneError(f"{what} must be finite, got {v}")
    return float(v)


def _positive(v, what: str) -> float:
    v = _finite(v, what)
    if not v > 0:
        raise SceneError(f"{what} must be finite and > 0, got {v}")
    return float(v)


@dataclass(frozen=True)
class Ground:
    """A table at z = ``height``: a log barrier per free node (:mod:`.elements.contact`).

    dhat: activation distance d̂ (sheet units); stiffness: κ, scaled per node by its
    rest area (a pressure scale; the resting gap under a load q per area is where
    κ|b'(d)| = q).
    """

    height: float = 0.0
    dhat: float = 0.01
    stiffness: float = 100.0

    def __post_init__(self):
        object.__setattr__(self, "height", _finite(self.height, "ground height"))
        object.__setattr__(self, "dhat", _positive(self.dhat, "ground dhat"))
        object.__setattr__(self, "stiffness", _positive(self.stiffness, "ground stiffness"))


@dataclass(frozen=True)
class SelfContact:
    """Point–triangle self-contact barrier (:mod:`.elements.contact`).

    dhat: activation distance d̂; stiffness: κ, scaled per pair by the node's rest area.
    """

    dhat: float = 0.01
    stiffness: float = 100.0

    def __post_init__(self):
        object.__setattr__(self, "dhat", _positive(self.dhat, "self-contact dhat"))
        object.__setattr__(self, "stiffness", _positive(self.stiffness, "self-contact stiffness"))


def _vec3(v, what: str) -> tuple[float, float, float]:
    a = np.asarray(v, dtype=float).ravel()
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise SceneError(f"{what} must be 3 finite numbers, got {v!r}")
    return tuple(float(t) for t in a)


@dataclass(frozen=True, eq=False)
class Scene:
    """An immutable design.

    Args:
        sheet: the current sheet (after cuts).
        material: material constants.
        pins, drags, loads, creases: the design's pins, drag springs, loads, creases.
        fixed: ((node, (x, y, z)), ...) nodes held fixed (hard constraints).
        gravity: whether gravity acts.
        template: how the original sheet was made (for scene files).
        cuts: the cut history (for scene files).
        bending: bending model, ``"hinge"`` (thesis) or ``"midedge"`` (convergent).
        ground: a table the sheet rests on (:class:`Ground`), or None.
        self_contact: self-contact barrier (:class:`SelfContact`), or None.
    """

    sheet: Sheet
    material: Material = field(default_factory=Material)
    pins: tuple[_pins.Pin, ...] = ()
    drags: tuple[Drag, ...] = ()
    loads: tuple[Load, ...] = ()
    creases: tuple[Crease, ...] = ()
    fixed: tuple[tuple[int, tuple[float, float, float]], ...] = ()
    gravity: bool = False
    template: dict | None = None
    cuts: tuple = ()
    bending: str = "hinge"
    ground: Ground | None = None
    self_contact: SelfContact | None = None

    # ------------------------------------------------------------------ constructors
    @classmethod
    def rectangle(
        cls,
        width: float = 2.1,
        height: float = 3.0,
        nx: int = 20,
        ny: int = 30,
        pattern: str = "regular",
        **kw,
    ) -> Scene:
        """A scene on a fresh rectangular sheet (A4, 20x30 cells by default)."""
        sheet = Sheet.rectangle(width, height, nx, ny, pattern)
        tpl = {
            "kind": "rectangle",
            "width": width,
            "height": height,
            "nx": nx,
            "ny": ny,
            "pattern": pattern,
        }
        return cls(sheet, template=tpl, **kw)

    def _with(self, **kw) -> Scene:
        return replace(self, **kw)

    # ------------------------------------------------------------------ operations
    def with_material(self, material: Material | None = None, **kw) -> Scene:
        """New scene with a new material (or some constants changed)."""
        m = material if material is not None else replace(self.material, **kw)
        return self._with(material=m)

    def with_gravity(self, on: bool = True) -> Scene:
        return self._with(gravity=bool(on))

    def with_bending(self, model: str) -> Scene:
        """New scene with bending model ``"hinge"`` (thesis, default) or ``"midedge"``.

        ``"midedge"`` is the convergent plate model of :mod:`shelljax.elements.midedge`
        (D = 6·kb, ν = λ/(λ+2μ)): exact plate energies on every pattern; solutions converge
        on the regular and equilateral patterns, not yet on "alternating" (``docs/accuracy.md``).
        """
        if model not in BENDING_MODELS:
            raise SceneError(f"unknown bending model {model!r}; use one of {BENDING_MODELS}")
        return self._with(bending=model)

    def with_ground(
        self, height: float | None = 0.0, *, dhat: float = 0.01, stiffness: float = 100.0
    ) -> Scene:
        """New scene with a table at z = ``height`` (None: no table).

        Free nodes are kept strictly above it by a log barrier active within ``dhat``;
        :func:`~shelljax.newton.solve` and :func:`~shelljax.newton.step` never step
        through it (see ``docs/contact.md``). Raises :class:`SceneError` on bad values.
        """
        if height is None:
            return self._with(ground=None)
        return self._with(ground=Ground(height, dhat, stiffness))

    def with_self_contact(
        self, on: bool = True, *, dhat: float = 0.01, stiffness: float = 100.0
    ) -> Scene:
        """New scene with point–triangle self-contact switched on (or off).

        Node–triangle pairs closer than ``dhat`` repel by a log barrier; the solvers
        detect them as the sheet moves and never step through a triangle (a node's own
        triangles and those of its 1-ring neighbours are exempt; see ``docs/contact.md``).
        """
        if not on:
            return self._with(self_contact=None)
        return self._with(self_contact=SelfContact(dhat, stiffness))

    @property
    def has_contact(self) -> bool:
        """Whether the scene has a ground or self-contact (the solvers then guard steps)."""
        return self.ground is not None or self.self_contact is not None

    def contact_assembler(self, x):
        """The assembler at state x (n, 3) including the self-contact pairs active there.

        Same as :attr:`assembler` without self-contact (whose pairs depend on x).
        """
        if self.self_contact is None:
            return self.assembler
        return contact.ContactSolver(self, self.assembler).assembler(np.asarray(x, float))

    def _point(self, point) -> int | SurfacePoint:
        if isinstance(point, SurfacePoint):
            if not (0 <= point.triangle < self.sheet.n_triangles):
                raise SceneError(f"unknown triangle id {point.triangle}")
            w = np.asarray(point.weights, float)
            if w.shape != (3,) or not np.all(np.isfinite(w)) or abs(w.sum() - 1) > 1e-9:
                raise SceneError(
                    f"barycentric weights must be 3 finite numbers summing to 1, got {point.weights}"
                )
            return point
        if isinstance(point, (int, np.integer)):
            try:
                self.sheet._check_nodes([int(point)])
            except MeshError as e:
                raise SceneError(str(e)) from None
            return int(point)
        p = np.asarray(point, dtype=float)
        if p.shape == (2,):
            try:
                return self.sheet.locate(p[None])[0]
            except MeshError as e:
                raise SceneError(str(e)) from None
        raise SceneError(f"a point is a node id, a SurfacePoint or template (x, y), got {point!r}")

    def drag(self, point, target, permanent: bool = False) -> Scene:
        """Add a drag spring from ``point`` (node id, SurfacePoint or template (x, y)) to ``target``.

        A new drag on a node or point replaces a temporary drag of the same point.
        """
        p = self._point(point)
        d = Drag(p, _vec3(target, "drag target"), bool(permanent))
        drags = tuple(o for o in self.drags if not (o.point == p and not o.permanent)) + (d,)
        new = self._with(drags=drags)
        new.reuse_assembler(self)  # a moved target: same pattern and kernels
        return new

    def reuse_assembler(self, other: Scene) -> bool:
        """Take ``other``'s built assembler if the two scenes differ only in drag targets.

        The drag set's targets are swapped in (:meth:`Assembler.with_params`): no new
        sparsity pattern, element sets or compilation for a drag that moves (each mouse
        move of the editor). Returns whether it did; otherwise :attr:`assembler` is built
        as usual when first used.
        """
        if "assembler" in self.__dict__ or "assembler" not in other.__dict__:
            return False
        if self.sheet is not other.sheet or self.self_contact is not None:
            return False
        for f in fields(self):
            if f.name not in ("sheet", "drags") and getattr(self, f.name) != getattr(other, f.name):
                return False
        if len(self.drags) != len(other.drags) or any(
            a.point != b.point or a.permanent != b.permanent
            for a, b in zip(self.drags, other.drags, strict=True)
        ):
            return False
        asm = other.assembler
        if self.drags:
            asm = asm.with_params("drag", self._drag_params(self.default_params(), np))
        self.__dict__["assembler"] = asm  # frozen dataclass: as cached_property stores it
        return True

    def release(self, point=None, permanent: bool = False) -> Scene:
        """Remove temporary drags (of ``point``, or all); with ``permanent`` also permanent ones."""
        p = None if point is None else self._point(point)
        keep = tuple(
            d
            for d in self.drags
            if not ((p is None or d.point == p) and (permanent or not d.permanent))
        )
        return self._with(drags=keep)

    def fix(self, nodes, positions=None) -> Scene:
        """Hold ``nodes`` fixed at ``positions`` (k, 3) (default: their rest positions, z = 0)."""
        try:
            nodes = self.sheet._check_nodes(np.atleast_1d(nodes))
        except MeshError as e:
            raise SceneError(str(e)) from None
        if positions is None:
            pos = np.column_stack([self.sheet.vertices[nodes], np.zeros(len(nodes))])
        else:
            pos = np.asarray(positions, float).reshape(len(nodes), 3)
            if not np.all(np.isfinite(pos)):
                raise SceneError("fixed positions must be finite")
        d = dict(self.fixed)
        d.update({int(n): tuple(map(float, p)) for n, p in zip(nodes, pos, strict=True)})
        return self._with(fixed=tuple(sorted(d.items())))

    def unfix(self, nodes=None) -> Scene:
        """Free ``nodes`` (default: all)."""
        if nodes is None:
            return self._with(fixed=())
        drop = set(int(n) for n in np.atleast_1d(nodes))
        return self._with(fixed=tuple((n, p) for n, p in self.fixed if n not in drop))

    def force(self, nodes, vector) -> Scene:
        """Add a constant force ``vector`` (3,) on each of ``nodes``."""
        try:
            nodes = self.sheet._check_nodes(np.atleast_1d(nodes))
        except MeshError as e:
            raise SceneError(str(e)) from None
        if len(nodes) == 0:
            raise SceneError("a load needs at least one node")
        ld = Load(tuple(int(n) for n in nodes), _vec3(vector, "force"))
        return self._with(loads=self.loads + (ld,))

    def crease(self, edge, rest_angle: float = 0.0, stiffness: float = 1.0) -> Scene:
        """Give an interior edge (node pair) a rest angle and/or stiffness factor (fold lines)."""
        a, b = sorted(int(v) for v in edge)
        if self._hinge_of_edge(a, b) is None:
            raise SceneError(f"({a}, {b}) is not an interior edge of the sheet")
        cs = tuple(c for c in self.creases if c.edge != (a, b)) + (
            Crease((a, b), float(rest_angle), float(stiffness)),
        )
        return self._with(creases=cs)

    def _hinge_of_edge(self, a: int, b: int) -> int | None:
        e = self.sheet.edges
        n = self.sheet.n_nodes
        key = e[self.sheet.hinge_edges]
        k = key[:, 0] * n + key[:, 1]
        i = np.searchsorted(k, a * n + b)
        return int(i) if i < len(k) and k[i] == a * n + b else None

    def add_pin(self, a, b) -> Scene:
        """Add a pin between handles ``a`` and ``b`` (:class:`Handle`, or template (x, y))."""
        ha = a if isinstance(a, _pins.Handle) else _pins.Handle(a)
        hb = b if isinstance(b, _pins.Handle) else _pins.Handle(b)
        if abs(ha.size - hb.size) > 1e-12 * max(ha.size, hb.size):
            raise SceneError(
                f"the two handles of a pin must have equal size, got {ha.size}, {hb.size}"
            )
        for h in (ha, hb):
            try:
                _pins.locate_handle(self.sheet, h)
            except MeshError as e:
                raise SceneError(str(e)) from None
        return self._with(pins=self.pins + (_pins.Pin(ha, hb),))

    # ------------------------------------------------------------------ structure
    @cached_property
    def _located_pins(self):
        """Per pin and handle: corner triangles (P, 2, 3) and corner node ids (P, 2, 3, 3)."""
        tris = np.zeros((len(self.pins), 2, 3), dtype=np.int64)
        for i, p in enumerate(self.pins):
            for j, h in enumerate((p.a, p.b)):
                try:
                    _, sps = _pins.locate_handle(self.sheet, h)
                except MeshError as e:
                    raise SceneError(f"pin {i}: {e}") from None
                tris[i, j] = [s.triangle for s in sps]
        return tris

    @cached_property
    def _drag_stencil(self):
        idx, w = [], []
        for d in self.drags:
            if isinstance(d.point, SurfacePoint):
                idx.append(self.sheet.triangles[d.point.triangle])
                w.append(d.point.weights)
            else:
                idx.append([d.point] * 3)
                w.append((1.0, 0.0, 0.0))
        return np.array(idx, dtype=np.int64).reshape(-1, 3), np.array(w, float).reshape(-1, 3)

    @cached_property
    def _load_stencil(self):
        idx = [n for ld in self.loads for n in ld.nodes]
        f = [ld.vector for ld in self.loads for _ in ld.nodes]
        return np.array(idx, dtype=np.int64).reshape(-1, 1), np.array(f, float).reshape(-1, 3)

    @property
    def fixed_mask(self) -> np.ndarray:
        m = np.zeros(self.sheet.n_nodes, dtype=bool)
        m[[n for n, _ in self.fixed]] = True
        return m

    def default_params(self) -> dict[str, np.ndarray]:
        """The scene's continuous values as a dict of arrays (the design parameters).

        Keys: ``rest`` (n, 2) template positions; ``lam``, ``mu``, ``kb``, ``kp``,
        ``kd``, ``density`` (scalars); ``g`` (3,); ``hinge_stiffness`` and
        ``rest_angle`` (h,) per hinge; ``drag_targets`` (d, 3); ``pin_centers``
        (P, 2, 2) and ``pin_angles`` (P, 2) of the pin handles; ``forces`` (l, 3).
        """
        m = self.material
        h = len(self.sheet.hinges)
        stiff, rest_angle = np.ones(h), np.zeros(h)
        for c in self.creases:
            i = self._hinge_of_edge(*c.edge)
            if i is not None:
                stiff[i], rest_angle[i] = c.stiffness, c.rest_angle
        return {
            "rest": np.array(self.sheet.vertices),
            "lam": np.float64(m.lam),
            "mu": np.float64(m.mu),
            "kb": np.float64(m.kb),
            "kp": np.float64(m.kp),
            "kd": np.float64(m.kd),
            "density": np.float64(m.density),
            "g": np.array(m.g),
            "hinge_stiffness": stiff,
            "rest_angle": rest_angle,
            "drag_targets": np.array([d.target for d in self.drags], float).reshape(-1, 3),
            "pin_centers": np.array([[p.a.center, p.b.center] for p in self.pins], float).reshape(
                -1, 2, 2
            ),
            "pin_angles": np.array([[p.a.angle, p.b.angle] for p in self.pins], float).reshape(
                -1, 2
            ),
            "forces": self._load_stencil[1],
        }

    def _drag_params(self, P: dict, xp) -> dict:
        """Element parameters of the drag set from the parameter dict P (see :meth:`default_params`)."""
        idx, w = self._drag_stencil
        k = xp.broadcast_to(xp.asarray(P["kd"]), (len(idx),))
        return {"w": xp.asarray(w), "target": xp.asarray(P["drag_targets"]), "k": k}

    def element_sets(self, params: dict | None = None) -> list[ElementSet]:
        """Element sets of this scene with element parameters computed from ``params``.

        Pure ``jax.numpy`` in ``params`` (differentiable); ``None`` uses the scene's own.
        Only terms the scene uses are built.
        """
        P = self.default_params() if params is None else {**self.default_params(), **params}
        # concrete values (the scene's own, or an edit's): NumPy and bucketed jitted maps,
        # so an edit that changes element counts compiles nothing (eager JAX would
        # compile each primitive for each new shape: ~0.8 s per cut at 20x30)
        xp = jnp if _tracing(P) else np
        sheet = self.sheet
        rest = xp.asarray(P["rest"])
        sets = [
            ElementSet(
                "membrane",
                membrane.energy,
                sheet.triangles,
                _vmap(membrane.prepare, (0, None, None), rest[sheet.triangles], P["lam"], P["mu"]),
                membrane.residual,
                translation_invariant=True,
            )
        ]
        if self.bending not in BENDING_MODELS:
            raise SceneError(f"unknown bending model {self.bending!r}; use one of {BENDING_MODELS}")
        if self.bending == "midedge":
            sets.append(_midedge_set(sheet, rest, P, xp))
        elif len(sheet.hinges):
            hp = _vmap(
                hinge.prepare,
                (0, None, 0, 0),
                rest[sheet.hinges],
                P["kb"],
                xp.asarray(P["hinge_stiffness"]),
                xp.asarray(P["rest_angle"]),
            )
            sets.append(
                ElementSet(
                    "hinge",
                    hinge.energy,
                    sheet.hinges,
                    hp,
                    hinge.residual,
                    translation_invariant=True,
                )
            )
        if self.pins:
            tris = self._located_pins  # (P, 2, 3)
            nodes = sheet.triangles[tris]  # (P, 2, 3 corners, 3 nodes)
            ws = []
            for i, p in enumerate(self.pins):
                for j, h in enumerate((p.a, p.b)):
                    c = _pins.handle_corners(
                        P["pin_centers"][i, j], P["pin_angles"][i, j], h.size, h.flip, xp
                    )
                    ws.append(_vmap(_bary, (0, 0), rest[nodes[i, j]], c))
            W = xp.stack(ws).reshape(len(self.pins), 2, 3, 3)
            idx = np.concatenate([nodes[:, 0], nodes[:, 1]], axis=2).reshape(
                -1, 6
            )  # spring per corner
            pp = _vmap(
                pin.prepare, (0, 0, None), W[:, 0].reshape(-1, 3), W[:, 1].reshape(-1, 3), P["kp"]
            )
            sets.append(ElementSet("pin", pin.energy, idx, pp, pin.residual))
        if self.drags:
            idx = self._drag_stencil[0]
            sets.append(
                ElementSet("drag", spring.energy, idx, self._drag_params(P, xp), spring.residual)
            )
        if self.loads:
            idx, _ = self._load_stencil
            sets.append(
                ElementSet(
                    "load",
                    load.energy,
                    idx,
                    {"w": xp.ones((len(idx), 1)), "f": xp.asarray(P["forces"])},
                    linear=True,
                )
            )
        if self.gravity:
            gp = _vmap(
                gravity.prepare,
                (0, None, None),
                rest[sheet.triangles],
                P["density"],
                xp.asarray(P["g"]),
            )
            sets.append(ElementSet("gravity", gravity.energy, sheet.triangles, gp, linear=True))
        if self.ground is not None:
            # free nodes only: fixed nodes are hard constraints (e.g. clamped on the table)
            free = np.flatnonzero(~self.fixed_mask)
            gr = self.ground
            sets.append(
                ElementSet(
                    "ground",
                    contact.ground_energy,
                    free[:, None],
                    {
                        "k": gr.stiffness * sheet.nodal_areas[free],
                        "height": np.full(len(free), gr.height),
                        "dhat": np.full(len(free), gr.dhat),
                    },
                )
            )
        return sets

    @cached_property
    def assembler(self) -> Assembler:
        """The scene's assembler (pattern built once per scene)."""
        return Assembler(self.sheet.n_nodes, self.element_sets(), fixed=self.fixed_mask)

    def initial_state(self, curvature: float = 0.05) -> np.ndarray:
        """(n, 3) the slightly curved flat sheet (see :meth:`Sheet.flat_state`), fixed nodes placed.

        With a ground, the sheet starts lifted to ``d̂`` above it (outside the barrier's
        band: contact solves need a strictly feasible start).
        """
        x = self.sheet.flat_state(curvature)
        if self.ground is not None:
            x[:, 2] += max(0.0, self.ground.height + self.ground.dhat - x[:, 2].min())
        for n, p in self.fixed:
            x[n] = p
        return x

    # ------------------------------------------------------------------ pin edits (thesis 3.2)
    def _pin_index(self, i) -> int:
        if not isinstance(i, (int, np.integer)) or isinstance(i, bool):
            raise SceneError(f"pin index must be an integer, got {i!r}")
        if not (-len(self.pins) <= int(i) < len(self.pins)):
            raise SceneError(f"no pin {i}: the scene has {len(self.pins)} pins")
        return int(i) % len(self.pins)

    def _edit_handle(self, i, which, edit) -> Scene:
        """New scene with handle ``which`` ("a"/"b" or 0/1) of pin ``i`` replaced by ``edit(h)``."""
        k = self._pin_index(i)
        side = {"a": 0, "b": 1, 0: 0, 1: 1}.get(which if isinstance(which, (str, int)) else None)
        if side is None or isinstance(which, bool):
            raise SceneError(f"pin handle must be 'a', 'b', 0 or 1, got {which!r}")
        p = self.pins[k]
        try:
            h = edit((p.a, p.b)[side])
            _pins.locate_handle(self.sheet, h)
        except MeshError as e:
            raise SceneError(f"pin {k} handle {'ab'[side]}: {e}") from None
        new = _pins.Pin(h, p.b) if side == 0 else _pins.Pin(p.a, h)
        return self._with(pins=self.pins[:k] + (new,) + self.pins[k + 1 :])

    def move_pin(self, i: int, which: str | int, center) -> Scene:
        """Move handle ``which`` of pin ``i`` to template point ``center`` (2,)."""
        return self._edit_handle(i, which, lambda h: h.moved(center))

    def rotate_pin(self, i: int, which: str | int, angle: float) -> Scene:
        """Rotate handle ``which`` of pin ``i`` by ``angle`` radians about its centre."""
        if not np.isfinite(angle):
            raise SceneError(f"rotation angle must be finite, got {angle!r}")
        return self._edit_handle(i, which, lambda h: h.rotated(float(angle)))

    def flip_pin(self, i: int, which: str | int) -> Scene:
        """Flip handle ``which`` of pin ``i`` (corner order ABC -> ACB: glue the other side)."""
        return self._edit_handle(i, which, lambda h: h.flipped())

    def delete_pin(self, i: int) -> Scene:
        """Remove pin ``i``."""
        k = self._pin_index(i)
        return self._with(pins=self.pins[:k] + self.pins[k + 1 :])

    # ------------------------------------------------------------------ cutting (thesis 3.3)
    def cut(self, path, pins: str = "raise") -> Scene:
        """New scene cut along ``path``, a list of node ids along mesh edges.

        See :func:`shelljax.cut.cut_sheet` for the rule and :func:`shelljax.cut.cut_scene`
        for how fixed nodes, drags, loads, creases and pins follow the cut. A pin whose
        handle the cut would straddle refuses the cut (``pins="raise"``) or is dropped
        with a warning (``pins="drop"``). Raises :class:`SceneError`.
        """
        from .cut import cut_scene

        return cut_scene(self, path, pins=pins)

    def cut_polyline(self, points, pins: str = "raise") -> Scene:
        """New scene cut along a template polyline (p, 2), snapped to mesh edges.

        The snapped node path is what :attr:`cuts` records (see
        :func:`shelljax.cut.snap_polyline` for the rule).
        """
        from .cut import cut_scene

        return cut_scene(self, polyline=points, pins=pins)


def _midedge_set(sheet: Sheet, rest, P, xp=jnp) -> ElementSet:
    """Mid-edge bending set: per-triangle 6-node stencils, creases mapped from hinges."""
    idx, has, hid = midedge.stencil(sheet)
    D, nu = midedge.rigidity(P["kb"], P["lam"], P["mu"])
    h = np.maximum(hid, 0)
    inner = hid >= 0
    ra = xp.where(inner, xp.asarray(P["rest_angle"])[h], 0.0)
    st = xp.where(inner, xp.asarray(P["hinge_stiffness"])[h], 1.0)
    mp = _vmap(midedge.prepare, (0, 0, None, None, 0, 0), rest[idx], xp.asarray(has), D, nu, ra, st)
    return ElementSet("midedge", midedge.energy, idx, mp, midedge.residual)


def _tracing(tree) -> bool:
    """Whether any leaf of ``tree`` is a JAX tracer (inside jit/grad)."""
    return any(isinstance(a, jax.core.Tracer) for a in jax.tree_util.tree_leaves(tree))


_MAPS: dict = {}


def _vmap(f, in_axes: tuple, *args):
    """``jax.vmap(f, in_axes)(*args)``; on concrete inputs, one cached jitted call.

    The batch (axis-0 arguments) is padded to a :func:`capacity` bucket by repeating
    its first element and the result cut back as NumPy arrays, so element counts that
    change with every edit hit the same compiled map. Under tracing: a plain vmap.
    """
    if _tracing(args):
        return jax.vmap(f, in_axes)(*args)
    m = next(len(a) for a, ax in zip(args, in_axes, strict=True) if ax == 0)
    cap = capacity(m)
    padded = []
    for a, ax in zip(args, in_axes, strict=True):
        if ax == 0:
            a = np.asarray(a)
            a = np.concatenate([a, np.repeat(a[:1], cap - m, axis=0)]) if cap > m else a
        padded.append(a)
    fn = _MAPS.get((f, in_axes))
    if fn is None:
        fn = _MAPS[(f, in_axes)] = jax.jit(jax.vmap(f, in_axes))
    return jax.tree_util.tree_map(lambda a: np.asarray(a)[:m], fn(*padded))


def _bary(tri_rest, q):
    """Barycentric weights (3,) of q (2,) in a rest triangle (3, 2); jnp, differentiable."""
    a, b, c = tri_rest
    T = jnp.stack([b - a, c - a], axis=1)
    l12 = jnp.linalg.solve(T, q - a)
    return jnp.concatenate([1.0 - jnp.sum(l12)[None], l12])
