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
    """[(points (k, 2) in mm, segments, style)] of the stroked paths of an SVG."""
    out = []
    for el in ET.parse(path).getroot().iter("{http://www.w3.org/2000/svg}path"):
        style = el.get("style", "")
        if stroke is not None and f"stroke: {stroke}" not in style:
            continue
        if dashed is not None and ("stroke-dasharray" in style) != dashed:
            continue
        d = el.get("d", "")
        if not d or "transform" in el.attrib:
            continue
        nums = np.array(re.findall(r"-?\d+\.?\d*(?:e-?\d+)?", d), float).reshape(-1, 2)
        out.append((nums * PT, len(re.findall(r"[LC]", d)) + d.count("z"), style))
    return out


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


def test_default_sheet_prints_on_one_a4_page_at_true_scale(tmp_path):
    scene = sj.Scene.rectangle(nx=6, ny=8)
    (pdf,) = export_template(scene, tmp_path / "t.pdf")
    sizes, n = pdf_pages(pdf)
    assert n == 1
    np.testing.assert_allclose(sizes[0], (210.0, 297.0), atol=1e-3)
    (svg,) = export_template(scene, tmp_path / "t.svg")
    np.testing.assert_allclose(svg_page_mm(svg), (210.0, 297.0), atol=1e-3)
    (outline,) = svg_paths(svg, stroke="#000000")
    pts = outline[0]
    # 2.1 units = 210 mm wide; 3.0 units = 300 mm, 3 mm more than A4: the page is centred
    # on the sheet and the paper's edge cuts the overhang (bleed)
    assert np.ptp(pts[:, 0]) == pytest.approx(210.0, abs=1e-3)
    assert np.ptp(pts[:, 1]) >= 297.0 - 1e-3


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
        frame = svg_paths(f, stroke="#4c4c4c", dashed=True)
        assert len(frame) == 1
        spans = np.maximum(spans, np.ptp(frame[0][0], axis=0))
    assert spans == pytest.approx([190.0, 277.0], abs=1e-3)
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
    assert "valley fold" in texts and "mountain fold" in texts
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
