"""SVG crease patterns in Origami Simulator's colour convention (needs ``svgelements``).

Stroke colours: black = outline (and holes), red = mountain, blue = valley, green =
cut, yellow = facet line, magenta = undriven hinge. The stroke opacity of a mountain
or valley line is its target fold angle as a fraction of 180° (opacity 1: folded
flat). ``line``, ``polyline``, ``polygon``, ``rect``, ``path`` (curves sampled) and
the other shapes are read with their transforms; colours other than these six are
ignored with a warning naming them (a colour counts if every channel is within 64/255
of the named one).

Coordinates: SVG user units are converted to millimetres (96 px per inch, the CSS
unit, and the document's width/height/viewBox), rounded to 1 nm (transforms leave
float noise that would make equal designs mesh differently), then to sheet units of
``unit_mm`` millimetres; the y axis is flipped (SVG's points down) and the pattern's
bounding box starts at (0, 0). Directions are seen from the viewer of the drawing,
which is the printed side (+z): a valley turns the faces towards the viewer.

Install with ``pip install "shelljax[svg]"`` (``svgelements``, MIT).
"""

from __future__ import annotations

import warnings
from xml.etree import ElementTree

import numpy as np

__all__ = ["COLOURS", "SVGError", "read_svg", "svg_pattern"]

COLOURS = {
    "B": (0, 0, 0),  # black: outline
    "M": (255, 0, 0),  # red: mountain
    "V": (0, 0, 255),  # blue: valley
    "C": (0, 255, 0),  # green: cut
    "F": (255, 255, 0),  # yellow: facet line
    "U": (255, 0, 255),  # magenta: undriven hinge
}
"""FOLD assignment of each Origami Simulator stroke colour (RGB)."""

_COLOUR_TOL = 64


class SVGError(ValueError):
    """An SVG file cannot be read as a crease pattern; the message names the problem."""


def _kind(colour) -> str | None:
    rgb = np.array([colour.red, colour.green, colour.blue])
    for k, ref in COLOURS.items():
        if np.all(np.abs(rgb - ref) <= _COLOUR_TOL):
            return k
    return None


def _polylines(shape, samples: int) -> list[tuple[list[complex], bool]]:
    """Subpaths of a shape as point lists (complex x + iy, user units) and closedness."""
    from svgelements import Close, Line, Move

    out, cur, start = [], [], None
    for seg in shape.segments(transformed=True):
        if isinstance(seg, Move):
            if len(cur) > 1:
                out.append((cur, False))
            start = complex(seg.end)
            cur = [start]
        elif isinstance(seg, Close):
            if cur and start is not None:
                if cur[-1] != start:
                    cur.append(start)
                out.append((cur, True))
            cur = [] if start is None else [start]
        elif isinstance(seg, Line):
            if not cur:
                cur = [complex(seg.start)]
            cur.append(complex(seg.end))
        else:  # curves and arcs: sampled
            if not cur:
                cur = [complex(seg.start)]
            pts = seg.npoint(np.linspace(0.0, 1.0, samples + 1)[1:])
            cur.extend(complex(x, y) for x, y in np.asarray(pts).reshape(-1, 2))
    if len(cur) > 1:
        out.append((cur, False))
    return out


def svg_pattern(source, unit_mm: float = 100.0, curve_samples: int = 16):
    """The crease pattern drawn in an SVG file.

    Args:
        source: path or file object of the SVG.
        unit_mm: millimetres per sheet unit (100: an A4 drawing is 2.1 x 2.97).
        curve_samples: straight pieces per curved path segment.
    Returns:
        (loops, lines, kinds, angles): outline loops [(k, 2)], lines [(2, 2)] (every
        straight piece of every non-black stroke), their FOLD assignments and fold
        angles (radians, valley > 0), in sheet units.
    Raises:
        SVGError: no black outline, or outline strokes that do not close.
    """
    try:
        from svgelements import SVG, Length, Shape
    except ImportError:  # pragma: no cover - exercised only without the extra
        raise ImportError(
            'SVG import needs svgelements: pip install "shelljax[svg]" (or svgelements)'
        ) from None
    if not (np.isfinite(unit_mm) and unit_mm > 0):
        raise SVGError(f"unit_mm must be finite and > 0, got {unit_mm}")
    try:
        svg = SVG.parse(source, reify=True, ppi=96.0)
    except ElementTree.ParseError as e:  # not XML: a clear refusal, not a parser's traceback
        raise SVGError(f"not an SVG file: {e}") from None
    # svgelements' own millimetre (its inch is 1/0.0393701 mm): a document in mm then
    # reads back in whole millimetres
    mm_per_px = 1.0 / Length("1mm").value(ppi=96.0)
    pieces: list[tuple[np.ndarray, str, float, bool]] = []
    unknown: dict[str, int] = {}
    for el in svg.elements():
        if not isinstance(el, Shape):
            continue
        stroke = el.stroke
        if stroke is None or stroke.value is None:
            continue
        kind = _kind(stroke)
        if kind is None:
            name = stroke.hex
            unknown[name] = unknown.get(name, 0) + 1
            continue
        # the attribute itself: the colour keeps opacity in 8 bits (0.5 -> 128/255)
        op = el.values.get("stroke-opacity")
        try:
            opacity = float(op) if op is not None else float(stroke.opacity)
        except (TypeError, ValueError):
            raise SVGError(f"stroke-opacity {op!r} is not a number") from None
        if not 0.0 <= opacity <= 1.0:
            raise SVGError(f"stroke-opacity must lie in [0, 1], got {opacity}")
        angle = {"M": -np.pi * opacity, "V": np.pi * opacity}.get(kind, 0.0)
        for pts, closed in _polylines(el, curve_samples):
            p = np.array([(z.real, z.imag) for z in pts]) * mm_per_px
            pieces.append((np.round(p, 6), kind, angle, closed))
    if unknown:
        names = ", ".join(f"{c} ({k} shapes)" for c, k in sorted(unknown.items()))
        warnings.warn(
            f"SVG: ignored strokes of unknown colours {names}; known: black outline, red "
            "mountain, blue valley, green cut, yellow facet, magenta undriven hinge",
            stacklevel=3,
        )
    if not any(k == "B" for _, k, _, _ in pieces):
        raise SVGError("the SVG has no black (outline) strokes")
    allp = np.concatenate([p for p, *_ in pieces])
    x0, y1 = allp[:, 0].min(), allp[:, 1].max()

    def to_sheet(p):
        return np.column_stack([p[:, 0] - x0, y1 - p[:, 1]]) / unit_mm

    black = [(to_sheet(p), c) for p, k, _, c in pieces if k == "B"]
    loops = _outline_loops(black)
    lines, kinds, angles = [], [], []
    for p, k, a, _ in pieces:
        if k == "B":
            continue
        q = to_sheet(p)
        for i in range(len(q) - 1):
            if not np.array_equal(q[i], q[i + 1]):
                lines.append(q[i : i + 2])
                kinds.append(k)
                angles.append(a)
    return loops, lines, kinds, np.array(angles, float)


def _outline_loops(black) -> list[np.ndarray]:
    """Closed loops from black strokes: closed shapes as they are, open pieces chained."""
    from .fold import FoldError, _loops_of

    loops, segs = [], []
    for p, closed in black:
        if closed or (len(p) > 3 and np.array_equal(p[0], p[-1])):
            loops.append(p[:-1] if np.array_equal(p[0], p[-1]) else p)
        else:
            segs.extend(p[i : i + 2] for i in range(len(p) - 1))
    if segs:
        pts = np.concatenate(segs)
        uniq, inv = np.unique(pts, axis=0, return_inverse=True)
        e = inv.reshape(-1, 2)
        e = e[e[:, 0] != e[:, 1]]
        try:
            chained = _loops_of(e)
        except FoldError as err:
            raise SVGError(f"black outline strokes do not close: {err}") from None
        loops.extend(uniq[lp] for lp in chained)
    return loops


def read_svg(
    source,
    unit_mm: float = 100.0,
    edge_length: float | None = None,
    min_angle: float = 25.0,
    crease_stiffness: float = 1.0,
    free_stiffness: float = 0.1,
    fold_fraction: float = 1.0,
    curve_samples: int = 16,
):
    """A meshed scene from an SVG crease pattern (see the module docstring).

    The outline and the mountain, valley, undriven and cut lines become mesh edges
    (:func:`shelljax.fold.scene_from_pattern`): creases with ``rest_angle =
    -fold angle`` (the hinge's sign), cuts opened. Raises :class:`SVGError` or
    :class:`~shelljax.fold.FoldError` on a pattern that cannot be meshed.
    """
    from .fold import FoldError, scene_from_pattern
    from .mesh import MeshError

    loops, lines, kinds, angles = svg_pattern(source, unit_mm, curve_samples)
    try:
        return scene_from_pattern(
            loops,
            lines,
            kinds,
            angles,
            edge_length,
            min_angle,
            crease_stiffness,
            free_stiffness,
            fold_fraction,
        )
    except MeshError as e:
        raise FoldError(f"the crease pattern cannot be meshed: {e}") from None
