"""Printable templates: page size, true scale, outlines without mesh edges, pin marks, tiling."""

import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest

import shelljax as sj
from shelljax.template import export_template

PT = 25.4 / 72.0  # mm per point
NS = {"s": "http://www.w3.org/2000/svg"}


def svg_page_mm(path):
    root = ET.parse(path).getroot()
    return tuple(float(root.get(k).removesuffix("pt")) * PT for k in ("width", "height"))


def svg_paths(path, stroke=None, dashed=None):
    """[(points (k, 2) in mm, segments, style)] of the stroked paths of an SVG, legend
    samples left out."""
    out = []
    for kind, pts, style, in_legend, d in svg_items(path, with_d=True):
        if kind != "path" or in_legend:
            continue
        if stroke is not None and f"stroke: {stroke}" not in style:
            continue
        if dashed is not None and ("stroke-dasharray" in style) != dashed:
            continue
        out.append((pts, len(re.findall(r"[LC]", d)) + d.count("z"), style))
    return out


def svg_items(path, with_d=False):
    """[(kind, points (k, 2) mm, style, in_legend)] of every path, marker and text of an
    SVG page: kind "path" (its vertices), "use" (a marker's position), "text" (anchor);
    with_d adds the path data (or "")."""
    out = []

    def walk(el, legend):
        legend = legend or el.get("id", "").startswith("legend_")
        tag = el.tag.rsplit("}", 1)[-1]
        style = el.get("style", "")
        if tag == "path" and el.get("d") and "transform" not in el.attrib:
            nums = re.findall(r"-?\d+\.?\d*(?:e-?\d+)?", el.get("d"))
            pts = np.array(nums, float).reshape(-1, 2) * PT
            out.append(("path", pts, style, legend, el.get("d")))
        elif tag in ("use", "text") and el.get("x") is not None:
            xy = np.array([[float(el.get("x")), float(el.get("y"))]]) * PT
            out.append((tag, xy, style + f"; text: {el.text}", legend, ""))
        if tag in ("defs", "clipPath"):
            return
        for ch in el:
            walk(ch, legend)

    walk(ET.parse(path).getroot(), False)
    return out if with_d else [o[:4] for o in out]


def assert_inside_printable(path, margin=5.0):
    """Every line, marker and text anchor lies in the paper minus the printer margin."""
    W, H = svg_page_mm(path)
    for kind, pts, style, _ in svg_items(path):
        if style.startswith("fill: #ffffff") and "stroke" not in style:
            continue  # the page's white background
        lo, hi = pts.min(0), pts.max(0)
        assert lo.min() >= margin - 0.05 and hi[0] <= W - margin + 0.05, (kind, style, lo, hi)
        assert hi[1] <= H - margin + 0.05, (kind, style, lo, hi)


def legend_and_geometry_boxes(path):
    """(legend frame box or None, [boxes of every drawn line and mark outside the legend,
    the tile trim frame and the check ruler excepted]) in page mm, each (x0, y0, x1, y1)."""
    legend, boxes = None, []
    for kind, pts, style, in_legend in svg_items(path):
        box = (*pts.min(0), *pts.max(0))
        if in_legend:
            if kind == "path" and "stroke: #cccccc" in style:
                legend = box
        elif kind == "path" and "stroke" in style and "stroke: #4c4c4c" not in style:
            if "stroke: #595959" not in style:  # the check ruler, in the note strip
                boxes.append(box)  # (a tile's trim frame surrounds whatever it holds)
        elif kind == "use":
            boxes.append(box)
    return legend, boxes


def boxes_meet(a, b):
    return a[0] <= b[2] and b[0] <= a[2] and a[1] <= b[3] and b[1] <= a[3]


def svg_texts(path):
    return [el.text for el in ET.parse(path).getroot().iter("{http://www.w3.org/2000/svg}text")]


def pdf_pages(path):
    data = path.read_bytes()
    boxes = re.findall(rb"/MediaBox \[\s*([\d.]+) ([\d.]+) ([\d.]+) ([\d.]+)\s*\]", data)
    return [(float(b[2]) * PT, float(b[3]) * PT) for b in boxes], len(
        re.findall(rb"/Type /Page\b(?!s)", data)
    )


def two_pieces():
    a = sj.Sheet.rectangle(1.0, 0.8, 3, 2)
    b = sj.Sheet.rectangle(0.6, 1.2, 2, 3, origin=(1.5, 0.0))
    sheet = sj.Sheet(
        np.vstack([a.vertices, b.vertices]), np.vstack([a.triangles, b.triangles + a.n_nodes])
    )
    return sj.Scene(sheet)


def test_default_sheet_fits_one_a4_page_inside_the_printer_margin(tmp_path):
    scene = sj.Scene.rectangle(nx=6, ny=8)  # 2.1 x 3.0 = 210 x 300 mm at 100 mm per unit
    with pytest.warns(sj.template.TemplateScaleWarning, match="94.3%"):
        (pdf,) = export_template(scene, tmp_path / "t.pdf")
    sizes, n = pdf_pages(pdf)
    assert n == 1
    np.testing.assert_allclose(sizes[0], (210.0, 297.0), atol=1e-3)
    with pytest.warns(sj.template.TemplateScaleWarning):
        files = export_template(scene, tmp_path / "t.svg")
    (svg,) = files
    np.testing.assert_allclose(svg_page_mm(svg), (210.0, 297.0), atol=1e-3)
    assert_inside_printable(svg, margin=5.0)
    (outline,) = svg_paths(svg, stroke="#000000")
    w, h = np.ptp(outline[0], axis=0)
    # shrunk by one factor so that 300 mm fit 297 - 2 * 5 - 4 (note strip) = 283 mm
    assert h == pytest.approx(283.0, abs=1e-3) and w / h == pytest.approx(2.1 / 3.0)
    assert files.scale == pytest.approx(283.0 / 300.0) and files.scale_mm == pytest.approx(
        100 * files.scale
    )
    (note,) = [t for t in svg_texts(svg) if t.startswith("shelljax template")]
    assert "scale 94.3%: 1 unit = 94.33 mm" in note and "print at 100 %" in note


def test_true_scale_when_it_fits_and_fit_tile_never_shrinks(tmp_path):
    scene = sj.Scene.rectangle(2.0, 2.8, nx=2, ny=2)  # 200 x 280: fits 200 x 283
    files = export_template(scene, tmp_path / "t.svg")
    assert files.scale == 1.0 and len(files) == 1
    (outline,) = svg_paths(files[0], stroke="#000000")
    np.testing.assert_allclose(np.ptp(outline[0], axis=0), (200.0, 280.0), atol=1e-3)
    (note,) = [t for t in svg_texts(files[0]) if t.startswith("shelljax template")]
    assert "1 unit = 100 mm: print at 100 %" in note
    big = sj.Scene.rectangle(nx=2, ny=2)  # the 210 x 300 mm sheet at true scale
    files = export_template(big, tmp_path / "tile.svg", fit="tile")
    assert files.scale == 1.0 and files.landscape and len(files) == 2  # 2 rows, not 2 x 2
    spans = []
    for f in files:
        np.testing.assert_allclose(svg_page_mm(f), (297.0, 210.0), atol=1e-3)
        assert_inside_printable(f)
        pts = np.vstack([p for p, _, _ in svg_paths(f, stroke="#000000")])
        spans.append(np.ptp(pts, axis=0))
    # each tile shows the full 210 mm width; the 300 mm height shared with a 10 mm overlap
    np.testing.assert_allclose([s[0] for s in spans], 210.0, atol=1e-3)
    assert sum(s[1] for s in spans) == pytest.approx(310.0, abs=1e-3)
    with pytest.raises(ValueError, match="fit"):
        export_template(big, tmp_path / "x.svg", fit="poster")


def test_known_edge_lengths_and_no_mesh_edges(tmp_path):
    scene = sj.Scene.rectangle(1.0, 1.5, nx=5, ny=7)
    (svg,) = export_template(scene, tmp_path / "t.svg", unit_mm=80.0)
    paths = svg_paths(svg, stroke="#000000")
    assert len(paths) == 1  # one outline, nothing else in black
    pts, segments, _ = paths[0]
    assert np.ptp(pts[:, 0]) == pytest.approx(80.0, abs=1e-3)
    assert np.ptp(pts[:, 1]) == pytest.approx(120.0, abs=1e-3)
    # the outline is the 4-sided rectangle: collinear boundary nodes merged, and none
    # of the 5 * 7 * 3 + 12 mesh edges is drawn
    assert segments == 4
    total = sum(s for _, s, _ in svg_paths(svg))
    assert total < len(scene.sheet.edges) / 4


def test_pins_are_numbered_marks_with_flip_dot(tmp_path):
    scene = sj.Scene.rectangle(1.0, 1.5, nx=4, ny=6)
    scene = scene.add_pin(sj.Handle((0.1, 0.3)), sj.Handle((0.9, 0.3), angle=1.0))
    scene = scene.add_pin(sj.Handle((0.1, 1.2)), sj.Handle((0.9, 1.2), flip=True))
    (svg,) = export_template(scene, tmp_path / "t.svg")
    texts = svg_texts(svg)
    assert texts.count("1") == 2 and texts.count("2") == 2
    assert any("mountain" not in t and "pin" in t for t in texts)  # legend
    # handle circles: radius = size (0.05 units = 5 mm)
    red = svg_paths(svg, stroke="#b03a2e")
    radii = [np.ptp(p[:, 0]) / 2 for p, s, st in red if "fill: none" in st and s > 4]
    assert len(radii) == 4 and np.allclose(radii, 5.0, atol=0.05)
    # one hollow (white-filled) centre dot for the flipped handle
    dots = [
        el.get("style")
        for el in ET.parse(svg).getroot().iter("{http://www.w3.org/2000/svg}use")
        if "stroke: #b03a2e; stroke-width" in el.get("style", "")
    ]
    assert len(dots) == 4 and sum("fill: #ffffff" in st for st in dots) == 1


def test_pieces_are_packed_without_overlap(tmp_path):
    scene = two_pieces()
    (svg,) = export_template(scene, tmp_path / "t.svg")
    boxes = []
    for pts, _, _ in svg_paths(svg, stroke="#000000"):
        boxes.append((pts.min(0), pts.max(0)))
    assert len(boxes) == 2
    sizes = sorted(tuple(np.round(hi - lo, 3)) for lo, hi in boxes)
    assert sizes == [(60.0, 120.0), (100.0, 80.0)]
    (a0, a1), (b0, b1) = boxes
    assert np.any(a1 < b0) or np.any(b1 < a0)  # separated along x or y
    for lo, hi in boxes:  # inside the page margins
        assert lo.min() >= 5.0 - 1e-6 and hi[0] <= 205.0 + 1e-6 and hi[1] <= 292.0 + 1e-6


def test_large_piece_is_tiled_with_alignment_marks(tmp_path):
    scene = sj.Scene.rectangle(3.0, 3.5, nx=3, ny=3)  # 300 x 350 mm on A4: 2 x 2 tiles
    files = export_template(scene, tmp_path / "big.svg")
    assert [f.name for f in files] == [f"big-{i}.svg" for i in range(1, 5)]
    spans = np.zeros(2)
    for f in files:
        texts = svg_texts(f)
        assert any(t.startswith("tile 1.") for t in texts)  # neighbour labels
        frame = [p for p, _, _ in svg_paths(f, stroke="#4c4c4c", dashed=True)]
        frame = max(frame, key=lambda p: np.ptp(p[:, 0]))  # the trim frame, not the legend's
        spans = np.maximum(spans, np.ptp(frame, axis=0))
        assert_inside_printable(f)
    # A4 less 5 mm printer margins, the 4 mm note strip and a 7 mm ring for the marks
    assert spans == pytest.approx([210 - 10 - 14, 297 - 10 - 4 - 14], abs=1e-3)
    (pdf,) = export_template(scene, tmp_path / "big.pdf")
    sizes, n = pdf_pages(pdf)
    assert n == 4 and len(sizes) == 4


def test_fold_hints_and_glue_tabs(tmp_path):
    scene = sj.Scene.rectangle(1.0, 1.0, nx=4, ny=4)
    v = scene.sheet.vertices
    x = np.column_stack([v, np.zeros(len(v))])
    r = v[:, 0] > 0.5 + 1e-9
    x[r, 0] = 0.5 + (v[r, 0] - 0.5) * np.cos(1.0)
    x[r, 2] = (v[r, 0] - 0.5) * np.sin(1.0)  # valley along x = 0.5
    scene = scene.add_pin(sj.Handle((0.08, 0.5)), sj.Handle((0.92, 0.5)))
    (svg,) = export_template(scene, tmp_path / "t.svg", fold_hints=True, x=x, glue_tabs=True)
    valley = svg_paths(svg, stroke="#1f5fa8", dashed=True)
    assert valley and not svg_paths(svg, stroke="#c0392b", dashed=True)[1:]  # legend only
    long = [p for p, _, _ in valley if np.ptp(p[:, 1]) > 50]
    assert len(long) == 1 and np.ptp(long[0][:, 0]) < 1e-6  # one straight line x = 0.5
    assert np.ptp(long[0][:, 1]) == pytest.approx(100.0, abs=1e-3)
    texts = svg_texts(svg)
    assert "valley fold" in texts and "mountain fold" not in texts  # only what is drawn
    (outline,) = svg_paths(svg, stroke="#000000", dashed=False)[:1]
    pts = outline[0]
    assert np.ptp(pts[:, 0]) == pytest.approx(106.0, abs=1e-3)  # 6 mm tab on the left
    assert outline[1] > 4


def test_bad_input_is_refused_before_writing(tmp_path):
    scene = sj.Scene.rectangle(1.0, 1.0, nx=2, ny=2)
    with pytest.raises(ValueError, match="pdf"):
        export_template(scene, tmp_path / "t.docx")
    with pytest.raises(ValueError, match="paper"):
        export_template(scene, tmp_path / "t.pdf", paper="B7")
    with pytest.raises(ValueError, match="unit_mm"):
        export_template(scene, tmp_path / "t.pdf", unit_mm=0.0)
    with pytest.raises(ValueError, match="x must"):
        export_template(scene, tmp_path / "t.pdf", fold_hints=True, x=np.zeros((3, 3)))
    assert list(tmp_path.iterdir()) == []


def test_cli_export_template(tmp_path, capsys):
    from shelljax.cli import main

    scene = sj.Scene.rectangle(1.0, 1.0, nx=2, ny=2)
    scene = scene.add_pin(sj.Handle((0.1, 0.5)), sj.Handle((0.9, 0.5)))
    f = sj.save(scene, tmp_path / "s.json")
    out = tmp_path / "t.svg"
    assert main(["export-template", str(f), "--out", str(out), "--paper", "120x150"]) == 0
    np.testing.assert_allclose(svg_page_mm(out), (120.0, 150.0), atol=1e-3)
    assert svg_texts(out).count("1") == 2
    big = sj.save(sj.Scene.rectangle(nx=2, ny=2), tmp_path / "a4.json")  # 210 x 300 mm
    tiles = tmp_path / "tiles.svg"
    assert main(["export-template", str(big), "--out", str(tiles), "--fit", "tile"]) == 0
    pages = sorted(tmp_path.glob("tiles-*.svg"))  # true scale: two landscape tiles
    assert len(pages) == 2 and svg_page_mm(pages[0]) == pytest.approx((297.0, 210.0))
    assert main(["export-template", str(tmp_path / "nope.json"), "--out", str(out)]) == 2
    assert main(["export-template", str(f), "--out", str(tmp_path / "t.txt")]) == 2
    err = capsys.readouterr().err
    assert "nope.json" in err and ".pdf" in err


def test_cuts_are_drawn_as_outline(tmp_path):
    scene = sj.Scene.rectangle(1.0, 1.0, nx=4, ny=4)  # node (i, j) has id 5 j + i
    slit = scene.cut([5 * j + 2 for j in range(4)])  # from the bottom edge up to y = 0.75
    (svg,) = export_template(slit, tmp_path / "slit.svg")
    (outline,) = svg_paths(svg, stroke="#000000")
    pts = outline[0]
    # one loop: 4 corners, the slit's foot twice (two sides) and its tip
    assert outline[1] == 7
    x_slit = pts[:, 0].min() + 50.0
    on_slit = np.isclose(pts[:, 0], x_slit, atol=1e-3)
    assert np.ptp(pts[on_slit, 1]) == pytest.approx(75.0, abs=1e-3)
    halves = scene.cut([5 * j + 2 for j in range(5)])  # all the way: two pieces
    (svg,) = export_template(halves, tmp_path / "halves.svg")
    boxes = [(p.min(0), p.max(0)) for p, _, _ in svg_paths(svg, stroke="#000000")]
    assert len(boxes) == 2
    for lo, hi in boxes:
        np.testing.assert_allclose(hi - lo, (50.0, 100.0), atol=1e-3)
    (a0, a1), (b0, b1) = boxes
    assert a1[0] < b0[0] or b1[0] < a0[0]


def test_crease_rest_angle_gives_a_hint_without_a_state_and_inner_pins_get_no_tab(tmp_path):
    scene = sj.Scene.rectangle(1.0, 1.0, nx=2, ny=2)  # node (i, j) has id 3 j + i
    scene = scene.crease((1, 4), rest_angle=0.8).crease((4, 7), rest_angle=0.8)  # x = 0.5
    scene = scene.add_pin(sj.Handle((0.3, 0.5)), sj.Handle((0.7, 0.5)))  # far from edges
    (svg,) = export_template(scene, tmp_path / "t.svg", fold_hints=True, glue_tabs=True)
    # θ̄ > 0 turns the wings away from the printed side: a mountain fold, one line
    (line,) = [
        p for p, _, _ in svg_paths(svg, stroke="#c0392b", dashed=True) if np.ptp(p[:, 1]) > 50
    ]
    assert np.ptp(line[:, 1]) == pytest.approx(100.0, abs=1e-3) and np.ptp(line[:, 0]) < 1e-6
    assert not [
        p for p, _, _ in svg_paths(svg, stroke="#1f5fa8", dashed=True) if np.ptp(p[:, 1]) > 50
    ]
    (outline,) = svg_paths(svg, stroke="#000000", dashed=False)[:1]
    assert outline[1] == 4  # no tab


def page_has_template(path):
    """Pin marks or glue tabs on the page (what sets the crown apart from its offcut)."""
    return bool(svg_paths(path, stroke="#b03a2e") or svg_paths(path, stroke="#737373"))


def test_crown_with_tabs_prints_no_offcut_page(tmp_path):
    from shelljax.designs import design

    scene, _ = design("crown")  # a strip cut off the sheet; the rest stays on the table
    for fit in ("auto", "tile"):
        files = export_template(scene, tmp_path / f"{fit}.svg", glue_tabs=True, fit=fit)
        assert files.offcuts == (1,)
        for f in files:
            assert page_has_template(f), f.name
            assert_inside_printable(f)
            # the offcut (1.5 units wide) is not drawn: only the 0.9-wide strip
            for pts, _, _ in svg_paths(f, stroke="#000000"):
                assert np.ptp(pts[:, 0]) <= 0.9 * files.scale_mm + 1e-3
        assert len(files) == (1 if fit == "auto" else 2)
    files = export_template(scene, tmp_path / "all.svg", glue_tabs=True, offcuts=True)
    assert files.offcuts == () and len(files) == 2
    widths = [np.ptp(p[:, 0]) for f in files for p, _, _ in svg_paths(f, stroke="#000000")]
    assert max(widths) == pytest.approx(1.5 * files.scale_mm, abs=1e-3)


def test_tube_with_tabs_does_not_spill_onto_near_empty_pages(tmp_path):
    from shelljax.demos import tube

    scene, _ = tube()  # 2.1 x 3.0 with tabs on the left: 216 x 300 mm
    with pytest.warns(sj.template.TemplateScaleWarning):
        files = export_template(scene, tmp_path / "t.svg", glue_tabs=True)
    assert len(files) == 1 and files.scale >= 0.85
    assert_inside_printable(files[0])
    assert svg_texts(files[0]).count("3") == 2  # all three pins on the one page
    # at true scale: two landscape tiles (portrait would take 2 x 2), each well filled
    files = export_template(scene, tmp_path / "tile.svg", glue_tabs=True, fit="tile")
    assert len(files) == 2 and files.scale == 1.0
    for f in files:
        np.testing.assert_allclose(svg_page_mm(f), (297.0, 210.0), atol=1e-3)
        assert_inside_printable(f)
        assert page_has_template(f)
        pts = np.vstack([p for p, _, _ in svg_paths(f, stroke="#000000")])
        w, h = np.ptp(pts, axis=0)
        assert w == pytest.approx(216.0, abs=1e-3) and h > 120.0
    # the paper's orientation can still be forced: portrait needs 2 x 2 tiles
    files = export_template(scene, tmp_path / "p.svg", glue_tabs=True, fit="tile", landscape=False)
    assert len(files) == 4 and all(page_has_template(f) for f in files)


def _legend_cases():
    from shelljax.demos import tube
    from shelljax.designs import design

    folded = sj.Scene.rectangle(1.0, 1.0, nx=2, ny=2).crease((1, 4), rest_angle=0.8)
    folded = folded.add_pin(sj.Handle((0.1, 0.5)), sj.Handle((0.9, 0.5), flip=True))
    packed = two_pieces().add_pin(sj.Handle((0.1, 0.4)), sj.Handle((1.6, 0.4)))
    return {
        "crown": (design("crown")[0], {}),
        "tube": (tube()[0], {}),
        "tube-tiles": (tube()[0], {"fit": "tile"}),
        "folded": (folded, {"fold_hints": True}),
        "packed": (packed, {}),
    }


@pytest.mark.parametrize("case", ["crown", "tube", "tube-tiles", "folded", "packed"])
def test_legend_never_covers_the_template(tmp_path, case):
    scene, kw = _legend_cases()[case]
    files = export_template(scene, tmp_path / "t.svg", glue_tabs=True, **kw)
    legends = 0
    for f in files:
        legend, boxes = legend_and_geometry_boxes(f)
        if legend is None:
            continue
        legends += 1
        assert_inside_printable(f)
        hits = [b for b in boxes if boxes_meet(legend, b)]
        assert not hits, (f.name, legend, hits)
    assert legends == 1


def test_legend_gets_its_own_page_rather_than_shrinking_a_true_scale_template(tmp_path):
    scene = sj.Scene.rectangle(2.0, 2.8, nx=2, ny=2)  # fits 200 x 283 mm with no room left
    scene = scene.add_pin(sj.Handle((0.1, 1.4)), sj.Handle((1.9, 1.4)))
    files = export_template(scene, tmp_path / "t.svg")
    assert files.scale == 1.0 and len(files) == 2
    first, second = (legend_and_geometry_boxes(f) for f in files)
    assert first[0] is None and svg_texts(files[0]).count("1") == 2
    assert second[0] is not None and not second[1]  # the legend alone
    assert not export_template(scene, tmp_path / "n.svg", legend=False)[1:]


def test_small_paper_and_deprecated_bleed_give_clear_messages(tmp_path):
    scene = sj.Scene.rectangle(1.0, 1.0, nx=2, ny=2)
    with pytest.raises(ValueError, match="too small for overlap_mm"):
        export_template(scene, tmp_path / "t.svg", paper=(35.0, 35.0), fit="tile")
    pinned = scene.add_pin(sj.Handle((0.1, 0.5)), sj.Handle((0.9, 0.5)))
    with pytest.raises(ValueError, match="legend=False"):
        export_template(pinned, tmp_path / "t.svg", paper=(40.0, 40.0), fit="shrink")
    with pytest.raises(ValueError, match="overlap_mm"):
        export_template(scene, tmp_path / "t.svg", overlap_mm=-1.0)
    assert list(tmp_path.iterdir()) == []
    files = export_template(
        pinned, tmp_path / "s.svg", paper=(40.0, 40.0), fit="shrink", legend=False
    )
    assert len(files) == 1 and files.scale == pytest.approx(26.0 / 100.0)  # 40 - 10 - 4 mm
    assert_inside_printable(files[0])
    with pytest.warns(DeprecationWarning, match="bleed_mm"):
        export_template(scene, tmp_path / "b.svg", bleed_mm=3.0)


def test_every_page_has_a_check_ruler_and_its_note_inside_the_printable_area(tmp_path):
    scene = sj.Scene.rectangle(3.0, 3.5, nx=3, ny=3)
    for paper in ("A4", "A5"):
        for f in export_template(scene, tmp_path / f"{paper}.svg", paper=paper):
            W, H = svg_page_mm(f)
            ruler = [
                p
                for p, _, st in svg_paths(f, stroke="#595959")
                if np.ptp(p[:, 1]) < 1e-6 and p[:, 1].max() < 5.0 + 4.0  # SVG y: from the top
            ]
            (bar,) = ruler
            assert np.ptp(bar[:, 0]) == pytest.approx(20.0, abs=1e-3)
            assert "20 mm" in svg_texts(f)
            assert_inside_printable(f)


def test_a_net_prints_its_fold_lines_by_default(tmp_path):
    # a cube's net (12 fold lines of one unit, all folded the same way): its creases are
    # the design, so the template draws them unless told not to (before: only with
    # fold_hints=True); seen from the printed side, the box's outside, all mountains
    from shelljax.designs import cube_net

    scene = cube_net(edge_length=0.25)

    def folds_mm(**kw):
        (svg,) = export_template(scene, tmp_path / "t.svg", unit_mm=50, **kw)
        assert not svg_paths(svg, stroke="#1f5fa8", dashed=True)  # no valley folds
        paths = svg_paths(svg, stroke="#c0392b", dashed=True)
        return sum(float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) for p, _, _ in paths)

    assert folds_mm() == pytest.approx(12 * 50.0, rel=1e-6)
    assert folds_mm(fold_hints=True) == pytest.approx(12 * 50.0, rel=1e-6)  # no x: the same
    assert folds_mm(fold_hints=False) == 0.0
