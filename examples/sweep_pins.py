"""Where to glue a paper tube: a sweep of pin placements, and the shape each one gives.

The thesis' tube (an A4 sheet whose long edges are glued by three pins,
``tube(pins=3)``) with two design parameters: ``shear``, how far every pin's second handle is shifted along the edge
(gluing the edges out of register makes the tube twist), and ``spread``, the distance
of the outer pins from the middle one. Each variant is solved to equilibrium and
measured: its **twist** (how far the glued edge turns about the tube's axis between the
outer pins, degrees) and its **width** (the widest distance across the middle row).
The response is not odd in the shear: the ``"regular"`` mesh's diagonals all lean one
way, so shearing along them is cheaper than against them (energies differ by 2x at
±0.3), and some variants settle in a neighbouring equilibrium: near zero shear the width
jumps between a round branch (~0.86) and a flattened one (~0.72). The full run
(``--all``, 2 processes) converged 199 of 200 (one at the iteration limit) in 3 minutes
on a shared 2-core machine; ``docs/images/sweep_pins.png`` is its plot.
The records are written to ``OUT/records`` as they finish, so an interrupted run picks
up where it stopped; the table goes to ``OUT/sweep_pins.csv`` and the plot to
``OUT/sweep_pins.png``.

    python examples/sweep_pins.py --out out/             # 4 x 3 variants, serially
    python examples/sweep_pins.py --out out/ --all --executor processes   # 20 x 10 = 200
    python examples/sweep_pins.py --out out/ --all --executor tcp://scheduler:8786
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from shelljax.demos import tube
from shelljax.sweep import grid, sweep

MARGIN = 0.08  # the demo's handle distance from the glued edges
MIDDLE = 1.5


def place_pins(scene, shear: float, spread: float):
    """The tube with pins at y = 1.5 - spread, 1.5, 1.5 + spread; handles b shifted by shear."""
    w = scene.sheet.vertices[:, 0].max()
    for i, y in enumerate((MIDDLE - spread, MIDDLE, MIDDLE + spread)):
        scene = scene.move_pin(i, "a", (MARGIN, y)).move_pin(i, "b", (w - MARGIN, y + shear))
    return scene


def shape(scene, x) -> dict:
    """Twist (degrees) and width of an equilibrium x (n, 3) of the tube.

    Twist: the rotation of the glued edge about the tube's axis between the node rows
    nearest the outer pins (axis through the two rows' centroids; the edge's node is
    each row's node at template x = 0). Width: the largest distance between two nodes
    of the middle row.
    """
    v = scene.sheet.vertices
    ys = np.unique(v[:, 1])

    def row(y):
        return v[:, 1] == ys[np.argmin(np.abs(ys - y))]

    lo, hi = row(scene.pins[0].a.center[1]), row(scene.pins[-1].a.center[1])
    c_lo, c_hi = x[lo].mean(0), x[hi].mean(0)
    axis = (c_hi - c_lo) / np.linalg.norm(c_hi - c_lo)

    def radial(mask, c):
        r = x[np.flatnonzero(mask)[np.argmin(v[mask, 0])]] - c
        return r - (r @ axis) * axis

    r_lo, r_hi = radial(lo, c_lo), radial(hi, c_hi)
    twist = np.degrees(np.arctan2(np.cross(r_lo, r_hi) @ axis, r_lo @ r_hi))
    mid = x[row(MIDDLE)]
    width = np.sqrt(((mid[:, None, :] - mid[None, :, :]) ** 2).sum(-1)).max()
    return {"twist_deg": float(twist), "width": float(width)}


def run(
    n_shear: int = 4,
    n_spread: int = 3,
    nx: int = 8,
    ny: int = 12,
    out: Path | None = None,
    executor="serial",
    workers: int | None = None,
    progress: bool = True,
):
    """Sweep ``n_shear x n_spread`` pin placements; returns the sweep's Results."""
    scene, opts = tube(nx, ny, pins=3)  # the three-pin design study
    params = grid(
        shear=[float(s) for s in np.linspace(-0.3, 0.3, n_shear)],
        spread=[float(s) for s in np.linspace(0.5, 1.1, n_spread)],
    )
    res = sweep(
        scene,
        params,
        apply=place_pins,
        measure=shape,
        solve_options={**opts, "max_iter": 400},
        executor=executor,
        workers=workers,
        out=None if out is None else Path(out) / "records",
        progress=progress,
        keep_x=False,
    )
    if out is not None:
        out = Path(out)
        rows = res.rows()
        with open(out / "sweep_pins.csv", "w", newline="") as f:
            wr = csv.DictWriter(f, fieldnames=list(rows[0]))
            wr.writeheader()
            wr.writerows(rows)
        plot(res, out / "sweep_pins.png")
    return res


def plot(res, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in res if r["converged"]]
    spreads = sorted({r["params"]["spread"] for r in ok})
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.6))
    cmap = plt.get_cmap("viridis")
    for j, s in enumerate(spreads):
        rs = sorted(
            (r for r in ok if r["params"]["spread"] == s), key=lambda r: r["params"]["shear"]
        )
        c = cmap(j / max(len(spreads) - 1, 1))
        sh = [r["params"]["shear"] for r in rs]
        a1.plot(sh, [r["values"]["twist_deg"] for r in rs], "o-", ms=3, color=c, label=f"{s:.2f}")
        a2.plot(sh, [r["values"]["width"] for r in rs], "o-", ms=3, color=c)
    a1.set(xlabel="shear of the glued edge", ylabel="twist (degrees)")
    a2.set(xlabel="shear of the glued edge", ylabel="width across the middle")
    a1.legend(title="pin spread", fontsize=7, title_fontsize=7)
    bad = len(res) - len(ok)
    fig.suptitle(f"{len(res)} pin placements" + (f" ({bad} not converged)" if bad else ""))
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("out"))
    ap.add_argument("--all", action="store_true", help="the full 20 x 10 = 200 variants")
    ap.add_argument("--executor", default="serial", help="serial, processes, dask or an address")
    ap.add_argument("--workers", type=int, default=None)
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    n = (20, 10) if a.all else (4, 3)
    res = run(*n, out=a.out, executor=a.executor, workers=a.workers)
    print(res)
    for r in res.rows()[:: max(1, len(res) // 12)]:
        print(
            f"shear {r['shear']:+.3f} spread {r['spread']:.2f}: {r['status']:>14s} "
            f"twist {r.get('twist_deg', float('nan')):+7.2f} deg  width {r.get('width', float('nan')):.3f}"
        )
    print("wrote", a.out / "sweep_pins.csv", "and", a.out / "sweep_pins.png")


if __name__ == "__main__":
    main()
