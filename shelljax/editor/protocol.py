"""The editor's message types and their validation.

A message is a JSON object ``{"type": NAME, ...fields}``. :data:`SCHEMA` lists every
type the editor accepts with its fields; :func:`validate` rejects anything else
(unknown types or fields, wrong types, non-finite numbers, oversized arrays) with a
:class:`ProtocolError`, before the session sees it.
"""

from __future__ import annotations

import math

__all__ = ["SCHEMA", "ProtocolError", "validate"]

MAX_PATH_NODES = 10_000
MAX_POLYLINE_POINTS = 10_000


class ProtocolError(ValueError):
    """A message that is not one of the editor's own; it was not applied."""


def _int(v, what):
    if isinstance(v, bool) or not isinstance(v, int):
        raise ProtocolError(f"{what} must be an integer, got {v!r}")
    return v


def _num(v, what):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ProtocolError(f"{what} must be a finite number, got {v!r}")
    return float(v)


def _bool(v, what):
    if not isinstance(v, bool):
        raise ProtocolError(f"{what} must be true or false, got {v!r}")
    return v


def _str(v, what):
    if not isinstance(v, str) or len(v) > 4096:
        raise ProtocolError(f"{what} must be a string, got {type(v).__name__}")
    return v


def _vec(k):
    def check(v, what):
        if not isinstance(v, list) or len(v) != k:
            raise ProtocolError(f"{what} must be a list of {k} numbers, got {v!r}")
        return [_num(t, what) for t in v]

    return check


def _nodes(v, what):
    if not isinstance(v, list) or not (1 <= len(v) <= MAX_PATH_NODES):
        raise ProtocolError(f"{what} must be a list of 1..{MAX_PATH_NODES} node ids")
    return [_int(t, what) for t in v]


def _points(v, what):
    if not isinstance(v, list) or not (1 <= len(v) <= MAX_POLYLINE_POINTS):
        raise ProtocolError(f"{what} must be a list of 1..{MAX_POLYLINE_POINTS} [x, y] points")
    return [_vec(2)(p, what) for p in v]


def _choice(*options):
    def check(v, what):
        if v not in options:
            raise ProtocolError(f"{what} must be one of {options}, got {v!r}")
        return v

    return check


def _handle(v, what):
    if not isinstance(v, dict):
        raise ProtocolError(f"{what} must be an object {{center, angle, size, flip}}")
    return _fields(v, HANDLE, what)


def _object(v, what):
    if not isinstance(v, dict):
        raise ProtocolError(f"{what} must be a JSON object")
    return v


HANDLE = {
    "center": (_vec(2), True),
    "angle": (_num, False),
    "size": (_num, False),
    "flip": (_bool, False),
}
_PIN = {"pin": (_int, True), "handle": (_choice("a", "b"), True)}

#: type -> {field: (checker, required)}
SCHEMA: dict[str, dict] = {
    "drag": {"node": (_int, True), "target": (_vec(3), True)},
    "release": {"node": (_int, True), "keep": (_bool, False), "target": (_vec(3), False)},
    "release_all": {},
    # one drag by its number in the state's drags (from 0): remove it, or (un)hold it
    "release_drag": {"drag": (_int, True)},
    "drag_permanent": {"drag": (_int, True), "permanent": (_bool, False)},
    "add_pin": {"a": (_handle, True), "b": (_handle, True)},
    "move_pin": {**_PIN, "center": (_vec(2), True)},
    "rotate_pin": {**_PIN, "angle": (_num, True)},
    "flip_pin": dict(_PIN),
    "delete_pin": {"pin": (_int, True)},
    "cut_preview": {"nodes": (_nodes, True)},
    "cut_clear": {},
    "cut": {"nodes": (_nodes, False)},
    # free cut: a template polyline, cut where drawn (snap false) or snapped to edges
    "cut_polyline_preview": {"points": (_points, True)},
    "cut_polyline": {"points": (_points, False), "snap": (_bool, False)},
    "material": {k: (_num, False) for k in ("lam", "mu", "kb", "kp", "density")},
    "gravity": {"on": (_bool, True)},
    # contact on/off: self-contact barrier, a table at z = 0 (library defaults for dhat)
    "contact": {"self": (_bool, False), "ground": (_bool, False)},
    "bending": {"model": (_choice("hinge", "midedge", "midedge_dof"), True)},
    # every crease folded to value (0..1) times its reference angle (a crease pattern)
    "fold_fraction": {"value": (_num, True)},
    # what the frames carry for the views (not a design change)
    "view": {"stretch": (_bool, False)},
    "undo": {},
    "redo": {},
    "reset": {},
    "save": {"path": (_str, False)},
    "load": {"path": (_str, False), "scene": (_object, False)},
    # a crease pattern file in the editor's folder (format from the suffix by default)
    "import": {
        "path": (_str, True),
        "format": (_choice("svg", "fold"), False),
        "edge_length": (_num, False),
        "unit_mm": (_num, False),
    },
    "export_template": {
        "path": (_str, False),
        "format": (_choice("svg", "pdf"), False),
        "fold_hints": (_bool, False),
        "glue_tabs": (_bool, False),
        "paper": (_str, False),
    },
}


def _fields(msg: dict, spec: dict, what: str) -> dict:
    extra = set(msg) - set(spec)
    if extra:
        raise ProtocolError(f"{what}: unknown field(s) {sorted(extra)}")
    out = {}
    for name, (check, required) in spec.items():
        if name in msg:
            out[name] = check(msg[name], f"{what}.{name}")
        elif required:
            raise ProtocolError(f"{what}: missing field {name!r}")
    return out


def validate(msg) -> dict:
    """Check one message against :data:`SCHEMA`; returns a clean copy.

    Raises:
        ProtocolError: not an object, unknown type, unknown/missing/ill-typed field.
    """
    if not isinstance(msg, dict):
        raise ProtocolError("a message must be a JSON object")
    t = msg.get("type")
    if not isinstance(t, str) or t not in SCHEMA:
        raise ProtocolError(f"unknown message type {t!r}")
    body = {k: v for k, v in msg.items() if k != "type"}
    out = _fields(body, SCHEMA[t], t)
    out["type"] = t
    return out
