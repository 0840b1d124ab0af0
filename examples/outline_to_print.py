"""From an outline to a printed template: a paper lantern with four round windows.

The outline (a 2.6 x 1.0 strip: a 2.5 circumference plus a 0.1 glue flap) and its
window holes are meshed by :meth:`shelljax.Sheet.from_outline`; a slanted slit from
the top edge is cut where it is drawn (``cut_polyline(..., snap=False)`` remeshes
around it instead of snapping it to mesh edges); three pins glue the flap under the
far end, and the equilibrium is the lantern. Out come the printable template (PDF,
true scale or shrunk to fit A4, numbered pin marks) and a picture of both.

    python examples/outline_to_print.py --out out/     # writes lantern.pdf, lantern.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import shelljax as sj

WIDTH, HEIGHT, FLAP = 2.5, 1.0, 0.1  # circumference, height, glue flap (sheet units, 10 cm)


def circle(cx: float, cy: float, r: float, k: int = 16) -> list[tuple[float, float]]:
    """A k-gon of radius r around (cx, cy): a round window hole."""
    t = 2 * np.pi * np.arange(k) / k
    return list(zip(cx + r * np.cos(t), cy + r * np.sin(t), strict=True))


def make_scene(edge_length: float = 0.1) -> sj.Scene:
    """The lantern: outline with 4 holes, a free slit, 3 pins joining the ends."""
    outer = [(0.0, 0.0), (WIDTH + FLAP, 0.0), (WIDTH + FLAP, HEIGHT), (0.0, HEIGHT)]
    windows = [circle(FLAP + WIDTH * (i + 0.5) / 4, 0.45, 0.17) for i in range(4)]
    scene = sj.Scene(sj.Sheet.from_outline(outer, windows, edge_length=edge_length))
    mid = FLAP + WIDTH / 2
    # starts just above the top edge (clipped there) and bends between two windows
    slit = [(mid + 0.02, HEIGHT + 0.01), (mid + 0.1, 0.8), (mid - 0.05, 0.6)]
    scene = scene.cut_polyline(slit, snap=False)
    for y in (0.15, 0.5, 0.85):  # the flap's centre line onto the far end's
        scene = scene.add_pin(sj.Handle((FLAP / 2, y)), sj.Handle((WIDTH + FLAP / 2, y)))
    return scene


def rolled(scene: sj.Scene) -> np.ndarray:
    """(n, 3) start state: the template rolled onto the lantern's cylinder.

    From the flat sheet, Newton pulls the pinned ends together through a twisted,
    crumpled figure-of-eight (a local minimum); rolled up first it settles in a few steps.
    """
    v = scene.sheet.vertices
    r = WIDTH / (2 * np.pi)
    phi = (v[:, 0] - FLAP / 2) / r
    return np.column_stack([r * np.sin(phi), v[:, 1], r * (1 - np.cos(phi))])


def run(edge_length: float = 0.1, out: str | Path = "out") -> dict:
    """Build, solve, print; returns the solve result, the scene and the files written."""
    scene = make_scene(edge_length)
    sheet = scene.sheet
    print(
        f"{sheet.n_nodes} nodes, {sheet.n_triangles} triangles, {len(sheet.boundary_loops)} loops"
    )
    res = sj.solve(scene, x0=rolled(scene), max_step=0.1)
    print(res.summary())
    if not res.converged:
        raise RuntimeError(f"the lantern did not settle: {res.summary()}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = sj.export_template(scene, out / "lantern.pdf", x=res.x, fold_hints=True)
    png = sj.side_by_side(scene, res.x, out / "lantern.png", title="lantern", dpi=80)
    for f in [*files, png]:
        print(f"wrote {f}")
    return {"result": res, "scene": scene, "files": [*files, png]}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--edge-length", type=float, default=0.1, help="mesh size (0.05: finer)")
    ap.add_argument("--out", default="out")
    a = ap.parse_args()
    run(a.edge_length, a.out)
