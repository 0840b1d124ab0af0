"""Accuracy of the bending and membrane models against analytic references.

References no fitting touched:

1. constant-curvature bending of a flat sheet (cylinder, sphere, saddle) against the
   Kirchhoff plate ``(D/2)((1-ν)|II|² + ν tr(II)²)``: ratios 1, 2(1+ν), 2(1-ν) in units
   of ``(D/2)κ²``, per mesh pattern and orientation, and convergence with mesh size;
2. pure bending: a strip rolled by an end rotation into a circular arc (up to a full
   circle), exact shape and energy ``(D/2)κ² A``;
3. the large-deflection cantilever under a dead tip load (the elastica, solved to 1e-10
   with ``scipy.integrate.solve_bvp``): tip deflection for ``P L²/EI`` = 0.5 … 10;
4. membrane: uniaxial stretch of a strip against the StVK closed form.

``D = 6 kb`` throughout (the mid-edge model's rigidity; the hinge's for a cylinder across
a grid axis of the regular pattern), ``ν = λ/(λ+2μ)``.

Run: ``python benchmarks/bench_accuracy.py [--quick]``; writes ``benchmarks/results/accuracy.md``
(tables) and ``benchmarks/results/accuracy_*.png``.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from scipy.integrate import solve_bvp

import shelljax as sj
from shelljax.elements import midedge

HERE = Path(__file__).resolve().parent
MODELS = ("hinge", "midedge")
PATTERNS = ("regular", "alternating", "equilateral")
KINDS = {"cylinder": 0.0, "sphere": 1.0, "saddle": -1.0}


def _rows(pattern: str, n: int, aspect: float = 1.0) -> int:
    """Rows for ``n`` columns on a sheet of height/width ``aspect`` (near-equilateral)."""
    return max(1, round(n * aspect / (0.8660254 if pattern == "equilateral" else 1.0)))


def bending_set(scene):
    (es,) = [e for e in scene.element_sets() if e.name in ("hinge", "midedge")]
    return es


_JIT: dict = {}


def element_energies(scene, x, es=None) -> np.ndarray:
    """(m,) bending energy per triangle (a hinge's energy split half to each side)."""
    es = es or bending_set(scene)
    f = _JIT.setdefault(es.energy, jax.jit(jax.vmap(es.energy)))
    E = np.asarray(f(jnp.asarray(x)[es.idx], es.params))
    if es.name == "midedge":
        return E
    et = scene.sheet.edge_triangles[scene.sheet.hinge_edges]
    return np.bincount(et.ravel(), np.repeat(E / 2, 2), scene.sheet.n_triangles)


# ---------------------------------------------------------------------------- 1. patches
def curvature_ratio(model, pattern, n, phi, nu_lam=(0.5, 1.0), kappa=1e-3):
    """Energy density / ((D/2)κ²) of a sheet bent to constant-curvature fields.

    Returns {kind: (interior ratio, whole-sheet ratio)}. The interior is the centre half
    of the sheet (free of boundary effects); the whole sheet includes them.
    """
    lam, mu = nu_lam
    scene = (
        sj.Scene.rectangle(1.0, 1.0, n, _rows(pattern, n), pattern)
        .with_bending(model)
        .without_self_contact()
    )
    scene = scene.with_material(lam=lam, mu=mu)
    es = bending_set(scene)
    D = midedge.rigidity(scene.material.kb, lam, mu)[0]
    v = scene.sheet.vertices - 0.5
    c, s = np.cos(phi), np.sin(phi)
    xr, yr = c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1]
    a = scene.sheet.areas
    cen = scene.sheet.vertices[scene.sheet.triangles].mean(1) - 0.5
    inner = np.all(np.abs(cen) < 0.25, axis=1)
    unit = 0.5 * D * kappa**2
    out = {}
    for kind, sign in KINDS.items():
        x = np.column_stack([scene.sheet.vertices, 0.5 * kappa * (xr**2 + sign * yr**2)])
        Et = element_energies(scene, x, es)
        out[kind] = (Et[inner].sum() / a[inner].sum() / unit, Et.sum() / a.sum() / unit)
    return out


def continuum_ratio(kind, nu):
    return {"cylinder": 1.0, "sphere": 2 * (1 + nu), "saddle": 2 * (1 - nu)}[kind]


def run_patches(quick):
    lam, mu = 0.5, 1.0  # ν = 0.2 separates sphere from saddle
    nu = lam / (lam + 2 * mu)
    phis = (0.0, np.pi / 8, np.pi / 4, np.pi / 2)
    rows = []
    for model in MODELS:
        for pattern in PATTERNS:
            for phi in phis:
                res = curvature_ratio(model, pattern, 12, phi, (lam, mu))
                r = {k: v[0] for k, v in res.items()}
                rows.append({"model": model, "pattern": pattern, "phi": phi, **r})
    ns = (4, 8, 16) if quick else (4, 8, 16, 32)
    conv = []
    for model in MODELS:
        for pattern in PATTERNS:
            for n in ns:
                res = curvature_ratio(model, pattern, n, np.pi / 8, (lam, mu))
                for kind in KINDS:
                    whole = res[kind][1]
                    conv.append(
                        {
                            "model": model,
                            "pattern": pattern,
                            "n": n,
                            "h": 1.0 / n,
                            "kind": kind,
                            "ratio": whole,
                            "error": abs(whole / continuum_ratio(kind, nu) - 1),
                        }
                    )
    return {"nu": nu, "orient": rows, "conv": conv}


# ---------------------------------------------------------------------------- 2. arc
def arc_points(s, y, kappa):
    """Points of the arc of curvature κ at arc length s (rolling about the y axis)."""
    if kappa == 0:
        return np.column_stack([s, y, np.zeros_like(s)])
    return np.column_stack([np.sin(kappa * s) / kappa, y, (1 - np.cos(kappa * s)) / kappa])


def run_arc(model, pattern, n, turns=(0.125, 0.25, 0.5, 1.0), steps=4):
    """Strip L=1, W=0.1 rolled by end rotation 2π·turn; both end pairs of node rows held
    on the arc. Returns per turn: energy error, shape error / L, Newton iterations."""
    L, W = 1.0, 0.1
    ny = 2
    scene = sj.Scene.rectangle(L, W, n, ny, pattern).with_bending(model).without_self_contact()
    v = scene.sheet.vertices
    h = L / n
    ends = np.where((v[:, 0] < 1.5 * h) | (v[:, 0] > L - 1.5 * h))[0]
    D = midedge.rigidity(scene.material.kb, scene.material.lam, scene.material.mu)[0]
    x = np.column_stack([v, np.zeros(len(v))])
    out = []
    k_prev = 0.0
    for turn in turns:
        kappa = 2 * np.pi * turn / L
        t0 = time.perf_counter()
        iters = 0
        res = None
        for k in np.linspace(k_prev, kappa, steps + 1)[1:]:
            sc = scene.fix(ends, arc_points(v[ends, 0], v[ends, 1], k))
            x = x.copy()
            x[ends] = arc_points(v[ends, 0], v[ends, 1], k)
            res = sj.solve(sc, x, max_step=0.05)
            x = res.x
            iters += res.iterations
        k_prev = kappa
        Eb = sum(val for name, val in sc.assembler.energy_terms(x).items() if name != "membrane")
        E_ref = 0.5 * D * kappa**2 * L * W
        centre = np.array([0.0, 0.0, 1.0 / kappa])
        r = np.linalg.norm((x - centre)[:, [0, 2]], axis=1)
        out.append(
            {
                "model": model,
                "pattern": pattern,
                "n": n,
                "turn": turn,
                "energy_ratio": Eb / E_ref,
                "shape_error": float(np.abs(r - 1 / kappa).max() / L),
                "iterations": iters,
                "converged": bool(res.converged),
                "time": time.perf_counter() - t0,
            }
        )
    return out


# ---------------------------------------------------------------------------- 3. elastica
def elastica(alpha):
    """Tip (horizontal shortening, deflection)/L of the clamped elastica with a dead tip
    load, α = P L²/EI: θ'' = -α cos θ, θ(0) = 0, θ'(1) = 0 (s = arc length / L)."""
    s = np.linspace(0, 1, 401)

    def f(s, y):
        th, m, xx, zz = y
        return np.vstack([m, -alpha * np.cos(th), np.cos(th), np.sin(th)])

    def bc(ya, yb):
        return np.array([ya[0], yb[1], ya[2], ya[3]])

    guess = np.zeros((4, len(s)))
    guess[0] = 0.5 * np.pi * (1 - np.exp(-alpha / 3)) * s
    guess[2] = s
    sol = solve_bvp(f, bc, s, guess, tol=1e-10, max_nodes=200000)
    if not sol.success:
        raise RuntimeError(f"elastica BVP failed for alpha={alpha}: {sol.message}")
    xe, ze = sol.y[2, -1], sol.y[3, -1]
    return 1 - xe, ze


def run_cantilever(model, pattern, n, alphas=(0.5, 1, 2, 5, 10)):
    """Strip L=1, W=0.1, two node rows at x=0 clamped; dead load P on the tip nodes.

    The clamped first cell ends the beam's tangent at its mid-line, so the free length is
    ``L - h/2``; α = P L_free²/EI with EI = D·W.
    """
    L, W = 1.0, 0.1
    scene = sj.Scene.rectangle(L, W, n, 2, pattern).with_bending(model).without_self_contact()
    v = scene.sheet.vertices
    h = L / n
    clamp = np.where(v[:, 0] < 1.5 * h)[0]
    tip = np.where(v[:, 0] > L - 1e-9)[0]
    D = midedge.rigidity(scene.material.kb, scene.material.lam, scene.material.mu)[0]
    EI = D * W
    Lf = L - h / 2
    x = np.column_stack([v, np.zeros(len(v))])
    out = []
    a_prev = 0.0
    for alpha in alphas:
        t0 = time.perf_counter()
        iters = 0
        for a in np.linspace(a_prev, alpha, 4)[1:]:
            P = a * EI / Lf**2
            sc = scene.fix(clamp).force(tip, (0.0, 0.0, -P / len(tip)))
            res = sj.solve(sc, x, max_step=0.05)
            x = res.x
            iters += res.iterations
        a_prev = alpha
        du_ref, dw_ref = elastica(alpha)
        dw = -x[tip, 2].mean() / Lf
        du = (L - x[tip, 0].mean()) / Lf
        out.append(
            {
                "model": model,
                "pattern": pattern,
                "n": n,
                "alpha": alpha,
                "deflection": dw,
                "deflection_ref": dw_ref,
                "shortening": du,
                "shortening_ref": du_ref,
                "error": abs(dw / dw_ref - 1),
                "iterations": iters,
                "converged": bool(res.converged),
                "time": time.perf_counter() - t0,
            }
        )
    return out


# ---------------------------------------------------------------------------- 4. membrane
def stvk_uniaxial(s, lam, mu):
    """(lateral stretch, energy density, nominal stress P_xx) for stretch s along x."""
    Exx = 0.5 * (s * s - 1)
    Eyy = -lam * Exx / (lam + 2 * mu)
    t = np.sqrt(1 + 2 * Eyy)
    W = 0.5 * lam * (Exx + Eyy) ** 2 + mu * (Exx**2 + Eyy**2)
    Sxx = lam * (Exx + Eyy) + 2 * mu * Exx
    return t, W, s * Sxx


def run_membrane(pattern, n, stretches=(1.01, 1.1, 1.5, 2.0), lam=300.0, mu=750.0):
    """Strip L=1, W=0.2 with ends held at the uniaxial solution; free interior nodes.

    Interior nodes start at the rest state stretched along x only, so Newton must find
    the lateral contraction. Reports energy and end-reaction errors.
    """
    L, W = 1.0, 0.2
    scene = (
        sj.Scene.rectangle(L, W, n, max(2, n // 5), pattern)
        .with_material(lam=lam, mu=mu)
        .without_self_contact()
    )
    v = scene.sheet.vertices
    ends = np.where((v[:, 0] < 1e-9) | (v[:, 0] > L - 1e-9))[0]
    right = np.where(v[:, 0] > L - 1e-9)[0]
    out = []
    for s in stretches:
        t, Wd, Pxx = stvk_uniaxial(s, lam, mu)
        exact = np.column_stack([s * v[:, 0], t * (v[:, 1] - W / 2) + W / 2, np.zeros(len(v))])
        sc = scene.fix(ends, exact[ends])
        x0 = np.column_stack([s * v[:, 0], v[:, 1], 1e-3 * np.sin(np.pi * v[:, 0])])
        res = sj.solve(sc, x0, hessian="exact")
        Em = sc.assembler.energy_terms(res.x)["membrane"]
        g = sj.gradient(sc, res.x)
        F = g[right, 0].sum()  # reaction = gradient at the held nodes
        out.append(
            {
                "pattern": pattern,
                "n": n,
                "stretch": s,
                "energy_error": abs(Em / (Wd * L * W) - 1),
                "force_error": abs(F / (Pxx * W) - 1),
                "shape_error": float(np.abs(res.x - exact).max()),
                "iterations": res.iterations,
                "converged": bool(res.converged),
            }
        )
    return out


# ---------------------------------------------------------------------------- report
def _md_table(rows, cols, fmt=None):
    fmt = fmt or {}
    head = "| " + " | ".join(cols) + " |\n|" + "---|" * len(cols) + "\n"
    body = ""
    for r in rows:
        cells = []
        for c in cols:
            val = r[c]
            cells.append(
                fmt[c](val) if c in fmt else (f"{val:.4g}" if isinstance(val, float) else str(val))
            )
        body += "| " + " | ".join(cells) + " |\n"
    return head + body


def plots(data, out: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    nu = data["patches"]["nu"]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), sharey=False)
    for ax, kind in zip(axes, KINDS, strict=True):
        for model, ls in (("hinge", "--"), ("midedge", "-")):
            for pattern, mk in zip(PATTERNS, "osd", strict=True):
                rr = [
                    r
                    for r in data["patches"]["orient"]
                    if r["model"] == model and r["pattern"] == pattern
                ]
                ax.plot(
                    [np.degrees(r["phi"]) for r in rr],
                    [r[kind] for r in rr],
                    ls,
                    marker=mk,
                    label=f"{model} {pattern}",
                )
        ax.axhline(continuum_ratio(kind, nu), color="k", lw=0.8)
        ax.set_title(f"{kind} (plate: {continuum_ratio(kind, nu):.2f})")
        ax.set_xlabel("bending direction (deg)")
    axes[0].set_ylabel("energy density / ((D/2)κ²)")
    axes[2].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "accuracy_patterns.png", dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for model, ls in (("hinge", "--"), ("midedge", "-")):
        for pattern, mk in zip(PATTERNS, "osd", strict=True):
            rr = [
                r
                for r in data["patches"]["conv"]
                if r["model"] == model and r["pattern"] == pattern and r["kind"] == "sphere"
            ]
            axes[0].loglog(
                [r["h"] for r in rr],
                [max(r["error"], 1e-16) for r in rr],
                ls,
                marker=mk,
                label=f"{model} {pattern}",
            )
            rr = [
                r
                for r in data["arc"]
                if r["model"] == model and r["pattern"] == pattern and r["turn"] == 0.5
            ]
            axes[1].loglog(
                [1 / r["n"] for r in rr],
                [max(abs(r["energy_ratio"] - 1), 1e-16) for r in rr],
                ls,
                marker=mk,
                label=f"{model} {pattern}",
            )
            rr = [
                r
                for r in data["cantilever"]
                if r["model"] == model and r["pattern"] == pattern and r["alpha"] == 10
            ]
            axes[2].loglog(
                [1 / r["n"] for r in rr],
                [max(r["error"], 1e-16) for r in rr],
                ls,
                marker=mk,
                label=f"{model} {pattern}",
            )
    axes[0].set_title("sphere patch, whole sheet: |ratio/2(1+ν) - 1|")
    axes[1].set_title("half-circle strip: |E/E_exact - 1|")
    axes[2].set_title("cantilever PL²/EI = 10: tip deflection error")
    for ax in axes:
        ax.set_xlabel("mesh size h / L")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "accuracy_convergence.png", dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5, 3.8))
    alphas = np.linspace(0.1, 10, 40)
    ax.plot(alphas, [elastica(a)[1] for a in alphas], "k-", label="elastica")
    nmax = max(r["n"] for r in data["cantilever"])
    for model, mk in (("hinge", "o"), ("midedge", "s")):
        for pattern in ("regular", "alternating"):
            rr = [
                r
                for r in data["cantilever"]
                if r["model"] == model and r["pattern"] == pattern and r["n"] == nmax
            ]
            ax.plot(
                [r["alpha"] for r in rr],
                [r["deflection"] for r in rr],
                mk,
                mfc="none",
                label=f"{model} {pattern} n={nmax}",
            )
    ax.set_xlabel("P L² / EI")
    ax.set_ylabel("tip deflection / L")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "accuracy_elastica.png", dpi=110)
    plt.close(fig)


def report(data) -> str:
    nu = data["patches"]["nu"]
    f3 = lambda v: f"{v:.3f}"
    deg = lambda v: f"{np.degrees(v):.1f}"
    e2 = lambda v: f"{v:.1e}"
    s = [f"Machine: {data['machine']}; date {data['date']}; jax {jax.__version__}.\n"]
    s.append(
        f"### Constant curvature (interior energy density / ((D/2)κ²), 12 cells across, ν = {nu:.2f}; "
        f"plate: cylinder 1, sphere {2 * (1 + nu):.2f}, saddle {2 * (1 - nu):.2f})\n"
    )
    s.append(
        _md_table(
            data["patches"]["orient"],
            ["model", "pattern", "phi", *KINDS],
            {"phi": deg, **{k: f3 for k in KINDS}},
        )
    )
    s.append(
        "\n### Convergence with mesh size (whole sheet incl. free boundaries, direction 22.5°): relative error\n"
    )
    conv = data["patches"]["conv"]
    rows = []
    for model in MODELS:
        for pattern in PATTERNS:
            for n in sorted({r["n"] for r in conv}):
                rr = {
                    r["kind"]: r["error"]
                    for r in conv
                    if r["model"] == model and r["pattern"] == pattern and r["n"] == n
                }
                rows.append({"model": model, "pattern": pattern, "cells": n, **rr})
    s.append(_md_table(rows, ["model", "pattern", "cells", *KINDS], {k: e2 for k in KINDS}))
    s.append(
        "\n### Pure bending: strip (L = 1, W = 0.1) rolled into an arc by end rotation (E_bend / ((D/2)κ² L W); shape = max |r - R| / L)\n"
    )
    s.append(
        _md_table(
            data["arc"],
            [
                "model",
                "pattern",
                "n",
                "turn",
                "energy_ratio",
                "shape_error",
                "iterations",
                "converged",
            ],
            {"energy_ratio": lambda v: f"{v:.4f}", "shape_error": e2},
        )
    )
    s.append(
        "\n### Cantilever elastica (L = 1, W = 0.1, dead tip load): tip deflection / L vs the elastica\n"
    )
    s.append(
        _md_table(
            data["cantilever"],
            [
                "model",
                "pattern",
                "n",
                "alpha",
                "deflection",
                "deflection_ref",
                "error",
                "iterations",
                "converged",
            ],
            {
                "deflection": lambda v: f"{v:.4f}",
                "deflection_ref": lambda v: f"{v:.4f}",
                "error": e2,
            },
        )
    )
    s.append("\n### Membrane: uniaxial stretch vs StVK closed form (λ = 300, μ = 750)\n")
    s.append(
        _md_table(
            data["membrane"],
            [
                "pattern",
                "n",
                "stretch",
                "energy_error",
                "force_error",
                "shape_error",
                "iterations",
                "converged",
            ],
            {"energy_error": e2, "force_error": e2, "shape_error": e2},
        )
    )
    return "".join(s)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer mesh sizes")
    ap.add_argument("--out", default=str(HERE / "results"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    data = {
        "machine": f"{platform.processor() or platform.machine()}, {platform.system()}, "
        f"{__import__('os').cpu_count()} cores",
        "date": time.strftime("%Y-%m-%d", time.gmtime()),
    }
    data["patches"] = run_patches(args.quick)
    print(f"patches done {time.perf_counter() - t0:.0f}s", flush=True)
    ns = (10, 20) if args.quick else (10, 20, 40)
    data["arc"] = [r for m in MODELS for p in PATTERNS for n in ns for r in run_arc(m, p, n)]
    print(f"arc done {time.perf_counter() - t0:.0f}s", flush=True)
    data["cantilever"] = [
        r
        for m in MODELS
        for p in ("regular", "alternating")
        for n in ns
        for r in run_cantilever(m, p, n)
    ]
    print(f"cantilever done {time.perf_counter() - t0:.0f}s", flush=True)
    data["membrane"] = [r for p in PATTERNS for r in run_membrane(p, 10)]
    text = report(data)
    print(text)
    (out / "accuracy.md").write_text(text)
    (out / "accuracy.json").write_text(json.dumps(data, indent=1, default=float))
    plots(data, out)
    print(f"total {time.perf_counter() - t0:.0f}s")


if __name__ == "__main__":
    main()
