"""Speed of the hot path: assembly breakdown, linear solvers, full Newton iterations,
scaling with mesh size, float32, element-kernel variants, optional terms, and the
Hessian treatments on the demo designs.

    python benchmarks/bench_speed.py            # full tables (~15-30 min on 2 cores)
    python benchmarks/bench_speed.py --quick    # 20x30 only, < 30 s after compiles

Prints markdown tables and writes them to ``benchmarks/results/speed[_quick].md``
(and the raw numbers to ``.json``). Times are medians over repeats; both wall-clock
and process CPU time are given, because the machine is shared: CPU time counts the
work done (all threads), wall time what a user waits for.
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import shelljax as sj
from shelljax import demos
from shelljax.assembly import Assembler, _element_egh, compile_count
from shelljax.linsolve import FactorizationError, Factorizer, available_backends

HERE = Path(__file__).resolve().parent
OUT = HERE / "results"
TABLES: list[str] = []
RAW: dict = {}


def emit(text: str = "") -> None:
    print(text, flush=True)
    TABLES.append(text)


def timed(f, repeats: int) -> tuple[float, float, float]:
    """(median wall, min wall, median CPU) in ms of ``f()`` after one warm-up call."""
    f()
    walls, cpus = [], []
    for _ in range(repeats):
        c, t = time.process_time(), time.perf_counter()
        f()
        walls.append(time.perf_counter() - t)
        cpus.append(time.process_time() - c)
    return 1e3 * float(np.median(walls)), 1e3 * float(np.min(walls)), 1e3 * float(np.median(cpus))


def fmt(t) -> str:
    return f"{t[0]:.1f} / {t[1]:.1f} / {t[2]:.1f}"


def machine() -> str:
    try:
        model = next(
            ln.split(":", 1)[1].strip()
            for ln in subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines()
            if ln.startswith("Model name")
        )
    except Exception:
        model = platform.processor()
    load = open("/proc/loadavg").read().split()[:3] if Path("/proc/loadavg").exists() else "?"
    return (
        f"{model}, {len(__import__('os').sched_getaffinity(0))} cores, "
        f"{datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC, load average {' '.join(load)}; "
        f"Python {platform.python_version()}, jax {jax.__version__}, "
        f"linear solvers {available_backends()}"
    )


def rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


# ------------------------------------------------------------------ pieces
def element_only(asm: Assembler, mode: str):
    """Jitted element derivatives of every set (no scatter), for the breakdown."""
    sets = [p for p in asm._padded if not p.es.linear]

    @jax.jit
    def f(x, arrays):
        out = []
        for p, (idx, params, _) in zip(sets, arrays, strict=True):
            fn = lambda xl, pp, p=p: _element_egh(  # noqa: E731
                p.es.energy, p.es.residual, mode, xl, pp, p.es.translation_invariant
            )
            out.append(jax.vmap(fn)(x[idx], params))
        return out

    arrays = [(p.idx, p.params, p.mask) for p in sets]
    return lambda xp: jax.block_until_ready(f(xp, arrays))


def kernels_only(asm: Assembler, mode: str):
    k = asm._kernels[2]
    return lambda xp: jax.block_until_ready(
        k(
            xp,
            asm._arrays,
            asm._slot_arrays,
            asm._full_of_upper_j,
            nnz_up_cap=asm.nnz_upper_cap,
            mode=mode,
        )
    )


def newton_iterations(asm, x0, hessian, n, solver="auto"):
    """Median wall and CPU ms per iteration of ``n`` Newton iterations from x0."""
    c = time.process_time()
    r = sj.newton.newton(asm, x0, hessian=hessian, max_iter=n, max_step=0.1, linear_solver=solver)
    cpu = time.process_time() - c
    t = np.diff([0.0] + [h["time"] for h in r.history])
    return 1e3 * float(np.median(t)), 1e3 * cpu / max(r.iterations, 1), r.iterations


def bench_size(nx, ny, repeats, solvers):
    t = time.perf_counter()
    scene = sj.Scene.rectangle(nx=nx, ny=ny).without_self_contact()
    sets = scene.element_sets()
    t_sets = time.perf_counter() - t
    n = scene.sheet.n_nodes
    t = time.perf_counter()
    asm = Assembler(n, sets)
    t_pattern = time.perf_counter() - t
    rng = np.random.default_rng(0)
    x = scene.initial_state() + 1e-3 * rng.normal(size=(n, 3))
    xp = asm._pad_x(x)
    row = {"grid": f"{nx}x{ny}", "triangles": len(sets[0]), "hinges": len(sets[1]), "dofs": 3 * n}
    row["nnz"] = asm.nnz
    row["element_sets_s"], row["pattern_s"] = t_sets, t_pattern
    for mode in ("gauss-newton", "exact"):
        t = time.perf_counter()
        asm.evaluate(x, mode)
        row[f"compile_{mode}_s"] = time.perf_counter() - t
    t = time.perf_counter()
    asm.energy(x)
    row["compile_energy_s"] = time.perf_counter() - t
    row["energy"] = timed(lambda: asm.energy(x), repeats)
    row["gradient"] = timed(lambda: asm.energy_gradient(x), repeats)
    for mode in ("gauss-newton", "exact"):
        el = element_only(asm, mode)
        fu = kernels_only(asm, mode)
        row[f"{mode}:elements"] = timed(lambda el=el: el(xp), repeats)
        row[f"{mode}:kernel"] = timed(lambda fu=fu: fu(xp), repeats)
        row[f"{mode}:evaluate"] = timed(lambda mode=mode: asm.evaluate(x, mode), repeats)
    _, _, H = asm.evaluate(x, "gauss-newton")
    shift = 1e-9 * float(H.diagonal().mean())
    b = np.random.default_rng(1).normal(size=3 * n)
    for s in solvers:
        # a Cholesky of the free sheet's GN matrix can meet a zero pivot at 1e-9 (seen
        # with PARDISO at 240x360): grow the shift as newton does and record the one used
        sh = shift
        while True:
            fac = Factorizer(s, spd=True)
            try:
                t = time.perf_counter()
                solve = fac(H, sh)  # first: includes the symbolic analysis for PARDISO
                break
            except FactorizationError:
                if sh > 1e3 * shift:
                    raise
                sh *= 10.0
        row[f"{s}:first_factor"] = 1e3 * (time.perf_counter() - t)
        row[f"{s}:shift"] = sh / shift * 1e-9
        row[f"{s}:factor"] = timed(lambda fac=fac, sh=sh: fac(H, sh), max(2, repeats // 2))
        solve = fac(H, sh)
        row[f"{s}:solve"] = timed(lambda solve=solve: solve(b), repeats)
    x0 = scene.initial_state()
    for hess in ("gauss-newton", "exact"):
        w, c, it = newton_iterations(asm, x0, hess, max(3, min(repeats, 8)))
        row[f"iteration:{hess}"] = (w, c)
    row["maxrss_mb"] = rss_mb()
    return row


def size_tables(rows, solvers):
    emit("### Setup and first compile (s)")
    emit()
    emit(
        "| grid | triangles | hinges | DOFs | nnz(H) | element sets | pattern | first GN evaluate "
        "(compile) | first exact evaluate | first energy |"
    )
    emit("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        emit(
            f"| {r['grid']} | {r['triangles']} | {r['hinges']} | {r['dofs']} | {r['nnz']} | "
            f"{r['element_sets_s']:.2f} | {r['pattern_s']:.2f} | {r['compile_gauss-newton_s']:.2f} | "
            f"{r['compile_exact_s']:.2f} | {r['compile_energy_s']:.2f} |"
        )
    emit()
    emit("### Assembly breakdown (ms: median wall / min wall / median CPU)")
    emit()
    emit(
        "`elements` = jitted vmapped element derivatives alone; `kernel` = the element sets' "
        "kernels in turn (elements + gradient/Hessian scatter); `evaluate` = the public call (kernel + host "
        "copy + CSR matrix + elimination)."
    )
    emit()
    emit("| grid | energy | energy+gradient | mode | elements | kernel | evaluate |")
    emit("|---|---|---|---|---|---|---|")
    for r in rows:
        for mode in ("gauss-newton", "exact"):
            emit(
                f"| {r['grid']} | {fmt(r['energy'])} | {fmt(r['gradient'])} | {mode} | "
                f"{fmt(r[f'{mode}:elements'])} | {fmt(r[f'{mode}:kernel'])} | "
                f"{fmt(r[f'{mode}:evaluate'])} |"
            )
    emit()
    emit("### Linear solves of H_GN + τI (ms: median wall / min wall / median CPU)")
    emit()
    emit(
        "| grid | backend | first factorisation (with analysis) | factorisation | solve | "
        "τ / mean diag |"
    )
    emit("|---|---|---|---|---|---|")
    for r in rows:
        for s in solvers:
            if f"{s}:factor" in r:
                emit(
                    f"| {r['grid']} | {s} | {r[f'{s}:first_factor']:.1f} | "
                    f"{fmt(r[f'{s}:factor'])} | {fmt(r[f'{s}:solve'])} | "
                    f"{r.get(f'{s}:shift', 1e-9):.0e} |"
                )
    emit()
    emit("### One full Newton iteration (evaluate, factorise, solve, line search; default solver)")
    emit()
    emit(
        "| grid | triangles | GN iteration ms (wall / CPU) | exact iteration ms (wall / CPU) | GN iterations/s (wall) | peak RSS MB |"
    )
    emit("|---|---|---|---|---|---|")
    for r in rows:
        g, e = r["iteration:gauss-newton"], r["iteration:exact"]
        emit(
            f"| {r['grid']} | {r['triangles']} | {g[0]:.1f} / {g[1]:.1f} | {e[0]:.1f} / {e[1]:.1f} | "
            f"{1e3 / g[0]:.1f} | {r['maxrss_mb']:.0f} |"
        )
    if len(rows) >= 2:
        m = np.log([r["triangles"] for r in rows])
        emit()
        for key, label in (
            ("iteration:gauss-newton", "GN iteration (CPU)"),
            ("iteration:exact", "exact iteration (CPU)"),
        ):
            t = np.log([r[key][1] for r in rows])
            emit(f"- fitted exponent of {label} time vs triangles: {np.polyfit(m, t, 1)[0]:.2f}")
        for key, label in (
            ("gauss-newton:evaluate", "GN assembly (CPU)"),
            ("exact:evaluate", "exact assembly (CPU)"),
        ):
            t = np.log([r[key][2] for r in rows])
            emit(f"- fitted exponent of {label} time vs triangles: {np.polyfit(m, t, 1)[0]:.2f}")
        s0 = available_backends()[0]
        t = np.log([r[f"{s0}:factor"][2] for r in rows])
        emit(
            f"- fitted exponent of {s0} factorisation (CPU) vs triangles: {np.polyfit(m, t, 1)[0]:.2f}"
        )
    emit()


# ------------------------------------------------------------------ float32
def bench_float32(nx, ny, repeats):
    scene = sj.Scene.rectangle(nx=nx, ny=ny).without_self_contact()
    sets = scene.element_sets()
    n = scene.sheet.n_nodes
    x = scene.initial_state() + 1e-3 * np.random.default_rng(0).normal(size=(n, 3))
    emit(
        f"### float64 vs float32 kernels ({nx}x{ny}; ms median wall / min / CPU; relative error vs float64)"
    )
    emit()
    emit(
        "| mode | float64 evaluate | float32 evaluate | rel. error E | rel. error g | rel. error H |"
    )
    emit("|---|---|---|---|---|---|")
    a64, a32 = Assembler(n, sets), Assembler(n, sets, dtype=np.float32)
    for mode in ("gauss-newton", "exact"):
        e0, g0, H0 = a64.evaluate(x, mode)
        e1, g1, H1 = a32.evaluate(x, mode)
        t64 = timed(lambda mode=mode: a64.evaluate(x, mode), repeats)
        t32 = timed(lambda mode=mode: a32.evaluate(x, mode), repeats)
        emit(
            f"| {mode} | {fmt(t64)} | {fmt(t32)} | {abs(e1 - e0) / abs(e0):.1e} | "
            f"{np.abs(g1 - g0).max() / np.abs(g0).max():.1e} | "
            f"{abs(H1 - H0).max() / abs(H0).max():.1e} |"
        )
    r64 = sj.newton.newton(a64, scene.initial_state(), max_step=0.1, max_iter=200)
    r32 = sj.newton.newton(a32, scene.initial_state(), max_step=0.1, max_iter=200, gtol=1e-5)
    emit()
    emit(
        f"- Newton, flat start, hybrid: float64 {r64.status} in {r64.iterations} iterations, "
        f"|g| {r64.grad_norm:.1e}; float32 kernels {r32.status} in {r32.iterations} "
        f"iterations, |g| {r32.grad_norm:.1e} (gtol 1e-5: the float32 gradient's round-off floor)"
    )
    emit()


# ------------------------------------------------------------------ kernel variants
def _kernel_variants(E, R, k):
    def gn(a, b):
        J = jax.jacfwd(R)(a, b).reshape(-1, 3 * k)
        return 2 * J.T @ J

    return {
        "grad": jax.vmap(jax.grad(E)),
        "hess": jax.vmap(jax.hessian(E)),
        "jf": jax.vmap(jax.jacfwd(jax.grad(E))),
        "jr": jax.vmap(jax.jacrev(jax.grad(E))),
        "gn": jax.vmap(gn),
        "proj": jax.vmap(lambda a, b: _element_egh(E, R, "project", a, b)[2]),
    }


def bench_kernels(nx, ny, repeats):
    sys.path.insert(0, str(HERE.parent / "tests"))
    import oracles as o

    scene = sj.Scene.rectangle(nx=nx, ny=ny).without_self_contact()
    sets = scene.element_sets()
    x = jnp.asarray(
        scene.initial_state()
        + 1e-3 * np.random.default_rng(0).normal(size=(scene.sheet.n_nodes, 3))
    )
    emit(f"### Element Hessian kernels ({nx}x{ny}, ms median wall / min / CPU)")
    emit()
    emit(
        "| set | elements | gradient | jax.hessian | jacfwd(grad) | jacrev(grad) | GN 2JᵀJ (jacfwd r) | per-element PSD projection | NumPy oracle, per-element loop (extrapolated) |"
    )
    emit("|---|---|---|---|---|---|---|---|---|")
    P = scene.default_params()
    rest = np.asarray(P["rest"])
    for es in sets[:2]:
        xl = x[es.idx]
        p = es.params
        E, R = es.energy, es.residual
        k = es.width
        variants = _kernel_variants(E, R, k)
        res = {}
        for key, f in variants.items():
            jf = jax.jit(f)
            res[key] = timed(
                lambda jf=jf, xl=xl, p=p: jax.block_until_ready(jf(xl, p)),
                repeats if key != "proj" else 2,
            )
        # the hand-derived NumPy oracle of the tests, one element at a time
        m = min(200, len(es))
        xs = np.asarray(xl[:m])
        if es.name == "membrane":
            rs = rest[es.idx[:m]]

            def f(xs=xs, rs=rs, m=m):
                return [o.membrane_hessian(xs[i], rs[i], P["lam"], P["mu"]) for i in range(m)]
        else:
            w = np.asarray(p["weight"][:m])

            def f(xs=xs, w=w, m=m):
                return [o.hinge_hessian(xs[i], w[i]) for i in range(m)]

        t = timed(f, 2)
        scale = len(es) / m
        emit(
            f"| {es.name} | {len(es)} | {fmt(res['grad'])} | {fmt(res['hess'])} | {fmt(res['jf'])} | "
            f"{fmt(res['jr'])} | {fmt(res['gn'])} | {fmt(res['proj'])} | {t[0] * scale:.0f} |"
        )
    emit()


# ------------------------------------------------------------------ optional terms
def bench_terms(nx, ny, repeats):
    base = sj.Scene.rectangle(nx=nx, ny=ny).without_self_contact()
    variants = {"membrane + hinge": base}
    s = base
    for y in (0.4, 1.5, 2.6):
        s = s.add_pin(sj.Handle((0.08, y), size=0.05), sj.Handle((2.02, y), size=0.05))
    variants["+ 3 pins"] = s
    variants["+ gravity"] = base.with_gravity(True)
    d = base
    for i in range(10):
        d = d.drag(i * 7, (0.1 * i, 0.2, 0.3))
    variants["+ 10 node drags"] = d
    variants["+ loads on 10 nodes"] = base.force(list(range(0, 70, 7)), (0.0, 0.0, -0.1))
    emit(f"### Cost of each optional term ({nx}x{ny}; GN evaluate, ms median wall / min / CPU)")
    emit()
    emit("| scene | element sets | GN evaluate | energy | first evaluate (compile) s |")
    emit("|---|---|---|---|---|")
    for name, sc in variants.items():
        asm = sc.assembler
        x = sc.initial_state()
        c0 = compile_count()
        t = time.perf_counter()
        asm.evaluate(x, "gauss-newton")
        tc = time.perf_counter() - t
        emit(
            f"| {name} | {', '.join(s.name for s in asm.sets)} | "
            f"{fmt(timed(lambda asm=asm, x=x: asm.evaluate(x, 'gauss-newton'), repeats))} | "
            f"{fmt(timed(lambda asm=asm, x=x: asm.energy(x), repeats))} | "
            f"{tc:.2f} ({compile_count() - c0} traces) |"
        )
    emit()


# ------------------------------------------------------------------ Hessian treatments
def bench_treatments(names, modes):
    emit(
        "### Hessian treatments from the flat start (the design's max_step and max_iter, "
        "else 300; default solver)"
    )
    emit()
    emit(
        "| design | DOFs | treatment | status | iterations | energy | final max|g| | wall s | CPU s |"
    )
    emit("|---|---|---|---|---|---|---|---|---|")
    for name in names:
        scene, opts = demos.DEMOS[name]()
        scene = scene.without_self_contact()  # the thesis' model, as recorded
        opts = {"max_iter": 300, **{k: v for k, v in opts.items() if k in ("max_step", "max_iter")}}
        asm = scene.assembler
        x0 = scene.initial_state()
        for m in ("gauss-newton", "exact"):
            asm.evaluate(x0, m)  # compile outside the timing
        asm.energy(x0)
        for mode in modes:
            c, t = time.process_time(), time.perf_counter()
            r = sj.solve(scene, hessian=mode, **opts)
            w, cp = time.perf_counter() - t, time.process_time() - c
            emit(
                f"| {name} | {3 * scene.sheet.n_nodes} | {mode} | {r.status} | {r.iterations} | "
                f"{r.energy:.8g} | {r.grad_norm:.1e} | {w:.2f} | {cp:.2f} |"
            )
    emit()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="20x30 only, few repeats (< 30 s)")
    ap.add_argument("--max-grid", type=int, default=240, help="largest nx (ny = 1.5 nx)")
    args = ap.parse_args(argv)
    solvers = available_backends()
    emit(f"Machine: {machine()}")
    emit()
    if args.quick:
        rows = [bench_size(20, 30, 3, solvers)]
        size_tables(rows, solvers)
    else:
        grids = [(nx, nx * 3 // 2) for nx in (20, 60, 120, 240) if nx <= args.max_grid]
        rows = []
        for nx, ny in grids:
            print(f"... {nx}x{ny}", flush=True)
            try:
                rows.append(bench_size(nx, ny, 9 if nx <= 60 else 5, solvers))
            except (FactorizationError, MemoryError) as e:  # the size that says stop
                emit(f"{nx}x{ny}: stopped: {type(e).__name__}: {e}")
                emit()
                break
        size_tables(rows, solvers)
        bench_float32(60, 90, 7)
        bench_kernels(60, 90, 7)
        bench_terms(60, 90, 7)
        bench_treatments(["tube"], ("hybrid", "gauss-newton", "exact", "project"))
        # the per-element projection is ~30x slower per iteration: not run on the rest
        bench_treatments(
            [n for n in ("animal", "boat", "crown") if n in demos.DEMOS],
            ("hybrid", "gauss-newton", "exact"),
        )
    RAW["rows"] = rows
    OUT.mkdir(exist_ok=True)
    stem = "speed_quick" if args.quick else "speed"
    (OUT / f"{stem}.md").write_text("\n".join(TABLES) + "\n")
    (OUT / f"{stem}.json").write_text(json.dumps(RAW, indent=1, default=float))
    print(f"wrote {OUT / stem}.md")


if __name__ == "__main__":
    main()
