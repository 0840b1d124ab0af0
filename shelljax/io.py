"""Scene files: versioned plain JSON, written atomically, read without executing anything.

Layout (version 2; a file without version-2 fields is written as version 1)::

    {"format": "shelljax-scene", "version": 1,
     "template": {"kind": "rectangle", "width": 2.1, ...}        # or {"kind": "mesh",
                                                                  #  "vertices": [[x, y], ...],
                                                                  #  "triangles": [[i, j, k], ...]}
     "cuts": [[n0, n1, ...], ...],          # replayed on load through Scene.cut
     "pins": [{"a": {"center": [x, y], "angle": 0.0, "size": 0.05, "flip": false},
               "b": {...}}, ...],
     "drags": [{"point": 12 | {"triangle": 3, "weights": [w0, w1, w2]},
                "target": [x, y, z], "permanent": false}, ...],
     "fixed": [[node, [x, y, z]], ...], "loads": [...], "creases": [...],
     "material": {"lam": 0.5, ...}, "gravity": false, ...,
     "self_contact": {"dhat": 0.0102, "stiffness": 100.0},  # or null: contact-free; a
                                            # file without it (older) is contact-free too
     "rest_shape": [[x, y, z], ...],        # version 2, optional: one per node (after cuts)
     "sheet_check": {"n_nodes": n, "n_triangles": m},
     "solve": {"max_step": 0.1},            # optional solver options for ``shelljax run``
     "state": {"version": 1, "x": [[x, y, z], ...]}}  # optional 3D shape (n, 3), e.g.
                                                       # the editor's, its next solve start

Every :class:`~shelljax.scene.Scene` dataclass field except ``sheet`` (rebuilt from
``template`` + ``cuts``) is written generically from its value and read back driven by
the field's type hint, so fields added to ``Scene`` later are covered automatically; a
value whose type the codec does not know is refused on save. Floats are written with
``repr`` precision, so a loaded scene has exactly the same energy at the same x.

Reading is validated in one place, :func:`from_dict`: each record goes through the
API's own checks (``Material``/``Handle``/``Crease``/``Ground`` constructors,
:meth:`Scene.add_pin`, :meth:`Scene.fix`, :meth:`Scene.force`, :meth:`Scene.with_bending`,
the drag point check of :meth:`Scene.drag`), and anything a sequence of API calls
could not have produced (duplicate fixed nodes or creases, a temporary drag followed by
another drag of its point) is refused. Every failure is a :class:`SceneFileError` whose
message starts with the JSON path of the field (``pins[2].a.center: ...``).

Size limits (module constants, read at each call, so a caller may raise them): each is
checked before the work it bounds is done, so a small file cannot make the loader run
for minutes or allocate gigabytes.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import math
import os
import re
import types
import typing
from pathlib import Path

import numpy as np

from .elements.hinge import hinge_of_edges
from .fileio import atomic_write
from .mesh import MeshError, Sheet, SurfacePoint

__all__ = ["save", "load", "load_with_options", "to_dict", "from_dict", "SceneFileError"]

FORMAT = "shelljax-scene"
VERSION = 2
#: scene fields that need a version-2 reader; a scene without them is written as
#: version 1, so older shelljax versions still read it
_VERSION_2_FIELDS = ("rest_shape", "moments")
SOLVE_OPTIONS = {
    "hessian": str,
    "gtol": float,
    "rtol": float,
    "max_iter": int,
    "linear_solver": str,
    "max_step": float,
    "switch_patience": int,
    "switch_stall": float,
    "definite": bool,
    "stages": int,  # Model.solve: closing stages from the flat sheet
    "restarts": int,  # Model.solve: closings tried again when one passes through itself
}
_HEADER = ("format", "version", "template", "sheet_check", "solve", "state")
#: version of the optional ``state`` record (the simulated positions stored beside the scene)
STATE_VERSION = 1

#: largest scene file read, in bytes (checked before reading)
MAX_FILE_BYTES = 32 * 2**20
#: deepest nesting of JSON lists/objects (the format itself needs 5)
MAX_DEPTH = 16
#: most nodes / triangles of the template sheet, counted before the sheet is built
#: (building costs ~25 µs and ~1.5 kB per node; the largest benchmark sheet, 240x360,
#: has 87k nodes)
MAX_NODES = 200_000
MAX_TRIANGLES = 400_000
#: most items in any other list of the file (drags, fixed nodes, loads, creases, the
#: nodes of one load, the nodes of one cut)
MAX_RECORDS = 100_000
#: most pins (each is located by a walk through the mesh: ~1-6 ms)
MAX_PINS = 1_000
#: most cuts, and most (cuts x template nodes): each replayed cut rebuilds the sheet
MAX_CUTS = 1_000
MAX_CUT_WORK = 2_000_000
#: largest |coordinate| or length (template sizes and vertices, pin centres and sizes,
#: drag targets, fixed positions, ground height and contact distances): beyond it the
#: squared lengths and areas of the mesh checks and energies overflow
MAX_COORD = 1e9
_INT_LIMIT = 2**63  # integers are node/triangle ids and counts: int64


class SceneFileError(ValueError):
    """A scene file is unreadable, malformed or has a wrong value; the message names the field."""


class _Bad(Exception):
    """A wrong value; ``path`` (field names and list indices) is filled in while unwinding."""

    def __init__(self, msg: str, *path):
        super().__init__(msg)
        self.msg = msg
        self.path = list(path)

    def error(self) -> SceneFileError:
        return SceneFileError(f"{_path_text(self.path)}: {self.msg}")


def _path_text(path) -> str:
    if not path:
        return "scene file"
    out = str(path[0])
    for p in path[1:]:
        out += f"[{p}]" if isinstance(p, int) else f".{p}"
    return out


def _within(key, fn, *args):
    """``fn(*args)``, with ``key`` put in front of the path of a :class:`_Bad` it raises."""
    try:
        return fn(*args)
    except _Bad as e:
        e.path.insert(0, key)
        raise


# ------------------------------------------------------------------ encoding
def _encode(v, where: str):
    """JSON-native form of a field value (dataclasses as objects over their fields)."""
    if v is None or isinstance(v, (bool, str)):
        return v
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        f = float(v)
        if not np.isfinite(f):
            raise SceneFileError(f"{where}: cannot save non-finite number {f}")
        return f
    if isinstance(v, np.ndarray):
        return _encode(v.tolist(), where)
    if isinstance(v, (tuple, list)):
        return [_encode(t, f"{where}[{i}]") for i, t in enumerate(v)]
    if isinstance(v, dict):
        out = {}
        for k, t in v.items():
            if not isinstance(k, str):
                raise SceneFileError(f"{where}: dict keys must be strings, got {k!r}")
            out[k] = _encode(t, f"{where}.{k}")
        return out
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {f.name: _encode(getattr(v, f.name), f"{where}.{f.name}") for f in _fields(v)}
    raise SceneFileError(f"{where}: cannot save a value of type {type(v).__name__}")


def _fields(obj_or_cls):
    return [f for f in dataclasses.fields(obj_or_cls) if f.init]


# ------------------------------------------------------------------ JSON text
class _Marker:
    """Stands in for a JSON value the parse refused (found and named by :func:`_find_marker`)."""

    def __init__(self, msg: str):
        self.msg = msg


class _DupKeys(dict):
    """A JSON object that repeated a key (the marker walk reports it)."""

    key: str = ""


class _Parser:
    """json.loads hooks: non-finite numbers, oversized integers and repeated keys become
    markers (the walk that names their field runs only when one was made)."""

    def __init__(self):
        self.bad = False

    def float(self, s: str):
        f = float(s)
        if math.isfinite(f):
            return f
        self.bad = True
        return _Marker(f"the number {s[:40]} overflows (numbers must be finite)")

    def int(self, s: str):
        digits = len(s.lstrip("-"))
        if digits <= 19:
            v = int(s)
            if -_INT_LIMIT <= v < _INT_LIMIT:
                return v
        self.bad = True
        return _Marker(
            f"the integer {s[:25]}{'...' if len(s) > 25 else ''} ({digits} digits) "
            f"is out of range (|n| must be < 2**63)"
        )

    def constant(self, s: str):
        self.bad = True
        return _Marker(f"{s} is not allowed (numbers must be finite)")

    def pairs(self, pairs):
        d = dict(pairs)
        if len(d) == len(pairs):
            return d
        self.bad = True
        seen = set()
        dup = next(k for k, _ in pairs if k in seen or seen.add(k))
        out = _DupKeys(d)
        out.key = dup
        return out


def _find_marker(data) -> _Bad | None:
    """The first refused value in document order, with its path (iterative: no recursion)."""
    stack = [(data, [])]
    while stack:
        v, path = stack.pop()
        if isinstance(v, _Marker):
            return _Bad(v.msg, *path)
        if isinstance(v, _DupKeys):
            return _Bad("this key appears twice in its object", *path, v.key)
        if isinstance(v, dict):
            stack.extend((t, path + [k]) for k, t in reversed(v.items()))
        elif isinstance(v, list):
            stack.extend((t, path + [i]) for i, t in reversed(list(enumerate(v))))
    return None


# a literal that may overflow a float (3-digit exponent, or 19+ digits) or an int64:
# only then are numbers parsed by (slower) Python hooks
_LONG_NUMBER = re.compile(rb"\d{19}|[eE][+-]?\d{3}")
_ESCAPE = re.compile(rb"\\.", re.DOTALL)
_STRING = re.compile(rb'"[^"]*"')
_NOT_BRACKETS = bytes(b for b in range(256) if b not in b"[]{}")
_TOKEN = re.compile(rb'"[^"]*"|[\[\]{},:]')


def _check_depth(raw: bytes) -> None:
    """Refuse nesting deeper than MAX_DEPTH before parsing (json recurses per level).

    Linear in the file: escapes, then strings, are cut out (so brackets inside strings do
    not count), and the depth is a running sum over the remaining brackets.
    """
    unescaped = _ESCAPE.sub(b"", raw)
    brackets = np.frombuffer(_STRING.sub(b"", unescaped).translate(None, _NOT_BRACKETS), np.uint8)
    depth = 0
    for i in range(0, len(brackets), 2**20):
        c = brackets[i : i + 2**20]
        run = depth + np.cumsum(np.where((c == ord("]")) | (c == ord("}")), -1, 1))
        if run.max() > MAX_DEPTH:
            raise _Bad(
                f"nested more than MAX_DEPTH={MAX_DEPTH} levels deep", *_deep_path(unescaped)
            )
        depth = int(run[-1])


def _deep_path(text: bytes) -> list:
    """Path to the first list/object nested deeper than MAX_DEPTH (text without escapes)."""
    stack: list[list] = []  # per open container: [is_list, current key or index]
    last = b'""'
    for m in _TOKEN.finditer(text):
        t = m.group()
        if t[0] == ord('"'):
            last = t
        elif t == b":":
            if stack and not stack[-1][0]:
                stack[-1][1] = last[1:-1].decode("utf-8", "replace")
        elif t == b",":
            if stack and stack[-1][0]:
                stack[-1][1] += 1
        elif t in (b"[", b"{"):
            if len(stack) >= MAX_DEPTH:
                break
            stack.append([t == b"[", 0 if t == b"[" else "?"])
        elif stack:
            stack.pop()
    return [k for _, k in stack]


def _parse(raw: bytes, path: Path):
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise SceneFileError(f"{path}: not UTF-8 text ({e.reason} at byte {e.start})") from None
    try:
        _check_depth(raw)
    except _Bad as e:
        raise e.error() from None
    hooks = _Parser()
    numbers = {}
    if _LONG_NUMBER.search(raw):  # else every literal is finite and |int| < 10**18: no hooks
        numbers = {"parse_float": hooks.float, "parse_int": hooks.int}
    try:
        data = json.loads(
            text, parse_constant=hooks.constant, object_pairs_hook=hooks.pairs, **numbers
        )
    except json.JSONDecodeError as e:
        raise SceneFileError(
            f"{path}: not valid JSON (truncated or corrupted?): {e.msg} at line {e.lineno} "
            f"column {e.colno}"
        ) from None
    except RecursionError:  # MAX_DEPTH raised above what this stack allows
        raise SceneFileError(f"{path}: nested too deeply for this Python stack") from None
    if hooks.bad:
        bad = _find_marker(data)
        if bad is not None:
            raise bad.error()
    return data


# ------------------------------------------------------------------ decoding (type-driven)
def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _describe(tp) -> str:
    if tp is float:
        return "a number"
    if tp is int:
        return "an integer"
    if tp is bool:
        return "true or false"
    if tp is str:
        return "a string"
    if tp is type(None):
        return "null"
    if dataclasses.is_dataclass(tp):
        return f"an object ({tp.__name__})"
    return str(tp).replace("typing.", "")


def _json_type(v) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, (int, float)):
        return f"the number {v}"[:60]
    if isinstance(v, str):
        return f"the string {v!r}"[:60]
    if isinstance(v, (list, tuple)):
        return f"a list of {len(v)} items"
    if isinstance(v, dict):
        return "an object"
    return f"a value of type {type(v).__name__}"


def _int(v) -> int:
    if not isinstance(v, int) or isinstance(v, bool):
        raise _Bad(f"expected an integer, got {_json_type(v)}")
    if not -_INT_LIMIT <= v < _INT_LIMIT:
        raise _Bad(f"the integer {v} is out of range (|n| must be < 2**63)")
    return int(v)


def _float(v) -> float:
    if isinstance(v, float):
        if not math.isfinite(v):
            raise _Bad(f"expected a finite number, got {v}")
        return float(v)
    if isinstance(v, int) and not isinstance(v, bool):
        return float(_int(v))
    raise _Bad(f"expected a number, got {_json_type(v)}")


def _bool(v) -> bool:
    if not isinstance(v, bool):
        raise _Bad(f"expected true or false, got {_json_type(v)}")
    return v


def _str(v) -> str:
    if not isinstance(v, str):
        raise _Bad(f"expected a string, got {_json_type(v)}")
    return v


def _none(v) -> None:
    if v is not None:
        raise _Bad(f"expected null, got {_json_type(v)}")
    return None


def _list(v, what: str = "a list", limit: int | None = None) -> list:
    if not isinstance(v, (list, tuple)):
        raise _Bad(f"expected {what}, got {_json_type(v)}")
    limit = MAX_RECORDS if limit is None else limit
    if len(v) > limit:
        raise _Bad(f"{len(v)} items, more than the limit of {limit}")
    return v


def _plain(v, depth: int = 0):
    """A free-form JSON value, lists frozen into tuples (nesting bounded by MAX_DEPTH)."""
    if depth > MAX_DEPTH:
        raise _Bad(f"nested more than MAX_DEPTH={MAX_DEPTH} levels deep")
    if isinstance(v, (list, tuple)):
        return tuple(_within(i, _plain, t, depth + 1) for i, t in enumerate(_list(v)))
    if isinstance(v, dict):
        return {_str(k): _within(k, _plain, t, depth + 1) for k, t in v.items()}
    if isinstance(v, float):
        return _float(v)
    if isinstance(v, int) and not isinstance(v, bool):
        return _int(v)
    if v is None or isinstance(v, (bool, str)):
        return v
    raise _Bad(f"expected a JSON value, got {_json_type(v)}")


_DECODERS: dict = {}  # type hint -> decoder; built once per type, holds no scene data


def _decoder(tp):
    """Function decoding a JSON value of type hint ``tp`` (raises :class:`_Bad`)."""
    f = _DECODERS.get(tp)
    if f is None:
        f = _DECODERS[tp] = _make_decoder(tp)
    return f


def _make_decoder(tp):
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    simple = {int: _int, float: _float, bool: _bool, str: _str, type(None): _none}
    if tp in simple:
        return simple[tp]
    if tp is typing.Any or tp is tuple or tp is dict:
        return _plain
    if origin in (typing.Union, types.UnionType):
        alts = [(a, _decoder(a)) for a in args]
        expected = " or ".join(_describe(a) for a in args)

        def union(v):
            fits = [d for a, d in alts if _kind_fits(v, a)]  # few alternatives: cheap
            if len(fits) == 1:  # one alternative has the value's JSON kind: its own error
                return fits[0](v)
            for d in fits:
                try:
                    return d(v)
                except _Bad:
                    pass
            raise _Bad(f"expected {expected}, got {_json_type(v)}")

        return union
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            item = _decoder(args[0])

            def var_tuple(v):
                out = []
                for i, t in enumerate(_list(v)):
                    try:
                        out.append(item(t))
                    except _Bad as e:
                        e.path.insert(0, i)
                        raise
                return tuple(out)

            return var_tuple
        items = [_decoder(a) for a in args]
        what = (
            f"{len(args)} numbers"
            if all(a is float for a in args)
            else f"a list of {len(args)} items"
        )

        def fixed_tuple(v):
            if not isinstance(v, (list, tuple)):
                raise _Bad(f"expected {what}, got {_json_type(v)}")
            if len(v) != len(items):
                raise _Bad(f"expected {what}, got {len(v)} items")
            out = []
            for i, (d, t) in enumerate(zip(items, v, strict=True)):
                try:
                    out.append(d(t))
                except _Bad as e:
                    e.path.insert(0, i)
                    raise
            return tuple(out)

        return fixed_tuple
    if origin is dict:
        return _plain
    if dataclasses.is_dataclass(tp):
        return _dataclass_decoder(tp)

    def unknown(v):
        raise _Bad(f"this shelljax cannot read values of type {tp}")

    return unknown


def _dataclass_decoder(cls):
    hints = typing.get_type_hints(cls)
    fields = {f.name: (_decoder(hints[f.name]), f) for f in _fields(cls)}
    required = [
        n
        for n, (_, f) in fields.items()
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    ]

    def decode(v):
        if not isinstance(v, dict):
            raise _Bad(f"expected an object ({cls.__name__}), got {_json_type(v)}")
        for k in v:
            if k not in fields:
                raise _Bad(f"unknown field {k!r} for {cls.__name__}")
        for k in required:
            if k not in v:
                raise _Bad("missing", k)
        kw = {}
        for k, t in v.items():
            try:
                kw[k] = fields[k][0](t)
            except _Bad as e:
                e.path.insert(0, k)
                raise
        try:
            return cls(**kw)
        except (ValueError, TypeError) as e:  # MeshError and SceneError are ValueErrors
            raise _Bad(str(e)) from None

    return decode


def _kind_fits(v, tp) -> bool:
    """Whether JSON value v has the kind (object, list, number, ...) that hint tp reads."""
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp) or tp is dict or origin is dict:
        return isinstance(v, dict)
    if tp is tuple or origin is tuple:
        return isinstance(v, (list, tuple))
    if tp is bool:
        return isinstance(v, bool)
    if tp in (int, float):
        return _is_number(v)
    if tp is str:
        return isinstance(v, str)
    if tp is type(None):
        return v is None
    return True


def _coords(values, *path) -> None:
    """Refuse a coordinate or length beyond MAX_COORD (``path`` names the field)."""
    for i, c in enumerate(values):
        if abs(c) > MAX_COORD:
            where = list(path) + ([i] if len(values) > 1 else [])
            raise _Bad(f"{c} is beyond MAX_COORD={MAX_COORD:g}", *where)


# ------------------------------------------------------------------ templates
def _template_dict(scene) -> tuple[dict, bool]:
    """(template, replay cuts?) for a scene; scenes built from a bare Sheet store its mesh."""
    if scene.template is not None:
        return _encode(scene.template, "template"), True
    s = scene.sheet
    return {"kind": "mesh", "vertices": s.vertices.tolist(), "triangles": s.triangles.tolist()}, (
        False
    )


_RECT_DEFAULTS = {
    k: p.default
    for k, p in inspect.signature(Sheet.rectangle).parameters.items()
    if p.default is not inspect.Parameter.empty
}


def _rectangle_counts(nx: int, ny: int, pattern: str) -> tuple[int, int]:
    """(nodes, triangles) :meth:`Sheet.rectangle` makes, as Python ints (nothing built)."""
    if pattern == "equilateral":  # odd rows have one node more
        return (ny // 2 + 1) * (nx + 1) + ((ny + 1) // 2) * (nx + 2), ny * (2 * nx + 1)
    return (nx + 1) * (ny + 1), 2 * nx * ny


def _plan_template(t):
    """(build, n_nodes, n_triangles, scene template, cuts applied?) with every size checked.

    ``build()`` makes the sheet; nothing proportional to the sheet's size is allocated
    before the node and triangle counts are known to be within MAX_NODES / MAX_TRIANGLES.
    """
    if not isinstance(t, dict):
        raise _Bad(f"expected an object, got {_json_type(t)}")
    t = dict(t)
    applied = _within("cuts_applied", _bool, t.pop("cuts_applied", False))
    kind = t.get("kind")
    if kind == "rectangle":
        types_ = {"width": _float, "height": _float, "nx": _int, "ny": _int, "pattern": _str}
        for k in t:
            if k != "kind" and k not in types_:
                raise _Bad(f"unknown field {k!r} for a rectangle")
        kw = {k: _within(k, types_[k], t[k]) for k in types_ if k in t}
        for k in ("width", "height"):
            if k in kw:
                _coords([kw[k]], k)
        full = {**_RECT_DEFAULTS, **kw}
        n = m = 0
        if full["nx"] >= 1 and full["ny"] >= 1:  # else Sheet.rectangle says what is wrong
            n, m = _rectangle_counts(full["nx"], full["ny"], full["pattern"])
            _limit_sheet(n, m, f"nx={full['nx']}, ny={full['ny']} gives")

        def build():
            return Sheet.rectangle(**kw)

        return build, n, m, t, applied
    if kind == "mesh":
        for k in t:
            if k not in ("kind", "vertices", "triangles"):
                raise _Bad(f"unknown field {k!r} for a mesh")
        for k in ("vertices", "triangles"):
            if k not in t:
                raise _Bad("missing", k)
        v, tr = t["vertices"], t["triangles"]
        for k, items in (("vertices", v), ("triangles", tr)):
            if not isinstance(items, list):
                raise _Bad(f"expected a list, got {_json_type(items)}", k)
        _limit_sheet(len(v), len(tr), "the mesh has")
        for i, p in enumerate(v):
            if not (isinstance(p, list) and len(p) == 2 and _is_number(p[0]) and _is_number(p[1])):
                raise _Bad(f"expected [x, y] numbers, got {_json_type(p)}", "vertices", i)
        for i, p in enumerate(tr):
            if not (isinstance(p, list) and len(p) == 3 and all(map(_is_id, p))):
                raise _Bad(f"expected [i, j, k] integers, got {_json_type(p)}", "triangles", i)
        # int64 ids (checked above) and finite floats: the arrays cannot overflow
        va = np.array(v, float).reshape(-1, 2)
        ta = np.array(tr, np.int64).reshape(-1, 3)
        far = ~(np.abs(va) <= MAX_COORD)  # also catches inf/nan given to from_dict
        if far.any():
            i = int(np.argmax(far.any(axis=1)))
            _within("vertices", _within, i, _coords, va[i].tolist())
            raise _Bad(f"expected finite numbers, got {va[i].tolist()}", "vertices", i)

        def build():
            return Sheet(va, ta)

        return build, len(v), len(tr), None, applied
    raise _Bad(f"expected 'rectangle' or 'mesh', got {_json_type(kind)}", "kind")


def _is_id(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and -_INT_LIMIT <= v < _INT_LIMIT


def _limit_sheet(n: int, m: int, what: str) -> None:
    if n > MAX_NODES:
        raise _Bad(f"{what} {n} nodes, more than MAX_NODES={MAX_NODES}")
    if m > MAX_TRIANGLES:
        raise _Bad(f"{what} {m} triangles, more than MAX_TRIANGLES={MAX_TRIANGLES}")


# ------------------------------------------------------------------ public API
#: Scene fields a scene file does not hold as such (the sheet is rebuilt from the template)
_NOT_STORED = ("sheet", "template", "extras")


def to_dict(scene, solve: dict | None = None, state=None) -> dict:
    """The JSON-native dict of a scene file (see the module docstring).

    Args:
        solve: optional solver options stored for ``shelljax run`` (keys of
            :data:`SOLVE_OPTIONS`).
        state: optional positions (n, 3) of the scene's nodes (e.g. the editor's
            current shape), stored as the ``state`` record.
    Raises:
        SceneFileError: a field holds a value the format cannot represent.
    """
    from .scene import Scene

    template, replay = _template_dict(scene)
    version = 2 if any(getattr(scene, f) for f in _VERSION_2_FIELDS) else 1
    out = {"format": FORMAT, "version": version, "template": template}
    if not replay and scene.cuts:
        template["cuts_applied"] = True  # the stored mesh already has the cuts
    if scene.extras:
        raise SceneFileError(
            f"extras: element-type data {[k for k, _ in scene.extras]} is not stored in "
            "scene files (docs/elements.md); remove it (Scene.with_extra(name, None)) to save"
        )
    for f in _fields(Scene):
        if f.name in _NOT_STORED or (f.name in _VERSION_2_FIELDS and version < 2):
            continue
        out[f.name] = _encode(getattr(scene, f.name), f.name)
    out["sheet_check"] = {"n_nodes": scene.sheet.n_nodes, "n_triangles": scene.sheet.n_triangles}
    if solve:
        out["solve"] = _encode(_check_solve(solve, "solve"), "solve")
    if state is not None:
        x = np.asarray(state, dtype=float)
        n = scene.sheet.n_nodes
        if x.shape != (n, 3) or not np.all(np.abs(x) <= MAX_COORD):
            raise SceneFileError(
                f"state: expected finite positions of shape ({n}, 3) within MAX_COORD, "
                f"got shape {x.shape}"
            )
        out["state"] = {"version": STATE_VERSION, "x": x.tolist()}
    return out


def _plan_state(v):
    """The ``state`` record's rows, checked for form before the sheet is built."""
    if not isinstance(v, dict) or set(v) != {"version", "x"}:
        raise _Bad(f"expected {{'version': {STATE_VERSION}, 'x': [[x, y, z], ...]}}")
    ver = _within("version", _int, v["version"])
    if ver != STATE_VERSION:
        raise _Bad(f"this shelljax reads state version {STATE_VERSION}, got {ver}", "version")
    rows = _within("x", _list, v["x"], "a list", MAX_NODES)
    for i, r in enumerate(rows):
        if not (isinstance(r, list) and len(r) == 3 and all(_is_number(c) for c in r)):
            raise _Bad("expected [x, y, z] (three numbers)", "x", i)
    x = np.array(rows, dtype=float).reshape(len(rows), 3)
    bad = ~(np.abs(x) <= MAX_COORD)
    if bad.any():
        i, k = np.argwhere(bad)[0]
        raise _Bad(f"{x[i, k]} is beyond MAX_COORD={MAX_COORD:g}", "x", int(i), int(k))
    return x


def _solve_rule(name: str, v) -> str | None:
    """Why solver option ``name`` cannot be ``v`` (None if it can): the solver's own rule."""
    from .model import check_closing
    from .newton import check_options

    try:
        # stages and restarts are Model.solve's, the rest Newton's
        (check_closing if name in ("stages", "restarts") else check_options)(**{name: v})
    except ValueError as e:
        return str(e)
    return None


def _check_solve(opts, where: str) -> dict:
    """Checked solver options; a null value means the solver's default (left out)."""
    try:
        if not isinstance(opts, dict):
            raise _Bad(f"expected an object, got {_json_type(opts)}")
        out = {}
        for k, v in opts.items():
            if k not in SOLVE_OPTIONS:
                raise _Bad(f"unknown solver option (known: {', '.join(SOLVE_OPTIONS)})", k)
            if v is None:
                continue
            tp = SOLVE_OPTIONS[k]
            if tp is float and isinstance(v, (np.floating, np.integer)):
                v = float(v)
            v = _within(k, _decoder(tp), v)
            why = _solve_rule(k, v)
            if why is not None:
                raise _Bad(why, k)
            out[k] = v
        return out
    except _Bad as e:
        e.path.insert(0, where)
        raise e.error() from None


def from_dict(data, *, with_state: bool = False) -> tuple:
    """(scene, solve options) from a scene file's dict. Raises :class:`SceneFileError`.

    With ``with_state``: (scene, solve options, x), x the stored ``state`` positions
    (n, 3) or None when the file has none. The record is validated either way.
    """
    try:
        out = _from_dict(data)
    except _Bad as e:
        raise e.error() from None
    return out if with_state else out[:2]


def _from_dict(data) -> tuple:
    from .scene import Scene

    if not isinstance(data, dict):
        raise _Bad(f"expected a JSON object, got {_json_type(data)}")
    if data.get("format") != FORMAT:
        raise _Bad(f"expected {FORMAT!r}, got {_json_type(data.get('format'))}", "format")
    ver = _within("version", _int, data.get("version"))
    if not 1 <= ver <= VERSION:
        raise _Bad(
            f"this shelljax reads version 1 to {VERSION} scene files, got version {ver}",
            "version",
        )
    if ver < 2:
        for k in _VERSION_2_FIELDS:
            if k in data:
                raise _Bad(f"is a version-2 field, but the file says version {ver}", k)
    if "template" not in data:
        raise _Bad("missing", "template")
    hints = typing.get_type_hints(Scene)
    fields = [f.name for f in _fields(Scene) if f.name not in _NOT_STORED]
    for k in data:
        if k not in fields and k not in _HEADER:
            raise _Bad("unknown field", k)
    build, n_nodes, _, tpl, applied = _within("template", _plan_template, data["template"])
    # record counts before any record object is made
    limits = {"pins": MAX_PINS, "cuts": MAX_CUTS, "rest_shape": MAX_NODES}
    for k in fields:
        if isinstance(data.get(k), list):
            _within(k, _list, data[k], "a list", limits.get(k))
    cuts = _within("cuts", _decode_cuts, data.get("cuts", []))
    if cuts and not applied and len(cuts) * n_nodes > MAX_CUT_WORK:
        raise _Bad(
            f"{len(cuts)} cuts of a {n_nodes}-node sheet: cuts x nodes is more than "
            f"MAX_CUT_WORK={MAX_CUT_WORK} (each replayed cut rebuilds the sheet)",
            "cuts",
        )
    decoders = {k: _decoder(hints[k]) for k in fields} | {"rest_shape": _decode_points}
    kw = {k: _within(k, decoders[k], data[k]) for k in fields if k in data and k != "cuts"}
    # files from before self-contact existed (no field) were contact-free, and stay so;
    # every file written since stores the field (null: off)
    kw.setdefault("self_contact", None)
    if "cuts" in data:
        kw["cuts"] = cuts
    solve = {} if data.get("solve") is None else _check_solve(data["solve"], "solve")
    state = None if data.get("state") is None else _within("state", _plan_state, data["state"])

    try:
        sheet = build()
    except MeshError as e:
        raise _Bad(str(e), "template") from None
    scene = Scene(sheet, template=tpl)
    if not applied:
        for i, c in enumerate(cuts):
            try:
                scene = scene.cut(list(c))
            except (ValueError, TypeError) as e:  # SceneError, MeshError
                raise _Bad(str(e), "cuts", i) from None
    chk = data.get("sheet_check")
    if chk is not None:
        got = {"n_nodes": scene.sheet.n_nodes, "n_triangles": scene.sheet.n_triangles}
        if not (isinstance(chk, dict) and set(chk) == set(got)):
            raise _Bad(
                f"expected {{'n_nodes': n, 'n_triangles': m}}, got {_json_type(chk)}", "sheet_check"
            )
        for k, v in chk.items():
            _within("sheet_check", _within, k, _int, v)
        if chk != got:
            raise _Bad(f"file says {chk}, template and cuts give {got}", "sheet_check")
    if state is not None and len(state) != scene.sheet.n_nodes:
        raise _Bad(
            f"{len(state)} positions for a sheet of {scene.sheet.n_nodes} nodes", "state", "x"
        )
    for name, check in _CHECKS.items():
        if name in kw:
            kw[name] = _within(name, check, scene, kw[name])
    return dataclasses.replace(scene, **kw), solve, state


# ------------------------------------------------------------------ record checks (API rules)
def _decode_cuts(v) -> tuple[tuple[int, ...], ...]:
    """The cut history: node paths, as :attr:`Scene.cuts` holds them."""
    path = _decoder(tuple[int, ...])
    return tuple(_within(i, path, c) for i, c in enumerate(_list(v, "a list", MAX_CUTS)))


def _check_pins(scene, pins):
    from . import pins as _pins
    from .scene import SceneError

    for i, p in enumerate(pins):
        for side in ("a", "b"):
            h = getattr(p, side)
            _coords(h.center, i, side, "center")
            _coords([h.size], i, side, "size")
        try:
            scene.add_pin(p.a, p.b)  # its checks only: pins are set all at once below
        except SceneError as e:
            msg, where = str(e), [i, "b", "size"]  # the one rule left when both handles locate
            for side in ("a", "b"):
                h = getattr(p, side)
                try:
                    _pins.locate_handle(scene.sheet, h)
                except MeshError as me:
                    msg, where = str(me), [i, side]
                    try:
                        scene.sheet.locate(np.asarray(h.center)[None])
                    except MeshError:
                        where.append("center")  # the centre itself is off the sheet
                    break
            raise _Bad(msg, *where) from None
    return pins


def _check_drags(scene, drags):
    from .scene import SceneError

    nodes = [d.point for d in drags if not isinstance(d.point, SurfacePoint)]
    try:
        scene.sheet._check_nodes(np.array(nodes, np.int64))  # Scene._point's node check, at once
        node_ok = True
    except MeshError:
        node_ok = False  # the loop below names the drag
    temporary: dict = {}  # point -> index of its temporary drag
    for i, d in enumerate(drags):
        p = d.point
        _coords(d.target, i, "target")
        try:
            if isinstance(p, SurfacePoint) or not node_ok:
                p = scene._point(p)  # Scene.drag's check of the point
        except SceneError as e:
            where = [i, "point"]
            if isinstance(d.point, SurfacePoint):
                ok = 0 <= d.point.triangle < scene.sheet.n_triangles
                where.append("weights" if ok else "triangle")
            raise _Bad(str(e), *where) from None
        j = temporary.get(p)
        if j is not None:
            raise _Bad(
                f"drags[{j}] is a temporary drag of the same point, and a new drag of a "
                "point replaces its temporary drag (Scene.drag)",
                i,
                "point",
            )
        if not d.permanent:
            temporary[p] = i
    return drags


def _check_fixed(scene, fixed):
    from .scene import SceneError

    if not fixed:
        return fixed
    seen: dict = {}
    for i, (n, pos) in enumerate(fixed):
        if n in seen:
            raise _Bad(f"node {n} is fixed twice (also fixed[{seen[n]}])", i, 0)
        seen[n] = i
        _coords(pos, i, 1)
    try:
        return scene.fix([n for n, _ in fixed], [p for _, p in fixed]).fixed
    except SceneError as e:
        for i, (n, pos) in enumerate(fixed):  # name the first record Scene.fix refuses
            try:
                scene.fix([n], [pos])
            except SceneError as e1:
                raise _Bad(str(e1), i, 0) from None
        raise _Bad(str(e)) from None


def _check_loads(scene, loads):
    from .scene import SceneError

    out = []
    for i, ld in enumerate(loads):
        try:
            out.append(scene.force(list(ld.nodes), ld.vector).loads[-1])
        except SceneError as e:
            raise _Bad(str(e), i, "nodes") from None
    return tuple(out)


def _check_creases(scene, creases):
    """Creases on interior edges, each edge once (as Scene.crease keeps them: sorted pair)."""
    from .scene import Crease

    if not creases:
        return creases
    sheet = scene.sheet
    n = sheet.n_nodes
    edges = [tuple(sorted(c.edge)) for c in creases]
    seen: dict = {}
    for i, e in enumerate(edges):
        if e in seen:
            raise _Bad(f"edge {e} has two creases (also creases[{seen[e]}])", i, "edge")
        seen[e] = i
    # Scene.crease's interior-edge test, for all creases at once
    inside = np.array([0 <= a < b < n for a, b in edges])
    interior = inside.copy()
    if inside.any():
        interior[inside] = hinge_of_edges(sheet, np.array(edges)[inside]) >= 0
    if not interior.all():
        i = int(np.argmin(interior))
        raise _Bad(f"{edges[i]} is not an interior edge of the sheet", i, "edge")
    return tuple(
        c if c.edge == e else Crease(e, c.rest_angle, c.stiffness)
        for c, e in zip(creases, edges, strict=True)
    )


def _check_bending(scene, model):
    from .scene import SceneError

    try:
        return scene.with_bending(model).bending
    except SceneError as e:
        raise _Bad(str(e)) from None


def _check_ground(scene, ground):
    if ground is not None:
        _coords([ground.height], "height")
        _coords([ground.dhat], "dhat")
    return ground


def _check_moments(scene, moments):
    """Each moment as Scene.moment makes it (its nodes join a boundary edge, axis not normal)."""
    from .scene import SceneError

    out = scene
    for i, mo in enumerate(moments):
        try:
            out = out.moment(list(mo.nodes), mo.axis, mo.magnitude)
        except SceneError as e:
            raise _Bad(str(e), i) from None
    return out.moments


def _decode_points(v):
    """None, or a list of up to MAX_NODES [x, y, z] numbers as a tuple of float triples."""
    if v is None:
        return None
    for i, p in enumerate(_list(v, "a list of [x, y, z] points or null", MAX_NODES)):
        if not (isinstance(p, list) and len(p) == 3 and all(map(_is_number, p))):
            raise _Bad(f"expected [x, y, z] numbers, got {_json_type(p)}", i)
    return tuple((float(a), float(b), float(c)) for a, b, c in v)


def _check_rest_shape(scene, rest):
    """One finite 3D point per node of the rebuilt sheet, as Scene.with_rest_shape checks."""
    from .scene import SceneError

    if rest is None:
        return None
    n = scene.sheet.n_nodes
    if len(rest) != n:
        raise _Bad(f"{len(rest)} points, but the sheet has {n} nodes")
    X = np.array(rest, dtype=float)
    far = ~(np.abs(X) <= MAX_COORD)
    if far.any():
        i = int(np.argmax(far.any(axis=1)))
        _within(i, _coords, X[i].tolist())
    try:
        return scene.with_rest_shape(X).rest_shape
    except SceneError as e:
        raise _Bad(str(e)) from None


def _check_self_contact(scene, sc):
    if sc is not None and sc.dhat is not None:  # None: relative to the mesh (the default)
        _coords([sc.dhat], "dhat")
    return sc


#: per Scene field, the check run on the rebuilt sheet (value -> value as the API keeps it)
_CHECKS = {
    "bending": _check_bending,
    "pins": _check_pins,
    "drags": _check_drags,
    "fixed": _check_fixed,
    "loads": _check_loads,
    "creases": _check_creases,
    "ground": _check_ground,
    "self_contact": _check_self_contact,
    "rest_shape": _check_rest_shape,
    "moments": _check_moments,
}


def save(scene, path, *, solve: dict | None = None, state=None) -> Path:
    """Write ``scene`` to ``path`` as a scene file, atomically (:func:`~.fileio.atomic_write`).

    Args:
        solve: optional solver options stored with the scene (used by ``shelljax run``).
        state: optional positions (n, 3) stored beside the scene (the ``state`` record).
    Returns:
        the path written.
    Raises:
        SceneFileError: the scene holds a value the format cannot represent
            (nothing is written then).
    """
    return atomic_write(Path(path), _dumps(to_dict(scene, solve, state)) + "\n")


def _dumps(v, indent: str = "") -> str:
    """JSON with one key per line but short lists (numbers, small tuples) kept on one line."""
    flat = json.dumps(v, allow_nan=False)
    if not isinstance(v, (dict, list)) or len(flat) + len(indent) <= 100:
        return flat
    inner = indent + "  "
    if isinstance(v, dict):
        items = [f"{inner}{json.dumps(k)}: {_dumps(t, inner)}" for k, t in v.items()]
        return "{\n" + ",\n".join(items) + "\n" + indent + "}"
    return "[\n" + ",\n".join(inner + _dumps(t, inner) for t in v) + "\n" + indent + "]"


def load_with_options(path, *, with_state: bool = False) -> tuple:
    """(scene, solve options dict) from a scene file. Raises :class:`SceneFileError`.

    With ``with_state``: (scene, solve options, x (n, 3) or None), see :func:`from_dict`.
    """
    path = Path(path)
    try:
        with open(path, "rb") as f:
            size = _file_size(f)
            if size > MAX_FILE_BYTES:
                raise SceneFileError(
                    f"{path}: {size} bytes, more than MAX_FILE_BYTES={MAX_FILE_BYTES}"
                )
            raw = _read_at_most(f, MAX_FILE_BYTES + 1, size)  # size may be 0 or stale
    except OSError as e:
        raise SceneFileError(f"cannot read scene file {path}: {e.strerror or e}") from None
    if len(raw) > MAX_FILE_BYTES:
        raise SceneFileError(f"{path}: more than MAX_FILE_BYTES={MAX_FILE_BYTES} bytes")
    return from_dict(_parse(raw, path), with_state=with_state)


def _read_at_most(f, limit: int, size: int) -> bytes:
    """Up to ``limit`` bytes, in chunks (``read(limit)`` would allocate ``limit`` at once)."""
    chunks, total = [], 0
    step = min(2**20, size + 1) if size else 2**20  # stat's size: one read, a small buffer
    while total < limit:
        want = min(step, limit - total)
        c = f.read(want)
        if not c:
            break
        step = 2**20 if len(c) == want else 2**16  # short read: most likely at the end
        chunks.append(c)
        total += len(c)
    return b"".join(chunks)


def _file_size(f) -> int:
    return os.fstat(f.fileno()).st_size


def load(path):
    """Read a scene file written by :func:`save`. Raises :class:`SceneFileError`."""
    return load_with_options(path)[0]
