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
            "packaged design, and export the printable true-scale template (SVG/PDF) with fold hints."
            " You learn the editing operations of `Scene` (each returns a new scene) and "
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


@notebook("03_inverse_design")
def _inverse_design():
    return [
        (
            "md",
            "# Inverse design through the differentiable equilibrium\n\n"
            "A paper strip clamped at one end sags under its own weight. Which **template** (the flat "
            "cut-out: its length and how much it tapers) makes it hang in a wanted shape? "
            "`sj.equilibrium(scene, params)` returns the static equilibrium x* as a JAX array that "
            "`jax.grad` differentiates by the implicit function theorem (one sparse adjoint solve per "
            "gradient, see `docs/differentiation.md`); SciPy's L-BFGS-B does the rest. You learn how to "
            "parametrise the template's rest positions, write a loss on x*, and read the result.",
        ),
        (
            "code",
            "import numpy as np\nimport jax, jax.numpy as jnp\nimport scipy.optimize as so\nimport shelljax as sj\n"
            "from shelljax.designs import PAPER_DENSITY   # copy paper's weight relative to its bending stiffness\n\n"
            "L0, W0, nx, ny = 1.5, 0.3, 12, 2            # a 15 cm x 3 cm strip (1 unit = 10 cm)\n"
            "h = L0 / nx\n"
            "scene = sj.Scene.rectangle(L0, W0, nx, ny).with_gravity().with_material(density=PAPER_DENSITY)\n"
            "v = scene.sheet.vertices\n"
            "scene = scene.fix(np.flatnonzero(v[:, 0] < 1.5 * h))   # two node columns clamped\n"
            "mid = np.flatnonzero(np.isclose(v[:, 1], W0 / 2))        # centre-line nodes\n"
            "print(scene.sheet.n_nodes, 'nodes;', sorted(sj.default_params(scene)))",
        ),
        (
            "md",
            "The design parameters θ = (a, b) map the sheet's rest positions (`params['rest']`, (n, 2)) with "
            "`jax.numpy` only, so the map is differentiable: beyond the clamp the strip is stretched by a "
            "factor *a* along its length and its width tapers linearly to (1 − *b*) at the tip.",
        ),
        (
            "code",
            "V = jnp.asarray(v)\n\n"
            "def template(theta):\n"
            "    a, b = theta\n"
            "    s = jnp.clip((V[:, 0] - h) / (L0 - h), 0.0, None)         # 0 at the clamp, 1 at the tip\n"
            "    x = jnp.where(V[:, 0] > h, h + a * (V[:, 0] - h), V[:, 0])\n"
            "    y = W0 / 2 + (V[:, 1] - W0 / 2) * (1 - b * s)\n"
            "    return jnp.stack([x, y], axis=1)\n\n"
            "def shape(theta):\n"
            "    return sj.equilibrium(scene, {'rest': template(theta)}, max_step=0.05)",
        ),
        (
            "md",
            "The wanted shape: the centre line of a strip with a = 1.2, b = 0.4 (in practice a sketch or a "
            "scan). The loss is the squared distance of the centre-line nodes to it.",
        ),
        (
            "code",
            "x_target = shape(jnp.array([1.2, 0.4]))\n\n"
            "def loss(theta):\n"
            "    return jnp.sum((shape(theta)[mid] - x_target[mid]) ** 2)\n\n"
            "value_and_grad = jax.value_and_grad(loss)\nhistory = []\n\n"
            "def f(theta):\n"
            "    l, g = value_and_grad(jnp.asarray(theta))\n"
            "    history.append(float(l))\n"
            "    return float(l), np.asarray(g)\n\n"
            "theta0 = np.array([1.0, 0.0])                 # start: the plain 15 cm strip\n"
            "x_start = shape(jnp.asarray(theta0))\n"
            "opt = so.minimize(f, theta0, jac=True, method='L-BFGS-B', bounds=[(0.8, 1.4), (0.0, 0.5)])\n"
            "print(opt.message, '| theta =', np.round(opt.x, 5), '| loss', f'{history[0]:.2e} -> {opt.fun:.2e}',\n"
            "      '|', len(history), 'equilibria + gradients')",
        ),
        (
            "code",
            "import matplotlib.pyplot as plt\n"
            "x_opt = np.asarray(shape(jnp.asarray(opt.x)))\n"
            "fig, ax = plt.subplots(1, 3, figsize=(11, 2.8), dpi=60)\n"
            "ax[0].semilogy(history, 'o-'); ax[0].set(title='loss', xlabel='evaluation')\n"
            "for x, lab, st in ((x_start, 'start', 'C0--'), (x_opt, 'optimised', 'C1-'), (x_target, 'target', 'k:')):\n"
            "    x = np.asarray(x)[mid]\n"
            "    ax[1].plot(x[:, 0], x[:, 2], st, lw=2, label=lab)\n"
            "ax[1].set(title='centre line (side view)', xlabel='x', ylabel='z', aspect='equal'); ax[1].legend(fontsize=8)\n"
            "for th, lab, st in ((theta0, 'start', 'C0--'), (opt.x, 'optimised', 'C1-')):\n"
            "    r = np.asarray(template(jnp.asarray(th)))\n"
            "    ax[2].triplot(r[:, 0], r[:, 1], scene.sheet.triangles, st, lw=0.6)\n"
            "ax[2].plot([], [], 'C0--', label='start'); ax[2].plot([], [], 'C1-', label='optimised')\n"
            "ax[2].set(title='template', aspect='equal', ylim=(-0.05, 0.75)); ax[2].legend(fontsize=8, ncol=2)\n"
            "fig.tight_layout()",
        ),
        (
            "md",
            "Why the taper matters: a strip's stiffness and weight both scale with its width, so a "
            "uniformly wider strip sags the same; a narrower tip carries less weight and sags less. Other "
            "parameters work the same way: `drag_targets`, `pin_centers`, per-hinge `rest_angle` "
            "(creases), `kb`, `density`. A loss on something that does not converge raises "
            "`sj.EquilibriumError` instead of returning a wrong gradient.",
        ),
    ]


@notebook("04_speed_vs_accuracy")
def _speed_vs_accuracy():
    return [
        (
            "md",
            "# Speed vs accuracy\n\nHow mesh size, bending model (`Scene.with_bending`), precision and "
            "Hessian treatment trade time for accuracy, on one chart, and how to choose. The test: a "
            "cantilever strip (L = 1, W = 0.1, two node columns clamped) with a dead tip load "
            "P L²/EI = 2, against the exact elastica. Sizes are kept small so this runs in seconds; "
            "`python benchmarks/bench_tradeoff.py` sweeps larger meshes (results in `benchmarks/RESULTS.md`).",
        ),
        (
            "code",
            "import time\nimport numpy as np\nfrom scipy.integrate import solve_bvp\nimport shelljax as sj\n"
            "from shelljax.elements import midedge\nfrom shelljax.newton import newton\n\nALPHA = 2.0   # P L^2 / EI\n\n"
            "def elastica_tip(alpha):\n"
            '    """Tip deflection / L of the clamped elastica: theta\'\' = -alpha cos(theta), theta(0) = theta\'(1) = 0."""\n'
            "    s = np.linspace(0, 1, 201)\n"
            "    f = lambda s, y: np.vstack([y[1], -alpha * np.cos(y[0]), np.sin(y[0])])\n"
            "    bc = lambda a, b: np.array([a[0], b[1], a[2]])\n"
            "    guess = np.zeros((3, s.size)); guess[0] = 0.5 * s\n"
            "    return solve_bvp(f, bc, s, guess, tol=1e-10).y[2, -1]\n\n"
            "ref = elastica_tip(ALPHA)\nprint(f'elastica tip deflection {ref:.5f} L')",
        ),
        (
            "md",
            "One case = build the strip with `n` cells along, assemble it with the wanted element precision "
            "(`Assembler(dtype=...)`; the linear algebra stays float64), solve from the flat sheet, take the best CPU time of "
            "three more solves (the first one includes JAX compilation).",
        ),
        (
            "code",
            "def case(n, model, pattern='regular', hessian='gauss-newton', dtype=np.float64):\n"
            "    L, W, h = 1.0, 0.1, 1.0 / n\n"
            "    scene = sj.Scene.rectangle(L, W, n, max(2, n // 10), pattern).with_bending(model)\n"
            "    v = scene.sheet.vertices\n"
            "    tip = np.flatnonzero(v[:, 0] > L - 1e-9)\n"
            "    D = midedge.rigidity(scene.material.kb, scene.material.lam, scene.material.mu)[0]\n"
            "    Lf = L - h / 2                      # the clamp ends at the first cell's middle\n"
            "    P = ALPHA * D * W / Lf**2\n"
            "    scene = scene.fix(np.flatnonzero(v[:, 0] < 1.5 * h)).force(tip, (0, 0, -P / len(tip)))\n"
            "    asm = sj.Assembler(scene.sheet.n_nodes, scene.element_sets(), fixed=scene.fixed_mask, dtype=dtype)\n"
            "    opts = dict(hessian=hessian, max_step=0.05, max_iter=300, gtol=0.0, rtol=1e-7)\n"
            "    x0 = scene.initial_state(0.0)\n"
            "    newton(asm, x0, **opts)             # warm-up: compiles\n"
            "    times = []\n"
            "    for _ in range(3):  # best of 3, CPU time: wall time on a shared machine measures the neighbours\n"
            "        t = time.process_time(); res = newton(asm, x0, **opts); times.append(time.process_time() - t)\n"
            "    t = min(times)\n"
            "    err = abs(-res.x[tip, 2].mean() / Lf / ref - 1)\n"
            "    return dict(n=n, model=model, pattern=pattern, hessian=hessian, dtype=np.dtype(dtype).name, time=t,\n"
            "                iterations=res.iterations, converged=res.converged, error=err)\n\n"
            "models = ('hinge', 'midedge')\n"
            "rows = [case(n, m) for m in models for n in (10, 20, 30)]        # regular pattern\n"
            "rows += [case(20, 'midedge', hessian='exact'), case(20, 'midedge', dtype=np.float32)]\n"
            "for r in rows:\n"
            "    print(f\"{r['model']:8s} {r['pattern']:11s} n={r['n']:3d} {r['hessian']:12s} {r['dtype']:8s} {r['time']:6.3f} s \"\n"
            "          f\"{r['iterations']:4d} it  error {r['error']:.2%}{'' if r['converged'] else '  NOT converged'}\")",
        ),
        (
            "code",
            "import matplotlib.pyplot as plt\nfig, ax = plt.subplots(figsize=(8, 3.4), dpi=60)\n"
            "base = lambda r: r['hessian'] == 'gauss-newton' and r['dtype'] == 'float64'\n"
            "for m, mk in (('hinge', 'o'), ('midedge', 's')):\n"
            "    rr = [r for r in rows if r['model'] == m and r['pattern'] == 'regular' and base(r)]\n"
            "    ax.plot([r['time'] for r in rr], [r['error'] for r in rr], mk + '-', label=f'{m}, regular, n = 10, 20, 30')\n"
            "for r, mk, lab in ((rows[-2], 'r^', 'midedge n=20, exact Hessian'), (rows[-1], 'gv', 'midedge n=20, float32 kernels')):\n"
            "    ax.plot(r['time'], r['error'], mk, ms=9, label=lab)\n"
            "ax.set(xscale='log', yscale='log', xlabel='CPU time to solution (s, compile excluded)',\n"
            "       ylabel='tip deflection error vs elastica')\nax.legend(fontsize=7, loc='center left', bbox_to_anchor=(1, 0.5)); fig.tight_layout()",
        ),
        (
            "md",
            "**Reading the chart and choosing.**\n\n"
            "* **Bending model.** The thesis' hinge model is cheapest per element, but its stiffness depends on "
            "the mesh pattern and cell shape, so its error does *not* fall with refinement: about 10 % at "
            "n = 20 and 30 (the 1 % at n = 10, with 2:1 cells, is no sign of accuracy: the error follows the cell shape). The mid-edge model "
            "converges with the mesh on the regular pattern (0.3 %, 0.08 %, 0.03 %): use "
            "`scene.with_bending('midedge')` when the shape must be right (fabrication, comparison with "
            "experiments); the hinge model is fine for interactive sketching and reproduces the thesis.\n"
            "* **Mesh pattern.** Results depend on it: on the `'alternating'` pattern (the one zigzag cuts "
            "need) `case(20, 'midedge', 'alternating')` is 16 % off in this test and the hinge 10 %; for "
            "quantitative work prefer the `'regular'` or `'equilateral'` pattern and check by refining.\n"
            "* **Mesh size.** Cost grows faster than the node count; pick the coarsest mesh whose error you "
            "accept, then refine once to check.\n"
            "* **Hessian.** `gauss-newton` (`case`'s default here; the solver's own default is `hybrid`) is PSD and robust far from equilibrium; `exact` reaches "
            "the same answer in fewer iterations (about 50 instead of 85 here, each one dearer) and is the better "
            "choice near a solution (warm starts while editing); `hybrid` switches automatically. The "
            "treatment changes the time, not the accuracy.\n"
            "* **Precision.** float32 element kernels are not faster on CPU and cannot reach a tight gradient "
            "tolerance (the solve stops at `NOT converged`, though the tip position is still good to the "
            "discretisation error); keep float64, the default.\n\n"
            "Timings here come from a shared 2-core machine and small sizes; see `benchmarks/RESULTS.md` for the "
            "full sweep.",
        ),
    ]


@notebook("05_real_paper")
def _real_paper():
    return [
        (
            "md",
            "# Real paper: physical units, the cantilever test, gravity\n\n"
            "Give the model a real material (`Material.from_physical`, or the presets "
            "`Material.paper_80gsm()` / `Material.cardstock_250gsm()`), let a clamped strip of it sag under "
            "its own weight (the textile/paper *cantilever bending test*) and compare with the elastica of a "
            "plate of bending stiffness D = Y t³ / (12 (1 − ν²)). You learn the unit conventions and when "
            "gravity matters for a paper design.",
        ),
        (
            "code",
            "import numpy as np\nfrom scipy.integrate import solve_bvp\nimport shelljax as sj\n"
            "from shelljax.materials import plate_constants\n\n"
            "# template lengths are in units of length_unit metres (default 0.1: the 2.1 x 3.0 sheet is A4)\n"
            "paper = sj.Material.paper_80gsm()          # Y = 4 GPa, nu = 0.3, t = 0.1 mm, 80 g/m^2\n"
            "card = sj.Material.cardstock_250gsm()      # Y = 3.5 GPa, t = 0.3 mm, 250 g/m^2\n"
            "print(paper)",
        ),
        (
            "md",
            "Units: energies are in joules. λ, μ are the plane-stress membrane constants × t (N/m) × length_unit²; "
            "kb = D/6 (J) calibrates the hinge model on a cylinder bent along the template axes; `density` is "
            "kg per model area (ρ t length_unit²) and g = 9.81 m/s² × length_unit. The paper's **bending length** "
            "(D / (ρ t g))^(1/3) says when gravity matters: much smaller designs ignore it, larger ones sag.",
        ),
        (
            "code",
            "PROPS = {'paper': (4.0e9, 0.3, 1.0e-4, 800.0), 'card': (3.5e9, 0.3, 3.0e-4, 250e-3 / 3.0e-4)}  # Y, nu, t, rho\n"
            "for name, (Y, nu, t, rho) in PROPS.items():\n"
            "    D = plate_constants(Y, nu, t)['D']\n"
            "    print(f'{name:5s}: D = {D * 1e3:.3f} mN m, bending length {100 * (D / (rho * t * 9.81)) ** (1 / 3):.1f} cm')",
        ),
        (
            "md",
            "**The cantilever test.** A 10 cm × 2 cm strip, its first two node columns clamped on the table's "
            "edge, sags under its own weight. The reference is the inextensible elastica "
            "D θ'' = q (L − s) cos θ, θ(0) = θ'(L) = 0 with q = ρ t g per unit width (a narrow strip can curl "
            "sideways, so it is a little softer, by up to 1 − ν² = 9 %: both bounds are printed).",
        ),
        (
            "code",
            "L, W, nx, ny = 1.0, 0.2, 20, 4\nh = L / nx\n"
            "strip = sj.Scene.rectangle(L, W, nx, ny).with_gravity()\n"
            "v = strip.sheet.vertices\n"
            "strip = strip.fix(np.flatnonzero(v[:, 0] < 1.5 * h))\n"
            "tip = np.flatnonzero(v[:, 0] > L - 1e-9)\nmid = np.flatnonzero(np.isclose(v[:, 1], W / 2))\n"
            "Lf = (L - h / 2) * 0.1                     # free length in metres (the clamp ends mid-cell)\n\n"
            "def elastica(q_over_D):\n"
            "    s = np.linspace(0, Lf, 201)\n"
            "    f = lambda s, y: np.vstack([y[1], q_over_D * (Lf - s) * np.cos(y[0]), np.cos(y[0]), np.sin(y[0])])\n"
            "    bc = lambda a, b: np.array([a[0], b[1], a[2], a[3]])\n"
            "    guess = np.zeros((4, s.size)); guess[2] = s\n"
            "    y = solve_bvp(f, bc, s, guess, tol=1e-8).y\n"
            "    return y[2], y[3]                       # x(s), z(s) in metres\n\n"
            "shapes = {}\n"
            "for name, mat in (('paper', paper), ('card', card)):\n"
            "    Y, nu, t, rho = PROPS[name]\n"
            "    D, q = plate_constants(Y, nu, t)['D'], rho * t * 9.81\n"
            "    for model in ('hinge', 'midedge'):\n"
            "        res = sj.solve(strip.with_material(mat).with_bending(model), max_step=0.05, max_iter=300)\n"
            "        shapes[name, model] = res.x[mid] * 0.1\n"
            "        print(f'{name:5s} {model:7s}: tip sag {-100 * res.x[tip, 2].mean() * 0.1:.2f} cm '\n"
            "              f\"({res.iterations} iterations, {'converged' if res.converged else 'NOT converged'})\")\n"
            "    shapes[name, 'plate'] = elastica(q / D)\n"
            "    shapes[name, 'beam'] = elastica(q / (D * (1 - nu**2)))\n"
            "    print(f'{name:5s} elastica: tip sag {-100 * shapes[name, \"plate\"][1][-1]:.2f} cm (plate D), '\n"
            "          f'{-100 * shapes[name, \"beam\"][1][-1]:.2f} cm (beam Y t^3/12)')",
        ),
        (
            "code",
            "import matplotlib.pyplot as plt\nfig, ax = plt.subplots(figsize=(6.5, 2.8), dpi=60)\n"
            "for name, c in (('paper', 'C0'), ('card', 'C1')):\n"
            "    for model, st in (('hinge', '-'), ('midedge', '--')):\n"
            "        x = shapes[name, model]\n"
            "        ax.plot(100 * x[:, 0], 100 * x[:, 2], c + st, label=f'{name}, {model}')\n"
            "    xe, ze = shapes[name, 'plate']\n"
            "    ax.plot(100 * (xe + 0.05 * h), 100 * ze, 'k:', lw=1)  # the clamp ends at x = h/2\n"
            "ax.plot([], [], 'k:', label='elastica (plate D)')\n"
            "ax.set(xlabel='x (cm)', ylabel='z (cm)', aspect='equal', title='clamped strips under their own weight')\n"
            "ax.legend(fontsize=7, ncol=3, loc='lower left'); fig.tight_layout()",
        ),
        (
            "md",
            "Paper sags a couple of centimetres over 10 cm; card, 3x thicker (27x stiffer, 3x heavier), "
            "barely. The mid-edge model lands between the plate and the beam references. The hinge model, "
            "whose kb is calibrated on uniform cylinders, sags about 15 % more than the plate on this coarse "
            "20 x 4 mesh: use `with_bending('midedge')` when comparing with a physical sheet (see "
            "`04_speed_vs_accuracy` and `docs/accuracy.md`).\n\n"
            "**Gravity in a design.** `scene.with_gravity()` adds the weight `material.density` × area with "
            "`material.g`; with `Material.paper_80gsm()` the values are physical. The thesis ignored gravity: "
            "`shelljax demo boat --gravity` shows its boat's paper mast falling over under the sail's weight "
            "(`shelljax.designs.PAPER_DENSITY` is copy paper's weight relative to the default `kb`).",
        ),
    ]


@notebook("06_editor_widget")
def _editor_widget():
    return [
        (
            "md",
            "# The interactive editor\n\n"
            "The editor shows the template (2D) beside the simulated sheet (3D): drag points, CTRL-drag to "
            "keep them, add/move/rotate/flip pins, cut, undo. You learn the three ways to use it: the web page "
            "(`shelljax edit`), the same editor as a Jupyter widget, and the `Session` object underneath, which "
            "you can drive from Python (scripted edits, tests, batch runs). See `docs/editor.md`.",
        ),
        (
            "md",
            "**From the shell** (opens a local page; Ctrl-C stops it):\n\n"
            "```bash\nshelljax edit design.json                 # edit a scene file (created on save)\n"
            "shelljax edit --port 8765 --no-browser    # then open http://127.0.0.1:8765\n```\n\n"
            "**In Python**, a `Session` holds the scene, its undo history and the simulated state. Every edit is a "
            "message (the page sends the same ones); bad messages are refused and leave the session unchanged.",
        ),
        (
            "code",
            "import numpy as np\nimport shelljax as sj\nfrom shelljax.editor import Session\n\n"
            "session = Session(sj.Scene.rectangle(nx=8, ny=12), iterations=50)\n"
            "v = session.scene.sheet.vertices\n"
            "c0, c1 = int(np.argmin(v.sum(1))), int(np.argmax(v[:, 0] - v[:, 1]))   # corners (0, 0), (2.1, 0)\n"
            "for node, target in ((c0, [0.45, 0.0, 0.3]), (c1, [1.65, 0.0, 0.3])):\n"
            "    print(session.handle({'type': 'drag', 'node': node, 'target': target}),       # mouse drag\n"
            "          session.handle({'type': 'release', 'node': node, 'keep': True}))     # CTRL-release: keep\n"
            "for _ in range(4):                          # the page's simulation thread does this continuously\n"
            "    session.step()\n"
            "print({k: session.stats[k] for k in ('energy', 'grad_norm', 'status')}, 'settled:', session.settled)",
        ),
        (
            "code",
            "pin = {'type': 'add_pin', 'a': {'center': [0.1, 0.5]}, 'b': {'center': [2.0, 0.5]}}\n"
            "print(session.handle(pin), len(session.scene.pins), 'pin')\n"
            "print(session.handle({'type': 'add_pin', 'a': {'center': [9.0, 0.5]}, 'b': {'center': [2.0, 0.5]}}))\n"
            "print(session.handle({'type': 'undo'}), len(session.scene.pins), 'pins after undo')\n"
            "print(session.handle({'type': 'teleport'}))",
        ),
        (
            "md",
            "`session.scene` is an ordinary immutable `Scene` (solve it, export it, save it); `session.x` is the "
            "current (n, 3) state, `session.state()` and `session.frame()` the JSON the page draws from.",
        ),
        (
            "code",
            "res = sj.solve(session.scene, x0=session.x, max_step=0.1)\nprint(res.summary())\n"
            "st = session.state(sheet=False)\nprint(sorted(st)[:8], '...', 'can_undo:', st['can_undo'])",
        ),
        (
            "md",
            '**The widget** needs the `widget` extra (`pip install "shelljax[widget]"`, i.e. anywidget). It '
            "runs the simulation in a background thread while displayed; `close()` stops it. The cell below "
            "skips cleanly where anywidget is not installed, and does not simulate, so it also runs headless.",
        ),
        (
            "code",
            "try:\n    from shelljax.editor import EditorWidget\nexcept ImportError as e:\n"
            "    EditorWidget = None\n    print(e)\n"
            "if EditorWidget is not None:\n"
            "    w = EditorWidget(session=session, simulate=False)   # simulate=True for live editing\n"
            "    display(w)\n"
            "    print('widget over the same session:', w.session is session)\n"
            "    w.close()",
        ),
    ]


@notebook("07_sweeps")
def _sweeps():
    return [
        (
            "md",
            "# Design studies: sweeps\n\nOne solve per parameter set with `shelljax.sweep.sweep`: here, where "
            "to put the three pins that glue a paper tube, and what that does to its shape. The same call runs "
            "serially (below), on local processes (`executor='processes'`) or on a Dask cluster "
            "(`executor='dask'` or a scheduler address); records come back in input order, a task that raises "
            "is recorded and the others go on, and with `out=` an interrupted sweep resumes where it stopped "
            "([docs/sweep.md](../docs/sweep.md), `examples/sweep_pins.py` runs 200 variants).",
        ),
        (
            "code",
            "import numpy as np\nimport shelljax as sj\nfrom shelljax.demos import tube\n"
            "from shelljax.sweep import grid, sweep\n\n"
            "scene, opts = tube(8, 12, pins=3)    # the thesis' tube: three pins glue the long edges\n"
            "W = scene.sheet.vertices[:, 0].max()\n\n"
            "def place_pins(scene, shear, spread):\n"
            "    # pins at 1.5 - spread, 1.5, 1.5 + spread; every second handle shifted along the edge by shear\n"
            "    for i, y in enumerate((1.5 - spread, 1.5, 1.5 + spread)):\n"
            "        scene = scene.move_pin(i, 'a', (0.08, y)).move_pin(i, 'b', (W - 0.08, y + shear))\n"
            "    return scene",
        ),
        (
            "md",
            "A **measure** turns each equilibrium into numbers for the table: the tube's twist (rotation of the "
            "glued edge about the tube's axis between the outer pins) and its width across the middle row.",
        ),
        (
            "code",
            "def shape(scene, x):\n"
            "    v = scene.sheet.vertices\n"
            "    ys = np.unique(v[:, 1])\n"
            "    row = lambda y: v[:, 1] == ys[np.argmin(abs(ys - y))]      # the node row nearest y\n"
            "    lo, hi = row(scene.pins[0].a.center[1]), row(scene.pins[-1].a.center[1])\n"
            "    c_lo, c_hi = x[lo].mean(0), x[hi].mean(0)\n"
            "    axis = (c_hi - c_lo) / np.linalg.norm(c_hi - c_lo)\n"
            "    def radial(mask, c):                                       # the glued edge's node (x = 0)\n"
            "        r = x[np.flatnonzero(mask)[np.argmin(v[mask, 0])]] - c\n"
            "        return r - (r @ axis) * axis\n"
            "    a, b = radial(lo, c_lo), radial(hi, c_hi)\n"
            "    mid = x[row(1.5)]\n"
            "    return {'twist_deg': float(np.degrees(np.arctan2(np.cross(a, b) @ axis, a @ b))),\n"
            "            'width': float(np.sqrt(((mid[:, None] - mid[None]) ** 2).sum(-1)).max())}\n\n"
            "params = grid(shear=[-0.2, 0.0, 0.2], spread=[0.6, 1.0]) + [{'shear': 0.0, 'spread': 1.6}]\n"
            "res = sweep(scene, params, apply=place_pins, measure=shape,\n"
            "            solve_options={**opts, 'max_iter': 400}, progress=False, keep_x=False)\n"
            "res",
        ),
        (
            "md",
            "The last parameter set puts the outer pins off the sheet: its record holds the error and the "
            "other six finished. `res.to_dataframe()` gives the table as a pandas DataFrame "
            '(`pip install "shelljax[sweep]"`); `res.rows()` the same rows as dicts.',
        ),
        (
            "code",
            "for r in res.rows():\n"
            "    err = r['error'] or ''\n"
            "    print(f\"shear {r['shear']:+.1f} spread {r['spread']:.1f}  {r['status']:>9s}  \"\n"
            "          f\"twist {r.get('twist_deg', np.nan):+6.1f} deg  width {r.get('width', np.nan):.3f}  {err[:60]}\")",
        ),
        (
            "code",
            "import matplotlib\nmatplotlib.use('Agg')\nimport matplotlib.pyplot as plt\nfrom IPython.display import Image\n\n"
            "fig, ax = plt.subplots(figsize=(5, 3.2))\n"
            "for spread in (0.6, 1.0):\n"
            "    rs = [r for r in res if r['converged'] and r['params']['spread'] == spread]\n"
            "    ax.plot([r['params']['shear'] for r in rs], [r['values']['twist_deg'] for r in rs], 'o-', label=f'spread {spread}')\n"
            "ax.set(xlabel='shear of the glued edge', ylabel='twist (degrees)'); ax.legend()\n"
            "fig.tight_layout(); fig.savefig('sweeps.png', dpi=70); plt.close(fig)\nImage('sweeps.png')",
        ),
        (
            "md",
            "**More than one core.** `executor='processes'` needs `apply` and `measure` importable by the worker "
            "processes (module-level functions in a `.py` file, as in `examples/sweep_pins.py`); Dask also sends "
            "functions defined here by value. With `out='runs/pins'` each record is written to its own file as it "
            "finishes, and the same call again only runs what is missing:\n\n"
            "```python\n"
            "res = sweep(scene, grid(shear=np.linspace(-0.3, 0.3, 20), spread=np.linspace(0.5, 1.1, 10)),\n"
            "            apply=place_pins, measure=shape, solve_options=opts,\n"
            "            executor='tcp://scheduler:8786', out='runs/pins')      # 200 variants on a cluster\n"
            "```",
        ),
    ]


SQUARE_TWIST_SVG = """<svg xmlns="http://www.w3.org/2000/svg" width="200mm" height="200mm" viewBox="0 0 200 200">
  <rect width="200" height="200" fill="none" stroke="#000"/>
  <polygon points="50,125 125,150 150,75 75,50" fill="none" stroke="#ff0000"/>
  <line x1="125" y1="150" x2="200" y2="175" stroke="#0000ff" stroke-opacity="0.5"/>
  <line x1="150" y1="75" x2="175" y2="0" stroke="#0000ff" stroke-opacity="0.5"/>
  <line x1="75" y1="50" x2="0" y2="25" stroke="#0000ff" stroke-opacity="0.5"/>
  <line x1="50" y1="125" x2="25" y2="200" stroke="#0000ff" stroke-opacity="0.5"/>
  <polyline points="125,150 125,200" fill="none" stroke="#ff0000" stroke-opacity="0.5"/>
  <polyline points="150,75 200,75" fill="none" stroke="#ff0000" stroke-opacity="0.5"/>
  <polyline points="75,50 75,0" fill="none" stroke="#ff0000" stroke-opacity="0.5"/>
  <polyline points="50,125 0,125" fill="none" stroke="#ff0000" stroke-opacity="0.5"/>
</svg>
"""


@notebook("08_templates")
def _templates():
    return [
        (
            "md",
            "# From outlines and crease patterns to paper\n\nTwo workflows of issue 13: (1) any "
            "**outline with holes** (`Sheet.from_outline`), a **free cut** where it is drawn "
            "(`cut_polyline(..., snap=False)`), pins, the equilibrium and the **printable template**; "
            "(2) an **SVG crease pattern** (Origami Simulator's colours) folded part of the way "
            "(`shelljax.fold.with_fold_fraction`), comparing the fold angles asked for with those reached. "
            "The same scripts: `examples/outline_to_print.py`, `examples/fold_svg.py`.",
        ),
        (
            "code",
            "import numpy as np\nimport matplotlib.pyplot as plt\nimport shelljax as sj\n"
            "from pathlib import Path\nfrom IPython.display import Image, SVG\n\n"
            "out = Path('out'); out.mkdir(exist_ok=True)\n"
            "W, H, FLAP = 2.5, 1.0, 0.1          # a lantern: circumference, height, glue flap (10 cm units)\n"
            "outer = [(0, 0), (W + FLAP, 0), (W + FLAP, H), (0, H)]\n"
            "t = 2 * np.pi * np.arange(16) / 16\n"
            "windows = [np.column_stack([FLAP + W * (i + 0.5) / 4 + 0.17 * np.cos(t), 0.45 + 0.17 * np.sin(t)])\n"
            "           for i in range(4)]\n"
            "sheet = sj.Sheet.from_outline(outer, windows, edge_length=0.12)\n"
            "print(sheet.n_nodes, 'nodes,', len(sheet.boundary_loops), 'boundary loops (outline + 4 windows)')",
        ),
        (
            "md",
            "**Free cut.** A slanted slit from the top edge, bending between two windows. With "
            "`snap=False` the triangles near the polyline are remeshed so the cut runs exactly along it "
            "(a snapped cut would zigzag along the existing edges). The part above the sheet is clipped "
            "at the border.",
        ),
        (
            "code",
            "mid = FLAP + W / 2\n"
            "slit = [(mid + 0.02, H + 0.01), (mid + 0.1, 0.8), (mid - 0.05, 0.6)]\n"
            "scene = sj.Scene(sheet).cut_polyline(slit, snap=False)\n"
            "print(scene.sheet.n_nodes, 'nodes after the cut')\n"
            "for y in (0.15, 0.5, 0.85):           # glue the flap under the far end\n"
            "    scene = scene.add_pin(sj.Handle((FLAP / 2, y)), sj.Handle((W + FLAP / 2, y)))",
        ),
        (
            "md",
            "**Solve.** From the flat sheet Newton pulls the glued ends together through a twisted "
            "figure-of-eight and stays in that local minimum; rolled onto the cylinder first, it "
            "settles in a few iterations.",
        ),
        (
            "code",
            "v = scene.sheet.vertices\nr = W / (2 * np.pi)\nphi = (v[:, 0] - FLAP / 2) / r\n"
            "x0 = np.column_stack([r * np.sin(phi), v[:, 1], r * (1 - np.cos(phi))])\n"
            "res = sj.solve(scene, x0=x0, max_step=0.1)\nprint(res.summary())\n"
            "sj.side_by_side(scene, res.x, out / 'lantern.png', dpi=50)\nImage(filename=str(out / 'lantern.png'))",
        ),
        (
            "md",
            "**Print.** The template to cut out: outline, windows and the slit as cut lines, the numbered "
            "pin marks, no mesh edges; true scale when it fits, else shrunk to one A4 page with its scale "
            "printed (`fit='tile'` keeps true scale over several pages).",
        ),
        (
            "code",
            "files = sj.export_template(scene, out / 'lantern.pdf', x=res.x, fold_hints=True)\n"
            "print([f.name for f in files])\n"
            "svg = sj.export_template(scene, out / 'lantern.svg', x=res.x, fold_hints=True)[0]\n"
            "SVG(filename=str(svg))",
        ),
        (
            "md",
            "## An SVG crease pattern, folded part way\n\nA square twist in Origami Simulator's "
            "convention: black outline, red mountain and blue valley lines, the stroke opacity being the "
            "fold angle as a fraction of 180° (here 180° and 90°). Reading it needs the `svg` extra "
            "(`pip install shelljax[svg]`: svgelements).",
        ),
        (
            "code",
            "from shelljax.fold import edge_fold_angles, with_fold_fraction\n\n"
            f'SQUARE_TWIST = """{SQUARE_TWIST_SVG}"""\n'
            "(out / 'square_twist.svg').write_text(SQUARE_TWIST)\n"
            "cp = sj.read_svg(out / 'square_twist.svg', unit_mm=25, edge_length=0.6)   # 200 mm -> 8 x 8\n"
            "print(cp.sheet.n_nodes, 'nodes,', len(cp.creases), 'crease edges')",
        ),
        (
            "md",
            "`with_fold_fraction(scene, f)` scales every crease's rest angle by f. Each fraction is "
            "solved from the previous one's shape; per kind of crease we print the FOLD angle asked "
            "for (valley > 0) and the mean one reached. A square twist cannot fold without bending its "
            "facets, so its creases fall short of, or overshoot, their rest angles.",
        ),
        (
            "code",
            "key = {tuple(e): i for i, e in enumerate(cp.sheet.edges.tolist())}\n"
            "ids = np.array([key[c.edge] for c in cp.creases])\n"
            "x, shapes = None, []\n"
            "for f in (0.25, 0.5, 0.75, 1.0):\n"
            "    s = with_fold_fraction(cp, f)\n"
            "    res = sj.solve(s, x0=x, max_step=0.1)\n"
            "    x = res.x\n"
            "    shapes.append((f, x))\n"
            "    asked = -np.rad2deg([c.rest_angle for c in s.creases])   # hinge sign = minus FOLD's\n"
            "    reached = np.rad2deg(edge_fold_angles(s, x)[ids])\n"
            "    groups = ', '.join(f'{a:+.0f}° -> {reached[np.isclose(asked, a)].mean():+.0f}°'\n"
            "                       for a in np.unique(np.round(asked, 6)))\n"
            "    print(f'f = {f:.2f} ({res.status}): {groups}')",
        ),
        (
            "code",
            "fig = plt.figure(figsize=(10, 2.8), dpi=60)\n"
            "for k, (f, x) in enumerate(shapes):\n"
            "    ax = fig.add_subplot(1, 4, k + 1, projection='3d')\n"
            "    ax.plot_trisurf(*x.T, triangles=cp.sheet.triangles, color='C0', alpha=0.85, lw=0.1)\n"
            "    c, h = (x.min(0) + x.max(0)) / 2, np.ptp(x, axis=0).max() / 2\n"
            "    ax.set(xlim=(c[0] - h, c[0] + h), ylim=(c[1] - h, c[1] + h), zlim=(c[2] - h, c[2] + h))\n"
            "    ax.set_axis_off(); ax.set_title(f'fold fraction {f:g}', y=0.92)\n"
            "plt.tight_layout(); plt.show()",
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
    # a widget's saved state holds the editor's whole script (~40 kB) and cannot run
    # without a kernel anyway: keep the committed notebooks small
    nb.metadata.pop("widgets", None)
    path = HERE / f"{name}.ipynb"
    nbformat.write(nb, path)
    return path


if __name__ == "__main__":
    names = sys.argv[1:] or list(NOTEBOOKS)
    for n in names:
        print("built", build(n, NOTEBOOKS[n]))
