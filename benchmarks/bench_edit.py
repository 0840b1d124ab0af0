"""Edit speed: time from an edit to the next converged equilibrium, warm-started.

The thesis' A4 sheet (20 x 30 cells, 1,200 triangles) glued into a tube (the demo tube: its tab glued by 15 pins); then a
sequence of edits as a user makes them: pin moves, drags (a temporary drag moved
twice, then made permanent), cuts (slits from the free edge). After each edit the
new scene is solved from the previous equilibrium (cut sheets: the copies start at
their originals' positions). Columns: the edit itself (new scene + assembler), the
solve, Newton iterations, and kernels compiled during the step.

Run: ``python benchmarks/bench_edit.py [--append]`` (``--append`` adds the table to
``benchmarks/RESULTS.md`` under "Edit to equilibrium"). ``--session``: the same edits
through the editor's :class:`~shelljax.editor.Session` (its solver settings, frames
published), timed from the message to the settled state, for each ``lag``;
``--session --contact``: those edits with self-contact on (a new scene's default; the
tables above are of the contact-free model, the editor's contact box off).
"""

from __future__ import annotations

import datetime
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import shelljax as sj
from shelljax.demos import tube


def _cpu() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        for line in out.splitlines():
            if line.startswith("Model name:"):
                return line.split(":", 1)[1].strip()
    except (OSError, subprocess.CalledProcessError):
        pass
    return platform.processor() or "unknown CPU"


def _default_hessian() -> str:
    import inspect

    from shelljax.newton import newton

    return inspect.signature(newton).parameters["hessian"].default


def _warm(before: sj.Scene, after: sj.Scene, x: np.ndarray) -> np.ndarray:
    """x for ``after``: old nodes keep their positions, cut copies take their original's."""
    n = before.sheet.n_nodes
    if after.sheet.n_nodes == n:
        return x
    from scipy.spatial import cKDTree

    _, orig = cKDTree(before.sheet.vertices).query(after.sheet.vertices[n:])
    return np.vstack([x, x[orig]])


def main(append: bool = False) -> str:
    # max_iter 400: from the round tube (the closing default) the first pin move crawls
    # with capped Gauss-Newton steps past 200
    opts = {"max_step": 0.1, "max_iter": 400}
    # the demo tube at 20x30: its 0.16 tab glued by a pin every 0.2 (15 pins; pin 7 at
    # y = 1.5). Until 2026-12-18 this was the three-pin tube, whose tab crosses itself.
    s = tube(20, 30)[0].without_self_contact()  # the editor's contact box off
    t0 = time.perf_counter()
    res = sj.solve(s, **opts)
    cold = time.perf_counter() - t0
    rows = [
        (
            "initial solve (cold, compiles)",
            0.0,
            cold,
            res.iterations,
            sj.compile_count(),
            res.intersection_free,
        )
    ]
    x = res.x
    corner = s.sheet.n_nodes - 1  # a free corner (x = 2.1, y = 3.0)
    edits = [
        ("move pin 7 handle b by 0.05", lambda s: s.move_pin(7, "b", (2.02, 1.55))),
        ("move pin 7 handle b back", lambda s: s.move_pin(7, "b", (2.02, 1.5))),
        ("rotate pin 0 handle a by 0.3 rad", lambda s: s.rotate_pin(0, "a", 0.3)),
        ("drag corner (temporary), +0.2 z", None),
        ("move the drag, +0.2 z", None),
        ("move the drag, +0.2 z", None),
        ("make it permanent (CTRL) and release", None),
        ("cut slit 0.4 from the top edge", lambda s: s.cut_polyline([(1.05, 3.0), (1.05, 2.6)])),
        ("cut slit 0.4 from the bottom edge", lambda s: s.cut_polyline([(1.05, 0.0), (1.05, 0.4)])),
        ("cut second top slit", lambda s: s.cut_polyline([(0.6, 3.0), (0.6, 2.7)])),
    ]
    target = None
    for name, op in edits:
        c0 = sj.compile_count()
        t0 = time.perf_counter()
        if op is not None:
            new = op(s)
        elif name.startswith("drag corner"):
            target = x[corner] + (0.0, 0.0, 0.2)
            new = s.drag(corner, target)
        elif name.startswith("move the drag"):
            target = target + (0.0, 0.0, 0.2)
            new = s.drag(corner, target)
        else:
            new = s.drag(corner, target, permanent=True).release(corner)
        new.assembler  # noqa: B018  (build the pattern: part of the edit)
        t_edit = time.perf_counter() - t0
        x0 = _warm(s, new, x)
        res = sj.solve(new, x0, **opts)
        if not res.converged:
            raise RuntimeError(f"{name}: {res.summary()}")
        rows.append(
            (name, t_edit, res.time, res.iterations, sj.compile_count() - c0, res.intersection_free)
        )
        s, x = new, res.x
    cpu = _cpu()
    today = datetime.date.today().isoformat()
    lines = [
        f"Machine: {cpu}, 2 cores shared with other jobs; {today}; "
        f"jax {__import__('jax').__version__}, Hessian {_default_hessian()!r} (solver default), "
        "max_step 0.1, "
        f"SuperLU unless CHOLMOD/PARDISO installed; A4 20x30 tube ({s.sheet.n_triangles} triangles).",
        "",
        "| edit | edit + assembler (ms) | solve to equilibrium (s) | Newton iterations "
        "| kernels compiled | intersection-free |",
        "|---|---|---|---|---|---|",
    ]
    for name, te, ts, it, cc, ok in rows:
        lines.append(f"| {name} | {1e3 * te:.0f} | {ts:.2f} | {it} | {cc} | {ok} |")
    table = "\n".join(lines)
    print(table)
    if append:
        p = Path(__file__).with_name("RESULTS.md")
        head = "" if p.exists() else "# Benchmark results\n"
        with p.open("a", encoding="utf-8") as f:
            f.write(f"{head}\n## Edit to equilibrium (benchmarks/bench_edit.py)\n\n{table}\n")
    return table


def session_edits(lags=(0, 4), contact: bool = False) -> str:
    """Edit to settled through the editor's Session (result checks off: they run apart);
    ``contact``: with self-contact (the default of a new scene), else contact-free."""
    from shelljax.editor import Session

    s0 = tube(20, 30)[0]
    s0 = s0 if contact else s0.without_self_contact()
    start = sj.solve(s0, max_step=0.1, max_iter=400).x
    edits = [
        ("move pin 7 handle b by 0.05", {"type": "move_pin", "pin": 7, "handle": "b", "center": [2.02, 1.55]}),
        ("move it back", {"type": "move_pin", "pin": 7, "handle": "b", "center": [2.02, 1.5]}),
        ("rotate pin 0 handle a by 0.3 rad", {"type": "rotate_pin", "pin": 0, "handle": "a", "angle": 0.3}),
        ("cut slit 0.4 from the top edge", {"type": "cut_polyline", "points": [[1.05, 3.0], [1.05, 2.6]]}),
    ]  # fmt: skip
    lines = [
        "| Session lag | edit | message to settled (s) | Newton iterations | status |",
        "|---|---|---|---|---|",
    ]
    for lag in lags:
        ses = Session(s0, lag=lag)
        ses.check_settled = False
        ses.start_from(start)
        while ses.step():
            pass
        for name, msg in edits:
            t0 = time.perf_counter()
            assert ses.handle(msg)["ok"]
            while ses.step():
                pass
            dt = time.perf_counter() - t0
            lines.append(f"| {lag} | {name} | {dt:.2f} | {ses.iteration} | {ses.stats['status']} |")
    table = "\n".join(lines)
    print(table)
    return table


if __name__ == "__main__":
    if "--session" in sys.argv:
        session_edits(contact="--contact" in sys.argv)
    else:
        main(append="--append" in sys.argv)
