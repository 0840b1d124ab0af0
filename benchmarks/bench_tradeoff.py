"""Speed–accuracy trade: error vs time to solution.

Problem: the cantilever strip (L = 1, W = 0.1, two node rows clamped, dead tip load
``P L²/EI = α``) against the elastica (``bench_accuracy.elastica``), solved by Newton
from the flat sheet. Swept: mesh size × bending model (hinge, midedge, midedge_dof) × precision
(float64, float32 element kernels via ``Assembler(dtype=...)``) × Hessian treatment
(exact, project, gauss-newton). Time to solution is the median wall time of repeated
solves after a warm-up solve (compilation excluded, reported separately).

Run: ``python benchmarks/bench_tradeoff.py [--quick]``; writes ``benchmarks/results/tradeoff.png``,
``benchmarks/results/tradeoff.md`` and ``benchmarks/results/tradeoff.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

import shelljax as sj
from shelljax.elements import midedge
from shelljax.newton import newton

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from bench_accuracy import elastica  # noqa: E402

MODES = ("exact", "project", "gauss-newton")
MODELS = ("hinge", "midedge", "midedge_dof")
DTYPES = {"float64": np.float64, "float32": np.float32}


def cantilever(model: str, n: int, alpha: float, pattern: str = "regular"):
    """(scene, x0, tip node ids, free length) of the clamped strip with n cells along."""
    L, W = 1.0, 0.1
    ny = max(2, n // 10)
    scene = sj.Scene.rectangle(L, W, n, ny, pattern).with_bending(model).without_self_contact()
    v = scene.sheet.vertices
    h = L / n
    clamp = np.where(v[:, 0] < 1.5 * h)[0]
    tip = np.where(v[:, 0] > L - 1e-9)[0]
    D = midedge.rigidity(scene.material.kb, scene.material.lam, scene.material.mu)[0]
    Lf = L - h / 2
    P = alpha * D * W / Lf**2
    scene = scene.fix(clamp).force(tip, (0.0, 0.0, -P / len(tip)))
    return scene, np.column_stack([v, np.zeros(len(v))]), tip, Lf


def run_case(model, n, dtype, mode, alpha, ref, repeats, pattern="regular"):
    scene, x0, tip, Lf = cantilever(model, n, alpha, pattern)
    m = scene.compile()  # its state has the auxiliary unknowns ("midedge_dof": edge angles)
    asm = sj.Assembler(
        m.assembler.n_nodes, scene.element_sets(), fixed=m.assembler.fixed, dtype=DTYPES[dtype]
    )
    x0 = m.full_state(x0)
    opts = dict(hessian=mode, max_step=0.05, max_iter=300, gtol=0.0, rtol=1e-7)
    t0 = time.perf_counter()
    res = newton(asm, x0, **opts)
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = newton(asm, x0, **opts)
        times.append(time.perf_counter() - t0)
    t = float(np.median(times))
    dw = -res.x[tip, 2].mean() / Lf
    return {
        "model": model,
        "n": n,
        "triangles": scene.sheet.n_triangles,
        "dtype": dtype,
        "hessian": mode,
        "time": t,
        "compile": max(first - t, 0.0),
        "iterations": res.iterations,
        "status": res.status,
        "deflection": float(dw),
        "error": float(abs(dw / ref - 1)),
    }


def plot(rows, path: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colors = {"exact": "tab:red", "project": "tab:green", "gauss-newton": "tab:blue"}
    markers = {"hinge": "o", "midedge": "s", "midedge_dof": "^"}
    fig, ax = plt.subplots(figsize=(10, 5))
    for model in MODELS:
        for mode in MODES:
            for dtype in DTYPES:
                rr = sorted(
                    (
                        r
                        for r in rows
                        if r["model"] == model and r["hessian"] == mode and r["dtype"] == dtype
                    ),
                    key=lambda r: r["n"],
                )
                if not rr:
                    continue
                ax.plot(
                    [r["time"] for r in rr],
                    [max(r["error"], 1e-8) for r in rr],
                    "-" if dtype == "float64" else ":",
                    color=colors[mode],
                    marker=markers[model],
                    mfc=colors[mode] if dtype == "float64" else "none",
                    label=f"{model}, {mode}, {dtype}",
                )
                for r in rr:
                    if r["status"] not in ("converged", "converged_roundoff"):
                        ax.plot(r["time"], max(r["error"], 1e-8), "kx", ms=9)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("time to solution (s, compile excluded)")
    ax.set_ylabel("tip deflection error vs elastica")
    ax.set_title("cantilever strip vs elastica; points: mesh sizes; x: not converged")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # off the data
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def table(rows) -> str:
    cols = ["model", "n", "triangles", "dtype", "hessian", "time", "compile", "iterations"]
    cols += ["status", "error"]
    s = "| " + " | ".join(cols) + " |\n|" + "---|" * len(cols) + "\n"
    for r in rows:
        cells = []
        for c in cols:
            v = r[c]
            if c in ("time", "compile"):
                cells.append(f"{v:.3f}")
            elif c == "error":
                cells.append(f"{v:.2e}")
            else:
                cells.append(str(v))
        s += "| " + " | ".join(cells) + " |\n"
    return s


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--alpha", type=float, default=2.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sizes", type=int, nargs="*", help="cells along the strip")
    ap.add_argument("--pattern", default="regular")
    ap.add_argument("--modes", nargs="*", default=list(MODES), choices=MODES)
    ap.add_argument("--models", nargs="*", default=list(MODELS), choices=MODELS)
    ap.add_argument("--dtypes", nargs="*", default=list(DTYPES), choices=list(DTYPES))
    ap.add_argument("--out", default=str(HERE / "results"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ns = args.sizes or ((10, 20) if args.quick else (10, 20, 40, 80))
    ref = elastica(args.alpha)[1]
    rows = []
    for model in args.models:
        for n in ns:
            for dtype in args.dtypes:
                for mode in args.modes:
                    r = run_case(model, n, dtype, mode, args.alpha, ref, args.repeats, args.pattern)
                    rows.append(r)
                    print(
                        f"{model:8s} n={n:3d} {dtype} {mode:12s} {r['time']:.3f}s "
                        f"it={r['iterations']:3d} {r['status']:18s} err={r['error']:.2e}",
                        flush=True,
                    )
    head = (
        f"Machine: {platform.machine()}, {os.cpu_count()} cores (shared); "
        f"date {time.strftime('%Y-%m-%d', time.gmtime())}; {args.pattern} pattern; cantilever α = {args.alpha}, "
        f"elastica tip deflection {ref:.6f} L; median of {args.repeats} solves.\n\n"
    )
    text = head + table(rows)
    print(text)
    (out / "tradeoff.md").write_text(text)
    (out / "tradeoff.json").write_text(json.dumps(rows, indent=1))
    plot(rows, out / "tradeoff.png")


if __name__ == "__main__":
    main()
