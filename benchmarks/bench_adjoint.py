"""Cost of one gradient through the equilibrium vs one forward solve.

Scene: an A4 sheet (2.1 x 3.0, regular grid) with its bottom node row fixed and its
top corners dragged up (a smooth bend); design parameters: rest positions, kb, drag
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
    sc = sj.Scene.rectangle(nx=nx, ny=ny).without_self_contact()
    n = sc.sheet.n_nodes
    sc = sc.fix(np.arange(nx + 1))
    return sc.drag(n - 1, (2.1, 2.7, 0.9)).drag(n - 1 - nx, (0.0, 2.7, 0.9))


def run_size(nx: int, ny: int, reps: int = 3) -> dict:
    """Run 0 compiles; runs 1.. (fresh drag targets, so fresh factorisations) are timed:
    the minimum wall and CPU (process) time over them is kept."""
    scene = make_scene(nx, ny)
    P0 = scene.default_params()
    keys = ("rest", "kb", "drag_targets")
    fw, fc, gw, gc, iters = [], [], [], [], []
    for r in range(reps):
        P = {k: jnp.asarray(P0[k]) for k in keys}
        P["drag_targets"] = P["drag_targets"] + 0.02 * r
        w0, c0 = time.perf_counter(), time.process_time()
        x, vjp = jax.vjp(lambda p, scene=scene: sj.equilibrium(scene, p), P)
        x.block_until_ready()
        w1, c1 = time.perf_counter(), time.process_time()
        ct = jnp.zeros_like(x).at[:, 2].set(1.0)
        g = vjp(ct)[0]
        jax.block_until_ready(g)
        w2, c2 = time.perf_counter(), time.process_time()
        assert all(np.all(np.isfinite(v)) for v in g.values())
        if r == 0:
            continue
        fw.append(w1 - w0)
        fc.append(c1 - c0)
        gw.append(w2 - w1)
        gc.append(c2 - c1)
        iters.append(last_result(scene).iterations)
    return {
        "size": f"{nx}x{ny}",
        "triangles": scene.sheet.n_triangles,
        "forward_s": min(fw),
        "forward_cpu_s": min(fc),
        "newton_iters": int(np.median(iters)),
        "gradient_s": min(gw),
        "gradient_cpu_s": min(gc),
        "ratio": min(gw) / min(fw),
        "ratio_cpu": min(gc) / min(fc),
    }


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
        "| sheet | triangles | Newton iterations | forward wall (s) | gradient wall (s) | ratio (wall) | forward CPU (s) | gradient CPU (s) | ratio (CPU) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['size']} | {r['triangles']} | {r['newton_iters']} | {r['forward_s']:.2f} | "
            f"{r['gradient_s']:.2f} | {r['ratio']:.2f} | {r['forward_cpu_s']:.2f} | "
            f"{r['gradient_cpu_s']:.2f} | {r['ratio_cpu']:.2f} |"
        )
    table = "\n".join(lines)
    print(table)
    if a.out:
        Path(a.out).write_text(table + "\n")
    return rows


if __name__ == "__main__":
    main()
