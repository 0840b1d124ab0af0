"""Sweep throughput: serial vs local processes vs a Dask LocalCluster; and batched evaluation.

Designs: the demo tube (``shelljax.demos.tube``, default 8x12 cells) with its middle pin's
second handle moved along y (one topology: one compile per worker). Each executor runs
the same ``--tasks`` variants from a fresh start (worker start-up and compilation
included, as a user sees it); Dask is then run again on the same, now warm, cluster.
Reported: wall time, designs per minute, the median and slowest time a task ran on its
worker (the slowest is a worker's first task: it compiles), the steady rate ``60 * workers
/ median``, and the per-task overhead ``(wall * workers - sum of task times) / tasks``
(process or cluster start-up, dispatch and idle workers, spread over the tasks). Load averages are printed beside each row:
on a shared machine other processes take cores from the workers.

``--vmap``: for equal-topology variants (B values of kb), the Gauss–Newton kernels (jitted together)
(energy, gradient, Hessian values) called in a loop vs ``jax.vmap`` over the B parameter
sets, next to the cost of one Newton iteration of a solve.

    python benchmarks/bench_sweep.py [--tasks 16] [--size 8x12] [--workers 2] [--vmap]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

import shelljax as sj
from shelljax.demos import tube
from shelljax.sweep import sweep

OUT = Path(__file__).parent / "results"


def loadavg() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "n/a"


def _cache() -> str:
    if os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        return "JAX_COMPILATION_CACHE_DIR"
    try:
        from shelljax._config import cache_dir
    except ImportError:  # a shelljax without its own cache
        return "off"
    d = cache_dir()
    return "off" if d is None else f"shelljax's ({d})"


def variants(n: int) -> list[dict]:
    return [{"pin1.b": (2.02, 1.5 + 0.4 * (i / max(n - 1, 1) - 0.5))} for i in range(n)]


def run(label: str, scene, opts, params, executor, workers: int) -> dict:
    la0 = loadavg()
    t0 = time.perf_counter()
    res = sweep(scene, params, solve_options=opts, executor=executor, workers=workers,
                progress=False, keep_x=False)  # fmt: skip
    wall = time.perf_counter() - t0
    assert not res.errors, res.errors
    times = np.array([r["time"] for r in res])
    task = float(np.mean(times))
    w = 1 if executor == "serial" else workers
    row = {
        "executor": label,
        "workers": w,
        "tasks": len(res),
        "wall_s": wall,
        "designs_per_min": 60 * len(res) / wall,
        "task_s": task,
        "median_task_s": float(np.median(times)),
        "slowest_task_s": float(times.max()),  # a worker's first: its compile
        "steady_designs_per_min": 60 * w / float(np.median(times)),
        "overhead_s": wall * w / len(res) - task,
        "iterations": float(np.mean([r["iterations"] for r in res])),
        "energies": [r["energy"] for r in res],
        "load_before": la0,
        "load_after": loadavg(),
    }
    print(
        f"{label:28s} wall {wall:6.1f} s  {row['designs_per_min']:6.1f} designs/min  "
        f"task median {row['median_task_s']:.2f} s, slowest {row['slowest_task_s']:.1f} s  overhead {row['overhead_s']:.2f} s/task  load {la0} -> {row['load_after']}",
        flush=True,
    )
    return row


def throughput(nx: int, ny: int, n: int, workers: int) -> list[dict]:
    scene, opts = tube(nx, ny, pins=3)  # the three-pin design study
    params = variants(n)
    rows = [run("serial", scene, opts, params, "serial", workers)]
    rows.append(run(f"processes ({workers})", scene, opts, params, "processes", workers))
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        print("dask not installed: Dask rows skipped")
        return rows
    t0 = time.perf_counter()
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:  # fmt: skip
        start = time.perf_counter() - t0
        print(f"LocalCluster start {start:.1f} s", flush=True)
        row = run(f"dask LocalCluster ({workers})", scene, opts, params, client, workers)
        row["wall_s"] += start  # a fresh cluster, as executor="dask" makes one
        row["designs_per_min"] = 60 * n / row["wall_s"]
        row["overhead_s"] = row["wall_s"] * workers / n - row["task_s"]
        rows.append(row)
        rows.append(run(f"dask, warm cluster ({workers})", scene, opts, params, client, workers))
    ref = rows[0]["energies"]
    for r in rows[1:]:
        assert np.allclose(r["energies"], ref, rtol=0, atol=1e-10), r["executor"]
    return rows


def batched(B: int = 16, sizes=((6, 8), (14, 20))) -> list[dict]:
    import jax
    import jax.numpy as jnp

    rows = []
    for nx, ny in sizes:
        base, opts = tube(nx, ny, pins=3)
        scenes = [base.with_material(kb=8e-4 * (1 + 0.05 * i)) for i in range(B)]
        asms = [s.assembler for s in scenes]
        x = sj.solve(scenes[0], **opts).x
        a0 = asms[0]

        def k(X, arrays, a0=a0):
            return a0._kernels[2](X, arrays, a0._slot_arrays, a0._full_of_upper_j,
                                  nnz_up_cap=a0.nnz_upper_cap, mode="gauss-newton")  # fmt: skip

        X = a0._pad_x(x)
        Xs = jnp.stack([X] * B)
        arrays = jax.tree_util.tree_map(lambda *t: jnp.stack(t), *[a._arrays for a in asms])
        vk = jax.jit(jax.vmap(k))
        jax.block_until_ready(vk(Xs, arrays))
        for a in asms:
            jax.block_until_ready(k(X, a._arrays))

        def best(f, reps=7):
            ts = []
            for _ in range(reps):
                t = time.perf_counter()
                f()
                ts.append(time.perf_counter() - t)
            return min(ts) / B

        def loop(X=X, asms=asms):
            for a in asms:
                jax.block_until_ready(k(X, a._arrays))

        def batch(vk=vk, Xs=Xs, arrays=arrays):
            np.asarray(vk(Xs, arrays)[2])

        loop, vmapped = best(loop), best(batch)
        r = sj.solve(scenes[1], **opts)
        row = {
            "sheet": f"{nx}x{ny}",
            "B": B,
            "loop_ms": 1e3 * loop,
            "vmap_ms": 1e3 * vmapped,
            "iteration_ms": 1e3 * r.time / r.iterations,
            "load": loadavg(),
        }
        print(
            f"{row['sheet']}: GN kernel per design: loop {row['loop_ms']:.3f} ms, vmap over "
            f"{B} {row['vmap_ms']:.3f} ms; one Newton iteration {row['iteration_ms']:.2f} ms "
            f"(load {row['load']})",
            flush=True,
        )
        rows.append(row)
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tasks", type=int, default=16)
    ap.add_argument("--size", default="8x12")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--vmap", action="store_true", help="also measure batched evaluation")
    ap.add_argument("--out", type=Path, default=OUT / "sweep.md")
    a = ap.parse_args()
    nx, ny = (int(v) for v in a.size.split("x"))
    head = (
        f"{datetime.now(UTC):%Y-%m-%d %H:%M} UTC, {platform.machine()}, {os.cpu_count()} cores, "
        f"jax {__import__('jax').__version__}; tube {a.size}, {a.tasks} pin variants; "
        f"compilation cache: {_cache()}"
    )
    print(head, flush=True)
    rows = throughput(nx, ny, a.tasks, a.workers)
    lines = [
        head,
        "",
        "| executor | workers | wall (s) | designs/min | task on worker: median / slowest (s) | steady designs/min | overhead per task (s) | load before -> after |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['executor']} | {r['workers']} | {r['wall_s']:.1f} | {r['designs_per_min']:.1f} | "
            f"{r['median_task_s']:.2f} / {r['slowest_task_s']:.1f} | {r['steady_designs_per_min']:.0f} | "
            f"{r['overhead_s']:.2f} | {r['load_before']} -> {r['load_after']} |"
        )
    data = {
        "header": head,
        "throughput": [{k: v for k, v in r.items() if k != "energies"} for r in rows],
    }
    if a.vmap:
        vrows = batched()
        data["vmap"] = vrows
        lines += [
            "",
            "Batched evaluation (Gauss–Newton kernels jitted together: energy, gradient, Hessian values):",
            "",
            "| sheet | B | loop (ms/design) | vmap (ms/design) | one Newton iteration (ms) | load |",
            "|---|---|---|---|---|---|",
        ]
        for r in vrows:
            lines.append(
                f"| {r['sheet']} | {r['B']} | {r['loop_ms']:.3f} | {r['vmap_ms']:.3f} | "
                f"{r['iteration_ms']:.2f} | {r['load']} |"
            )
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text("\n".join(lines) + "\n")
    a.out.with_suffix(".json").write_text(json.dumps(data, indent=1) + "\n")
    print("wrote", a.out)


if __name__ == "__main__":
    main()
