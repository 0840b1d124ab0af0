"""The README's headline examples run as printed (forward solve, then the gradient)."""

import re
from pathlib import Path

import numpy as np

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_example_and_inverse_design_snippet_run():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert len(blocks) >= 2
    ns: dict = {}
    exec(compile(blocks[0] + blocks[1], "README.md", "exec"), ns)  # noqa: S102
    assert ns["res"].converged
    assert ns["H"].shape == (3 * ns["scene"].sheet.n_nodes,) * 2
    g = np.asarray(ns["g"])
    assert g.shape == (ns["scene"].sheet.n_nodes, 2) and np.all(np.isfinite(g))
    assert np.abs(g).max() > 0  # the wanted width differs from the simulated one
