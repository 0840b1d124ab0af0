"""Stability envelope: which parameter ranges converge, in how many Newton iterations.

A4 sheet (2.1 x 3.0, ``--cells`` x 1.5·cells) with two opposite corners dragged up (the
smoke-test design), swept one parameter at a time from the defaults: μ/kb, kp (with a
pin across the sheet), sheet size (everything scaled), drag reach (in sheet sizes), and
the amplitude of a crumpled random start; for the default (hybrid) and exact Hessians,
float64/float32 (hybrid only) element kernels and both bending models. float32 runs use ``gtol = 1e-4·max|g(x0)|``
(its round-off floor; float64 uses the default 1e-9 + 1e-9·max|g(x0)|) and SuperLU.

Run: ``python benchmarks/bench_envelope.py [--cells 4]``; writes ``benchmarks/results/envelope.md``.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np

import shelljax as sj
from shelljax.newton import newton

HERE = Path(__file__).resolve().parent


def design(cells, size=1.0, reach=0.3, kp=None, **material):
    W, H = 2.1 * size, 3.0 * size
    s = sj.Scene.rectangle(W, H, cells, int(1.5 * cells)).without_self_contact()
    if material:
        s = s.with_material(**material)
    n = s.sheet.n_nodes
    s = s.drag(0, (0.2 * W, 0.1 * H, reach * H)).drag(n - 1, (0.8 * W, 0.9 * H, reach * H))
    if kp is not None:
        s = s.with_material(kp=kp).add_pin(
            sj.Handle((0.1 * W, 0.5 * H), size=0.03 * W),
            sj.Handle((0.9 * W, 0.5 * H), size=0.03 * W),
        )
    return s


def run(scene, x0, mode, dtype):
    asm = (
        scene.assembler
        if dtype == "float64"
        else sj.Assembler(
            scene.sheet.n_nodes, scene.element_sets(), fixed=scene.fixed_mask, dtype=np.float32
        )
    )
    # float32 runs use SuperLU: with PARDISO the size-1e-4 case aborts the process with
    # heap corruption after the solve returns (reported in RESULTS.md)
    opts = {} if dtype == "float64" else {"gtol": 0.0, "rtol": 1e-4, "linear_solver": "splu"}
    t0 = time.perf_counter()
    try:
        res = newton(asm, x0, hessian=mode, max_iter=300, **opts)
    except Exception as e:  # a clear exception is an acceptable outcome; record it
        return f"error: {type(e).__name__}", 0, time.perf_counter() - t0, False
    finite = bool(np.all(np.isfinite(res.x)))
    return res.status, res.iterations, time.perf_counter() - t0, finite


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, default=4)
    ap.add_argument("--out", default=str(HERE / "results"))
    ap.add_argument("--only", nargs="*", help="parameters to sweep (default: all)")
    args = ap.parse_args(argv)
    c = args.cells
    kb = sj.Material().kb
    sweeps = []
    for r in (1e2, 1e4, 1e6, 1e8, 1e10, 1e12):
        sweeps.append(("mu/kb", f"{r:.0e}", design(c, mu=r * kb), None))
    for kp in (1e-2, 1.0, 1e2, 1e4, 1e6):
        sweeps.append(("kp", f"{kp:.0e}", design(c, kp=kp), None))
    for size in (1e-4, 1e-2, 1.0, 1e2):
        sweeps.append(("size", f"{size:.0e}", design(c, size=size), None))
    for reach in (0.3, 1.0, 3.0, 10.0):
        sweeps.append(("drag reach", f"{reach:g}", design(c, reach=reach), None))
    rng = np.random.default_rng(0)
    for amp in (0.1, 0.3, 1.0):
        s = design(c)
        x = np.column_stack([s.sheet.vertices, np.zeros(s.sheet.n_nodes)])
        x = x + amp * rng.normal(size=x.shape)
        sweeps.append(("crumpled start", f"{amp:g}", s, x))
    if args.only:
        sweeps = [s for s in sweeps if s[0] in args.only]
    rows = []
    for name, val, scene, x0 in sweeps:
        for model in ("hinge", "midedge"):
            sc = scene.with_bending(model)
            start = sc.initial_state() if x0 is None else x0
            for dtype in ("float64", "float32"):
                if model == "midedge" and dtype == "float32":
                    continue
                cells = []
                for mode in ("hybrid", "exact"):
                    if dtype == "float32" and mode == "exact":
                        cells.append("—")
                        continue
                    status, it, t, finite = run(sc, start, mode, dtype)
                    ok = status in ("converged", "converged_roundoff")
                    cells.append(
                        f"{'✓' if ok else '✗ ' + status} {it}" + ("" if finite else " NaN!")
                    )
                rows.append((name, val, model, dtype, *cells))
                print(" | ".join(rows[-1]), flush=True)
    head = (
        f"Machine: {platform.machine()}, {os.cpu_count()} cores (shared); "
        f"date {time.strftime('%Y-%m-%d', time.gmtime())}; A4 sheet {c}x{int(1.5 * c)} cells, "
        "two corners dragged; entries: converged (✓) or the stop status, then iterations.\n\n"
    )
    cols = ("parameter", "value", "bending", "dtype", "hybrid (default)", "exact")
    text = head + "| " + " | ".join(cols) + " |\n|" + "---|" * len(cols) + "\n"
    text += "".join("| " + " | ".join(r) + " |\n" for r in rows)
    print(text)
    Path(args.out, "envelope.md").write_text(text)


if __name__ == "__main__":
    main()
