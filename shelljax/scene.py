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
from .restshape import triangle_areas
from .values import Crease, Drag, Ground, Load, Moment, SelfContact, finite, vec3

__all__ = [
    "BENDING_MODELS",
    "Material",
    "Scene",
    "Drag",
    "Load",
    "Moment",
    "Crease",
    "Ground",
    "SelfContact",
    "SceneError",
]

BENDING_MODELS = ("hinge", "midedge", "midedge_dof")
#: the default self-contact distance d̂ per mean rest edge length: the packaged designs'
#: sheets (edges ~0.17) get ~0.0102, their measured d̂; a fine mesh a smaller one, so
#: that a barrier never spans a cell (a hinge's neighbours stay out of it at rest)
DHAT_PER_EDGE = 0.06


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
        bending: bending model, ``"hinge"`` (thesis), ``"midedge"`` or ``"midedge_dof"``
            (convergent on every mesh; see :meth:`with_bending`).
        ground: a table the sheet rests on (:class:`Ground`), or None.
        self_contact: self-contact barrier (:class:`SelfContact`), or None (the
            thesis' contact-free model, :meth:`without_self_contact`). On by default:
            ``SelfContact()`` (d̂ None) is given ``DHAT_PER_EDGE`` times the sheet's mean
            rest edge length when the scene is made.
        extras: ((name, value), ...) data of element types outside the built-in ones
            (read by their terms' stencil builders; see ``docs/elements.md``).
        rest_shape: ((x, y, z), ...) per node, the 3D rest shape of a shell curved at
            rest, or None (flat: the template is the rest shape); see
            :meth:`with_rest_shape`.
        moments: moment loads on boundary edges (:meth:`moment`).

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
    self_contact: SelfContact | None = SelfContact()
    extras: tuple[tuple[str, object], ...] = ()
    rest_shape: tuple[tuple[float, float, float], ...] | None = None
    moments: tuple[Moment, ...] = ()

    def __post_init__(self):
        sc = self.self_contact
        if sc is not None and sc.dhat is None:  # relative to this mesh, fixed from now on
            dhat = DHAT_PER_EDGE * self.rest_edge_length
            object.__setattr__(self, "self_contact", SelfContact(dhat, sc.stiffness))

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

    @classmethod
    def strip(
        cls,
        length: float,
        width: float,
        nx: int,
        ny: int,
        pattern: str = "regular",
        clamp: str | None = "edge",
        **kw,
    ) -> Scene:
        """A strip along +x from x = 0 to ``length``, clamped at x = 0 (a cantilever).

        A rotation-free shell has no rotations to fix: fixing one row of nodes holds
        positions only (a hinged edge), and fixing two rows holds the tangent *between*
        them. So ``clamp``:

        * ``"edge"`` (exact): the template starts half a cell before the clamp line,
          at x = -h/2 with h = length / (nx - 1/2), and the rows at x = -h/2 and h/2 are
          fixed: the tangent is held at x = 0 and the free strip is exactly ``length``
          long (the half cell behind the clamp line is inside the clamp);
        * ``"rows"``: the template is [0, length] and its first two rows are fixed: the
          tangent is held at x = h/2, half a cell inside (the free length is
          ``length - h/2``; cantilever tips come out O(h) too stiff);
        * None: nothing fixed.

        ``nx`` cells along the template, ``ny`` across; the free end is the row at
        ``x = length`` (``np.isclose(scene.sheet.vertices[:, 0], length)``).
        """
        if clamp not in ("edge", "rows", None):
            raise SceneError(f"clamp must be 'edge', 'rows' or None, got {clamp!r}")
        if isinstance(nx, bool) or not isinstance(nx, (int, np.integer)) or nx < 2:
            raise SceneError(f"a strip needs nx >= 2 cells along it, got {nx!r}")
        h = length / (nx - 0.5) if clamp == "edge" else length / nx
        x0 = -0.5 * h if clamp == "edge" else 0.0
        try:
            sheet = Sheet.rectangle(length - x0, width, nx, ny, pattern, origin=(x0, 0.0))
        except MeshError as e:
            raise SceneError(str(e)) from None
        scene = cls(sheet, **kw)
        if clamp is None:
            return scene
        x = sheet.vertices[:, 0]
        rows = np.flatnonzero(
            np.isclose(x, x0, atol=1e-9 * h) | np.isclose(x, x0 + h, atol=1e-9 * h)
        )
        return scene.fix(rows)

    @classmethod
    def spherical_cap(
        cls,
        edge_length: float,
        radius: float = 1.0,
        polar_angle: float = np.pi / 2,
        hole: float = 0.0,
        **kw,
    ) -> Scene:
        """A scene of a spherical cap curved at rest (a hemisphere by default, pole up).

        The template is the disk of radius ``radius · polar_angle`` (with a hole of
        radius ``hole`` at the pole if > 0) meshed by :meth:`Sheet.from_outline`; the rest
        shape (:meth:`with_rest_shape`) maps it onto the sphere by the azimuthal
        equidistant map (template radius = arc length from the pole). The rim and the
        hole's edge are polygons of a multiple of 4 nodes, four rim nodes at azimuths
        0°, 90°, 180° and 270°. The cap is not developable: it has no print template.
        """
        rho = float(radius) * float(polar_angle)
        loops = []
        for r in (rho, float(hole)) if hole > 0 else (rho,):
            k = max(8, 4 * int(round(2 * np.pi * r / edge_length / 4)))
            a = 2 * np.pi * np.arange(k) / k
            loops.append(r * np.column_stack([np.cos(a), np.sin(a)]))
        sheet = Sheet.from_outline(loops[0], loops[1:], edge_length)
        v = sheet.vertices
        r = np.linalg.norm(v, axis=1)
        s = np.where(r > 0, radius * np.sin(r / radius) / np.where(r > 0, r, 1.0), 1.0)
        X = np.column_stack([v * s[:, None], radius * np.cos(r / radius)])
        return cls(sheet, **kw).with_rest_shape(X)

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
        """New scene with bending model ``model`` (one of :data:`BENDING_MODELS`).

        * ``"hinge"`` (default): the thesis' discrete shells; fast, but its rigidity and
          Poisson ratio depend on the mesh, and solutions do not converge to a plate.
        * ``"midedge"``: a rotation-free plate model (:mod:`shelljax.elements.midedge`;
          D = 6·kb, ν = λ/(λ+2μ)): exact energies on every pattern, convergent solutions
          (O(h²)) on the regular and equilateral patterns only, not on "alternating",
          Delaunay meshes or near cuts.
        * ``"midedge_dof"`` (the recommended accurate model): mid-edge bending with one
          director angle per edge (:mod:`shelljax.elements.midedge_dof`, same D and ν):
          constant-curvature states are discrete equilibria on every mesh, and solutions
          converge (O(h) or better) on every pattern and on jittered Delaunay meshes. The
          edge angles are carried inside the model (``Result.x`` stays (n, 3)); an
          iteration costs 4-8x the hinge's at 60x90 (``benchmarks/RESULTS.md``).

        See ``docs/accuracy.md`` for which to use when.
        """
        if model not in BENDING_MODELS:
            raise SceneError(f"unknown bending model {model!r}; use one of {BENDING_MODELS}")
        return self._with(bending=model)

    def with_rest_shape(self, positions) -> Scene:
        """New scene whose shell is curved at rest: 3D rest ``positions`` (n, 3) (None: flat).

        The template (``sheet.vertices``) keeps its role for everything drawn on it
        (pins, drags at template points, cuts, the print); the physics uses the rest
        shape: the membrane is measured against the rest triangles' own metric, bending
        against the rest curvature (hinge: rest dihedral angles; mid-edge: the rest
        second fundamental form), gravity and inertia against the rest areas. So the
        scene at ``x = positions`` has zero elastic energy and gradient. A crease's
        ``rest_angle`` adds to the rest shape's dihedral angle there. The template is a
        flat development of the rest shape only if their edge lengths agree; the print
        template of any other rest shape is refused (``docs/scene.md``).

        Raises:
            SceneError: wrong shape, non-finite values or degenerate rest triangles.
        """
        if positions is None:
            return self._with(rest_shape=None)
        X = np.asarray(positions, dtype=float)
        n = self.sheet.n_nodes
        if X.shape != (n, 3):
            raise SceneError(f"a rest shape must have shape ({n}, 3), got {X.shape}")
        bad = np.flatnonzero(~np.isfinite(X).all(axis=1))
        if len(bad):
            raise SceneError(f"rest shape has NaN or Inf at nodes {bad[:10].tolist()}")
        area = triangle_areas(X, self.sheet.triangles)
        scale = max(float(np.ptp(X, axis=0).max()), 1e-300) ** 2
        flat = np.flatnonzero(area <= 1e-14 * scale)
        if len(flat):
            raise SceneError(f"degenerate rest triangles (zero area): {flat[:10].tolist()}")
        return self._with(rest_shape=tuple(map(tuple, X.tolist())))

    @cached_property
    def rest_positions(self) -> np.ndarray:
        """(n, 3) rest positions: the rest shape, or the template at z = 0 (read-only)."""
        if self.rest_shape is None:
            X = np.column_stack([self.sheet.vertices, np.zeros(self.sheet.n_nodes)])
        else:
            X = np.array(self.rest_shape, dtype=float)
        X.setflags(write=False)
        return X

    @cached_property
    def rest_edge_length(self) -> float:
        """The mean rest length of the sheet's edges."""
        x, e = self.rest_positions, np.asarray(self.sheet.edges)
        return float(np.linalg.norm(x[e[:, 1]] - x[e[:, 0]], axis=1).mean())

    @cached_property
    def rest_nodal_areas(self) -> np.ndarray:
        """(n,) lumped rest area per node (a third of each triangle's rest area)."""
        if self.rest_shape is None:
            return self.sheet.nodal_areas
        a = triangle_areas(self.rest_positions, self.sheet.triangles)
        return np.bincount(self.sheet.triangles.ravel(), np.repeat(a / 3.0, 3), self.sheet.n_nodes)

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
        self, on: bool = True, *, dhat: float | None = None, stiffness: float = 100.0
    ) -> Scene:
        """New scene with self-contact switched on (or off).

        Node–triangle and edge–edge pairs closer than ``dhat`` repel by a log barrier;
        the solvers detect them as the sheet moves and never step through a triangle or
        an edge (pairs sharing a node, and pairs already within ``dhat`` at rest, are
        exempt; see ``docs/contact.md``). ``dhat`` defaults to :data:`DHAT_PER_EDGE`
        (0.06) times the sheet's mean rest edge length, fixed then: the scene keeps the
        value (later cuts do not change it; scene files store it).
        """
        if not on:
            return self._with(self_contact=None)
        return self._with(self_contact=SelfContact(dhat, stiffness))

    def without_self_contact(self) -> Scene:
        """New scene without self-contact: the thesis' model, for comparison (its solves
        may pass through themselves; ``Result.intersection_free`` says so)."""
        return self._with(self_contact=None)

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
        """Hold ``nodes`` fixed at ``positions`` (k, 3) (default: their rest positions,
        :attr:`rest_positions`)."""
        try:
            nodes = self.sheet._check_nodes(np.atleast_1d(nodes))
        except MeshError as e:
            raise SceneError(str(e)) from None
        if positions is None:
            pos = self.rest_positions[nodes]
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

    def moment(self, nodes, axis, magnitude: float) -> Scene:
        """Add a moment ``magnitude`` about ``axis`` (3,) on the boundary edges joining ``nodes``.

        Conservative, with potential ``-magnitude · φ``: φ is the rotation about the
        fixed axis (right-hand rule) of the triangles touching the edge (of their fibre
        across the axis; shared by rest area, :mod:`.elements.moment`). In plane bending about the axis (an end moment on a
        strip whose end lies along the axis) it turns with the end, i.e. the *follower*
        end moment of the roll-up benchmark; out of that plane the axis stays fixed in
        space. One solve follows the end within half a turn of its start; for larger
        rotations ramp it with :meth:`Model.ramp_moments` (``docs/scene.md``).

        Raises:
            SceneError: unknown nodes, no boundary edge between them, a bad axis or
                magnitude, or an axis normal to the sheet at the edge.
        """
        try:
            ids = self.sheet._check_nodes(np.atleast_1d(nodes))
        except MeshError as e:
            raise SceneError(str(e)) from None
        a = np.asarray(vec3(axis, "moment axis"))
        if not np.linalg.norm(a) > 0:
            raise SceneError("a moment's axis must not be zero")
        a = a / np.linalg.norm(a)
        mo = Moment(
            tuple(int(n) for n in ids), tuple(float(t) for t in a), finite(magnitude, "magnitude")
        )
        new = self._with(moments=self.moments + (mo,))
        idx, which, _ = elements.moment.stencil(new)  # refuses nodes joining no edge
        tri = self.rest_positions[idx[which == len(self.moments)]]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        along = np.abs(n @ a) / np.linalg.norm(n, axis=1)
        if along.max() > 1 - 1e-9:
            raise SceneError(
                "a moment's axis must not be normal to the sheet at its edge (the rotation "
                "about it is then undefined)"
            )
        return new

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

    def glue(self, a, b, pins: int = 3, size: float = 0.05, turned_over: bool = False) -> Scene:
        """Add ``pins`` pins gluing template segment ``a`` onto segment ``b``: a seam.

        ``a``, ``b``: ((x0, y0), (x1, y1)); a's start is glued onto b's start and its end
        onto b's end, with pins at the fractions (k + ½)/pins along both (a glue tab's
        centre line onto the line as far inside the face it goes under, say; every
        handle must lie on the sheet). Each pin's second handle is turned so that a's
        direction meets b's, and with ``turned_over`` flipped too (the paper glued with
        its other side up, a Möbius strip's): a pin also holds the relative rotation of
        the two sides, and pins left at one angle on segments that meet at an angle
        twist the seam (a cube's net then crumples instead of closing).
        """
        p = np.asarray(a, dtype=float)
        q = np.asarray(b, dtype=float)
        for name, seg in (("a", p), ("b", q)):
            if seg.shape != (2, 2) or not np.all(np.isfinite(seg)):
                raise SceneError(
                    f"segment {name} must be two finite template points, got {seg.tolist()}"
                )
        if isinstance(pins, bool) or not isinstance(pins, (int, np.integer)) or pins < 1:
            raise SceneError(f"pins must be an integer >= 1, got {pins!r}")
        da, db = p[1] - p[0], q[1] - q[0]
        la, lb = float(np.hypot(*da)), float(np.hypot(*db))
        if min(la, lb) <= 1e-12 * max(la, lb, 1.0):
            raise SceneError(
                f"segments to glue must have nonzero length, got {la:.3g} and {lb:.3g}"
            )
        # the map of a onto b near a pin: a's direction turned (or mirrored) onto b's
        ua, ub = da / la, db / lb
        ra = np.array([[ua[0], -ua[1]], [ua[1], ua[0]]])  # local frame (along, left) of a
        rb = np.array([[ub[0], -ub[1]], [ub[1], ub[0]]])
        m = rb @ (np.diag([1.0, -1.0]) if turned_over else np.eye(2)) @ ra.T
        scene = self
        for k in range(int(pins)):
            t = (k + 0.5) / pins
            pa, pb = p[0] + t * da, q[0] + t * db
            h = _pins.Handle(tuple(pa), size=size)
            scene = scene.add_pin(
                h, _pins.glued_handle(h, lambda x, pa=pa, pb=pb: pb + m @ (x - pa))
            )
        return scene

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

        A scene curved at rest starts at its rest shape (``curvature`` is ignored).

        With a ground, the sheet starts lifted to ``d̂`` above it (outside the barrier's
        band: a contact solve may not start at or below the table).
        """
        if self.rest_shape is None:
            x = self.sheet.flat_state(curvature)
        else:
            x = np.array(self.rest_positions)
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
