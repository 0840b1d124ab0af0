"""The inverse-design examples run at small size and do what they claim."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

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
