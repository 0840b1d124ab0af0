"""Every Python block of the README runs, in order, as printed (one namespace, like a
reader pasting them into one session)."""

import re
from pathlib import Path

import numpy as np

README = Path(__file__).resolve().parents[1] / "README.md"


def test_every_readme_python_block_runs_in_order(tmp_path, monkeypatch):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert len(blocks) >= 5
    monkeypatch.chdir(tmp_path)  # the blocks write files (templates, states, scenes)
    ns: dict = {}
    for i, block in enumerate(blocks):
        exec(compile(block, f"README.md python block {i + 1}", "exec"), ns)  # noqa: S102
        if i == 1:  # the headline example and the inverse-design gradient
            assert ns["res"].converged
            assert ns["H"].shape == (3 * ns["scene"].sheet.n_nodes,) * 2
            g = np.asarray(ns["g"])
            assert g.shape == (ns["scene"].sheet.n_nodes, 2) and np.all(np.isfinite(g))
            assert np.abs(g).max() > 0  # the wanted width differs from the simulated one
