"""Printable templates: the cut-out sheet at true (or a stated) scale as PDF or SVG (the
thesis' missing "export to print").

What is drawn (all in millimetres on the paper, ``unit_mm`` millimetres per sheet unit):

* the outline of every piece and every cut as solid lines (the sheet's boundary loops;
  collinear boundary nodes are merged, mesh edges are never drawn);
* fold lines: dashed mountain and dash-dot valley lines, seen from the printed side
  (see :func:`shelljax.fold.edge_assignments`), with a legend: by default where a
  crease has a rest angle (the design's folds), with ``fold_hints`` also where the
  state ``x`` bends by more than ``threshold``;
* pins as numbered marks, the same number on both handles: a circle of the handle's
  size, an arrow to the handle's first corner (its angle), a short tick towards its
  second corner (so a flipped handle shows the tick on the other side), and a dot at
  the centre, filled for a plain handle and hollow for a flipped one (glue its other
  side). Gluing matches the two marks of a number with arrows and ticks on top of each
  other;
* optional glue tabs: a tapered flap outside the outline next to handle ``a`` of every
  pin that lies near an edge; fold it along its dotted base and glue it under the
  matching handle ``b``.

Layout (see docs/export.md for the reasons): nothing is drawn within the printer's
margin (``margin_mm``); a 4 mm strip at the top of every page says the page number and
the scale. Pieces (connected components of the sheet) keep their orientation; all share
one scale. ``fit="auto"`` prints true scale when every piece fits a page, else shrinks
all of them by one factor down to ``min_scale`` (the 210 x 300 mm design sheet on A4 at
94.3 %), else tiles true scale. Pieces that fit are shelf-packed onto as few pages as
possible; larger ones are tiled over their bounding box: each tile shows a window framed
by a dotted trim line, repeats ``overlap_mm`` of its neighbours' content, and carries
crosses that fall on the neighbour's crosses and labels naming the neighbouring tiles.
Offcuts (pieces without pins, creases or folds in a pinned scene) are left out. The
legend lists what is drawn and goes into free space, never over the template.

Output: PDF writes one multi-page file (matplotlib's ``PdfPages``). SVG writes one
file per page: ``path`` itself when there is a single page, else ``stem-1.svg``,
``stem-2.svg``, ... next to it. Text stays text (SVG ``<text>``, embedded TrueType in
PDF). Files are written atomically.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .export import check_state
from .fileio import atomic_write
from .fold import FOLD_THRESHOLD, edge_assignments
from .pins import handle_corners, locate_handle
from .restshape import check_printable

__all__ = ["PAPER_SIZES", "TemplateFiles", "TemplateScaleWarning", "export_template"]

PAPER_SIZES: dict[str, tuple[float, float]] = {
    "A3": (297.0, 420.0),
    "A4": (210.0, 297.0),
    "A5": (148.0, 210.0),
    "letter": (215.9, 279.4),
    "legal": (215.9, 355.6),
}
"""Portrait paper sizes (width, height) in millimetres."""

_PT_PER_MM = 72.0 / 25.4
_TOL_MM = 1e-6
_PIN_COLOR = "#b03a2e"
_STYLE = {
    "M": dict(color="#c0392b", ls=(0, (8, 4)), lw=0.7),  # dashed
    "V": dict(color="#1f5fa8", ls=(0, (8, 3, 1.5, 3)), lw=0.7),  # dash-dot
}


@dataclass
class _Piece:
    """Geometry of one piece in sheet units."""

    outlines: list = field(default_factory=list)  # closed (k, 2) polylines
    folds: list = field(default_factory=list)  # (polyline (k, 2), "M" | "V")
    tab_bases: list = field(default_factory=list)  # (k, 2) dotted fold lines of tabs
    marks: list = field(default_factory=list)  # (number, Handle)
    lo: np.ndarray | None = None
    hi: np.ndarray | None = None


def _simplify(loop: np.ndarray) -> np.ndarray:
    """Drop vertices of a closed polyline (k, 2) where it runs straight on."""
    p = loop
    if len(p) < 4:
        return p
    d_in = p - np.roll(p, 1, axis=0)
    d_out = np.roll(p, -1, axis=0) - p
    cross = d_in[:, 0] * d_out[:, 1] - d_in[:, 1] * d_out[:, 0]
    dot = (d_in * d_out).sum(1)
    scale = np.linalg.norm(d_in, axis=1) * np.linalg.norm(d_out, axis=1)
    keep = (np.abs(cross) > 1e-9 * scale) | (dot <= 0)
    return p[keep] if keep.sum() >= 3 else p


def _chains(edges: np.ndarray) -> list[np.ndarray]:
    """Split a set of undirected edges (k, 2) into maximal node paths (and cycles)."""
    adj: dict[int, list[int]] = {}
    for a, b in edges.tolist():
        adj.setdefault(a, []).append(b)
        adj.setdefault(b, []).append(a)
    used: set[tuple[int, int]] = set()
    out = []

    def walk(a: int, b: int) -> list[int]:
        path = [a]
        while (min(a, b), max(a, b)) not in used:
            used.add((min(a, b), max(a, b)))
            path.append(b)
            if len(adj[b]) != 2:
                break
            nxt = [c for c in adj[b] if (min(b, c), max(b, c)) not in used]
            if not nxt:
                break
            a, b = b, nxt[0]
        return path

    ends = [v for v, nb in adj.items() if len(nb) != 2]
    for v in ends + list(adj):  # paths from ends and junctions first, then cycles
        for w in adj[v]:
            if (min(v, w), max(v, w)) not in used:
                out.append(np.array(walk(v, w)))
    return out


def _arc(P: np.ndarray):
    """Cumulative arc length of a closed polyline: (k + 1,) with total at the end."""
    seg = np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=1)
    return np.r_[0.0, np.cumsum(seg)]


def _point_at(P: np.ndarray, cum: np.ndarray, s: float) -> np.ndarray:
    L = cum[-1]
    s = s % L
    i = min(int(np.searchsorted(cum, s, side="right")) - 1, len(P) - 1)
    t = (s - cum[i]) / max(cum[i + 1] - cum[i], 1e-300)
    return (1 - t) * P[i] + t * P[(i + 1) % len(P)]


def _between(P: np.ndarray, cum: np.ndarray, sa: float, sb: float) -> np.ndarray:
    """Points of the closed polyline from arc length sa to sb (> sa), both ends included."""
    L = cum[-1]
    s_v = np.concatenate([cum[:-1], cum[:-1] + L, cum[:-1] + 2 * L])
    idx = np.tile(np.arange(len(P)), 3)
    sa_w = sa % L
    sb_w = sa_w + (sb - sa)
    inner = (s_v > sa_w + 1e-12) & (s_v < sb_w - 1e-12)
    return np.vstack([_point_at(P, cum, sa), P[idx[inner]], _point_at(P, cum, sb)])


def _nearest_on_loop(P: np.ndarray, cum: np.ndarray, q: np.ndarray) -> tuple[float, float]:
    """(distance, arc length) of the point of the closed polyline nearest to q."""
    A, B = P, np.roll(P, -1, axis=0)
    d = B - A
    t = np.clip(((q - A) * d).sum(1) / np.maximum((d * d).sum(1), 1e-300), 0.0, 1.0)
    dist = np.linalg.norm(A + t[:, None] * d - q, axis=1)
    i = int(np.argmin(dist))
    return float(dist[i]), float(cum[i] + t[i] * (cum[i + 1] - cum[i]))


def _tab_outer(base: np.ndarray, width: float) -> np.ndarray:
    """The outer, tapered side of a glue tab on base (k, 2), sheet on the base's left."""
    d = np.diff(base, axis=0)
    t = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
    n_seg = np.column_stack([t[:, 1], -t[:, 0]])  # right-hand normal: outside the sheet
    n_v = np.vstack([n_seg[:1], n_seg[:-1] + n_seg[1:], n_seg[-1:]])
    n_v /= np.maximum(np.linalg.norm(n_v, axis=1, keepdims=True), 1e-300)
    outer = base + width * n_v
    outer[0] += width * t[0]  # 45-degree taper at both ends
    outer[-1] -= width * t[-1]
    return outer


def _piece_geometry(
    scene, x, fold_hints: bool, threshold: float, glue_tabs: bool, tab_width: float
) -> list[_Piece]:
    sheet = scene.sheet
    labels = sheet.components()
    node_piece = np.empty(sheet.n_nodes, dtype=np.int64)
    node_piece[sheet.triangles] = labels[:, None]
    pieces = [_Piece() for _ in range(int(labels.max()) + 1)]
    V = sheet.vertices

    loops = [(int(node_piece[lp[0]]), _simplify(V[lp])) for lp in sheet.boundary_loops]
    cums = [_arc(P) for _, P in loops]
    tabs: list[list[tuple[float, float]]] = [[] for _ in loops]

    for number, p in enumerate(scene.pins, start=1):
        for h in (p.a, p.b):
            _, sps = locate_handle(sheet, h)
            k = int(labels[sps[0].triangle])
            pieces[k].marks.append((number, h))
        if not glue_tabs:
            continue
        h = p.a
        k = int(labels[locate_handle(sheet, h)[1][0].triangle])
        best = None
        for j, ((kp, P), cum) in enumerate(zip(loops, cums, strict=True)):
            if kp != k:
                continue
            dist, s = _nearest_on_loop(P, cum, np.asarray(h.center))
            if best is None or dist < best[0]:
                best = (dist, s, j)
        length = max(6.0 * h.size, 3.0 * tab_width)
        if best is None or best[0] > 3.0 * h.size + tab_width:
            continue  # the pin is not next to an edge: glue the surfaces, no tab
        dist, s, j = best
        if length >= 0.5 * cums[j][-1]:
            continue
        tabs[j].append((s - 0.5 * length, s + 0.5 * length))

    for j, ((k, P), cum) in enumerate(zip(loops, cums, strict=True)):
        L = cum[-1]
        kept: list[tuple[float, float]] = []
        for s0, s1 in sorted(tabs[j], key=lambda t: t[0] % L):
            a, b = s0 % L, s0 % L + (s1 - s0)
            if kept and (a < kept[-1][1] or b > kept[0][0] + L):
                continue  # overlaps a tab already on this loop
            kept.append((a, b))
        if not kept:
            pieces[k].outlines.append(P)
            continue
        parts = []
        for i, (s0, s1) in enumerate(kept):
            base = _between(P, cum, s0, s1)
            pieces[k].tab_bases.append(base)
            parts.append(np.vstack([base[:1], _tab_outer(base, tab_width), base[-1:]]))
            nxt = kept[(i + 1) % len(kept)][0] + (L if i + 1 == len(kept) else 0.0)
            parts.append(_between(P, cum, s1, nxt)[1:-1])
        pieces[k].outlines.append(np.vstack(parts))

    if fold_hints:
        asg, _ = edge_assignments(scene, x, threshold)
        for kind in ("M", "V"):
            sel = sheet.edges[asg == kind]
            for chain in _chains(sel):
                pieces[int(node_piece[chain[0]])].folds.append((V[chain], kind))

    for k, pc in enumerate(pieces):
        pts = np.vstack(pc.outlines) if pc.outlines else V[node_piece == k]
        pc.lo, pc.hi = pts.min(0), pts.max(0)
    return pieces


Rect = tuple[float, float, float, float]  # (x0, y0, x1, y1) in page mm

_HEADER_MM = 4.0  # strip at the top of the printable area for the page's note
_TILE_RING_MM = 7.0  # around a tile's window: trim frame, crosses, neighbour labels
_CROSS_MM = 4.0  # arm of an alignment cross
_RULER_MM = 20.0  # check ruler in the note strip


@dataclass
class _Placement:
    piece: int
    offset: np.ndarray  # page mm of the piece's (lo) corner
    window: Rect | None = None  # tile: the page rect it shows
    tile: tuple[int, int, int, int] | None = None  # (row, col, rows, cols)
    overlap: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # band mm: l, r, b, t


@dataclass
class _Page:
    placements: list[_Placement]
    legend: tuple[float, float, int] | None = None  # lower-left corner (mm), columns


def _overlaps(a: Rect, b: Rect, gap: float = 0.0) -> bool:
    return a[0] < b[2] + gap and b[0] < a[2] + gap and a[1] < b[3] + gap and b[1] < a[3] + gap


def _clip_polyline(q: np.ndarray, rect: Rect) -> list[np.ndarray]:
    """Parts (k, 2) of the polyline q (k, 2) inside rect (Liang-Barsky per segment)."""
    x0, y0, x1, y1 = rect
    chains: list[np.ndarray] = []
    cur: list[np.ndarray] = []

    def flush():
        if len(cur) >= 2:
            chains.append(np.array(cur))
        cur.clear()

    for a, b in zip(q[:-1], q[1:], strict=True):
        d = b - a
        t0, t1, inside = 0.0, 1.0, True
        for p, r in ((-d[0], a[0] - x0), (d[0], x1 - a[0]), (-d[1], a[1] - y0), (d[1], y1 - a[1])):
            if p == 0.0:
                inside = inside and r >= 0.0
            elif p < 0.0:
                t0 = max(t0, r / p)
            else:
                t1 = min(t1, r / p)
        if not inside or t0 > t1:
            flush()
            continue
        if t0 > 0.0:
            flush()
        if not cur:
            cur.append(a + t0 * d)
        cur.append(a + t1 * d)
        if t1 < 1.0:
            flush()
    flush()
    return chains


def _polylines(pc: _Piece):
    """Every drawn polyline of a piece in sheet units, outlines closed."""
    for P in pc.outlines:
        yield np.vstack([P, P[:1]])
    yield from pc.tab_bases
    for P, _ in pc.folds:
        yield P


def _has_geometry(pc: _Piece, scale: float, rect: Rect) -> bool:
    """Whether any line or pin mark of the piece (drawn at scale, lo at 0) meets rect."""
    for P in _polylines(pc):
        if _clip_polyline((P - pc.lo) * scale, rect):
            return True
    for _, h in pc.marks:
        c = (np.asarray(h.center) - pc.lo) * scale
        r = h.size * scale
        if _overlaps((c[0] - r, c[1] - r, c[0] + r, c[1] + r), rect):
            return True
    return False


def _tile_axis(length: float, window: float, overlap: float) -> tuple[int, float]:
    """(count, start) of windows covering [0, length], the grid centred on it."""
    if length <= window + _TOL_MM:
        return 1, (length - window) / 2
    n = math.ceil((length - overlap) / (window - overlap) - 1e-9)
    span = n * window - (n - 1) * overlap
    return n, (length - span) / 2


def _layout(
    pieces: list[_Piece],
    scale: float,
    area: Rect,
    gap: float,
    overlap: float,
    legend_sizes: list[tuple[float, float]],
) -> tuple[list[_Page], bool]:
    """Pages (and whether the legend found free space) for the pieces drawn at ``scale``.

    Pieces that fit ``area`` are shelf-packed, tallest first; larger ones are tiled
    over their bounding box (with tabs); empty tiles are left out. The legend goes into
    the first free spot of the first page that has one (shapes ``legend_sizes`` (w, h) mm
    for 1, 2, ... columns), else onto a page of its own at the end.
    """
    ax0, ay0, ax1, ay1 = area
    aw, ah = ax1 - ax0, ay1 - ay0
    sizes = [(pc.hi - pc.lo) * scale for pc in pieces]
    fit = [k for k, s in enumerate(sizes) if s[0] <= aw + _TOL_MM and s[1] <= ah + _TOL_MM]
    big = [k for k in range(len(pieces)) if k not in fit]
    pages: list[_Page] = []
    blocked: list[list[Rect]] = []  # per page: rects the legend must stay clear of
    free: list[Rect] = []  # per page: where the legend may go
    page: list[_Placement] = []
    xc, top, row_h = ax0, ay1, 0.0
    for k in sorted(fit, key=lambda k: (-sizes[k][1], k)):
        w, h = sizes[k]
        if page and xc + w > ax1 + _TOL_MM:
            xc, top, row_h = ax0, top - row_h - gap, 0.0
        if page and top - h < ay0 - _TOL_MM:
            pages.append(_Page(page))
            page, xc, top, row_h = [], ax0, ay1, 0.0
        page.append(_Placement(k, np.array([xc, top - h])))
        xc += w + gap
        row_h = max(row_h, h)
    if page:
        pages.append(_Page(page))
    for pg in pages:
        blocked.append([(*p.offset, *(p.offset + sizes[p.piece])) for p in pg.placements])
        free.append(area)
    t = _TILE_RING_MM
    win = (ax0 + t, ay0 + t, ax1 - t, ay1 - t)
    uw, uh = win[2] - win[0], win[3] - win[1]
    if big and min(uw, uh) <= overlap + 1.0:
        raise ValueError(
            f"tiles of {uw:.0f} x {uh:.0f} mm on this paper are too small for "
            f"overlap_mm={overlap:g}; use larger paper, a smaller overlap or fit='shrink'"
        )
    for k in big:
        w, h = sizes[k]
        cols, sx = _tile_axis(w, uw, overlap)
        rows, sy = _tile_axis(h, uh, overlap)
        for r in range(rows):
            for c in range(cols):
                # content mm of the window's lower-left corner; row 0 at the top
                cx0 = sx + c * (uw - overlap)
                cy0 = sy + (rows - 1 - r) * (uh - overlap)
                if not _has_geometry(pieces[k], scale, (cx0, cy0, cx0 + uw, cy0 + uh)):
                    continue
                off = np.array([win[0] - cx0, win[1] - cy0])
                band = (
                    overlap if c > 0 else 0.0,
                    overlap if c < cols - 1 else 0.0,
                    overlap if r < rows - 1 else 0.0,
                    overlap if r > 0 else 0.0,
                )
                pages.append(_Page([_Placement(k, off, win, (r, c, rows, cols), band)]))
                lo = np.maximum(off, win[:2])
                hi = np.minimum(off + sizes[k], win[2:])
                x0, y0, x1, y1 = win
                a = _CROSS_MM
                blocked.append(
                    [
                        (*lo, *hi),
                        (x0, y0, x0 + max(band[0], a), y1),  # overlap bands and crosses
                        (x1 - max(band[1], a), y0, x1, y1),
                        (x0, y0, x1, y0 + max(band[2], a)),
                        (x0, y1 - max(band[3], a), x1, y1),
                    ]
                )
                free.append(win)
    placed = False
    for i, pg in enumerate(pages):
        spot = _free_spot(free[i], blocked[i], legend_sizes, gap)
        if spot is not None:
            pg.legend, placed = spot, True
            break
    if not placed and legend_sizes:
        spot = _free_spot(area, [], legend_sizes, gap)
        pages.append(_Page([], spot if spot is not None else (ax0, ay0, 1)))
    return pages, placed or not legend_sizes


def _free_spot(area: Rect, blocked: list[Rect], shapes, gap: float):
    """Lowest, then leftmost (x, y, columns) where a legend of one of the shapes (w, h)
    fits inside area clear of the blocked rects by ``gap``; None if nowhere."""
    best = None
    for ncol, (lw, lh) in enumerate(shapes, start=1):
        xs = (
            {area[0], area[2] - lw}
            | {r[2] + gap for r in blocked}
            | {r[0] - gap - lw for r in blocked}
        )
        ys = (
            {area[1], area[3] - lh}
            | {r[3] + gap for r in blocked}
            | {r[1] - gap - lh for r in blocked}
        )
        for y in sorted(ys):
            for x in sorted(xs):
                box = (x, y, x + lw, y + lh)
                if not (
                    box[0] >= area[0] - _TOL_MM
                    and box[1] >= area[1] - _TOL_MM
                    and box[2] <= area[2] + _TOL_MM
                    and box[3] <= area[3] + _TOL_MM
                ):
                    continue
                if any(_overlaps(box, r, gap - _TOL_MM) for r in blocked):
                    continue
                if best is None or (y, x) < best[:2]:
                    best = (y, x, ncol)
                break
    return None if best is None else (best[1], best[0], best[2])


def _draw_piece(ax, pc: _Piece, scale: float, offset: np.ndarray, clip: Rect | None) -> None:
    from matplotlib.patches import Circle

    def mm(p):
        return (np.asarray(p) - pc.lo) * scale + offset

    def lines(q, **style):
        for part in [q] if clip is None else _clip_polyline(q, clip):
            ax.plot(part[:, 0], part[:, 1], **style)

    for P in pc.outlines:
        lines(mm(np.vstack([P, P[:1]])), color="k", lw=0.8, solid_joinstyle="miter")
    for base in pc.tab_bases:
        lines(mm(base), color="0.45", lw=0.5, ls=(0, (1.5, 2)))
    for P, kind in pc.folds:
        lines(mm(P), **_STYLE[kind])
    for number, h in pc.marks:
        c = mm(h.center)
        r = h.size * scale
        if clip is not None and not _overlaps((c[0] - r, c[1] - r, c[0] + r, c[1] + r), clip):
            continue
        cor = mm(handle_corners(np.asarray(h.center), h.angle, h.size, h.flip))
        ax.add_patch(Circle(c, r, fill=False, ec=_PIN_COLOR, lw=0.4))
        ax.annotate(
            "",
            xy=cor[0],
            xytext=c,
            arrowprops=dict(
                arrowstyle="-|>", color=_PIN_COLOR, lw=0.6, mutation_scale=5, shrinkA=0, shrinkB=0
            ),
            annotation_clip=True,
        )
        tick = c + 0.5 * (cor[1] - c)
        ax.plot([c[0], tick[0]], [c[1], tick[1]], color=_PIN_COLOR, lw=0.6)
        ax.plot(
            *c,
            "o",
            ms=max(1.5, 0.25 * r * _PT_PER_MM),
            mec=_PIN_COLOR,
            mew=0.5,
            mfc="white" if h.flip else _PIN_COLOR,
        )
        u = np.array([np.cos(h.angle + np.pi), np.sin(h.angle + np.pi)])
        fs = float(np.clip(0.5 * r * _PT_PER_MM, 4.0, 10.0))
        ax.text(
            *(c + 0.55 * r * u),
            str(number),
            color=_PIN_COLOR,
            fontsize=fs,
            ha="center",
            va="center",
            clip_on=True,
        )


def _legend_handles(folds: set[str], pins: bool, flipped: bool, tabs: bool, tiled: bool):
    """Legend entries for what the template shows."""
    from matplotlib.lines import Line2D

    items = [Line2D([], [], color="k", lw=0.8, label="cut")]
    if "M" in folds:
        items.append(Line2D([], [], **_STYLE["M"], label="mountain fold"))
    if "V" in folds:
        items.append(Line2D([], [], **_STYLE["V"], label="valley fold"))
    if pins:
        items.append(
            Line2D(
                [],
                [],
                color=_PIN_COLOR,
                marker="o",
                ls="",
                ms=3,
                label="pin n: glue onto the other n, arrows and ticks aligned",
            )
        )
    if flipped:
        items.append(
            Line2D(
                [],
                [],
                color=_PIN_COLOR,
                marker="o",
                mfc="white",
                ls="",
                ms=3,
                label="hollow dot: flipped handle, glue its other side",
            )
        )
    if tabs:
        items.append(
            Line2D(
                [],
                [],
                color="0.45",
                lw=0.5,
                ls=(0, (1.5, 2)),
                label="glue tab: fold here, glue under the pin's other end",
            )
        )
    if tiled:
        items.append(
            Line2D(
                [],
                [],
                color="0.3",
                lw=0.4,
                ls=(0, (2, 2)),
                label="tile: trim here, lay onto the neighbour, crosses on crosses",
            )
        )
    return items


_LEGEND_KW = dict(fontsize=5, frameon=True, framealpha=1.0, handlelength=3, borderaxespad=0.0)


def _legend_sizes(handles) -> list[tuple[float, float]]:
    """(width, height) mm of the legend with 1, 2, ... columns (at most 3)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    out = []
    for ncol in range(1, min(3, len(handles)) + 1):
        fig = Figure(figsize=(8, 8), dpi=72)
        FigureCanvasAgg(fig)
        leg = fig.legend(handles=handles, ncol=ncol, **_LEGEND_KW)
        bb = leg.get_window_extent(fig.canvas.get_renderer())
        # 1 px = 1 pt at 72 dpi; a little room for the PDF/SVG font metrics
        out.append((bb.width / _PT_PER_MM + 1.0, bb.height / _PT_PER_MM + 0.5))
    return out


def _fit_text(over, x: float, y: float, text: str, width: float, fontsize: float = 5.0) -> None:
    """A centred, one-line note, its font shrunk until it is at most ``width`` mm wide."""
    from matplotlib.textpath import TextPath

    w = TextPath((0, 0), text, size=fontsize).get_extents().width / _PT_PER_MM
    fs = fontsize * min(1.0, 0.97 * width / max(w, 1e-9))
    over.text(x, y, text, fontsize=fs, ha="center", va="center", color="0.35")


def _page_figure(pg: _Page, pieces, scale, W, H, margin, info, handles):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(W / 25.4, H / 25.4), dpi=72)
    over = fig.add_axes((0, 0, 1, 1))
    over.set_xlim(0, W)
    over.set_ylim(0, H)
    over.set_axis_off()
    for pl in pg.placements:
        if pl.window is None:
            _draw_piece(over, pieces[pl.piece], scale, pl.offset, None)
            continue
        x0, y0, x1, y1 = pl.window
        w, h = x1 - x0, y1 - y0
        # marks are clipped by this window's axes, lines by _clip_polyline
        ax = fig.add_axes((x0 / W, y0 / H, w / W, h / H))
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_axis_off()
        ax.set_aspect("auto")
        _draw_piece(ax, pieces[pl.piece], scale, pl.offset, pl.window)
        r, c, rows, cols = pl.tile
        frame = dict(color="0.3", lw=0.4, ls=(0, (2, 2)))
        over.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], **frame)
        bl, br, bb, bt = pl.overlap
        # the neighbours' window edges inside this one: the overlap's other trim line
        for xe in (x0 + bl, x1 - br) if bl or br else ():
            if x0 < xe < x1:
                over.plot([xe, xe], [y0, y1], color="0.6", lw=0.3, ls=(0, (1, 2)))
        for ye in (y0 + bb, y1 - bt) if bb or bt else ():
            if y0 < ye < y1:
                over.plot([x0, x1], [ye, ye], color="0.6", lw=0.3, ls=(0, (1, 2)))
        # crosses at points both neighbours print: the window corners and the ends of
        # the overlap lines, so laying one tile on the other puts crosses on crosses
        a = _CROSS_MM
        xs = sorted({x0, x1, x0 + bl, x1 - br})
        ys = sorted({y0, y1, y0 + bb, y1 - bt})
        for cx in xs:
            for cy in ys:
                if cx in (x0, x1) or cy in (y0, y1):
                    over.plot([cx - a, cx + a], [cy, cy], color="0.15", lw=0.4)
                    over.plot([cx, cx], [cy - a, cy + a], color="0.15", lw=0.4)
        nb = {
            "left": (r, c - 1, x0 - 2.5, (y0 + y1) / 2, 90),
            "right": (r, c + 1, x1 + 2.5, (y0 + y1) / 2, -90),
            "up": (r - 1, c, (x0 + x1) / 2, y1 + 2.5, 0),
            "down": (r + 1, c, (x0 + x1) / 2, y0 - 2.5, 0),
        }
        for rr, cc, tx, ty, rot in nb.values():
            if 0 <= rr < rows and 0 <= cc < cols:
                over.text(
                    tx,
                    ty,
                    f"tile {pl.piece + 1}.{rr + 1}.{cc + 1}",
                    fontsize=5,
                    ha="center",
                    va="center",
                    rotation=rot,
                    color="0.3",
                )
        info = (
            f"piece {pl.piece + 1}, tile {pl.piece + 1}.{r + 1}.{c + 1} of {rows} x {cols} | "
            + info
        )
    # a ruler of known length in the note strip: measure it to check the print is 100 %
    # (on paper too narrow for both, the note gets the whole strip)
    yb, x1 = H - margin - _HEADER_MM / 2, W - margin
    room = W - 2 * margin - _RULER_MM - 12.0
    if room >= 40.0:
        x0 = x1 - _RULER_MM
        grey = dict(color="0.35", lw=0.5, solid_capstyle="butt")
        over.plot([x0, x1], [yb, yb], **grey)
        for xt in (x0, x1):
            over.plot([xt, xt], [yb - 1.0, yb + 1.0], **grey)
        label = f"{_RULER_MM:g} mm"
        over.text(x0 - 1.0, yb, label, fontsize=5, ha="right", va="center", color="0.35")
    else:
        room = W - 2 * margin
    _fit_text(over, margin + room / 2, yb, info, room)
    if pg.legend is not None and handles:
        lx, ly, ncol = pg.legend
        over.legend(
            handles=handles,
            loc="lower left",
            bbox_to_anchor=(lx, ly),
            bbox_transform=over.transData,
            ncol=ncol,
            **_LEGEND_KW,
        )
    return fig


class TemplateScaleWarning(UserWarning):
    """The template was shrunk to fit the paper (see :class:`TemplateFiles`)."""


class TemplateFiles(list):
    """The written files (a list of Path), with how the template was laid out.

    Attributes:
        scale_mm: millimetres per sheet unit as printed.
        scale: ``scale_mm / unit_mm`` (1.0: true scale; < 1: shrunk to fit).
        paper_mm: (width, height) of the paper as used (landscape: width > height).
        landscape: whether the paper was turned.
        pages: number of pages.
        offcuts: pieces (0-based component ids) left out as offcuts.
    """

    scale_mm: float
    scale: float
    paper_mm: tuple[float, float]
    landscape: bool
    pages: int
    offcuts: tuple[int, ...]


_FITS = ("auto", "tile", "shrink")


def _choose(pieces, unit_mm, papers, area_of, gap, overlap, legend_sizes, fit, min_scale):
    """(scale, paper index, pages) for the fit rule; see :func:`export_template`."""

    def plan(s, i):
        return _layout(pieces, s, area_of(i), gap, overlap, legend_sizes)

    def biggest(i):  # largest scale at which every piece fits one page's area
        x0, y0, x1, y1 = area_of(i)
        ext = np.array([pc.hi - pc.lo for pc in pieces])
        return float(
            np.min([(x1 - x0) / ext[:, 0].clip(1e-300), (y1 - y0) / ext[:, 1].clip(1e-300)])
        )

    def shrunk(i):  # largest scale <= unit_mm with every piece on one page, legend beside
        hi = min(unit_mm, biggest(i) * (1 - 1e-9))
        pages, ok = plan(hi, i)
        if ok:
            return hi, pages
        lo = 0.0
        for _ in range(30):  # bisection on the legend finding free space
            mid = 0.5 * (lo + hi)
            if plan(mid, i)[1]:
                lo = mid
            else:
                hi = mid
        if lo == 0.0:  # no scale gives the legend room: it gets its own page
            return hi, pages
        return lo, plan(lo, i)[0]

    idx = range(len(papers))
    if fit in ("auto", "tile"):
        true = [i for i in idx if biggest(i) >= unit_mm * (1 - 1e-9)]
        if fit == "auto" and not true:
            cands = [(s, -len(p), -i, p) for i in idx for s, p in [shrunk(i)]]
            s, _, neg_i, pages = max(cands, key=lambda c: c[:3])
            if s >= min_scale * unit_mm * (1 - 1e-12):
                return s, -neg_i, pages
        plans = [(len(p), i, p) for i in (true or idx) for p in [plan(unit_mm, i)[0]]]
        n, i, pages = min(plans, key=lambda c: c[:2])
        return unit_mm, i, pages
    cands = [(s, -len(p), -i, p) for i in idx for s, p in [shrunk(i)]]
    s, _, neg_i, pages = max(cands, key=lambda c: c[:3])
    return s, -neg_i, pages


def export_template(
    scene,
    path,
    unit_mm: float = 100.0,
    paper: str | tuple[float, float] = "A4",
    fold_hints: bool | None = None,
    x: np.ndarray | None = None,
    glue_tabs: bool = False,
    *,
    threshold: float = FOLD_THRESHOLD,
    margin_mm: float = 5.0,
    gap_mm: float = 4.0,
    tab_mm: float = 6.0,
    landscape: bool | None = None,
    bleed_mm: float | None = None,
    dpi: float = 150.0,
    fit: str = "auto",
    min_scale: float = 0.85,
    overlap_mm: float = 10.0,
    offcuts: bool = False,
    legend: bool = True,
) -> TemplateFiles:
    """Write a printable template of ``scene`` to ``path`` (``.pdf``, ``.svg`` or ``.png``).

    Nothing is drawn within ``margin_mm`` of the paper's edge (the printer's margin);
    the top 4 mm of the printable area hold each page's note (page, scale, "print at
    100 %"); the legend never covers the template.

    Args:
        scene: the design (its current, possibly cut sheet).
        path: output file; the suffix picks PDF (one multi-page file) or SVG / PNG (one
            file per page: ``path`` for one page, ``stem-1.svg``, ``stem-2.svg``, ... else).
        unit_mm: millimetres per sheet unit (100: the 2.1 x 3.0 design sheet is A4-sized).
        paper: a name in :data:`PAPER_SIZES` or (width, height) in mm.
        fold_hints: draw mountain / valley lines (from ``x`` and the scene's creases).
            None (default): the design's own folds only, the creases with a rest angle
            (``fold_line``, a crease pattern), whatever ``x``: a net prints with its
            folds; False: none.
        x: (n, 3) state whose bends give the fold hints (e.g. ``solve(scene).x``).
        glue_tabs: add glue tabs next to pins that sit near an edge.
        threshold: |fold angle| in radians above which an edge of ``x`` is a fold line.
        margin_mm: the printer's margin: nothing is drawn closer to the paper's edge.
        gap_mm: spacing between packed pieces (and the legend).
        tab_mm: glue tab width at true scale.
        landscape: turn the paper (True), keep it as given (False), or None: the
            orientation that prints at the larger scale, then on fewer pages.
        bleed_mm: ignored (deprecated): pieces are never cut off by the paper's edge.
        dpi: resolution of ``.png`` output (a raster preview).
        fit: ``"auto"``: true scale if every piece fits a page, else shrink everything
            by the same factor down to ``min_scale`` so that it does (the 210 x 300 mm
            design sheet on A4 prints at 94.3 %), else true scale with large pieces
            tiled. ``"tile"``: always true scale, large pieces tiled. ``"shrink"``: shrink
            as far as needed for every piece to fit one page.
        min_scale: the smallest factor ``"auto"`` shrinks by before it tiles instead.
        overlap_mm: content repeated on both of two neighbouring tiles (glue strip).
        offcuts: also draw offcuts: pieces without pins, creases or folds in a scene
            that has pins (the rest of the sheet a design was cut from).
        legend: draw the legend.
    Returns:
        the written files, a list with the layout's scale, paper and page count
        (:class:`TemplateFiles`).
    Warns:
        TemplateScaleWarning: the template was shrunk to fit (its pages say so).
    Raises:
        ValueError: unknown suffix, paper or fit, non-positive scale, bad ``x``, paper
            too small for its margins.
        SceneError: a rest shape with no flat development (:func:`~.restshape.check_printable`).
    """
    check_printable(scene)
    path = Path(path)
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in ("pdf", "svg", "png"):
        raise ValueError(f"template format must be .pdf, .svg or .png, got {path.name!r}")
    if isinstance(paper, str):
        if paper not in PAPER_SIZES:
            raise ValueError(
                f"unknown paper {paper!r}; use one of {sorted(PAPER_SIZES)} or (w, h) mm"
            )
        W, H = PAPER_SIZES[paper]
    else:
        try:
            W, H = (float(v) for v in paper)
        except (TypeError, ValueError):
            raise ValueError(
                f"paper must be a name or (width, height) in mm, got {paper!r}"
            ) from None
    for name, v in (
        ("unit_mm", unit_mm),
        ("paper width", W),
        ("paper height", H),
        ("tab_mm", tab_mm),
    ):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive number, got {v}")
    if fit not in _FITS:
        raise ValueError(f"fit must be one of {_FITS}, got {fit!r}")
    if not (np.isfinite(min_scale) and 0 < min_scale <= 1):
        raise ValueError(f"min_scale must be in (0, 1], got {min_scale}")
    if bleed_mm is not None:
        import warnings

        warnings.warn(
            "bleed_mm is ignored: templates are shrunk to fit or tiled, never cut by the "
            "paper's edge",
            DeprecationWarning,
            stacklevel=2,
        )
    if not (np.isfinite(margin_mm) and 0 <= margin_mm < min(W, H) / 4):
        raise ValueError(f"margin_mm must be in [0, {min(W, H) / 4}), got {margin_mm}")
    if not (np.isfinite(gap_mm) and gap_mm >= 0):
        raise ValueError(f"gap_mm must be >= 0, got {gap_mm}")
    if not (np.isfinite(overlap_mm) and overlap_mm >= 0):
        raise ValueError(f"overlap_mm must be >= 0, got {overlap_mm}")
    if x is not None:
        x = check_state(scene, x)

    tab_units = tab_mm / unit_mm
    if fold_hints is None:
        fold_hints = any(c.rest_angle for c in scene.creases)
        hints_x = None  # the declared folds, not the state's bends
    else:
        hints_x = x
    pieces = _piece_geometry(scene, hints_x, bool(fold_hints), threshold, glue_tabs, tab_units)
    keep = list(range(len(pieces)))
    if scene.pins and not offcuts:
        # an offcut takes no part in the model: no pin, crease or fold on it
        asg, _ = edge_assignments(scene, x, threshold)
        node_piece = np.empty(scene.sheet.n_nodes, dtype=np.int64)
        node_piece[scene.sheet.triangles] = scene.sheet.components()[:, None]
        shaped = set(node_piece[scene.sheet.edges[np.isin(asg, ["M", "V", "U"]), 0]].tolist())
        keep = [k for k, pc in enumerate(pieces) if pc.marks or k in shaped]
    dropped = tuple(k for k in range(len(pieces)) if k not in keep)
    drawn = [pieces[k] for k in keep]

    papers = [(W, H)]
    if landscape is None:
        if W != H:
            papers.append((H, W))
    elif landscape:
        papers = [(max(W, H), min(W, H))]

    def area_of(i: int) -> Rect:
        pw, ph = papers[i]
        return (margin_mm, margin_mm, pw - margin_mm, ph - margin_mm - _HEADER_MM)

    from .export import require_matplotlib

    matplotlib = require_matplotlib()
    rc = {
        "path.simplify": False,
        "svg.fonttype": "none",
        "pdf.fonttype": 42,
        "svg.hashsalt": "shelljax",
    }
    written = TemplateFiles()
    with matplotlib.rc_context(rc):
        folds = {kind for pc in drawn for _, kind in pc.folds}
        content = (
            folds,
            any(pc.marks for pc in drawn),
            any(h.flip for pc in drawn for _, h in pc.marks),
            any(pc.tab_bases for pc in drawn),
        )

        def legend_for(tiled: bool):
            if not (legend and (any(content) or tiled)):
                return [], []
            handles = _legend_handles(*content, tiled)
            sizes = _legend_sizes(handles)
            if not any(
                _free_spot(area_of(i), [], sizes, 0.0) is not None for i in range(len(papers))
            ):
                raise ValueError(
                    f"paper {W:g} x {H:g} mm with margin {margin_mm:g} mm is too small for "
                    "the legend; use legend=False"
                )
            return handles, sizes

        handles, sizes = legend_for(False)
        scale, ip, pages = _choose(
            drawn, unit_mm, papers, area_of, gap_mm, overlap_mm, sizes, fit, min_scale
        )
        if any(pl.window is not None for pg in pages for pl in pg.placements):
            handles, sizes = legend_for(True)  # tiles add the trim line's entry
            pages = _layout(drawn, scale, area_of(ip), gap_mm, overlap_mm, sizes)[0]
        W, H = papers[ip]
        written.scale_mm = float(scale)
        written.scale = float(scale / unit_mm)
        written.paper_mm = (W, H)
        written.landscape = W > H
        written.pages = len(pages)
        written.offcuts = dropped
        if scale < unit_mm:
            import warnings

            warnings.warn(
                f"template shrunk to {scale / unit_mm:.1%} to fit the paper: 1 unit = "
                f"{scale:.4g} mm (unit_mm={unit_mm:g}); fit='tile' prints true scale",
                TemplateScaleWarning,
                stacklevel=2,
            )
            scale_note = f"scale {scale / unit_mm:.1%}: 1 unit = {scale:.4g} mm (shrunk to fit)"
        else:
            scale_note = f"1 unit = {unit_mm:g} mm"
        figs = []
        for i, pg in enumerate(pages):
            info = (
                f"shelljax template, page {i + 1}/{len(pages)}, {scale_note}: "
                "print at 100 % (actual size)"
            )
            if dropped and i == 0:
                info += f" | {len(dropped)} offcut piece(s) not drawn"
            figs.append(_page_figure(pg, drawn, scale, W, H, margin_mm, info, handles))
        if fmt == "pdf":
            from matplotlib.backends.backend_pdf import PdfPages

            def write_pdf(tmp):
                with PdfPages(tmp, metadata={"Creator": "shelljax", "CreationDate": None}) as pdf:
                    for f in figs:
                        pdf.savefig(f)

            written.append(atomic_write(path, write_pdf))
        else:
            names = (
                [path]
                if len(figs) == 1
                else [path.with_name(f"{path.stem}-{i + 1}{path.suffix}") for i in range(len(figs))]
            )
            meta = {"Date": None} if fmt == "svg" else {}
            for f, p in zip(figs, names, strict=True):
                written.append(
                    atomic_write(
                        p, lambda tmp, f=f: f.savefig(tmp, format=fmt, dpi=dpi, metadata=meta)
                    )
                )
    return written
