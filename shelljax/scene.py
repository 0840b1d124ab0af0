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

from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from . import cut as _cut
from . import elements
from . import freecut as _freecut
from . import pins as _pins
from .errors import MeshError, SceneError
from .materials import Material
from .mesh import Sheet, SurfacePoint
from .model import compile_scene
from .values import Crease, Drag, Ground, Load, SelfContact, vec3

__all__ = [
    "BENDING_MODELS",
    "Material",
    "Scene",
    "Drag",
    "Load",
    "Crease",
    "Ground",
    "SelfContact",
    "SceneError",
]

BENDING_MODELS = ("hinge", "midedge")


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
        extras: ((name, value), ...) data of element types outside the built-in ones
            (read by their terms' stencil builders; see ``docs/elements.md``).

    The physics of a scene is built in one place, :meth:`compile` (a
    :class:`~shelljax.model.Model`); every solver entry point goes through it.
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
    extras: tuple[tuple[str, object], ...] = ()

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

    def with_extra(self, name: str, value) -> Scene:
        """New scene with element-type data ``name`` set to ``value`` (None removes it)."""
        if not isinstance(name, str) or not name:
            raise SceneError(f"an extra's name must be a non-empty string, got {name!r}")
        kept = tuple((k, v) for k, v in self.extras if k != name)
        return self._with(extras=kept if value is None else kept + ((name, value),))

    def extra(self, name: str, default=None):
        """The element-type data stored under ``name`` (see :meth:`with_extra`)."""
        return next((v for k, v in self.extras if k == name), default)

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
        """The assembler at state x (n, 3) including the contact pairs active there."""
        return self.compile().assembler_at(x)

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
        d = Drag(p, vec3(target, "drag target"), bool(permanent))
        drags = tuple(o for o in self.drags if not (o.point == p and not o.permanent)) + (d,)
        return self._with(drags=drags)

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
        ld = Load(tuple(int(n) for n in nodes), vec3(vector, "force"))
        return self._with(loads=self.loads + (ld,))

    def crease(self, edge, rest_angle: float = 0.0, stiffness: float = 1.0) -> Scene:
        """Give an interior edge (node pair) a rest angle and/or stiffness factor (fold lines)."""
        a, b = sorted(int(v) for v in edge)
        if elements.hinge.hinge_of_edges(self.sheet, [(a, b)])[0] < 0:
            raise SceneError(f"({a}, {b}) is not an interior edge of the sheet")
        cs = tuple(c for c in self.creases if c.edge != (a, b)) + (
            Crease((a, b), float(rest_angle), float(stiffness)),
        )
        return self._with(creases=cs)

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
    def located_pins(self) -> np.ndarray:
        """(P, 2, 3) per pin and handle: the triangles holding the handle's corners.

        Raises :class:`SceneError` naming the pin if a handle no longer lies on the sheet.
        """
        tris = np.zeros((len(self.pins), 2, 3), dtype=np.int64)
        for i, p in enumerate(self.pins):
            for j, h in enumerate((p.a, p.b)):
                try:
                    _, sps = _pins.locate_handle(self.sheet, h)
                except MeshError as e:
                    raise SceneError(f"pin {i}: {e}") from None
                tris[i, j] = [s.triangle for s in sps]
        return tris

    @property
    def fixed_mask(self) -> np.ndarray:
        """(n,) bool: nodes held fixed."""
        m = np.zeros(self.sheet.n_nodes, dtype=bool)
        m[[n for n, _ in self.fixed]] = True
        return m

    def default_params(self) -> dict[str, np.ndarray]:
        """The scene's continuous values as a dict of arrays (the design parameters).

        Keys: ``rest`` (n, 2) template positions; ``lam``, ``mu``, ``kb``, ``kp``,
        ``kd``, ``density`` (scalars); ``g`` (3,); ``hinge_stiffness`` and
        ``rest_angle`` (h,) per hinge; ``drag_targets`` (d, 3); ``pin_centers``
        (P, 2, 2) and ``pin_angles`` (P, 2) of the pin handles; ``forces`` (l, 3); and
        those of any further element type (each term declares its own).
        """
        return elements.design_defaults(self)

    def element_sets(self, params: dict | None = None) -> list:
        """Element sets of this scene with element parameters computed from ``params``.

        Pure ``jax.numpy`` in ``params`` (differentiable); ``None`` uses the scene's own.
        Only terms the scene uses are built (see :func:`shelljax.elements.element_sets`).
        """
        if self.bending not in BENDING_MODELS:
            raise SceneError(f"unknown bending model {self.bending!r}; use one of {BENDING_MODELS}")
        return elements.element_sets(self, params)

    def compile(self):
        """The scene's compiled :class:`~shelljax.model.Model` (element sets, sparsity
        pattern, kernels, contact, constraints), from a bounded cache keyed by content."""
        return compile_scene(self)

    @property
    def assembler(self):
        """The assembler of the scene's static terms (``self.compile().assembler``)."""
        return self.compile().assembler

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
        return _cut.cut_scene(self, path, pins=pins)

    def fold_line(self, points, rest_angle: float = 0.0, stiffness: float = 1.0) -> Scene:
        """New scene with a crease (fold line) along a template polyline (p, 2), the sheet
        remeshed around it so the crease follows it exactly (:func:`shelljax.freecut.fold_line`).

        ``rest_angle``: target fold angle (radians; mountain/valley by its sign, see
        :class:`Crease`); ``stiffness``: bending factor there (< 1: a soft crease).
        """
        return _freecut.fold_line(self, points, rest_angle, stiffness)

    def cut_polyline(self, points, pins: str = "raise", snap: bool = True) -> Scene:
        """New scene cut along a template polyline (p, 2), snapped to mesh edges.

        The snapped node path is what :attr:`cuts` records (see
        :func:`shelljax.cut.snap_polyline` for the rule). ``snap=False`` remeshes
        around the polyline so the cut follows it exactly (:func:`shelljax.freecut.free_cut`).
        """
        if not snap:
            return _freecut.free_cut(self, points, pins=pins)

        return _cut.cut_scene(self, polyline=points, pins=pins)
