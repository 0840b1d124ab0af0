"""Contact geometry cost: this package's NumPy/SciPy detection against the IPC Toolkit.

For realistic states (an A4 sheet folded onto itself at 20x30 and 60x90 cells, the
layers 1.5 d̂ apart; the packaged crown solved) it times, per call:

* ``pairs``: the active set (node–triangle and edge–edge pairs within 2 d̂), ours
  (cKDTree + exact distances) vs ``ipctk.Candidates.build`` (its default broad phase,
  candidates only, no distances);
* ``step``: the conservative step bound for a step pressing the upper layer down by
  d̂ (no impact) and by 3 d̂ (through the lower layer), ours (:func:`safe_step`) vs
  ``ipctk.compute_collision_free_stepsize`` (tight-inclusion CCD, same exclusions);
* ``intersect``: the self-intersection test, ours vs ``ipctk.has_intersections``;

with ``--designs`` (alone) every packaged design, three coarse tubes and the held-out
designs (:func:`shelljax.designs.held_out`) solved from the flat sheet without and with
self-contact (contact-free closing first, then contact;
Newton's ``definite`` on, and, for comparison, off), written to
``benchmarks/results/contact_designs.md``;
and, with ``--solves``, contact-on vs contact-off solves of a freely bending 20x30 sheet
and of the tube demo (nothing within d̂: the cost of having contact switched on); with
``--stack`` (alone: the geometry rows are skipped) the contact stress test of
tests/test_contact_stack.py at a larger size: a strip folded into ten creased layers
1.5 d̂ apart, the bottom held, the top pressed down (iterations, time, compiles, max
contact pairs, min gap, status, intersection-free).

Run: ``PYTHONPATH=. python benchmarks/bench_contact.py [--solves] [--stack] [--designs]``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

import shelljax as sj
from shelljax import contact_geometry as geo
from shelljax.elements.contact import ContactSolver

DHAT = 0.01


def folded(nx: int, ny: int, gap: float = 1.5 * DHAT):
    """A 2.1 x 3.0 sheet folded over y = 1.5 (U-turn of radius gap/2): (scene, x, upper)."""
    s = sj.Scene.rectangle(2.1, 3.0, nx, ny)
    v = s.sheet.vertices
    R = gap / 2
    y = v[:, 1]
    phi = np.clip((y - 1.5) / R, 0, np.pi)
    bend = y < 1.5 + np.pi * R
    x = np.column_stack(
        [
            v[:, 0],
            np.where(
                y <= 1.5, y, np.where(bend, 1.5 + R * np.sin(phi), 1.5 - (y - 1.5 - np.pi * R))
            ),
            np.where(y <= 1.5, 0.0, np.where(bend, R * (1 - np.cos(phi)), 2 * R)),
        ]
    )
    return s.with_self_contact(dhat=DHAT), x, y > 1.5 + np.pi * R


def best(f, n=5):
    """(min seconds over n calls, last result)."""
    t, out = np.inf, None
    for _ in range(n):
        t0 = time.perf_counter()
        out = f()
        t = min(t, time.perf_counter() - t0)
    return t, out


def ipctk_mesh(solver: ContactSolver, x: np.ndarray):
    import ipctk

    tri = solver.triangles.astype(np.int32)
    mesh = ipctk.CollisionMesh(
        np.asfortranarray(x), np.asfortranarray(solver.edges, np.int32), np.asfortranarray(tri)
    )
    # ipctk filters vertex pairs; ours are point–triangle and edge–edge pairs: each
    # excluded pair's vertex pairs are filtered (more than ours where they are not empty;
    # the folded sheets here have none)
    ex = solver.excluded
    mt, ne = len(tri), len(solver.edges)
    pairs = [(int(p), int(c)) for k in ex.point_triangle for p in [k // mt] for c in tri[k % mt]]
    e = solver.edges
    pairs += [(int(a), int(b)) for k in ex.edge_edge for a in e[k // ne] for b in e[k % ne]]
    mesh.can_collide = ipctk.make_sparse_filter(
        {(min(a, b), max(a, b)): False for a, b in pairs if a != b}, True
    )
    return mesh


def geometry_row(name: str, scene, x: np.ndarray, dx_list) -> list[str]:
    solver = ContactSolver(scene, scene.assembler)
    rows = []
    t_pairs, ((pt, _), (ee, _)) = best(lambda: solver._pairs(x, 2 * DHAT))
    rows.append(
        f"| {name} | pairs (2 d̂) | ours {1e3 * t_pairs:.1f} ms ({len(pt)} pt, {len(ee)} ee)"
    )
    steps = []
    for label, dx in dx_list:
        t, a = best(lambda dx=dx: solver.step_limit(x, dx), 3)
        steps.append((label, dx, t, a))
    t_int, free = best(lambda: geo.is_intersection_free(x, solver.triangles, backend="numpy"), 3)
    if geo.HAVE_IPCTK:
        import ipctk

        mesh = ipctk_mesh(solver, x)
        xf = np.asfortranarray(x)

        def cands():
            c = ipctk.Candidates()
            c.build(mesh, xf, 2 * DHAT)
            return c

        t_ip, c = best(cands)
        rows[-1] += (
            f" | ipctk {1e3 * t_ip:.1f} ms ({len(c.fv_candidates)} fv, "
            f"{len(c.ee_candidates)} ee candidates) |"
        )
        # the default max_iterations (1e7) did not finish in 5 minutes on the through step
        # (aligned grids meet degenerately); 1e4 keeps it to seconds
        ccd = ipctk.TightInclusionCCD(1e-6, 10_000, 0.8)
        for label, dx, t, a in steps:
            x1 = np.asfortranarray(x + dx)
            ti, ai = best(
                lambda x1=x1: ipctk.compute_collision_free_stepsize(mesh, xf, x1, 0.0, None, ccd),
                1,
            )
            rows.append(
                f"| {name} | step ({label}) | ours {1e3 * t:.1f} ms (α {a:.3g}) | "
                f"ipctk {1e3 * ti:.1f} ms (α {ai:.3g}) |"
            )
        ti, fi = best(lambda: not ipctk.has_intersections(mesh, xf), 3)
        rows.append(
            f"| {name} | intersection-free | ours {1e3 * t_int:.1f} ms ({free}) | "
            f"ipctk {1e3 * ti:.1f} ms ({fi}) |"
        )
    else:
        rows[-1] += " | (ipctk not installed) |"
        for label, _, t, a in steps:
            rows.append(f"| {name} | step ({label}) | ours {1e3 * t:.1f} ms (α {a:.3g}) | |")
        rows.append(f"| {name} | intersection-free | ours {1e3 * t_int:.1f} ms ({free}) | |")
    return rows


def solve_rows() -> list[str]:
    from shelljax.demos import tube

    rows = []
    s = sj.Scene.rectangle(2.1, 3.0, 20, 30)
    bent = s.fix([0, 20], [[0.0, 0.0, 0.0], [2.1, 0.0, 0.0]])
    v = s.sheet.vertices
    top = int(np.argmin((v[:, 0] - 1.05) ** 2 + (v[:, 1] - 3.0) ** 2))
    bent = bent.drag(top, (1.05, 1.5, 1.2))  # pulled up and over: bends, never touches
    cases = [("bending 20x30 sheet", bent, {"max_step": 0.1}), ("tube demo", *tube())]
    for name, sc, opts in cases:
        out = []
        for on in (False, True):
            # on: the scene's default self-contact (d̂ from the mesh); off: the thesis' model
            scene = sc if on else sc.without_self_contact()
            sj.solve(scene, **opts)  # warm the kernels
            t0 = time.perf_counter()
            r = sj.solve(scene, **opts)
            out.append((time.perf_counter() - t0, r))
        (t0_, r0), (t1, r1) = out
        pairs = max((h.get("contact_pairs", 0) for h in r1.history), default=0)
        rows.append(
            f"| {name} | off {t0_:.2f} s ({r0.iterations} it) | on {t1:.2f} s "
            f"({r1.iterations} it, max {pairs} pairs) | x{t1 / t0_:.2f} |"
        )
    return rows


def stack_rows(sizes=((4, 2), (8, 4)), max_iter: int = 25) -> list[str]:
    """Ten pressed folded layers (tests/test_contact_stack.py) per (nx, ny) cells a layer."""
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
    from test_contact_stack import pressed_stack

    rows = []
    for nx, ny in sizes:
        s, x0, layer = pressed_stack(10, nx, ny)
        sc = s.with_self_contact(dhat=2 * DHAT)
        tri = s.sheet.triangles
        bad = []
        cb = lambda i, x, rec, bad=bad, tri=tri: (
            bad.append(i) if len(geo.intersecting_triangle_pairs(x, tri)) else None
        )
        c0, t0 = sj.compile_count(), time.perf_counter()
        r = sj.solve(sc, x0, max_step=0.1, max_iter=max_iter, callback=cb)
        t = time.perf_counter() - t0
        (pt, d), (ee, ed) = ContactSolver(sc, sc.assembler)._pairs(r.x, 2 * sc.self_contact.dhat)
        gap = min(d.min(initial=np.inf), ed.min(initial=np.inf))
        pairs = max(h["contact_pairs"] for h in r.history)
        rows.append(
            f"| 10 layers of {nx}x{ny} ({s.sheet.n_nodes} nodes) | {r.iterations} | {t:.1f} s "
            f"({sj.compile_count() - c0} compiles) | {pairs} | {gap:.2e} | {r.status} "
            f"(grad {r.grad_norm:.2g}) | {len(bad)} of {r.iterations} |"
        )
        print(rows[-1], flush=True)
    return rows


def _timed(scene, opts, repeat: int = 3, **kw):
    """The fastest of ``repeat`` solves after one that compiles: (seconds, result). (On
    this shared 2-core machine single timings of one solve varied by up to 1.6x.)"""
    sj.solve(scene, **opts, **kw)
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        r = sj.solve(scene, **opts, **kw)
        best = min(best, time.perf_counter() - t0)
    return best, r


def design_rows() -> list[str]:
    """Designs from flat without and with self-contact (see the module docstring)."""
    from shelljax.demos import DEMOS, tube
    from shelljax.designs import held_out

    cases = [(n, *DEMOS[n]()) for n in ("tube", "crown", "boat", "animal")]
    coarse = ((8, 12, 6), (10, 14, 7), (8, 12, 12))
    cases += [(f"tube {a}x{b}, {p} pins", *tube(a, b, p)) for a, b, p in coarse]
    cases += [(f"{n} (held out)", s, o) for n, (s, o) in held_out().items()]
    rows = [
        "| design | contact-free | contact (free first) | ratio | contact, definite=False |",
        "|---|---|---|---|---|",
    ]

    def cell(t, r):
        phases = [sum(1 for h in r.history if h.get("phase") == k) for k in (0, 1)]
        its = f"{phases[0]} + {phases[1]}" if phases[1] else f"{r.iterations}"
        flags = ("free" if r.intersection_free else "INTERSECTING") + (
            ", stable" if r.stable else ", SADDLE"
        )
        return f"{its} it, {t:.2f} s, E {r.energy:.6f}, {r.status}, {flags}"

    for name, s, opts in cases:
        opts = {k: v for k, v in opts.items() if k != "x0"}
        t0, r0 = _timed(s.without_self_contact(), opts)
        sc = s if s.self_contact is not None else s.with_self_contact()  # (on by default)
        t1, r1 = _timed(sc, opts)
        t2, r2 = _timed(sc, opts, definite=False)
        rows.append(
            f"| {name} | {cell(t0, r0)} | {cell(t1, r1)} | x{t1 / t0:.2f} | {cell(t2, r2)} |"
        )
        print(rows[-1], flush=True)
    return rows


def main(argv: list[str]) -> None:
    load0 = open("/proc/loadavg").read().split()[:3]
    print(f"load {load0}, ipctk {geo.HAVE_IPCTK}")
    if "--designs" in argv:
        rows = design_rows()
        load = open("/proc/loadavg").read().split()[:3]
        out = Path(__file__).resolve().parent / "results" / "contact_designs.md"
        stamp = f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, load {load0} -> {load}"
        note = "times: the fastest of three solves after one that compiles"
        out.write_text("\n".join([stamp, "", note, "", *rows]) + "\n")
        print(f"load {load}; wrote {out}")
        return
    if "--stack" in argv:
        print(
            "| stack | iterations | time | max pairs | min gap | status | intersecting iterates |"
            "\n|---|---|---|---|---|---|---|"
        )
        stack_rows()
        print(f"load {open('/proc/loadavg').read().split()[:3]}")
        if "--solves" not in argv:
            return
    print("| state | operation | ours | ipctk |\n|---|---|---|---|")
    for nx, ny in ((20, 30), (60, 90)):
        scene, x, upper = folded(nx, ny)
        down = np.zeros_like(x)
        down[upper, 2] = -1.0
        dx = [("down d̂", DHAT * down), ("down 3 d̂, through", 3 * DHAT * down)]
        for r in geometry_row(f"folded {nx}x{ny}", scene, x, dx):
            print(r, flush=True)
    from shelljax.designs import design

    scene, opts = design("crown")
    res = sj.solve(scene, **opts)
    sc = scene.with_self_contact(dhat=DHAT)
    rng = np.random.default_rng(0)
    dx = [("random 0.02", 0.02 * rng.normal(size=res.x.shape))]
    for r in geometry_row("crown (solved)", sc, res.x, dx):
        print(r, flush=True)
    if "--solves" in argv:
        print("\n| solve | contact off | contact on | ratio |\n|---|---|---|---|")
        for r in solve_rows():
            print(r, flush=True)
    print(f"load {open('/proc/loadavg').read().split()[:3]}")


if __name__ == "__main__":
    main(sys.argv[1:])
