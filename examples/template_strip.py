"""Template optimisation: find the 2D rest shape of a clamped strip whose equilibrium
under gravity hits a target 3D shape.

The target is the equilibrium of a hidden template (a tapered strip curved in the
plane, so it droops and twists); we start from the plain rectangle and optimise the
rest positions of all unclamped nodes with SciPy's L-BFGS, the gradient coming from
``jax.grad`` through :func:`shelljax.equilibrium` (one adjoint solve per step).

    python examples/template_strip.py --out out/    # prints the loss history, writes a PNG
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize as so

import shelljax as sj


def make_scene(nx: int = 12, ny: int = 2) -> sj.Scene:
    """A 3 x 0.5 strip clamped along its first cell column, under gravity."""
    sc = sj.Scene.rectangle(width=3.0, height=0.5, nx=nx, ny=ny).with_material(kb=2.0)
    clamp = np.flatnonzero(sc.sheet.vertices[:, 0] <= 3.0 / nx + 1e-9)
    return sc.fix(clamp).with_gravity()


def hidden_template(rest: np.ndarray) -> np.ndarray:
    """The design we pretend not to know: tapered towards the tip and bent in the plane."""
    x, y = rest[:, 0], rest[:, 1]
    s = np.clip(x - 0.25, 0.0, None) / 2.75
    return np.column_stack([x, 0.25 + (y - 0.25) * (1.0 - 0.4 * s) + 0.15 * s**2])


def run(nx: int = 12, ny: int = 2, iters: int = 40, out: str | Path | None = None) -> list[float]:
    """Optimise; returns the loss history (first entry: the initial template)."""
    scene = make_scene(nx, ny)
    rest0 = scene.default_params()["rest"]
    free = ~scene.fixed_mask
    opts = {"hessian": "exact", "gtol": 1e-9}
    target = np.asarray(sj.equilibrium(scene, {"rest": hidden_template(rest0)}, **opts))
    state = {"x0": scene.initial_state()}

    def loss(rest):
        x = sj.equilibrium(scene, {"rest": rest}, state["x0"], **opts)
        return jnp.mean(jnp.sum((x - target) ** 2, axis=1)), x

    vg = jax.value_and_grad(loss, has_aux=True)
    history: list[float] = []

    def f(z):
        rest = rest0.copy()
        rest[free] = z.reshape(-1, 2)
        (val, x), g = vg(jnp.asarray(rest))
        state["x0"] = np.asarray(x)  # warm start the next solve
        history.append(float(val))
        print(f"eval {len(history) - 1:3d}  loss {float(val):.3e}", flush=True)
        return float(val), np.asarray(g)[free].ravel()

    z0 = rest0[free].ravel()
    # bounds keep L-BFGS's first, gradient-scaled trial step from inverting triangles
    res = so.minimize(
        f,
        z0,
        jac=True,
        method="L-BFGS-B",
        bounds=list(zip(z0 - 0.4, z0 + 0.4, strict=True)),
        options={"maxiter": iters},
    )
    print(f"loss {history[0]:.3e} -> {min(history):.3e} ({res.message})")
    if out is not None:
        rest = rest0.copy()
        rest[free] = res.x.reshape(-1, 2)
        _picture(scene, rest, state["x0"], target, Path(out) / "template_strip.png")
    return history


def _picture(scene, rest, x, target, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    tri = scene.sheet.triangles
    fig = plt.figure(figsize=(11, 4.5))
    ax = fig.add_subplot(1, 2, 1)
    ax.triplot(*scene.sheet.vertices.T, tri, color="0.7", lw=0.6, label="initial template")
    ax.triplot(*rest.T, tri, color="C0", lw=0.8, label="optimised template")
    ax.set_aspect("equal")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title("2D template")
    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    ax3.plot_trisurf(*x.T, triangles=tri, color="C0", alpha=0.7)
    ax3.scatter(*target.T, color="C3", s=6, label="target")
    ax3.set_title("equilibrium (blue) vs target (red)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    print(f"wrote {path}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nx", type=int, default=12)
    ap.add_argument("--ny", type=int, default=2)
    ap.add_argument("--iters", type=int, default=40)
    ap.add_argument("--out", default="out")
    a = ap.parse_args()
    run(a.nx, a.ny, a.iters, a.out)
