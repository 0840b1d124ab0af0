"""Build and execute the notebooks from the cell sources below.

Run ``python notebooks/_make.py [name ...]`` after changing a notebook's cells; the
executed notebooks (outputs kept small) are committed. ``tests/test_notebooks.py``
re-executes every committed notebook so they cannot rot.
"""

from __future__ import annotations

import sys
from pathlib import Path

import nbformat
from nbclient import NotebookClient

HERE = Path(__file__).parent
NOTEBOOKS: dict[str, list[tuple[str, str]]] = {}


def notebook(name):
    def deco(fn):
        NOTEBOOKS[name] = fn()
        return fn

    return deco


@notebook("01_quickstart")
def _quickstart():
    return [
        (
            "md",
            "# Quickstart\n\nMake an A4 sheet, drag two corners towards each other, solve for the "
            "static equilibrium, look at the template beside the 3D shape and inspect the Newton history.",
        ),
        (
            "code",
            "import numpy as np\nimport shelljax as sj\n\nscene = sj.Scene.rectangle(nx=10, ny=14)  # 2.1 x 3.0, 10 x 14 cells\n"
            "sheet = scene.sheet\nprint(sheet.n_nodes, 'nodes,', sheet.n_triangles, 'triangles,', len(sheet.hinges), 'hinges')",
        ),
        (
            "md",
            "Corner nodes: the sheet's node 0 is at the origin; the last node is the opposite corner. "
            "A permanent drag is the thesis' CTRL-drag: a zero-length spring to a 3D target.",
        ),
        (
            "code",
            "v = sheet.vertices\nc0 = int(np.argmin(v.sum(1)))        # (0, 0)\nc1 = int(np.argmax(v[:, 0] - v[:, 1]))  # (2.1, 0)\n"
            "scene = scene.drag(c0, (0.45, 0.0, 0.3), permanent=True).drag(c1, (1.65, 0.0, 0.3), permanent=True)\n"
            "res = sj.solve(scene, max_step=0.1)\nprint(res.summary())",
        ),
        (
            "code",
            "for h in res.history[-5:]:\n    print(f\"{h['iteration']:3d}  E={h['energy']:.8f}  |g|={h['grad_norm']:.2e}  step={h['step']:.2f}\")",
        ),
        (
            "code",
            "from shelljax.export import side_by_side\nfrom IPython.display import Image\n"
            "side_by_side(scene, res.x, 'quickstart.png', dpi=70)\nImage('quickstart.png')",
        ),
        ("md", "The assembled energy, gradient and sparse Hessian are public:"),
        (
            "code",
            "E = sj.energy(scene, res.x)\ng = sj.gradient(scene, res.x)\nH = sj.hessian(scene, res.x)\n"
            "print(f'E = {E:.6f}, max|g| = {np.abs(g).max():.1e}, H: {H.shape}, nnz = {H.nnz}')",
        ),
    ]


def build(name: str, cells) -> Path:
    nb = nbformat.v4.new_notebook()
    nb.cells = [
        nbformat.v4.new_markdown_cell(s) if k == "md" else nbformat.v4.new_code_cell(s)
        for k, s in cells
    ]
    nb.metadata["kernelspec"] = {
        "name": "python3",
        "display_name": "Python 3",
        "language": "python",
    }
    NotebookClient(
        nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(HERE)}}
    ).execute()
    path = HERE / f"{name}.ipynb"
    nbformat.write(nb, path)
    return path


if __name__ == "__main__":
    names = sys.argv[1:] or list(NOTEBOOKS)
    for n in names:
        print("built", build(n, NOTEBOOKS[n]))
