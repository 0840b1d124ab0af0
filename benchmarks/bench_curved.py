"""Curved rest shapes, end moments and the exact clamp: convergence and cost.

1. Pinched hemisphere (R = 1, a 0.3-arc hole at the pole whose edge is held, four
   alternating radial point loads F = 0.001 at the rim, kb = 0.05): radial displacement
   at a load against the finest mesh, both bending models.
2. Roll-up: a strip L = 1, W = 0.1 (ν = 0) clamped exactly at x = 0 (``Scene.strip``),
   end moment M = 2π D W / L ramped in 8 stages (``Model.ramp_moments``): the circle's
   radius against L/2π, its roundness and whether the end returns to the clamp.
3. Cantilever against the elastica (``bench_accuracy.elastica``, α = P L²/EI = 2): the
   exact clamp (``clamp="edge"``) against two fixed rows (``clamp="rows"``, the tangent
   held half a cell in) with the nominal length L.

Run: ``python benchmarks/bench_curved.py``; writes ``benchmarks/results/curved.md`` and
``benchmarks/results/curved.json``.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

import shelljax as sj

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from bench_accuracy import elastica  # noqa: E402


def pinched_hemisphere(h: float, bending: str = "midedge"):
    """(scene, node of the first inward load): the pinched hemisphere of the docstring
    (``tests/test_restshape.py`` uses it too)."""
    sc = sj.Scene.spherical_cap(h, hole=0.3, bending=bending).with_material(kb=0.05)
    v = sc.sheet.vertices
    r = np.linalg.norm(v, axis=1)
    sc = sc.fix(np.flatnonzero(np.abs(r - 0.3) < 1e-9))
    rim = np.flatnonzero(np.abs(r - np.pi / 2) < 1e-9)
    for k, t in enumerate((0.0, np.pi / 2, np.pi, 1.5 * np.pi)):
        d = np.array([np.cos(t), np.sin(t), 0.0])
        i = rim[np.argmin(np.linalg.norm(v[rim] - np.pi / 2 * d[:2], axis=1))]
        sc = sc.force([i], 0.001 * (-1) ** (k + 1) * d)  # in at 0° and 180°, out at 90°, 270°
    return sc, sc.loads[0].nodes[0]


def hemisphere(h: float, bending: str) -> dict:
    sc, i = pinched_hemisphere(h, bending)
    X = sc.rest_positions
    t0 = time.perf_counter()
    res = sc.compile().solve(X, check=False, gtol=1e-6)
    return {
        "h": h,
        "bending": bending,
        "nodes": sc.sheet.n_nodes,
        "u_in": float(-(res.x[i] - X[i])[0]),
        "iterations": res.iterations,
        "status": str(res.status),
        "time": time.perf_counter() - t0,
    }


def roll(nx: int, bending: str, clamp: str = "edge") -> dict:
    L, W = 1.0, 0.1
    s = (
        sj.Scene.strip(L, W, nx, 2, clamp=clamp)
        .with_bending(bending)
        .with_material(lam=0.0)
        .without_self_contact()
    )
    v = s.sheet.vertices
    end = np.flatnonzero(np.isclose(v[:, 0], L))
    D = 6 * s.material.kb
    s = s.moment(end, (0, -1, 0), 2 * np.pi * D * W / L)
    t0 = time.perf_counter()
    res, _ = s.compile().ramp_moments(steps=8, check=False)
    wall = time.perf_counter() - t0
    P = res.x[v[:, 0] >= 0][:, [0, 2]]
    A = np.column_stack([2 * P, np.ones(len(P))])
    c = np.linalg.lstsq(A, (P**2).sum(1), rcond=None)[0]
    radius = float(np.sqrt(c[2] + c[0] ** 2 + c[1] ** 2))
    return {
        "nx": nx,
        "bending": bending,
        "radius_error": radius * 2 * np.pi / L - 1,
        "roundness": float(np.linalg.norm(P - c[:2], axis=1).std() / radius),
        "end_gap": float(np.linalg.norm(res.x[end][:, [0, 2]], axis=1).max()),
        "iterations": res.iterations,
        "status": str(res.status),
        "time": wall,
    }


def cantilever(nx: int, clamp: str, alpha: float = 2.0) -> dict:
    L, W = 1.0, 0.1
    s = sj.Scene.strip(L, W, nx, 2, clamp=clamp).with_bending("midedge").without_self_contact()
    v = s.sheet.vertices
    tip = np.flatnonzero(np.isclose(v[:, 0], L))
    D, _ = sj.elements.midedge.rigidity(s.material.kb, s.material.lam, s.material.mu)
    x = s.initial_state()
    for a in np.linspace(0, alpha, 4)[1:]:
        sc = s.force(tip, (0.0, 0.0, -a * D * W / L**2 / len(tip)))
        res = sc.compile().solve(x, max_step=0.05, check=False)
        x = res.x
    ref = elastica(alpha)[1]
    dw = -x[tip, 2].mean() / L
    return {"nx": nx, "clamp": clamp, "deflection": dw, "ref": ref, "error": dw / ref - 1}


def main() -> None:
    out = {"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores"}
    out["load"] = open("/proc/loadavg").read().split()[:3]
    out["date"] = time.strftime("%Y-%m-%d")
    out["hemisphere"] = [
        hemisphere(h, b) for b in ("midedge", "hinge") for h in (0.4, 0.2, 0.1, 0.05)
    ]
    out["roll"] = [roll(n, b) for b in ("midedge", "hinge") for n in (10, 20, 40)]
    out["cantilever"] = [cantilever(n, c) for c in ("edge", "rows") for n in (10, 20, 40)]
    out["load_after"] = open("/proc/loadavg").read().split()[:3]
    res = HERE / "results"
    res.mkdir(exist_ok=True)
    (res / "curved.json").write_text(json.dumps(out, indent=1))
    lines = [f"# Curved rest shapes, moments, clamps ({out['date']}, load {out['load']})", ""]
    lines += ["| model | h | nodes | u (load in) | error vs finest | iterations | time (s) |"]
    lines += ["|---|---:|---:|---:|---:|---:|---:|"]
    for b in ("midedge", "hinge"):
        rows = [r for r in out["hemisphere"] if r["bending"] == b]
        ref = rows[-1]["u_in"]
        for r in rows:
            e = abs(r["u_in"] / ref - 1)
            lines.append(
                f"| {b} | {r['h']} | {r['nodes']} | {r['u_in']:.5g} | {e:.2%} | "
                f"{r['iterations']} | {r['time']:.1f} |"
            )
    lines += [
        "",
        "| model | nx | radius/(L/2π) - 1 | roundness | end gap | iterations | time (s) |",
    ]
    lines += ["|---|---:|---:|---:|---:|---:|---:|"]
    for r in out["roll"]:
        lines.append(
            f"| {r['bending']} | {r['nx']} | {r['radius_error']:+.4f} | {r['roundness']:.1e} | "
            f"{r['end_gap']:.4f} | {r['iterations']} | {r['time']:.1f} |"
        )
    lines += ["", "| clamp | nx | tip deflection / elastica - 1 |", "|---|---:|---:|"]
    for r in out["cantilever"]:
        lines.append(f"| {r['clamp']} | {r['nx']} | {r['error']:+.4f} |")
    (res / "curved.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
