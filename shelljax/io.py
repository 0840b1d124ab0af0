"""Scene files: versioned plain JSON, written atomically, read without executing anything.

Layout (version 1)::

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
     "sheet_check": {"n_nodes": n, "n_triangles": m},
     "solve": {"max_step": 0.1}}            # optional solver options for ``shelljax run``

Every :class:`~shelljax.scene.Scene` dataclass field except ``sheet`` (rebuilt from
``template`` + ``cuts``) is written generically from its value and read back driven by
the field's type hint, so fields added to ``Scene`` later are covered automatically; a
value whose type the codec does not know is refused on save. Floats are written with
``repr`` precision, so a loaded scene has exactly the same energy at the same x.
"""

from __future__ import annotations

import dataclasses
import json
import os
import tempfile
import types
import typing
from pathlib import Path

import numpy as np

from .mesh import MeshError, Sheet

__all__ = ["save", "load", "load_with_options", "to_dict", "from_dict", "SceneFileError"]

FORMAT = "shelljax-scene"
VERSION = 1
SOLVE_OPTIONS = {
    "hessian": str,
    "gtol": float,
    "rtol": float,
    "max_iter": int,
    "linear_solver": str,
    "max_step": float,
    "switch_patience": int,
}
_HEADER = ("format", "version", "template", "sheet_check", "solve")


class SceneFileError(ValueError):
    """A scene file is unreadable, malformed or has a wrong value; the message names the field."""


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


def _decode(v, tp, where: str):
    """Value of type hint ``tp`` from its JSON form; SceneFileError naming ``where`` if wrong."""
    if tp is typing.Any:
        return _freeze(v)
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        fits = [a for a in args if _kind_fits(v, a)]
        if len(fits) == 1:  # one alternative has the value's JSON kind: report its own error
            return _decode(v, fits[0], where)
        for alt in fits:
            try:
                return _decode(v, alt, where)
            except SceneFileError:
                pass
        expected = " or ".join(_describe(a) for a in args)
        raise SceneFileError(f"{where}: expected {expected}, got {_json_type(v)}")
    if tp is type(None):
        if v is not None:
            raise SceneFileError(f"{where}: expected null, got {_json_type(v)}")
        return None
    if tp is bool:
        if not isinstance(v, bool):
            raise SceneFileError(f"{where}: expected true or false, got {_json_type(v)}")
        return v
    if tp is int:
        if not isinstance(v, int) or isinstance(v, bool):
            raise SceneFileError(f"{where}: expected an integer, got {_json_type(v)}")
        return v
    if tp is float:
        if not _is_number(v):
            raise SceneFileError(f"{where}: expected a number, got {_json_type(v)}")
        return float(v)
    if tp is str:
        if not isinstance(v, str):
            raise SceneFileError(f"{where}: expected a string, got {_json_type(v)}")
        return v
    if tp is tuple or origin is tuple:
        fixed_len = bool(args) and not (len(args) == 2 and args[1] is Ellipsis)
        what = "a list"
        if fixed_len:
            what = (
                f"{len(args)} numbers"
                if all(a is float for a in args)
                else f"a list of {len(args)} items"
            )
        if not isinstance(v, list):
            raise SceneFileError(f"{where}: expected {what}, got {_json_type(v)}")
        if not args:  # bare ``tuple``: any JSON, frozen into tuples
            return _freeze(v)
        if not fixed_len:
            return tuple(_decode(t, args[0], f"{where}[{i}]") for i, t in enumerate(v))
        if len(v) != len(args):
            raise SceneFileError(f"{where}: expected {what}, got {len(v)} items")
        return tuple(
            _decode(t, a, f"{where}[{i}]") for i, (t, a) in enumerate(zip(v, args, strict=True))
        )
    if tp is dict or origin is dict:
        if not isinstance(v, dict):
            raise SceneFileError(f"{where}: expected an object, got {_json_type(v)}")
        return v
    if dataclasses.is_dataclass(tp):
        return _decode_dataclass(v, tp, where)
    raise SceneFileError(f"{where}: this shelljax cannot read values of type {tp}")


def _decode_dataclass(v, cls, where: str):
    if not isinstance(v, dict):
        raise SceneFileError(f"{where}: expected an object ({cls.__name__}), got {_json_type(v)}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in _fields(cls)}
    unknown = sorted(set(v) - set(fields))
    if unknown:
        raise SceneFileError(f"{where}: unknown field {unknown[0]!r} for {cls.__name__}")
    kw = {}
    for name, f in fields.items():
        if name in v:
            kw[name] = _decode(v[name], hints[name], f"{where}.{name}")
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise SceneFileError(f"{where}.{name}: missing")
    try:
        return cls(**kw)
    except (ValueError, TypeError) as e:  # MeshError and SceneError are ValueErrors
        raise SceneFileError(f"{where}: {e}") from None


def _kind_fits(v, tp) -> bool:
    """Whether JSON value v has the kind (object, list, number, ...) that hint tp reads."""
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp) or tp is dict or origin is dict:
        return isinstance(v, dict)
    if tp is tuple or origin is tuple:
        return isinstance(v, list)
    if tp is bool:
        return isinstance(v, bool)
    if tp in (int, float):
        return _is_number(v)
    if tp is str:
        return isinstance(v, str)
    if tp is type(None):
        return v is None
    return True


def _freeze(v):
    if isinstance(v, list):
        return tuple(_freeze(t) for t in v)
    if isinstance(v, dict):
        return {k: _freeze(t) for k, t in v.items()}
    return v


def _json_type(v) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, (int, float)):
        return f"the number {v}"
    if isinstance(v, str):
        return f"the string {v!r}"[:60]
    if isinstance(v, list):
        return f"a list of {len(v)} items"
    return "an object"


# ------------------------------------------------------------------ templates
def _template_dict(scene) -> tuple[dict, bool]:
    """(template, replay cuts?) for a scene; scenes built from a bare Sheet store its mesh."""
    if scene.template is not None:
        return _encode(scene.template, "template"), True
    s = scene.sheet
    return {"kind": "mesh", "vertices": s.vertices.tolist(), "triangles": s.triangles.tolist()}, (
        False
    )


def _sheet_from_template(t) -> Sheet:
    if not isinstance(t, dict):
        raise SceneFileError(f"template: expected an object, got {_json_type(t)}")
    kind = t.get("kind")
    try:
        if kind == "rectangle":
            allowed = {"kind", "width", "height", "nx", "ny", "pattern"}
            extra = sorted(set(t) - allowed)
            if extra:
                raise SceneFileError(f"template: unknown field {extra[0]!r} for a rectangle")
            kw = {}
            for k, tp in (("width", float), ("height", float), ("nx", int), ("ny", int)):
                if k in t:
                    kw[k] = _decode(t[k], tp, f"template.{k}")
            if "pattern" in t:
                kw["pattern"] = _decode(t["pattern"], str, "template.pattern")
            return Sheet.rectangle(**kw)
        if kind == "mesh":
            v = t.get("vertices")
            tr = t.get("triangles")
            if not isinstance(v, list) or not all(
                isinstance(p, list) and len(p) == 2 and all(map(_is_number, p)) for p in v
            ):
                raise SceneFileError("template.vertices: expected a list of [x, y] numbers")
            if not isinstance(tr, list) or not all(
                isinstance(p, list)
                and len(p) == 3
                and all(isinstance(i, int) and not isinstance(i, bool) for i in p)
                for p in tr
            ):
                raise SceneFileError("template.triangles: expected a list of [i, j, k] integers")
            return Sheet(np.array(v, float).reshape(-1, 2), np.array(tr, np.int64).reshape(-1, 3))
    except MeshError as e:
        raise SceneFileError(f"template: {e}") from None
    raise SceneFileError(f"template.kind: expected 'rectangle' or 'mesh', got {kind!r}")


# ------------------------------------------------------------------ public API
def to_dict(scene, solve: dict | None = None) -> dict:
    """The JSON-native dict of a scene file (see the module docstring).

    Args:
        solve: optional solver options stored for ``shelljax run`` (keys of
            :data:`SOLVE_OPTIONS`).
    Raises:
        SceneFileError: a field holds a value the format cannot represent.
    """
    from .scene import Scene

    template, replay = _template_dict(scene)
    out = {"format": FORMAT, "version": VERSION, "template": template}
    if not replay and scene.cuts:
        template["cuts_applied"] = True  # the stored mesh already has the cuts
    for f in _fields(Scene):
        if f.name in ("sheet", "template"):
            continue
        out[f.name] = _encode(getattr(scene, f.name), f.name)
    out["sheet_check"] = {"n_nodes": scene.sheet.n_nodes, "n_triangles": scene.sheet.n_triangles}
    if solve:
        out["solve"] = _encode(_check_solve(solve, "solve"), "solve")
    return out


def _check_solve(opts, where: str) -> dict:
    if not isinstance(opts, dict):
        raise SceneFileError(f"{where}: expected an object, got {_json_type(opts)}")
    out = {}
    for k, v in opts.items():
        if k not in SOLVE_OPTIONS:
            raise SceneFileError(
                f"{where}.{k}: unknown solver option (known: {', '.join(SOLVE_OPTIONS)})"
            )
        if v is None:
            out[k] = None
            continue
        tp = SOLVE_OPTIONS[k]
        if tp is float and isinstance(v, (np.floating, np.integer)):
            v = float(v)
        out[k] = _decode(v, tp, f"{where}.{k}")
    return out


def from_dict(data) -> tuple:
    """(scene, solve options) from a scene file's dict. Raises :class:`SceneFileError`."""
    from .scene import Scene, SceneError

    if not isinstance(data, dict):
        raise SceneFileError(f"scene file: expected a JSON object, got {_json_type(data)}")
    if data.get("format") != FORMAT:
        raise SceneFileError(f"format: expected {FORMAT!r}, got {data.get('format')!r}")
    ver = data.get("version")
    if not isinstance(ver, int) or isinstance(ver, bool):
        raise SceneFileError(f"version: expected an integer, got {_json_type(ver)}")
    if ver != VERSION:
        raise SceneFileError(
            f"version: this shelljax reads version {VERSION} scene files, got version {ver}"
        )
    if "template" not in data:
        raise SceneFileError("template: missing")
    hints = typing.get_type_hints(Scene)
    fields = {f.name: f for f in _fields(Scene) if f.name not in ("sheet", "template")}
    unknown = sorted(set(data) - set(fields) - set(_HEADER))
    if unknown:
        raise SceneFileError(f"{unknown[0]}: unknown field")
    tpl = dict(data["template"]) if isinstance(data["template"], dict) else data["template"]
    applied = isinstance(tpl, dict) and tpl.pop("cuts_applied", False) is True
    sheet = _sheet_from_template(tpl)
    kw = {name: _decode(data[name], hints[name], name) for name in fields if name in data}
    scene = Scene(sheet, template=tpl if tpl.get("kind") != "mesh" else None)
    if not applied:
        for i, c in enumerate(kw.get("cuts", ())):
            try:
                scene = scene.cut(list(c) if isinstance(c, tuple) else c)
            except (SceneError, MeshError, AttributeError, TypeError) as e:
                raise SceneFileError(f"cuts[{i}]: {e}") from None
    scene = dataclasses.replace(scene, **kw)
    chk = data.get("sheet_check")
    if chk is not None:
        got = {"n_nodes": scene.sheet.n_nodes, "n_triangles": scene.sheet.n_triangles}
        if chk != got:
            raise SceneFileError(f"sheet_check: file says {chk}, template and cuts give {got}")
    _validate(scene)
    solve = _check_solve(data.get("solve") or {}, "solve")
    return scene, solve


def _validate(scene) -> None:
    """Check node/triangle ids and handle locations against the rebuilt sheet."""
    from .mesh import SurfacePoint
    from .scene import SceneError

    n, m = scene.sheet.n_nodes, scene.sheet.n_triangles

    def node(v, where):
        if not 0 <= v < n:
            raise SceneFileError(f"{where}: node {v} does not exist (the sheet has {n} nodes)")

    for i, d in enumerate(scene.drags):
        if isinstance(d.point, SurfacePoint):
            if not 0 <= d.point.triangle < m:
                raise SceneFileError(f"drags[{i}].point.triangle: no triangle {d.point.triangle}")
        else:
            node(d.point, f"drags[{i}].point")
    for i, (v, _) in enumerate(scene.fixed):
        node(v, f"fixed[{i}][0]")
    for i, ld in enumerate(scene.loads):
        for j, v in enumerate(ld.nodes):
            node(v, f"loads[{i}].nodes[{j}]")
    for i, c in enumerate(scene.creases):
        if scene._hinge_of_edge(*sorted(c.edge)) is None:
            raise SceneFileError(f"creases[{i}].edge: {c.edge} is not an interior edge")
    try:
        scene._located_pins  # noqa: B018  (locates every handle)
    except SceneError as e:
        raise SceneFileError(f"pins: {e}") from None


def save(scene, path, *, solve: dict | None = None) -> Path:
    """Write ``scene`` to ``path`` as a scene file, atomically (temp file + rename).

    Args:
        solve: optional solver options stored with the scene (used by ``shelljax run``).
    Returns:
        the path written.
    Raises:
        SceneFileError: the scene holds a value the format cannot represent
            (nothing is written then).
    """
    path = Path(path)
    text = _dumps(to_dict(scene, solve)) + "\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, _file_mode(path))  # mkstemp makes 0600; give what open() would
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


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


def _file_mode(path: Path) -> int:
    """Mode for a written file: the replaced file's, else 0666 less the umask."""
    try:
        return path.stat().st_mode & 0o777
    except OSError:
        mask = os.umask(0)
        os.umask(mask)
        return 0o666 & ~mask


def _reject_constant(c):
    raise SceneFileError(f"scene file: {c} is not allowed (numbers must be finite)")


def load_with_options(path) -> tuple:
    """(scene, solve options dict) from a scene file. Raises :class:`SceneFileError`."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise SceneFileError(f"cannot read scene file {path}: {e.strerror or e}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise SceneFileError(f"{path}: not UTF-8 text ({e.reason} at byte {e.start})") from None
    try:
        data = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as e:
        raise SceneFileError(
            f"{path}: not valid JSON (truncated or corrupted?): {e.msg} at line {e.lineno} "
            f"column {e.colno}"
        ) from None
    return from_dict(data)


def load(path):
    """Read a scene file written by :func:`save`. Raises :class:`SceneFileError`."""
    return load_with_options(path)[0]
