"""Fold an SVG crease pattern part of the way: a square twist at 25, 50, 75 and 100 %.

``examples/data/square_twist.svg`` is drawn in Origami Simulator's convention: black
outline, red mountain and blue valley lines, the stroke opacity being the fold angle
as a fraction of 180 degrees (here 180 and 90). :func:`shelljax.read_svg` meshes
it with every line as mesh edges and every crease as a hinge rest angle;
:func:`shelljax.fold.with_fold_fraction` scales those rest angles, and each fraction is
solved warm-started from the previous one. Printed per fraction: the solver's status
and, for each kind of crease, the fold angle asked for and the one the sheet reaches
(a square twist does not fold without bending its facets, so the creases fall short of
or overshoot their angles).

    python examples/fold_svg.py --out out/      # also writes fold_svg.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import shelljax as sj
from shelljax.fold import edge_fold_angles, with_fold_fraction

PATTERN = Path(__file__).parent / "data" / "square_twist.svg"
FRACTIONS = (0.25, 0.5, 0.75, 1.0)


def reached_angles(scene: sj.Scene, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per crease: (asked, reached) FOLD fold angles in degrees (valley > 0), (c,) each."""
    key = {tuple(e): i for i, e in enumerate(scene.sheet.edges.tolist())}
    ids = np.array([key[c.edge] for c in scene.creases])
    asked = -np.rad2deg([c.rest_angle for c in scene.creases])  # hinge sign is FOLD's minus
    return asked, np.rad2deg(edge_fold_angles(scene, x)[ids])


def run(
    edge_length: float = 0.5,
    fractions=FRACTIONS,
    out: str | Path | None = None,
) -> list[dict]:
    """Fold at each fraction; returns per fraction its status and angle table."""
    # 200 mm drawn at 25 mm per sheet unit: an 8 x 8 sheet
    scene = sj.read_svg(PATTERN, unit_mm=25.0, edge_length=edge_length)
    print(f"{scene.sheet.n_nodes} nodes, {len(scene.creases)} crease edges")
    x, rows, states = None, [], []
    for f in fractions:
        folded = with_fold_fraction(scene, f)
        res = sj.solve(folded, x0=x, max_step=0.1)
        x = res.x
        asked, reached = reached_angles(folded, x)
        groups = []
        for a in np.unique(np.round(asked, 6)):
            on = np.isclose(asked, a)
            groups.append((float(a), float(reached[on].mean()), float(reached[on].std())))
        rows.append({"fraction": f, "status": res.status, "groups": groups})
        states.append((f, folded, x))
        print(f"fold fraction {f:.2f}: {res.status} in {res.iterations} iterations")
        for a, m, s in groups:
            kind = "valley" if a > 0 else "mountain"
            print(f"  {kind:8s} asked {a:7.1f} deg  reached {m:7.1f} +- {s:4.1f} deg")
    if out is not None:
        _picture(states, Path(out) / "fold_svg.png")
    return rows


def _picture(states, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    fig = plt.figure(figsize=(3.2 * len(states), 3.4))
    for k, (f, scene, x) in enumerate(states):
        ax = fig.add_subplot(1, len(states), k + 1, projection="3d")
        ax.plot_trisurf(*x.T, triangles=scene.sheet.triangles, color="C0", alpha=0.85, lw=0.1)
        lo, hi = x.min(0), x.max(0)
        c, r = (lo + hi) / 2, (hi - lo).max() / 2
        ax.set(xlim=(c[0] - r, c[0] + r), ylim=(c[1] - r, c[1] + r), zlim=(c[2] - r, c[2] + r))
        ax.set_axis_off()
        ax.set_title(f"fold fraction {f:g}", y=0.92)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    print(f"wrote {path}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--edge-length", type=float, default=0.5, help="mesh size (sheet: 8 x 8)")
    ap.add_argument("--out", default="out")
    a = ap.parse_args()
    run(a.edge_length, out=a.out)
