"""SVG crease patterns: the same designs as FOLD files, colours, opacity, transforms, refusals."""

from pathlib import Path

import numpy as np
import pytest

import shelljax as sj
from shelljax.fold import FoldError, read_fold
from shelljax.outline import triangle_angles

pytest.importorskip("svgelements")

from shelljax.svg import SVGError, read_svg, svg_pattern  # noqa: E402

DATA = Path(__file__).parent / "data"


def crease_set(scene):
    return sorted((c.edge, round(c.rest_angle, 12), c.stiffness) for c in scene.creases)


@pytest.mark.parametrize(
    "name, unit_mm, h, kinds",
    [
        ("diagonal", 100.0, 0.1, {-np.pi}),
        ("waterbomb", 100.0, 0.2, {-np.pi, np.pi}),
        ("square_twist", 25.0, 0.5, {np.pi, np.pi / 2, -np.pi / 2}),
    ],
)
def test_svg_and_fold_give_the_same_sheet_and_creases(name, unit_mm, h, kinds):
    a = sj.read_svg(DATA / f"{name}.svg", unit_mm=unit_mm, edge_length=h)
    b = sj.read_fold(DATA / f"{name}.fold", edge_length=h).scene
    np.testing.assert_array_equal(a.sheet.vertices, b.sheet.vertices)
    np.testing.assert_array_equal(a.sheet.triangles, b.sheet.triangles)
    assert crease_set(a) == crease_set(b) and len(a.creases) > 0
    assert {round(c.rest_angle, 12) for c in a.creases} == {round(k, 12) for k in kinds}
    assert triangle_angles(a.sheet.vertices, a.sheet.triangles).min() >= 25.0
    # every FOLD crease edge is covered by mesh creases of its angle
    fold = read_fold(DATA / f"{name}.fold").scene if name != "square_twist" else None
    if fold is not None:
        L = sum(np.linalg.norm(np.subtract(*a.sheet.vertices[list(c.edge)])) for c in a.creases)
        Lf = sum(
            np.linalg.norm(np.subtract(*fold.sheet.vertices[list(c.edge)])) for c in fold.creases
        )
        assert L == pytest.approx(Lf, rel=1e-12)
    assert sj.read_svg(DATA / f"{name}.svg", unit_mm=unit_mm, edge_length=h).sheet.n_nodes == (
        a.sheet.n_nodes
    )


def write(tmp_path, body, size=100):
    p = tmp_path / "p.svg"
    p.write_text(
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{size}mm" height="{size}mm" '
        f'viewBox="0 0 {size} {size}">\n{body}\n</svg>\n'
    )
    return p


def test_colours_opacity_and_unknown_colours(tmp_path):
    p = write(
        tmp_path,
        """
  <rect x="0" y="0" width="100" height="100" fill="none" stroke="black"/>
  <line x1="10" y1="50" x2="90" y2="50" stroke="#ff0000" stroke-opacity="0.25"/>
  <line x1="50" y1="10" x2="50" y2="40" stroke="#0000ff"/>
  <line x1="10" y1="80" x2="40" y2="80" stroke="#ff00ff"/>
  <line x1="60" y1="80" x2="90" y2="80" stroke="#ffff00"/>
  <line x1="70" y1="0" x2="70" y2="30" stroke="#00ff00"/>
  <line x1="10" y1="90" x2="90" y2="90" stroke="#123456"/>
  <circle cx="20" cy="20" r="5" fill="#00ff00"/>
""",
    )
    with pytest.warns(UserWarning, match="#123456"):
        loops, lines, kinds, angles = svg_pattern(p)
    assert sorted(kinds) == ["C", "F", "M", "U", "V"]
    ang = dict(zip(kinds, angles, strict=True))
    assert ang["M"] == pytest.approx(-0.25 * np.pi) and ang["V"] == pytest.approx(np.pi)
    # y points up: the red line at SVG y = 50 is at y = 0.5, the blue one from y 0.9 to 0.6
    red = lines[kinds.index("M")]
    np.testing.assert_allclose(red, [[0.1, 0.5], [0.9, 0.5]])
    np.testing.assert_allclose(lines[kinds.index("V")], [[0.5, 0.9], [0.5, 0.6]])
    with pytest.warns(UserWarning, match="#123456"):
        s = read_svg(p, edge_length=0.05, free_stiffness=0.2)
    v = s.sheet.vertices
    by_y = {}
    for c in s.creases:
        y = v[list(c.edge), 1]
        assert y[0] == pytest.approx(y[1]) or np.allclose(v[list(c.edge), 0], 0.5)
        by_y.setdefault(round(float(y.mean()), 6), set()).add(
            (round(c.rest_angle, 12), c.stiffness)
        )
    assert by_y[0.5] == {(round(0.25 * np.pi, 12), 1.0)}  # mountain: hinge angle > 0
    assert by_y[0.2] == {(0.0, 0.2)}  # magenta: free hinge
    assert 0.1 not in by_y and 0.2 in by_y  # the yellow facet line is no crease
    # the green line is cut: its two sides are boundary
    be = s.sheet.boundary_half_edges
    blen = np.linalg.norm(v[be[:, 0]] - v[be[:, 1]], axis=1).sum()
    assert blen == pytest.approx(4.0 + 2 * 0.3)


def test_transforms_paths_curves_and_units(tmp_path):
    p = write(
        tmp_path,
        """
  <g transform="translate(50 50) rotate(30)">
    <rect x="-20" y="-10" width="40" height="20" fill="none" stroke="black"/>
  </g>
  <path d="M 150 150 m -10 0 a 10 10 0 1 0 20 0 a 10 10 0 1 0 -20 0 z" fill="none" stroke="black"/>
  <path d="M 130 50 L 170 50 L 170 70 L 130 70 Z M 140 55 h 20 v 10 h -20 z" fill="none" stroke="#000000"/>
""",
        size=200,
    )
    loops, *_ = svg_pattern(p, unit_mm=10.0, curve_samples=32)
    s = read_svg(p, unit_mm=10.0, edge_length=0.5, curve_samples=32)
    # rotated 4 x 2 rectangle, a circle of radius 1 (64 straight pieces), a 4 x 2 frame
    # with a 2 x 1 hole (even-odd)
    circle = 0.5 * 64 * np.sin(2 * np.pi / 64)
    assert s.sheet.area == pytest.approx(8.0 + circle + 8.0 - 2.0, rel=1e-6)
    assert len(s.sheet.boundary_loops) == 4 and s.sheet.n_components == 3
    rect = loops[0]  # the rotated rectangle, a closed shape
    edge = np.diff(np.vstack([rect, rect[:1]]), axis=0)
    assert np.allclose(sorted(np.linalg.norm(edge, axis=1)), [2, 2, 4, 4])
    assert np.degrees(np.arctan2(*edge[0][::-1])) % 90 == pytest.approx(
        60.0
    )  # rotated by 30 (y flipped)


@pytest.mark.parametrize(
    "body, err, msg",
    [
        ('<line x1="0" y1="0" x2="10" y2="10" stroke="red"/>', SVGError, "no black"),
        (
            '<polyline points="0,0 10,0 10,10" fill="none" stroke="black"/>',
            SVGError,
            "do not close",
        ),
        (
            '<rect width="10" height="10" stroke="black"/><line x1="1" y1="1" x2="9" y2="9" '
            'stroke="red" stroke-opacity="1.5"/>',
            SVGError,
            "stroke-opacity",
        ),
    ],
)
def test_bad_svg_is_refused(tmp_path, body, err, msg):
    with pytest.raises(err, match=msg):
        read_svg(write(tmp_path, body))


def test_unmeshable_pattern_is_a_clear_error(tmp_path):
    p = write(tmp_path, '<rect width="10" height="10" fill="none" stroke="black"/>')
    with pytest.raises(FoldError, match="cannot be meshed"):
        read_svg(p, edge_length=1e-4)  # more nodes than max_nodes


def test_a_file_that_is_not_xml_is_refused_with_an_svg_error(tmp_path):
    p = tmp_path / "broken.svg"
    p.write_text("not xml <<")
    with pytest.raises(SVGError, match="not an SVG file"):
        read_svg(p, edge_length=0.1)
