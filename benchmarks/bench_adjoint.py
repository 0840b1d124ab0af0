"""Cost of one gradient through the equilibrium vs one forward solve.

Scene: an A4 sheet (2.1 x 3.0, regular grid) with its bottom node row fixed and its
top corners dragged up and inwards; design parameters: rest positions, kb, drag
targets; loss: sum of heights. Each size is run twice with different drag targets
and the second run is timed, so kernels are compiled but the backward pass must
assemble and factorise a fresh Hessian (no reuse of the first run's factorisation).

    python benchmarks/bench_adjoint.py [--sizes 20x30,60x90] [--out benchmarks/adjoint.md]
"""

from __future__ import annotations

import argparse
import platform
import time
from datetime import UTC, datetime
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import shelljax as sj
from shelljax.adjoint import last_result
from shelljax.linsolve import available_backends


def make_scene(nx: int, ny: int) -> sj.Scene:
    sc = sj.Scene.rectangle(nx=nx, ny=ny)
    n = sc.sheet.n_nodes
    sc = sc.fix(np.arange(nx + 1))
    return sc.drag(n - 1, (1.8, 2.6, 0.8)).drag(n - 1 - nx, (0.3, 2.6, 0.8))


def run_size(nx: int, ny: int, reps: int = 2) -> dict:
    scene = make_scene(nx, ny)
    P0 = scene.default_params()
    keys = ("rest", "kb", "drag_targets")
    out = {}
    for r in range(reps):
        P = {k: jnp.asarray(P0[k]) for k in keys}
        P["drag_targets"] = P["drag_targets"] + 0.05 * r
        t0 = time.perf_counter()
        x, vjp = jax.vjp(lambda p, scene=scene: sj.equilibrium(scene, p), P)
        x.block_until_ready()
        t1 = time.perf_counter()
        ct = jnp.zeros_like(x).at[:, 2].set(1.0)
        g = vjp(ct)[0]
        jax.block_until_ready(g)
        t2 = time.perf_counter()
        res = last_result(scene)
        out = {
            "size": f"{nx}x{ny}",
            "triangles": scene.sheet.n_triangles,
            "forward_s": t1 - t0,
            "newton_iters": res.iterations,
            "gradient_s": t2 - t1,
            "ratio": (t2 - t1) / (t1 - t0),
            "finite": bool(all(np.all(np.isfinite(v)) for v in g.values())),
        }
    return out


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="20x30,60x90")
    ap.add_argument("--out", default=None, help="also write the table to this file")
    a = ap.parse_args(argv)
    rows = []
    for s in a.sizes.split(","):
        nx, ny = (int(v) for v in s.split("x"))
        rows.append(run_size(nx, ny))
        print(rows[-1], flush=True)
    head = (
        f"{datetime.now(UTC):%Y-%m-%d %H:%M} UTC, {platform.processor() or platform.machine()}, "
        f"jax {jax.__version__}, linear solver {available_backends()[0]}"
    )
    lines = [
        head,
        "",
        "| sheet | triangles | forward solve (s) | Newton iterations | gradient (s) | gradient / forward |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['size']} | {r['triangles']} | {r['forward_s']:.2f} | {r['newton_iters']} | "
            f"{r['gradient_s']:.2f} | {r['ratio']:.2f} |"
        )
    table = "\n".join(lines)
    print(table)
    if a.out:
        Path(a.out).write_text(table + "\n")
    return rows


if __name__ == "__main__":
    main()
