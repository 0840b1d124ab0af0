"""The editor's session: one scene being edited while its simulation runs.

Plain Python, no browser needed. A :class:`Session` holds the current immutable
:class:`~shelljax.Scene`, the simulated positions ``x`` (n, 3) and the undo/redo
stacks. :meth:`Session.handle` applies one validated message (see
:mod:`shelljax.editor.protocol`) by calling the library's scene operations; a refused
operation returns ``{"ok": False, "error": ...}`` and leaves the session unchanged.
:meth:`Session.step` runs a few Newton iterations warm-started from the previous ``x``
(the continuous simulation; from the flat sheet pins and drags close in stages, as
``sj.solve`` does); :meth:`Session.state` and :meth:`Session.frame` serialise the design
and the positions for the page, the frame with the solver's phase (compiling, solving,
checking, settled, error), and once settled the result's checks (``Model.check``).
Refused messages' errors are in the page's terms (:func:`user_message`).

Thread safety: every public method takes the session lock, except that the Newton
iterations in :meth:`step` run outside it, on a snapshot, so edits never wait for the
solver; a result computed for a scene whose topology changed meanwhile is dropped.
"""

from __future__ import annotations

import base64
import json
import re
import threading
import time
import traceback
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..assembly import capacity
from ..cut import node_path, transfer_state
from ..export import principal_stretches
from ..history import History
from ..io import SceneFileError, from_dict, load_with_options, save
from ..mesh import MeshError
from ..model import Model
from ..pins import Handle, handle_corners, locate_handle
from ..scene import Scene, SceneError
from .protocol import ProtocolError, validate

__all__ = ["Session", "ProtocolError"]

MATERIAL_KEYS = ("lam", "mu", "kb", "kp", "density")
#: Newton's Hessian while a drag is held (PSD and the cheapest per iteration: each mouse
#: move a new target) and otherwise (an edit settling: the hybrid's quadratic tail, as
#: ``sj.solve``; _warm_up compiles both)
HESSIAN = "gauss-newton"
SETTLE_HESSIAN = "hybrid"
#: an edit of a settled sheet (a pin moved, rotated or deleted, a drag released, the
#: material) settles with the exact Hessian made positive definite by a shift: the glued
#: tube's pin move in 32 iterations instead of the hybrid's 61 contact-free (Gauss–Newton's
#: steps cut to 1/8-1/2 there), its move back 14 instead of 35, to the same minima; with
#: self-contact (since 2026-12-24) 24 instead of 47 (benchmarks/RESULTS.md). A cut keeps
#: the hybrid (its transferred state starts near the new equilibrium: 8 iterations
#: against 13).
EDIT_HESSIAN = "exact"
#: frames that may reuse the last factorisation while a drag is held (Session's ``lag``)
LAG = 4
STOP = (
    "converged",
    "converged_roundoff",
    "line_search_failed",
    "stalled",
)  # nothing left to iterate


def _kind(asm) -> tuple:
    """What decides which kernels an assembler runs: its capacity buckets and sets."""
    return (capacity(asm.n_nodes),) + tuple((es.name, capacity(len(es))) for es in asm.sets)


class Session:
    """An editing session over one scene.

    Args:
        scene: the scene to edit (default: an A4 sheet, 20x30 cells, of 80 g/m² paper,
            ``shelljax.designs.PAPER_DENSITY``).
        path: scene file that ``save`` writes to when no path is given.
        root: directory that ``save``/``load``/``export_template`` paths must lie in
            (default: ``path``'s directory, else the current directory).
        iterations: most Newton iterations per :meth:`step` (each one is a frame).
        max_step: largest nodal displacement of one Newton step (keeps big drags stable).
        lag: Newton's lagged factorisation (:func:`~shelljax.newton.newton`'s ``lag``)
            while a drag is held: up to this many frames step with the last
            factorisation, assembling only energy and gradient (0: factorise every
            frame). An edit settling afterwards factorises every iteration.
        solve_options: the scene file's solver options (``shelljax.io.SOLVE_OPTIONS``),
            saved back with the scene; their ``stages`` (default 5) and ``restarts``
            (default 0) are those of a solve from the flat sheet with pins or drags
            (:meth:`Model.solve`; at the start, after *Reset shape*, a load without a
            stored shape).
    """

    def __init__(
        self,
        scene: Scene | None = None,
        path: str | Path | None = None,
        root: str | Path | None = None,
        iterations: int = 20,
        max_step: float = 0.1,
        solve_options: dict | None = None,
        lag: int = LAG,
    ):
        self._lock = threading.RLock()
        self.changed = threading.Condition(self._lock)
        if scene is None:  # a sheet of paper: gravity, once on, weighs it as 80 g/m²
            from ..designs import PAPER_DENSITY

            scene = Scene.rectangle().with_material(density=PAPER_DENSITY)
        self.scene = scene
        self.path = Path(path).resolve() if path is not None else None
        base = root if root is not None else (self.path.parent if self.path else Path.cwd())
        self.root = Path(base).resolve()
        self.iterations = int(iterations)
        self.max_step = float(max_step)
        self.lag = int(lag)
        self.x = self.scene.initial_state()
        # committed designs; ``self.scene`` may run ahead of ``history.current`` by a
        # transient edit (a drag gesture in progress), which is never an undo step
        self.history = History(self.scene)
        self.cut_preview: list[int] = []
        self.polyline_preview: list[list[float]] = []  # (p, 2) free cut being drawn
        self.version = 0  # bumps on every design change (state must be re-sent)
        self.topology = 0  # bumps when the sheet changes (cut, load)
        self.opened = 0  # bumps when a design is opened (load, import): the views fit it
        self.frame_id = 0  # bumps when x changes
        self.settled = False  # the last Newton iterations converged: nothing to do
        self.last_error: str | None = None  # the last refused message's error (its reply)
        # the simulation's own error: shown with the state until the design changes (a
        # refused message's error goes only to its reply, so a new page shows no old one)
        self.sim_error: str | None = None
        self.compiling = False  # the helper is compiling a new kind of scene's kernels
        self.checking = 0  # how many settled shapes' checks are running
        self._checkers: list[threading.Thread] = []
        self.iteration = 0  # Newton iterations since the last edit
        self.info_id = 0  # bumps when the solver's phase or checks change (frame events)
        # the settled shape's checks (Result.intersection_free, stable, min_eigenvalue)
        self.checks: dict | None = None
        self.check_settled = True  # run Model.check once the solver has settled
        # closing stages for solves from the flat sheet (a scene file's "stages" option)
        self.solve_options = dict(solve_options or {})
        self.close_iter = 400  # most Newton iterations per closing stage
        self.close_from_flat = True  # x is the flat sheet: the next solve closes in stages
        # the sheet (topology) of the last settled shape; -1: none since the flat sheet
        self._settled_topology = -1
        self.closing = False
        self.show_stretch = False  # frames carry each triangle's stretch (the page colours it)
        self._ready: Scene | None = None
        self._in_use: Scene | None = None  # the scene step() iterates on
        self._warm: set = set()  # kinds of scenes whose kernels are compiled
        self._ahead_of: Scene | None = None  # the latest scene warmed ahead of an edit
        self._guessed: set = set()  # (kind of scene, edit) pairs warmed ahead
        self._stop: threading.Event | None = None  # set by run()
        self.stats = {"energy": float("nan"), "grad_norm": float("nan"), "status": "start"}
        # the fold-fraction slider's reference: each crease's rest angle at fraction 1
        self._fold_full: dict[tuple[int, int], float] = {}

    # ------------------------------------------------------------------ messages
    def handle(self, message) -> dict:
        """Apply one message (a dict, or its JSON text).

        Returns:
            ``{"ok": True, ...}`` (possibly with a ``result``) or ``{"ok": False,
            "error": message}``; on error the session is unchanged.
        """
        try:
            msg = validate(json.loads(message) if isinstance(message, (str, bytes)) else message)
        except ProtocolError as e:
            return {"ok": False, "error": f"rejected message: {e}"}
        except json.JSONDecodeError as e:
            return {"ok": False, "error": f"rejected message: not JSON ({e.msg})"}
        with self._lock:
            try:
                result = getattr(self, "_op_" + msg["type"])(msg)
            except (
                SceneError,
                SceneFileError,
                MeshError,
                OSError,
                ValueError,
                NotImplementedError,
            ) as e:
                self.last_error = user_message(str(e))
                return {"ok": False, "error": self.last_error}
            except Exception as e:  # a bug: report it and keep serving (scene unchanged)
                traceback.print_exc()
                self.last_error = f"internal error: {type(e).__name__}: {e}"
                return {"ok": False, "error": self.last_error}
            self.last_error = None
            out = {"ok": True}
            if result is not None:
                out["result"] = result
            return out

    def _commit(self, scene: Scene, undoable: bool = True) -> None:
        """Make ``scene`` current; an undoable change is pushed onto :attr:`history`."""
        if scene is self.scene and not undoable:
            return
        self._check_buildable(scene)
        if undoable:
            self.history.push(scene)
        self._set_scene(scene)

    def _check_buildable(self, scene: Scene) -> None:
        """Refuse scenes whose element sets cannot be built (e.g. a pin lost by a cut)."""
        if scene.sheet is not self.scene.sheet or scene.pins != self.scene.pins:
            scene.located_pins  # noqa: B018  (raises SceneError naming the pin)

    def _set_scene(self, scene: Scene) -> None:
        old = self.scene
        self.scene = scene
        if scene.sheet is not old.sheet:
            self.x = _transfer(old, self.x, scene)
            self.topology += 1
            self.frame_id += 1
            self.cut_preview = []
            self.polyline_preview = []
        for n, p in scene.fixed:
            self.x[n] = p
        self.version += 1
        self._unsettle()

    def _unsettle(self) -> None:
        """The shape is to be solved anew: no settled flags, checks or old sim error."""
        self.settled = False
        self.iteration = 0
        self.checks = None
        self.sim_error = None
        self.info_id += 1
        self.changed.notify_all()

    # drag: spring to the mouse; CTRL (keep) holds the node; a new drag frees it
    def _op_drag(self, m):
        node = m["node"]
        s = self.scene.release(node, permanent=True).drag(node, m["target"])
        self._commit(s, undoable=False)

    def _op_release(self, m):
        node = m["node"]
        s = self.scene.release(node)
        if m.get("keep"):
            target = m.get("target")
            if target is None:  # hold it where the mouse left it, else where it is
                held = [d.target for d in self.scene.drags if d.point == node and not d.permanent]
                target = held[-1] if held else self.x[node].tolist()
            s = s.release(node, permanent=True).drag(node, target, permanent=True)
        self._commit(s, undoable=s.drags != self.history.current.drags)

    def _op_release_all(self, m):
        if not self.scene.drags:
            raise SceneError("there are no drags to release")
        self._commit(self.scene.release(permanent=True))

    def _op_release_drag(self, m):
        """Remove one drag (its number in :meth:`state`'s ``drags``, from 0)."""
        self._commit(self._rebuild_drags(m["drag"], None))

    def _op_drag_permanent(self, m):
        """Make one drag permanent (kept, saved) or temporary again."""
        self._commit(self._rebuild_drags(m["drag"], m.get("permanent", True)))

    def _rebuild_drags(self, i: int, permanent: bool | None) -> Scene:
        """The scene with drag ``i`` removed (``permanent`` None) or re-flagged.

        Built through the public API (release all, drag again in order), so the drags
        keep their order and :meth:`Scene.drag`'s checks.
        """
        drags = self.scene.drags
        if not 0 <= i < len(drags):
            raise SceneError(f"no drag {i + 1}: the scene has {len(drags)} drags")
        s = self.scene.release(permanent=True)
        for k, d in enumerate(drags):
            if k == i and permanent is None:
                continue
            s = s.drag(d.point, d.target, d.permanent if k != i else permanent)
        return s

    def _op_add_pin(self, m):
        a, b = (_handle(m[k]) for k in ("a", "b"))
        _apart(a, b, len(self.scene.pins))
        self._commit(self.scene.add_pin(a, b))
        return {"pin": len(self.scene.pins) - 1}

    def _op_move_pin(self, m):
        s = self._call("move_pin", m["pin"], m["handle"], tuple(m["center"]))
        p = s.pins[m["pin"]]
        _apart(p.a, p.b, m["pin"])
        self._commit(s)

    def _op_rotate_pin(self, m):
        self._commit(self._call("rotate_pin", m["pin"], m["handle"], float(m["angle"])))

    def _op_flip_pin(self, m):
        self._commit(self._call("flip_pin", m["pin"], m["handle"]))

    def _op_delete_pin(self, m):
        self._commit(self._call("delete_pin", m["pin"]))

    def _op_cut_preview(self, m):
        self.cut_preview = self.node_path(m["nodes"])
        self.version += 1
        self.changed.notify_all()
        return {"path": self.cut_preview}

    def _op_cut_clear(self, m):
        self.cut_preview = []
        self.polyline_preview = []
        self.version += 1
        self.changed.notify_all()

    def _op_cut(self, m):
        path = self.node_path(m["nodes"]) if "nodes" in m else list(self.cut_preview)
        if len(path) < 2:
            raise SceneError("a cut needs a path of at least two nodes")
        self._commit(_cut_something(self.scene, self._call("cut", path)))
        return {"n_nodes": self.scene.sheet.n_nodes}

    def _op_cut_polyline_preview(self, m):
        self.polyline_preview = [list(p) for p in m["points"]]
        self.version += 1
        self.changed.notify_all()
        return {"points": len(self.polyline_preview)}

    def _op_cut_polyline(self, m):
        """Cut along a template polyline (default: the preview); ``snap`` false remeshes
        around it so the cut runs where it was drawn (:meth:`Scene.cut_polyline`)."""
        points = m["points"] if "points" in m else list(self.polyline_preview)
        if len(points) < 2:
            raise SceneError("a free cut needs a polyline of at least two points")
        new = self.scene.cut_polyline(points, snap=m.get("snap", False))
        self._commit(_cut_something(self.scene, new))
        return {"n_nodes": self.scene.sheet.n_nodes}

    def _op_import(self, m):
        """Replace the design by a crease pattern read from an SVG or FOLD file."""
        path = self._file(m["path"], default=None)
        fmt = m.get("format") or {".svg": "svg", ".fold": "fold"}.get(path.suffix.lower())
        if fmt is None:
            raise ValueError(f"cannot tell the format of {path.name}: name it .svg or .fold")
        kw = {"edge_length": m["edge_length"]} if "edge_length" in m else {}
        if "unit_mm" in m:
            if fmt != "svg":
                raise ValueError("unit_mm applies to SVG files only (FOLD files carry lengths)")
            kw["unit_mm"] = m["unit_mm"]
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            if fmt == "svg":
                try:
                    from ..svg import read_svg

                    scene, x0 = read_svg(path, **kw), None
                except ImportError as e:  # the optional svg extra is missing
                    raise NotImplementedError(str(e)) from None
            else:
                from ..fold import read_fold

                imp = read_fold(path, **kw)
                scene, x0 = imp.scene, imp.x0
        self._check_buildable(scene)
        self._commit(scene)
        self.opened += 1
        # a FOLD file's folded form is the start state; otherwise the flat sheet
        self.start_from(x0)
        out = {"n_nodes": scene.sheet.n_nodes, "n_creases": len(scene.creases)}
        if caught:
            out["warnings"] = [str(w.message) for w in caught]
        return out

    def _op_material(self, m):
        kw = {k: float(m[k]) for k in MATERIAL_KEYS if k in m}
        self._commit(self.scene.with_material(**kw))

    def _op_gravity(self, m):
        self._commit(self.scene.with_gravity(m["on"]))

    def _op_contact(self, m):
        s = self.scene
        if "self" in m and m["self"] != (s.self_contact is not None):
            s = s.with_self_contact(m["self"])
        if "ground" in m and m["ground"] != (s.ground is not None):
            s = s.with_ground(0.0 if m["ground"] else None)
        if s is self.scene:
            return
        self._commit(s)

    def fold_fraction(self) -> float | None:
        """How far the creases are folded against the slider's reference (1: as they
        were given or last re-based); None without a creased edge to fold."""
        cur = {c.edge: c.rest_angle for c in self.scene.creases}
        full = self._fold_full
        if set(full) == set(cur) and any(full.values()):
            e = max(full, key=lambda k: abs(full[k]))
            f = cur[e] / full[e]
            if all(abs(cur[k] - f * full[k]) <= 1e-12 * (1.0 + abs(full[k])) for k in cur):
                return f
        # another crease set (a load, an edit): it is its own reference
        return 1.0 if any(cur.values()) else None

    def _op_fold_fraction(self, m):
        """Fold every crease to ``value`` (0..1) times its reference rest angle (the
        creases as given: an imported crease pattern folds from flat at 0 to its full
        fold at 1). An undoable design change."""
        f = m["value"]
        if not 0.0 <= f <= 1.0:
            raise ValueError(f"fold fraction must be between 0 and 1, got {f:g}")
        at = self.fold_fraction()
        if at is None:
            raise ValueError("no creases to fold: import a crease pattern or add fold lines")
        if at == 1.0:  # re-based on the creases as they are now
            self._fold_full = {c.edge: c.rest_angle for c in self.scene.creases}
        full = self._fold_full
        creases = tuple(replace(c, rest_angle=f * full[c.edge]) for c in self.scene.creases)
        self._commit(self.scene._with(creases=creases))

    def _op_view(self, m):
        """What the frames carry for the page's views (no design change, no undo step)."""
        if "stretch" in m:
            self.show_stretch = m["stretch"]
        self.info_id += 1  # a frame with (or without) the stretch goes out now
        self.changed.notify_all()

    def _op_bending(self, m):
        self._commit(self._call("with_bending", m["model"]))

    def _op_undo(self, m):
        if not self.history.can_undo:
            raise SceneError("nothing to undo")
        self._set_scene(self.history.undo())

    def _op_redo(self, m):
        if not self.history.can_redo:
            raise SceneError("nothing to redo")
        self._set_scene(self.history.redo())

    def _op_reset(self, m):
        """Restart the simulation from the flat sheet (the design is unchanged)."""
        self.start_from(None)

    def _op_save(self, m):
        # the shape goes with the design: reopened, it is the solve's start
        path = self._file(m.get("path"), default=self.path)
        path = save(self.scene, path, solve=self.solve_options or None, state=self.x)
        self.path = path
        self.version += 1
        self.changed.notify_all()
        return {"path": str(path)}

    def _op_load(self, m):
        if "scene" in m:  # the file's content, sent by the page
            scene, opts, x = from_dict(m["scene"], with_state=True)
        else:
            path = self._file(m.get("path"), default=self.path)
            scene, opts, x = load_with_options(path, with_state=True)
            self.path = path
        self._check_buildable(scene)
        self._commit(scene)
        self.opened += 1
        self.solve_options = opts  # the design's own (its stages, as sj.solve uses them)
        self.start_from(x)
        return {"n_nodes": scene.sheet.n_nodes, "stored_shape": x is not None}

    @property
    def opening(self) -> bool:
        """Whether no shape has settled since the flat sheet (the opening settle is
        ``sj.solve``'s; edits of a settled shape take :data:`EDIT_HESSIAN`)."""
        return self._settled_topology < 0

    @property
    def stages(self) -> int:
        """Closing stages of a solve from the flat sheet (the file's ``stages``, else 5)."""
        return int(self.solve_options.get("stages", 5))

    @property
    def restarts(self) -> int:
        """Closings tried again from perturbed starts while the closing from the flat
        sheet passes through itself (the file's ``restarts``, else 0; as ``sj.solve``:
        the packaged animal head's SuperLU closing crosses itself at the first two)."""
        return int(self.solve_options.get("restarts", 0))

    def start_from(self, x) -> None:
        """Solve on from positions x (n, 3) (a stored shape), or the flat sheet if None."""
        with self._lock:
            self.close_from_flat = x is None
            if x is None:
                self._settled_topology = -1  # the opening settle: sj.solve's, to its shape
            self.x = self.scene.initial_state() if x is None else np.array(x, dtype=float)
            for n, p in self.scene.fixed:
                self.x[n] = p
            self.frame_id += 1
            self._unsettle()

    def _op_export_template(self, m):
        fmt = m.get("format", "svg")
        stem = self.path.stem if self.path else "scene"
        path = self._file(m.get("path"), default=self.root / f"{stem}_template.{fmt}")
        files = self.export_template(path, m)
        return {"path": ", ".join(str(f) for f in files), "pages": files.pages}

    def export_template(self, path: Path, options: dict):
        """Write the printable template of the current design (``shelljax.export_template``).

        ``options``: ``fold_hints`` (the folds of the current shape and the creases;
        off: the creases with a rest angle only, ``export_template``'s default),
        ``glue_tabs``, ``paper`` (a name of ``PAPER_SIZES``), as in the message.
        """
        try:
            from ..template import export_template
        except ImportError:
            raise NotImplementedError("this shelljax has no template export yet") from None
        with self._lock:
            scene, x = self.scene, self.x.copy()
        kw = {k: options[k] for k in ("glue_tabs", "paper") if k in options}
        kw["fold_hints"] = True if options.get("fold_hints") else None
        with warnings.catch_warnings():  # a template shrunk to fit says so in its notes
            warnings.simplefilter("ignore")
            return export_template(scene, path, x=x, **kw)

    def _call(self, name: str, *args) -> Scene:
        """``scene.name(*args)``, or a clear error if this shelljax lacks the operation."""
        op = getattr(self.scene, name, None)
        if op is None:
            raise NotImplementedError(f"this shelljax has no Scene.{name} yet")
        return op(*args)

    def _file(self, path, default) -> Path:
        """Resolve a user-given file path; it must lie under :attr:`root`."""
        if path is None:
            if default is None:
                raise ValueError("no file name given")
            path = default
        p = Path(path)
        p = (p if p.is_absolute() else self.root / p).resolve()
        if not p.is_relative_to(self.root):
            raise ValueError(f"file {p} is outside the editor's folder {self.root}")
        return p

    # ------------------------------------------------------------------ paths
    def node_path(self, waypoints) -> list[int]:
        """Shortest edge path (in the rest mesh) through the given node ids, joined.

        Raises:
            SceneError: unknown node ids, or waypoints in different pieces of the sheet.
        """
        try:
            return node_path(self.scene.sheet, waypoints)
        except MeshError as e:
            raise SceneError(str(e)) from None

    # ------------------------------------------------------------------ simulation
    def step(self) -> bool:
        """Run up to :attr:`iterations` Newton iterations from the current x.

        Every iterate is published as a frame (Newton's callback), and the solve stops
        early when a newer scene is ready to iterate on (a drag moved the target).

        Returns:
            whether x changed (False when settled or when the scene changed meanwhile).
        """
        with self._lock:
            if self.settled:
                return False
            scene = self.scene
            ready = self._ready  # newest scene whose assembler is built (see run)
            if ready is not None and ready.sheet is scene.sheet:
                scene = ready
            if scene is not self._in_use:
                self._in_use = scene
                self.changed.notify_all()  # the helper may build the next one
            x, topo = self.x.copy(), self.topology
            # from the flat sheet, pins and drags close in stages (Model.solve's close,
            # as sj.solve does): a plain solve from flat may reach another shape
            close = self.close_from_flat and scene is self.scene and bool(scene.pins or scene.drags)
            self.close_from_flat = False
            self.closing = close
        t = [time.perf_counter()]
        moved = [False]
        stopped = [False]  # once a frame asked to stop, later stages publish nothing

        def publish(_it, xi, rec) -> bool:
            stopped[0] = stopped[0] or _publish(xi, rec)
            return stopped[0]

        def _publish(xi, rec) -> bool:
            with self._lock:
                if self.topology != topo:
                    return True
                if not np.all(np.isfinite(xi)):  # keep the last finite state
                    self.sim_error = "simulation: non-finite positions"
                    return True
                now = time.perf_counter()
                self.stats = {**rec, "status": "running", "ms": 1e3 * (now - t[0])}
                self.stats["iteration"] = self.iteration = self.iteration + 1
                t[0] = now
                self.x = np.array(xi)
                self.frame_id += 1
                moved[0] = True
                self.changed.notify_all()
                newer = self._ready if self._ready is not None else self.scene
                stopping = self._stop is not None and self._stop.is_set()
                return stopping or (newer is not scene and newer.sheet is scene.sheet)

        try:
            # the scene's model: the same physics (contact included) as sj.solve; a moved
            # drag target reuses the pattern and kernels of the model cache
            # a held drag (its target moves with the mouse): Gauss-Newton frames with a
            # lagged factor; an edit of a shape settled on this sheet: EDIT_HESSIAN; the
            # rest (the settle from flat, after a cut) the hybrid's
            # quadratic tail (the Gauss-Newton tail took 299 iterations, 4.6 s, after a
            # pin move on the tube)
            held = any(not d.permanent for d in scene.drags)
            edit = not held and topo == self._settled_topology
            opts = dict(
                check=False,  # frames: the checks run once settled (not per burst)
                max_step=self.max_step,
                hessian=HESSIAN if held else EDIT_HESSIAN if edit else SETTLE_HESSIAN,
                lag=self.lag if held else 0,
                gtol=1e-7,
                rtol=0.0,
                callback=publish,
            )
            if edit:  # (only then: Model.solve's own default turns it on with contact)
                opts["definite"] = True
            model = scene.compile()
            if close:
                res = model.solve(
                    x,
                    close=True,
                    stages=self.stages,
                    restarts=self.restarts,
                    max_iter=self.close_iter,
                    **opts,
                )
            else:
                res = model.solve(x, close=False, max_iter=self.iterations, **opts)
        except (SceneError, MeshError, ValueError) as e:
            with self._lock:
                self.closing = False
                self.sim_error = user_message(f"simulation: {e}")
                self.settled = True
                self.version += 1  # re-send the state: the page shows the error
                self.info_id += 1
                self.changed.notify_all()
            return False
        with self._lock:
            self.closing = False
            if self.topology != topo:
                return moved[0]
            self.stats = {**self.stats, "status": res.status}
            self.stats.update(energy=res.energy, grad_norm=res.grad_norm)
            settled = scene is self.scene and res.status in STOP
            if settled:
                self.settled, self._settled_topology = True, topo
                self.checking += int(self.check_settled)
            self.info_id += 1
            self.changed.notify_all()
            background = self._stop is not None
        if settled and self.check_settled:
            # the checks take seconds on a large sheet (an eigenvalue solve): under run()
            # they go to their own thread, so the next edit's frames do not wait for them
            if background:
                t = threading.Thread(target=self._check, args=(scene, res, topo), daemon=True)
                self._checkers = [c for c in self._checkers if c.is_alive()] + [t]
                t.start()
            else:
                self._check(scene, res, topo)
        return moved[0]

    def _check(self, scene: Scene, res, topo: int) -> None:
        """The settled shape's checks (:meth:`Model.check`), published unless an edit came."""
        try:
            scene.compile().check(res)
            checks = {
                "intersection_free": bool(res.intersection_free),
                "seams_only": bool(res.seams_cross),  # crossings along glued seams only
                "stable": bool(res.stable),
                "min_eigenvalue": _num(res.min_eigenvalue),
            }
        except (SceneError, MeshError, ValueError, ArithmeticError) as e:
            checks = {"error": user_message(str(e))}
        with self._lock:
            self.checking -= 1
            if self.topology == topo and scene is self.scene and self.settled:
                self.checks = checks
            self.info_id += 1
            self.changed.notify_all()

    def run(self, stop: threading.Event, idle: float = 0.25) -> None:
        """Simulate until ``stop`` is set (the server's background thread).

        A helper thread builds each new scene's assembler (element sets, sparsity
        pattern) while Newton keeps iterating on the previous one, so a drag's frames
        do not wait for the rebuild its every mouse move causes.
        """
        builder = threading.Thread(target=self._build, args=(stop,), daemon=True)
        builder.start()
        self._stop = stop
        try:
            while not stop.is_set():
                if not self.step():
                    with self._lock:
                        if self.settled:
                            self.changed.wait(idle)
                    if not self.settled:
                        time.sleep(0.001)
        finally:
            # return only when no thread is inside XLA: exiting the interpreter while one
            # is aborts the process
            builder.join()
            for t in self._checkers:
                t.join()

    def _build(self, stop: threading.Event) -> None:
        tried = None
        while not stop.is_set():
            with self._lock:
                # one build per scene the solver takes up: on a busy machine building
                # every mouse move's scene would take the solver's CPU time
                r = self._ready
                behind = r is not None and r is not self._in_use and r.sheet is self.scene.sheet
                ahead = None
                if self.scene is tried or behind:
                    if not (self.settled and self.scene is not self._ahead_of):
                        self.changed.wait(0.25)
                        continue
                    ahead = self._ahead_of = self.scene
                else:
                    scene = tried = self.scene
            if ahead is not None:  # nothing to build: the user looks at a settled scene
                try:
                    self._warm_ahead(ahead, stop)
                except Exception as err:  # a guess, never worth the builder thread
                    warnings.warn(f"editor: compiling ahead failed: {err}", stacklevel=1)
                continue
            try:
                self._warm_up(scene.compile().assembler)
            except (SceneError, MeshError, ValueError):
                continue  # step() reports it when it reaches this scene
            with self._lock:
                self._ready = scene

    def _warm_up(self, asm, quiet: bool = False) -> None:
        """Compile a new kind of scene's kernels here, not in the middle of a Newton step.

        The first scene with a new element set or capacity bucket (the first pin, drag
        or cut) traces that set's JAX kernels, which takes a second or two; doing it
        in the helper thread keeps the previous scene animating meanwhile. ``quiet``:
        ahead of an edit (:meth:`_warm_ahead`), so the page is not told "compiling".
        """
        key = _kind(asm)
        if key in self._warm:
            return
        x = self.x if self.x.shape == (asm.n_nodes, 3) else np.zeros((asm.n_nodes, 3))
        if not quiet:
            with self._lock:  # the page says so: seconds with no new frame otherwise
                self.compiling = True
                self.info_id += 1
                self.changed.notify_all()
        try:
            asm.energy(x)
            asm.energy_gradient(x)
            asm.evaluate(x, HESSIAN)
        finally:
            if not quiet:
                with self._lock:
                    self.compiling = False
                    self.info_id += 1
                    self.changed.notify_all()
        self._warm.add(key)
        # the exact Hessian (the settling tail's and the result check's) after the frames
        # could start: a held drag's frames need only the Gauss-Newton kernels
        asm.evaluate(x, "exact")

    def _warm_ahead(self, scene: Scene, stop: threading.Event) -> None:
        """While the user looks at a settled scene: compile the kernels of the edits most
        likely next, a first drag and a first pin, if the scene has none (measured on
        the glued tube at 20x30, cold compilation cache: a session's first drag waited
        1.6 s for its 4 kernels).
        Models are built directly, not through the model cache, so no design the user
        made is evicted for a guess."""
        asm = scene.compile().assembler
        kind = _kind(asm)
        names = {es.name for es in asm.sets}
        sheet = scene.sheet
        free = np.flatnonzero(~scene.fixed_mask)
        guesses = {}
        if "drag" not in names and len(free):
            node = int(free[-1])
            target = (*sheet.vertices[node], 0.1)  # the kernels do not depend on it
            guesses["drag"] = lambda: scene.drag(node, target)
        if "pin" not in names and sheet.n_triangles > 1:
            c = sheet.vertices[sheet.triangles].mean(1)
            far = int(np.argmax(((c - c[0]) ** 2).sum(1)))
            guesses["pin"] = lambda: scene.add_pin(Handle(tuple(c[0])), Handle(tuple(c[far])))
        for name, guess in guesses.items():
            if stop.is_set() or self.scene is not scene:
                return  # the user moved on: build what they made instead
            if (kind, name) in self._guessed:
                continue  # this kind of scene's guess is compiled (or was refused)
            self._guessed.add((kind, name))
            try:
                self._warm_up(Model(guess()).assembler, quiet=True)
            except (SceneError, MeshError, ValueError):
                continue  # a guess the scene refuses (e.g. a pin handle off a narrow sheet)

    def phase(self) -> str:
        """What the simulation is doing: compiling, solving, checking, settled or error."""
        with self._lock:
            if self.sim_error is not None:
                return "error"
            if self.settled:
                return "checking" if self.checking and self.checks is None else "settled"
            return "compiling" if self.compiling else "solving"

    # ------------------------------------------------------------------ serialisation
    def frame(self) -> dict:
        """Positions for the page: ``x`` is base64 of float32 (n, 3), row-major."""
        with self._lock:
            return {
                "frame": self.frame_id,
                "version": self.version,
                "topology": self.topology,
                "n": int(self.x.shape[0]),
                "x": base64.b64encode(self.x.astype("<f4").tobytes()).decode("ascii"),
                "settled": self.settled,
                "phase": self.phase(),
                "info": self.info_id,
                "iteration": self.iteration,
                "status": self.stats.get("status"),
                # closing stages from the flat sheet: this stage (from 0; -1: the folding
                # of creases first, pins and drags slack) of ``stages``
                "stage": self.stats.get("stage") if self.closing else None,
                "stages": self.stages if self.closing else None,
                # with self-contact, closing from flat: 0 contact-free, 1 with contact
                "contact_phase": self.stats.get("phase") if self.closing else None,
                # between them: the solves putting glued seams' layers in one order (0, …)
                "seam_order": self.stats.get("order") if self.closing else None,
                "checks": self.checks,
                "energy": _num(self.stats.get("energy")),
                "grad_norm": _num(self.stats.get("grad_norm")),
                "ms": _num(self.stats.get("ms", float("nan"))),
                **self._stretch(),
            }

    def _stretch(self) -> dict:
        """``stretch``: base64 float32 (m,), each triangle's largest deviation of a principal
        stretch from 1 (:func:`shelljax.export.principal_stretches`); when asked for."""
        if not self.show_stretch or self.x.shape != (self.scene.sheet.n_nodes, 3):
            return {}
        lo, hi = principal_stretches(self.scene, self.x)
        dev = np.maximum(hi - 1.0, 1.0 - lo)
        return {
            "stretch": base64.b64encode(dev.astype("<f4").tobytes()).decode("ascii"),
            "stretch_max": _num(dev.max(initial=0.0)),
        }

    def state(self, sheet: bool = True) -> dict:
        """The design as JSON-able data (sheet, pins, drags, material, tools' state).

        Args:
            sheet: include the sheet (``vertices`` (n, 2), ``triangles`` (m, 3),
                ``boundary`` loops); a client that has this ``topology`` may skip it.
        """
        with self._lock:
            s, mesh = self.scene, self.scene.sheet
            pins = []
            for p in s.pins:
                ends = []
                for h in (p.a, p.b):
                    try:
                        _, sps = locate_handle(mesh, h)
                        points = [[sp.triangle, *sp.weights] for sp in sps]
                    except MeshError:
                        points = None
                    ends.append(
                        {
                            "center": list(h.center),
                            "angle": h.angle,
                            "size": h.size,
                            "flip": h.flip,
                            "corners": handle_corners(
                                np.asarray(h.center), h.angle, h.size, h.flip
                            ).tolist(),
                            "points": points,
                        }
                    )
                pins.append({"a": ends[0], "b": ends[1]})
            drags = [
                {
                    "rest": _rest_point(mesh, d.point),
                    "node": d.point if isinstance(d.point, int) else None,
                    "point": None
                    if isinstance(d.point, int)
                    else [d.point.triangle, *d.point.weights],
                    "target": list(d.target),
                    "permanent": d.permanent,
                }
                for d in s.drags
            ]
            creases = [[int(c.edge[0]), int(c.edge[1]), c.rest_angle] for c in s.creases]
            out = {
                "creases": creases,
                "version": self.version,
                "topology": self.topology,
                "opened": self.opened,
                "n_nodes": mesh.n_nodes,
                "pins": pins,
                "drags": drags,
                "fixed": [n for n, _ in s.fixed],
                "material": {k: getattr(s.material, k) for k in MATERIAL_KEYS},
                "gravity": s.gravity,
                "self_contact": s.self_contact is not None,
                "ground": s.ground is not None,
                "bending": s.bending,
                "fold_fraction": self.fold_fraction(),
                "cut_preview": list(self.cut_preview),
                "polyline_preview": [list(p) for p in self.polyline_preview],
                "n_cuts": len(s.cuts),
                "can_undo": self.history.can_undo,
                "can_redo": self.history.can_redo,
                "path": str(self.path) if self.path else None,
                "error": self.sim_error,
            }
            if sheet:
                out["vertices"] = mesh.vertices.tolist()
                out["triangles"] = mesh.triangles.tolist()
                out["boundary"] = [loop.tolist() for loop in mesh.boundary_loops]
            return out


def _num(v) -> float | None:
    v = float(v) if v is not None else float("nan")
    return v if np.isfinite(v) else None


def _handle(d: dict) -> Handle:
    try:
        return Handle(
            tuple(d["center"]),
            float(d.get("angle", 0.0)),
            float(d.get("size", 0.05)),
            bool(d.get("flip", False)),
        )
    except MeshError as e:
        raise SceneError(str(e)) from None


def _transfer(old: Scene, x: np.ndarray, new: Scene) -> np.ndarray:
    """Carry positions x (n_old, 3) over to a new sheet.

    A sheet cut along mesh edges: :func:`shelljax.cut.transfer_state` (exact: every
    copy where its original is). A remeshed sheet (a free cut, a fold line): a new node
    at an old node's rest point takes its position, one elsewhere (on the drawn line)
    the old state interpolated at its rest point. An unrelated sheet (a loaded file)
    starts flat.
    """
    from scipy.spatial import cKDTree

    if old.sheet.n_nodes == new.sheet.n_nodes and np.array_equal(
        old.sheet.vertices, new.sheet.vertices
    ):
        return x.copy()
    try:
        return transfer_state(old.sheet, new.sheet, x)
    except MeshError:
        pass
    dist, j = cKDTree(old.sheet.vertices).query(new.sheet.vertices)
    scale = float(np.ptp(new.sheet.vertices, axis=0).max())
    far = dist > 1e-6 * scale
    if far.all():
        return new.initial_state()
    y = np.asarray(x, float)[j].copy()
    T = old.sheet.triangles
    for i in np.flatnonzero(far):
        try:
            p = old.sheet.locate(new.sheet.vertices[i][None])[0]
        except MeshError:
            continue  # off the old sheet: the nearest old node's position
        y[i] = np.asarray(p.weights) @ np.asarray(x, float)[T[p.triangle]]
    return y


def user_message(text: str) -> str:
    """A library message in the editor's terms.

    Pins are numbered from 1 on the page (``1a``, ``1b``) and from 0 in the library;
    numbers print plainly (no ``np.float64(...)``); the ``pins='drop'`` keyword of
    :meth:`Scene.cut` is not offered by the editor, so its advice is left out.
    """
    text = re.sub(r"np\.(?:float|int)\d*\(([^()]*)\)", lambda m: _plain(m[1]), text)
    text = re.sub(r"\bpin (\d+)\b", lambda m: f"pin {int(m[1]) + 1}", text)
    text = re.sub(
        r"\bpins \[([\d, ]+)\]",
        lambda m: "pins " + ", ".join(str(int(v) + 1) for v in m[1].split(",")),
        text,
    )
    return text.replace(", or cut with pins='drop'", "")


def _plain(number: str) -> str:
    try:
        return f"{float(number):.6g}"
    except ValueError:
        return number


def _apart(a: Handle, b: Handle, index: int) -> None:
    """Refuse a pin whose handles overlap: it would glue a spot (nearly) to itself."""
    gap = float(np.hypot(a.center[0] - b.center[0], a.center[1] - b.center[1]))
    if gap < a.size + b.size:
        raise SceneError(
            f"pin {index}: handles a and b overlap ({gap:.3g} apart, size {a.size:.3g}): "
            "a pin glues two different spots; place b further away or make the handles smaller"
        )


def _cut_something(old: Scene, new: Scene) -> Scene:
    """``new``, unless the cut changed nothing (along the border or an earlier cut)."""
    # a cut opens the paper: the outline grows by twice the cut's length; one along the
    # border (or an earlier cut) leaves it as long as it was, even where a free cut
    # remeshed the sheet around it
    grown = _outline_length(new.sheet) - _outline_length(old.sheet)
    scale = float(np.ptp(old.sheet.vertices, axis=0).max())
    if new.sheet is old.sheet or grown <= 1e-9 * scale:
        raise SceneError(
            "nothing to cut: the path runs along the sheet's border or an earlier cut; "
            "draw it across the paper"
        )
    return new


def _outline_length(sheet) -> float:
    """Total length of the sheet's boundary loops (outline, holes and cut sides)."""
    v = sheet.vertices
    return float(
        sum(
            np.linalg.norm(v[np.roll(loop, -1)] - v[loop], axis=1).sum()
            for loop in sheet.boundary_loops
        )
    )


def _rest_point(mesh, point) -> list[float]:
    """Template position (2,) of a drag's point (a node id or a SurfacePoint)."""
    if isinstance(point, int):
        return mesh.vertices[point].tolist()
    tri = mesh.triangles[point.triangle]
    return (np.asarray(point.weights) @ mesh.vertices[tri]).tolist()
