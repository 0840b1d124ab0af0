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


@notebook("02_papercraft")
def _papercraft():
    return [
        (
            "md",
            "# Papercraft: the crown\n\nRebuild the thesis' paper crown (section 5) step by step from "
            "one A4 sheet with a **cut**, two **pins** and permanent **drags**, simulate it, compare with the "
            "packaged design, and export the printable true-scale template (SVG/PDF) with fold hints "
            ". You learn the editing operations of `Scene` (each returns a new scene) and "
            "`shelljax.export_template`.",
        ),
        (
            "code",
            "from pathlib import Path\nimport numpy as np\nimport shelljax as sj\nfrom IPython.display import Image\n\n"
            "out = Path('out'); out.mkdir(exist_ok=True)\n"
            "W, H, NX, NY = 2.1, 3.0, 14, 20\n"
            "# 'alternating' cells flip their diagonal, so cuts can zigzag along both diagonals\n"
            "scene = sj.Scene.rectangle(W, H, NX, NY, pattern='alternating')\n"
            "dx, dy = W / NX, H / NY",
        ),
        (
            "md",
            "**Cut.** A zigzag polyline from the bottom to the top edge separates a strip "
            "(x < 0.6-0.9) from the rest of the sheet; `cut_polyline` snaps it to mesh edges "
            "and records the node path in `scene.cuts`.",
        ),
        (
            "code",
            "zigzag = [((4 if (j // 2) % 2 == 0 else 6) * dx, j * dy) for j in range(0, NY + 1, 2)]\n"
            "scene = scene.cut_polyline(zigzag)\n"
            "print(len(scene.cuts), 'cut through', len(scene.cuts[0]), 'nodes;', scene.sheet.n_nodes, 'nodes now')",
        ),
        (
            "md",
            "**Pins** glue the strip's two ends with an overlap of 0.2 (handle *a* at y = 0.1 onto handle *b* at "
            "y = 2.9). **Permanent drags** (the thesis' CTRL-drag) pull the bottom edge and a line 0.45 up onto a "
            "ring, and three **fixed** nodes keep the offcut on the table.",
        ),
        (
            "code",
            "L = 2.8                                   # circumference: 3.0 minus the glued overlap\n"
            "for x in (0.15, 0.45):\n"
            "    scene = scene.add_pin(sj.Handle((x, 0.1), size=0.04), sj.Handle((x, 0.1 + L), size=0.04))\n"
            "R, c = L / (2 * np.pi), np.array([1.5, 1.5, 0.0])\n"
            "for k in range(7):\n"
            "    y = 0.1 + 0.4 * k\n"
            "    phi = 2 * np.pi * (y - 0.1) / L\n"
            "    for h in (0.0, 0.45):\n"
            "        scene = scene.drag((h, y), c + [R * np.cos(phi), R * np.sin(phi), h], permanent=True)\n"
            "v = scene.sheet.vertices\n"
            "corners = [int(np.argmin(((v - p) ** 2).sum(1))) for p in ((2.1, 0.0), (2.1, 3.0), (1.5, 1.5))]\n"
            "scene = scene.fix(corners)\n"
            "print(len(scene.pins), 'pins,', len(scene.drags), 'drags,', len(scene.fixed), 'fixed nodes')",
        ),
        (
            "md",
            "The same design ships as a scene file (`shelljax demo crown` runs it); ours matches it:",
        ),
        (
            "code",
            "from shelljax.designs import design\n"
            "packaged, opts = design('crown')\n"
            "print('same cut:', packaged.cuts == scene.cuts, '| same pins:', packaged.pins == scene.pins,\n"
            "      '| same drags:', packaged.drags == scene.drags, '| solve options:', opts)",
        ),
        (
            "md",
            "**Simulate.** `max_step` caps each Newton step's largest displacement: gluing far-apart points "
            "in one step would crumple the paper.",
        ),
        (
            "code",
            "res = sj.solve(scene, max_step=0.1)\nprint(res.summary())\n"
            "sj.side_by_side(scene, res.x, out / 'crown.png', dpi=60, elev=30)\nImage(str(out / 'crown.png'))",
        ),
        (
            "md",
            "**Print.** `export_template` writes the cut-out at true scale (100 mm per sheet unit): "
            "outlines and cuts (no mesh edges), numbered pin marks, mountain/valley hints from the "
            "simulated bends (the crown's ring bends smoothly, so there are none here). Each piece that is as tall "
            "as the sheet gets a page of its own. `.svg` and `.pdf` print; `.png` is a preview. "
            "`glue_tabs=True` adds flaps next to pins near an edge (the piece then outgrows A4 and is tiled).",
        ),
        (
            "code",
            "from IPython.display import display\n"
            "kw = dict(fold_hints=True, x=res.x)\n"
            "files = sj.export_template(scene, out / 'crown.pdf', **kw) + sj.export_template(scene, out / 'crown.svg', **kw)\n"
            "png = sj.export_template(scene, out / 'crown_preview.png', dpi=30, **kw)\n"
            "print([f.name for f in files])\ndisplay(*(Image(str(f)) for f in png))",
        ),
        (
            "md",
            "Save the design to edit it later (`shelljax edit out/crown.json`) or to simulate it from the shell "
            "(`shelljax run out/crown.json --out DIR`). Scene files are versioned JSON; see `docs/scene.md`.",
        ),
        (
            "code",
            "path = sj.save(scene, out / 'crown.json', solve={'max_step': 0.1})\n"
            "print(path.name, path.stat().st_size // 1024, 'kB; reloads equal:', sj.load(path).drags == scene.drags)",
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
