"""The inverse-design examples run at small size and do what they claim."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from shelljax.pins import locate_handle

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _load(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_template_strip_loss_falls_by_orders_of_magnitude(tmp_path):
    hist = _load("template_strip").run(nx=6, ny=1, iters=25, out=tmp_path)
    assert min(hist) < 1e-3 * hist[0]
    assert (tmp_path / "template_strip.png").stat().st_size > 0


def test_fold_design_loss_falls(tmp_path):
    hist = _load("fold_design").run(n=4, iters=30, out=tmp_path)
    assert min(hist) < 1e-2 * hist[0]
    assert (tmp_path / "fold_design.png").stat().st_size > 0


@pytest.mark.parametrize("nx", [8])
def test_calibrate_kb_recovers_the_calibrated_stiffness(tmp_path, nx):
    out = _load("calibrate_kb").run(nx=nx, iters=8, out=tmp_path)
    kb, angle = out["history"][-1]
    assert abs(angle - np.deg2rad(41.5)) < 1e-6
    # Peirce's 41.5° rule and the hinge calibration agree to a few per cent
    assert 1.0 < out["kb"] / out["kb_model"] < 1.4
    assert (tmp_path / "calibrate_kb.png").stat().st_size > 0


def test_outline_to_print_makes_a_lantern_and_its_template(tmp_path):
    out = _load("outline_to_print").run(edge_length=0.15, out=tmp_path)
    res, scene = out["result"], out["scene"]
    assert res.converged
    # outline + 4 windows + the opened slit (which joins the outline: still 5 loops)
    assert len(scene.sheet.boundary_loops) == 5 and len(scene.pins) == 3
    x, v = res.x, scene.sheet.vertices
    tri = scene.sheet.triangles

    def corners(h):  # (3, 3) positions of a handle's corners
        sps = locate_handle(scene.sheet, h)[1]
        return np.array([np.asarray(sp.weights) @ x[tri[sp.triangle]] for sp in sps])

    for pin in scene.pins:  # glued: the two handles' corners meet
        assert np.abs(corners(pin.a) - corners(pin.b)).max() < 1e-2
    # a closed ring: radius about circumference / 2 pi around the lantern's axis (y)
    ring = x[np.abs(v[:, 1] - 0.9) < 0.05][:, [0, 2]]
    # least-squares circle |p|^2 = 2 c.p + k through the ring's nodes
    A = np.column_stack([2 * ring, np.ones(len(ring))])
    (cx, cz, k), *_ = np.linalg.lstsq(A, (ring**2).sum(1), rcond=None)
    r = np.linalg.norm(ring - [cx, cz], axis=1)
    assert abs(r.mean() - 2.5 / (2 * np.pi)) < 0.05 and r.std() < 0.05
    pdf, png = (tmp_path / "lantern.pdf"), (tmp_path / "lantern.png")
    assert pdf.read_bytes().startswith(b"%PDF") and png.stat().st_size > 0


def test_fold_svg_reaches_larger_angles_as_the_fraction_grows(tmp_path):
    pytest.importorskip("svgelements")
    rows = _load("fold_svg").run(edge_length=0.8, fractions=(0.5, 1.0), out=tmp_path)
    assert [r["fraction"] for r in rows] == [0.5, 1.0]
    assert all(r["status"].startswith("converged") for r in rows)
    for half, full in zip(rows[0]["groups"], rows[1]["groups"], strict=True):
        assert full[0] == pytest.approx(2 * half[0])  # the asked angle scales
        assert np.sign(half[1]) == np.sign(half[0])  # each kind bends its own way
        assert abs(full[1]) > abs(half[1])  # and further at the full fold
    assert (tmp_path / "fold_svg.png").stat().st_size > 0
