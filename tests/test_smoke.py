"""End-to-end smoke test of the public API and the CLI demo."""

import numpy as np

import shelljax as sj
from shelljax.cli import main


def test_tube_demo_runs(tmp_path):
    assert main(["demo", "tube", "--out", str(tmp_path)]) == 0
    for name in ("tube.obj", "tube.vtu", "tube_template.obj", "tube.png"):
        assert (tmp_path / name).stat().st_size > 0


def test_dragged_corners_converge():
    scene = sj.Scene.rectangle(nx=4, ny=6)
    scene = scene.drag(0, (0.3, 0.2, 0.4)).drag(scene.sheet.n_nodes - 1, (1.8, 2.8, 0.4))
    res = sj.solve(scene)
    assert res.converged, res.summary()
    assert np.all(np.isfinite(res.x))
    g = sj.gradient(scene, res.x)
    assert np.abs(g).max() < 1e-6
