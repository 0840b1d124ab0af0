"""Fold-line design: choose per-hinge rest angles so a clamped sheet folds into a
target shape.

The target is the equilibrium of a hidden crease pattern (a valley fold across the
middle and a mountain fold on one flap); we start from a flat sheet (all rest angles
0) and optimise the rest angle of every hinge with SciPy's L-BFGS, the gradient
coming from ``jax.grad`` through :func:`shelljax.equilibrium`.

    python examples/fold_design.py --out out/    # prints the loss history, writes a PNG
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize as so

import shelljax as sj


def make_scene(n: int = 6) -> sj.Scene:
    """A unit sheet with n x n cells, its bottom two node rows clamped."""
    sc = sj.Scene.rectangle(width=1.0, height=1.0, nx=n, ny=n, pattern="alternating")
    sc = sc.with_material(kb=0.01)
    return sc.fix(np.flatnonzero(sc.sheet.vertices[:, 1] <= 1.0 / n + 1e-9))


def hidden_rest_angles(scene: sj.Scene) -> np.ndarray:
    """(h,) the crease pattern to recover: valley along y = 0.5, mountain along x = 0.5 above."""
    v = scene.sheet.vertices
    e = scene.sheet.hinges[:, :2]
    a, b = v[e[:, 0]], v[e[:, 1]]
    horiz = np.isclose(a[:, 1], 0.5) & np.isclose(b[:, 1], 0.5)
    vert = np.isclose(a[:, 0], 0.5) & np.isclose(b[:, 0], 0.5) & (a[:, 1] > 0.49) & (b[:, 1] > 0.49)
    return 0.9 * horiz - 0.6 * vert


def run(n: int = 6, iters: int = 60, out: str | Path | None = None) -> list[float]:
    """Optimise; returns the loss history (first entry: the flat design)."""
    scene = make_scene(n)
    opts = {"hessian": "exact", "gtol": 1e-9}
    truth = hidden_rest_angles(scene)
    target = np.asarray(sj.equilibrium(scene, {"rest_angle": truth}, **opts))
    state = {"x0": scene.initial_state()}

    def loss(theta):
        x = sj.equilibrium(scene, {"rest_angle": theta}, state["x0"], **opts)
        return jnp.mean(jnp.sum((x - target) ** 2, axis=1)), x

    vg = jax.value_and_grad(loss, has_aux=True)
    history: list[float] = []

    def f(z):
        (val, x), g = vg(jnp.asarray(z))
        state["x0"] = np.asarray(x)  # warm start
        history.append(float(val))
        print(f"eval {len(history) - 1:3d}  loss {float(val):.3e}", flush=True)
        return float(val), np.asarray(g)

    h = len(truth)
    res = so.minimize(
        f,
        np.zeros(h),
        jac=True,
        method="L-BFGS-B",
        bounds=[(-2.5, 2.5)] * h,  # folds stay below ±143°; avoids flipping a hinge
        options={"maxiter": iters},
    )
    print(f"loss {history[0]:.3e} -> {min(history):.3e} ({res.message})")
    print(f"max |rest angle - hidden| on the creases: {np.abs(res.x - truth).max():.3g} rad")
    if out is not None:
        path = Path(out) / "fold_design.png"
        path.parent.mkdir(parents=True, exist_ok=True)
        sj.side_by_side(scene, state["x0"], path, title="optimised rest angles: equilibrium")
        print(f"wrote {path}")
    return history


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=6)
    ap.add_argument("--iters", type=int, default=60)
    ap.add_argument("--out", default="out")
    a = ap.parse_args()
    run(a.n, a.iters, a.out)
