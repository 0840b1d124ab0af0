"""Cost of the bending models: one Newton iteration of a 60x90 sheet per model.

For ``"hinge"``, ``"midedge"`` and ``"midedge_dof"`` (edge angles as auxiliary nodes):
the model's assembler (pattern, kernels), a few Gauss–Newton and exact Newton
iterations from a slightly perturbed bent state of a clamped sheet (the wall time of
each iteration from the solver's history: evaluate, factorise, solve, line search), and
the evaluate alone. Prints a Markdown table with the machine and load.

``--solve`` adds a whole Gauss–Newton solve from that state to convergence per model:
its iterations and time, and the median wall time of its full-step iterations (no
line-search cut: evaluate, factorise, solve and one energy), the iteration a converging
solve mostly takes; the first table's few iterations from the perturbed state are cut by
the line search, whose extra energies weigh differently per model.

    python benchmarks/bench_bending_cost.py [--grid 60 90] [--iterations 6] [--solve]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_speed import machine  # noqa: E402

import shelljax as sj  # noqa: E402
from shelljax.newton import newton  # noqa: E402

MODELS = ("hinge", "midedge", "midedge_dof")


def _bent(model: str, nx: int, ny: int):
    """(model, X, build seconds): the clamped sheet with a tip load, slightly perturbed
    from a bent state."""
    scene = sj.Scene.rectangle(1.0, 1.5, nx, ny).with_bending(model).without_self_contact()
    v = scene.sheet.vertices
    scene = scene.fix(np.where(v[:, 1] < 1e-9)[0]).force(
        np.where(v[:, 1] > 1.5 - 1e-9)[0], (0.0, 0.0, -1e-4)
    )
    t = time.perf_counter()
    m = scene.compile()
    t_build = time.perf_counter() - t
    rng = np.random.default_rng(0)
    x = np.column_stack([v, 0.05 * v[:, 1] ** 2]) + 1e-4 * rng.normal(size=(len(v), 3))
    return m, m.full_state(m.place_fixed(x)), t_build


def _iteration_ms(result) -> np.ndarray:
    """(iterations,) wall ms of each iteration of a Newton result, from its history."""
    return 1e3 * np.diff([0.0] + [h["time"] for h in result.history])


def solve_cost(model: str, nx: int, ny: int) -> dict:
    """A whole Gauss–Newton solve from :func:`_bent`'s state (kernels and analysis warm)."""
    m, X, _ = _bent(model, nx, ny)
    asm = m.assembler
    newton(asm, X, hessian="gauss-newton", max_iter=1)  # compile, analyse
    r = newton(asm, X, hessian="gauss-newton", max_iter=400)
    full = _iteration_ms(r)[np.array([h["step"] for h in r.history]) == 1.0]
    return {
        "model": model,
        "status": str(r.status),
        "iterations": r.iterations,
        "time": r.time,
        "full_steps": len(full),
        "full_ms": float(np.median(full)) if len(full) else float("nan"),
    }


def run(model: str, nx: int, ny: int, iterations: int) -> dict:
    m, X, t_build = _bent(model, nx, ny)
    asm = m.assembler
    row = {"model": model, "dofs": 3 * asm.n_nodes, "nnz": asm.nnz, "build_s": t_build}
    for mode in ("gauss-newton", "exact"):
        t = time.perf_counter()
        asm.evaluate(X, mode)  # compile
        row[f"compile:{mode}"] = time.perf_counter() - t
        walls = []
        for _ in range(5):
            t = time.perf_counter()
            asm.evaluate(X, mode)
            walls.append(time.perf_counter() - t)
        row[f"evaluate:{mode}"] = 1e3 * float(np.median(walls))
        newton(asm, X, hessian=mode, max_iter=1)  # the linear solver's analysis
        r = newton(asm, X, hessian=mode, max_iter=iterations, gtol=0.0, rtol=0.0)
        dt = _iteration_ms(r)
        row[f"iteration:{mode}"] = float(np.median(dt)) if len(dt) else float("nan")
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", type=int, nargs=2, default=(60, 90))
    ap.add_argument("--iterations", type=int, default=6)
    ap.add_argument("--models", nargs="*", default=list(MODELS), choices=MODELS)
    ap.add_argument("--solve", action="store_true", help="also a whole solve per model")
    args = ap.parse_args(argv)
    nx, ny = args.grid
    print(f"Machine: {machine()}\n")
    print(f"{nx}x{ny} sheet, clamped edge, tip load; median wall ms\n")
    cols = "| model | DOFs | nnz | GN evaluate | GN iteration | exact evaluate | exact iteration |"
    print(cols + "\n|" + "---|" * 7)
    rows = []
    for model in args.models:
        r = run(model, nx, ny, args.iterations)
        rows.append(r)
        print(
            f"| {model} | {r['dofs']} | {r['nnz']} | {r['evaluate:gauss-newton']:.1f} | "
            f"{r['iteration:gauss-newton']:.1f} | {r['evaluate:exact']:.1f} | "
            f"{r['iteration:exact']:.1f} |",
            flush=True,
        )
    base = rows[0]
    for r in rows[1:]:
        print(
            f"\n{r['model']} / {base['model']}: GN iteration "
            f"{r['iteration:gauss-newton'] / base['iteration:gauss-newton']:.2f}x, exact "
            f"{r['iteration:exact'] / base['iteration:exact']:.2f}x",
            end="",
        )
    print()
    if not args.solve:
        return
    print("\nWhole Gauss–Newton solves from that state (warm; wall)\n")
    print("| model | status | iterations | solve (s) | full-step iterations | their median (ms) |")
    print("|" + "---|" * 6)
    solves = []
    for model in args.models:
        r = solve_cost(model, nx, ny)
        solves.append(r)
        print(
            f"| {model} | {r['status']} | {r['iterations']} | {r['time']:.2f} | "
            f"{r['full_steps']} | {r['full_ms']:.1f} |",
            flush=True,
        )
    for r in solves[1:]:
        b = solves[0]
        print(
            f"\n{r['model']} / {b['model']}: full-step iteration {r['full_ms'] / b['full_ms']:.2f}x, "
            f"solve {r['time'] / b['time']:.2f}x",
            end="",
        )
    print()


if __name__ == "__main__":
    main()
