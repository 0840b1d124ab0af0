"""Recover the hinge stiffness kb from a cantilever bending test, with the gradient.

The cantilever test for paper and textiles (Peirce 1930; ASTM D1388): a strip is
pushed over a ledge until the line from the ledge edge to its tip droops by 41.5°.
The overhang l then gives the bending length c = l/2 and the bending rigidity
G = w c³ (w: weight per area). Here the "measurement" is simulated: the overhang
that real 80 g/m² paper (:meth:`Material.paper_80gsm`) would show, l = 2 (D/w)^(1/3).
We then find the kb at which the simulated strip with that overhang droops by exactly
41.5°, by Newton's method on log kb with d(angle)/d(kb) from ``jax.grad`` through
:func:`shelljax.equilibrium`, and compare it with ``D/(2c)``, c = 3 the calibrated
hinge ratio of :mod:`shelljax.materials`.

Measured (nx = 16 cells over the overhang, 0.25 dm wide strip): recovered kb over
D/(2c) = 1.19 on the alternating pattern 2 cells wide (the default), 1.52 on the
regular pattern 2 cells wide and 1.93 one cell wide. The hinge model lets a narrow
regular strip bend partly across its diagonals, which is softer than the cylinder the
calibration uses; the remaining few per cent are Peirce's 41.5° approximation and the
beam-vs-plate rigidity (a free narrow strip bends anticlastically, EI/b = (1-ν²)D).

    python examples/calibrate_kb.py --out out/    # prints the iterations, writes a PNG
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import shelljax as sj
from shelljax.materials import BENDING_RATIO, plate_constants

TARGET = np.deg2rad(41.5)


def measured_overhang() -> tuple[float, float, float]:
    """(overhang l in dm, true D in J, weight per area w in N/m²) of 80 g/m² paper."""
    D = plate_constants(4.0e9, 0.3, 1.0e-4)["D"]
    w = 800.0 * 1.0e-4 * 9.81
    return 2.0 * (D / w) ** (1.0 / 3.0) * 10.0, D, w


def make_scene(
    overhang: float, nx: int = 16, ny: int = 1, width: float = 0.25, pattern: str = "regular"
) -> tuple[sj.Scene, int]:
    """A paper strip clamped on the ledge (x <= 0) with ``overhang`` dm beyond it."""
    clamp = 2.0 * overhang / nx  # two cells on the ledge
    sheet = sj.Sheet.rectangle(
        overhang + clamp, width, nx + 2, ny, pattern=pattern, origin=(-clamp, 0.0)
    )
    sc = sj.Scene(sheet, sj.Material.paper_80gsm()).with_gravity()
    on_ledge = np.flatnonzero(sheet.vertices[:, 0] <= 1e-9)
    tip = int(np.argmax(sheet.vertices[:, 0] - 1e-6 * sheet.vertices[:, 1]))
    return sc.fix(on_ledge), tip


def run(
    nx: int = 16, iters: int = 8, out: str | Path | None = None, ny: int = 2, pattern="alternating"
) -> dict:
    """Returns {"kb": recovered, "kb_model": D/(2c), "history": [(kb, angle)]}."""
    l, D, w = measured_overhang()
    scene, tip = make_scene(l, nx, ny, pattern=pattern)
    opts = {"hessian": "exact", "gtol": 1e-11, "max_step": 0.1}
    state = {"x0": scene.initial_state(0.0)}

    def angle(log_kb):
        x = sj.equilibrium(scene, {"kb": jnp.exp(log_kb)}, state["x0"], **opts)
        return jnp.arctan2(-x[tip, 2], x[tip, 0]), x

    va = jax.value_and_grad(angle, has_aux=True)
    s = np.log(scene.material.kb * 4.0)  # start from a 4x too stiff guess
    history = []
    for it in range(iters):
        (a, x), da = va(s)
        state["x0"] = np.asarray(x)
        history.append((float(np.exp(s)), float(a)))
        print(
            f"iter {it}  kb {np.exp(s):.5e}  droop {np.rad2deg(float(a)):8.4f} deg  "
            f"d(droop)/d(log kb) {float(da):.4f}",
            flush=True,
        )
        if abs(float(a) - TARGET) < 1e-9:
            break
        s = s - float(np.clip((float(a) - TARGET) / float(da), -1.0, 1.0))
    kb = float(np.exp(s))
    kb_model = D / (2.0 * BENDING_RATIO[pattern])
    G = w * (l / 20.0) ** 3
    print(f"overhang {l:.4f} dm; Peirce rigidity G = w c^3 = {G:.4e} J (true D {D:.4e} J)")
    print(f"recovered kb {kb:.5e}; D/(2c) = {kb_model:.5e} (ratio {kb / kb_model:.4f})")
    if out is not None:
        path = Path(out) / "calibrate_kb.png"
        path.parent.mkdir(parents=True, exist_ok=True)
        sj.side_by_side(
            scene, state["x0"], path, title="cantilever test at 41.5 deg", elev=0, azim=-90
        )
        print(f"wrote {path}")
    return {"kb": kb, "kb_model": kb_model, "history": history}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nx", type=int, default=16)
    ap.add_argument("--iters", type=int, default=8)
    ap.add_argument("--out", default="out")
    a = ap.parse_args()
    run(a.nx, a.iters, a.out)
