"""Printable templates: the cut-out sheet at true scale as PDF or SVG (the thesis' missing
"export to print").

What is drawn (all in millimetres on the paper, ``unit_mm`` millimetres per sheet unit):

* the outline of every piece and every cut as solid lines (the sheet's boundary loops;
  collinear boundary nodes are merged, mesh edges are never drawn);
* optional fold hints: dashed mountain and dash-dot valley lines where the state ``x``
  bends by more than ``threshold`` or a crease has a rest angle, seen from the printed
  side (see :func:`shelljax.fold.edge_assignments`), with a legend;
* pins as numbered marks, the same number on both handles: a circle of the handle's
  size, an arrow to the handle's first corner (its angle), a short tick towards its
  second corner (so a flipped handle shows the tick on the other side), and a dot at
  the centre, filled for a plain handle and hollow for a flipped one (glue its other
  side). Gluing matches the two marks of a number with arrows and ticks on top of each
  other;
* optional glue tabs: a tapered flap outside the outline next to handle ``a`` of every
  pin that lies near an edge; fold it along its dotted base and glue it under the
  matching handle ``b``.

Layout: pieces (connected components of the sheet) keep their orientation and scale.
Pieces that fit inside the margins are shelf-packed onto as few pages as possible; a
piece that fits the paper only without margins, or overhangs it by at most ``bleed_mm``
(the default 2.1 x 3.0 sheet, 210 x 300 mm, on A4, 210 x 297 mm), gets a page of its
own, centred, and the paper's edge is its cut line there; larger pieces are tiled over several pages: each tile shows
a window of the piece framed by a dotted trim line with alignment crosses at its
corners and labels naming the neighbouring tiles.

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

__all__ = ["PAPER_SIZES", "export_template"]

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


@dataclass
class _Placement:
    piece: int
    offset: np.ndarray  # page mm of the piece's (lo) corner
    window: tuple[float, float, float, float] | None = None  # tile: page rect (x, y, w, h)
    tile: tuple[int, int, int, int] | None = None  # (row, col, rows, cols)


def _layout(
    sizes: list[np.ndarray], W: float, H: float, margin: float, gap: float, bleed: float = 0.0
):
    """Pages as lists of placements; sizes are piece extents (w, h) in mm."""
    pages: list[list[_Placement]] = []
    fit = [
        k
        for k, s in enumerate(sizes)
        if s[0] <= W - 2 * margin + _TOL_MM and s[1] <= H - 2 * margin + _TOL_MM
    ]
    solo = [
        k
        for k, s in enumerate(sizes)
        if k not in fit and s[0] <= W + bleed + _TOL_MM and s[1] <= H + bleed + _TOL_MM
    ]
    big = [k for k in range(len(sizes)) if k not in fit and k not in solo]
    # shelf packing, tallest first, rows from the top of the page
    page: list[_Placement] = []
    xc, top, row_h = margin, H - margin, 0.0
    for k in sorted(fit, key=lambda k: (-sizes[k][1], k)):
        w, h = sizes[k]
        if page and xc + w > W - margin + _TOL_MM:
            xc, top, row_h = margin, top - row_h - gap, 0.0
        if page and top - h < margin - _TOL_MM:
            pages.append(page)
            page, xc, top, row_h = [], margin, H - margin, 0.0
        page.append(_Placement(k, np.array([xc, top - h])))
        xc += w + gap
        row_h = max(row_h, h)
    if page:
        pages.append(page)
    for k in solo:
        pages.append([_Placement(k, np.array([(W - sizes[k][0]) / 2, (H - sizes[k][1]) / 2]))])
    tm = max(margin, 10.0)  # tiles need room for marks and labels
    uw, uh = W - 2 * tm, H - 2 * tm
    for k in big:
        w, h = sizes[k]
        cols, rows = math.ceil(w / uw - 1e-9), math.ceil(h / uh - 1e-9)
        for r in range(rows):
            for c in range(cols):
                # window (c, r) of the tile grid, grid top-left at the piece's top-left
                wx0 = c * uw
                wy0 = h - (r + 1) * uh
                off = np.array([tm - wx0, tm - wy0])
                pages.append([_Placement(k, off, (tm, tm, uw, uh), (r, c, rows, cols))])
    return pages


def _draw_piece(ax, pc: _Piece, unit_mm: float, offset: np.ndarray) -> None:
    from matplotlib.patches import Circle

    def mm(p):
        return (np.asarray(p) - pc.lo) * unit_mm + offset

    for P in pc.outlines:
        q = mm(np.vstack([P, P[:1]]))
        ax.plot(q[:, 0], q[:, 1], color="k", lw=0.8, solid_joinstyle="miter")
    for base in pc.tab_bases:
        q = mm(base)
        ax.plot(q[:, 0], q[:, 1], color="0.45", lw=0.5, ls=(0, (1.5, 2)))
    for P, kind in pc.folds:
        q = mm(P)
        ax.plot(q[:, 0], q[:, 1], **_STYLE[kind])
    for number, h in pc.marks:
        c = mm(h.center)
        r = h.size * unit_mm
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


def _legend(ax, fold_hints: bool, pins: bool, tabs: bool) -> None:
    from matplotlib.lines import Line2D

    items = [Line2D([], [], color="k", lw=0.8, label="cut")]
    if fold_hints:
        items.append(Line2D([], [], **_STYLE["M"], label="mountain fold"))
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
    ax.legend(
        handles=items,
        loc="lower left",
        fontsize=5,
        frameon=True,
        framealpha=0.85,
        borderaxespad=0.8,
        handlelength=3,
    )


def _page_figure(placements, pieces, unit_mm, W, H, margin, info, legend_args):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(W / 25.4, H / 25.4), dpi=72)
    over = fig.add_axes((0, 0, 1, 1))
    over.set_xlim(0, W)
    over.set_ylim(0, H)
    over.set_axis_off()
    tiled = placements[0].window is not None
    if tiled:
        pl = placements[0]
        x0, y0, w, h = pl.window
        ax = fig.add_axes((x0 / W, y0 / H, w / W, h / H))
        ax.set_xlim(x0, x0 + w)
        ax.set_ylim(y0, y0 + h)
    else:
        ax = over
    ax.set_axis_off()
    ax.set_aspect("auto")
    for pl in placements:
        _draw_piece(ax, pieces[pl.piece], unit_mm, pl.offset)
    if tiled:
        r, c, rows, cols = pl.tile
        over.plot(
            [x0, x0 + w, x0 + w, x0, x0],
            [y0, y0, y0 + h, y0 + h, y0],
            color="0.3",
            lw=0.4,
            ls=(0, (2, 2)),
        )
        a = 6.0
        for cx in (x0, x0 + w):
            for cy in (y0, y0 + h):
                over.plot([cx - a, cx + a], [cy, cy], color="k", lw=0.4)
                over.plot([cx, cx], [cy - a, cy + a], color="k", lw=0.4)
        nb = {
            "left": (r, c - 1, x0 - 1.5, y0 + h / 2, 90),
            "right": (r, c + 1, x0 + w + 1.5, y0 + h / 2, -90),
            "up": (r - 1, c, x0 + w / 2, y0 + h + 1.5, 0),
            "down": (r + 1, c, x0 + w / 2, y0 - 1.5, 0),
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
            f"piece {pl.piece + 1}, tile {pl.piece + 1}.{r + 1}.{c + 1} (row, column of {rows} x {cols}) | "
            + info
        )
    solo_full = (
        (not tiled) and margin > 0 and any(pl.offset.min() < margin - _TOL_MM for pl in placements)
    )
    if margin >= 3.0 and not solo_full or tiled:
        ym = H - max(margin, 10.0 if tiled else margin) * 0.5  # top: the legend sits low
        over.text(W / 2, ym, info, fontsize=5, ha="center", va="center", color="0.35")
    if legend_args is not None:
        _legend(over, *legend_args)
    return fig


def export_template(
    scene,
    path,
    unit_mm: float = 100.0,
    paper: str | tuple[float, float] = "A4",
    fold_hints: bool = False,
    x: np.ndarray | None = None,
    glue_tabs: bool = False,
    *,
    threshold: float = FOLD_THRESHOLD,
    margin_mm: float = 5.0,
    gap_mm: float = 4.0,
    tab_mm: float = 6.0,
    landscape: bool = False,
    bleed_mm: float = 3.0,
    dpi: float = 150.0,
) -> list[Path]:
    """Write a printable, true-scale template of ``scene`` to ``path`` (``.pdf`` or ``.svg``).

    Args:
        scene: the design (its current, possibly cut sheet).
        path: output file; the suffix picks PDF (one multi-page file) or SVG (one file
            per page: ``path`` for one page, ``stem-1.svg``, ``stem-2.svg``, ... else).
        unit_mm: millimetres per sheet unit (100: the 2.1 x 3.0 sheet is A4).
        paper: a name in :data:`PAPER_SIZES` or (width, height) in mm.
        fold_hints: draw mountain / valley lines (from ``x`` and the scene's creases).
        x: (n, 3) state whose bends give the fold hints (e.g. ``solve(scene).x``).
        glue_tabs: add glue tabs next to pins that sit near an edge.
        threshold: |fold angle| in radians above which an edge of ``x`` is a fold line.
        margin_mm, gap_mm: page margin and spacing between packed pieces.
        tab_mm: glue tab width.
        landscape: turn the paper.
        bleed_mm: a piece up to this much larger than the paper still prints on one
            page, centred, the paper's edge cutting off the overhang: the default
            2.1 x 3.0 sheet is 210 x 300 mm, A4 is 210 x 297 mm.
        dpi: resolution of ``.png`` output (a raster preview, one file per page like SVG).
    Returns:
        the written files.
    Raises:
        ValueError: unknown suffix or paper, non-positive scale, bad ``x``.
    """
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
    if landscape:
        W, H = max(W, H), min(W, H)
    for name, v in (
        ("unit_mm", unit_mm),
        ("paper width", W),
        ("paper height", H),
        ("tab_mm", tab_mm),
    ):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive number, got {v}")
    if not (np.isfinite(bleed_mm) and bleed_mm >= 0):
        raise ValueError(f"bleed_mm must be >= 0, got {bleed_mm}")
    if not (np.isfinite(margin_mm) and 0 <= margin_mm < min(W, H) / 4):
        raise ValueError(f"margin_mm must be in [0, {min(W, H) / 4}), got {margin_mm}")
    if x is not None:
        x = check_state(scene, x)

    pieces = _piece_geometry(scene, x, fold_hints, threshold, glue_tabs, tab_mm / unit_mm)
    sizes = [(pc.hi - pc.lo) * unit_mm for pc in pieces]
    pages = _layout(sizes, W, H, margin_mm, gap_mm, bleed_mm)
    legend_args = None
    if fold_hints or scene.pins or glue_tabs:
        legend_args = (
            fold_hints,
            bool(scene.pins),
            glue_tabs and any(pc.tab_bases for pc in pieces),
        )

    from .export import require_matplotlib

    matplotlib = require_matplotlib()
    rc = {
        "path.simplify": False,
        "svg.fonttype": "none",
        "pdf.fonttype": 42,
        "svg.hashsalt": "shelljax",
    }
    written: list[Path] = []
    with matplotlib.rc_context(rc):
        figs = []
        for i, pls in enumerate(pages):
            info = f"shelljax template, page {i + 1}/{len(pages)}, 1 unit = {unit_mm:g} mm: print at 100 % (actual size)"
            figs.append(
                _page_figure(
                    pls, pieces, unit_mm, W, H, margin_mm, info, legend_args if i == 0 else None
                )
            )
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
