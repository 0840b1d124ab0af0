"""Start-up: how long a new process takes before it is useful, with the compilation cache.

Every number comes from fresh interpreters (``sys.executable``), each run with its own
new cache directory (``SHELLJAX_CACHE_DIR``), so nothing from an earlier run or from
the user's cache is reused:

* ``shelljax --help`` (``python -m shelljax.cli --help``): wall time.
* ``shelljax demo tube``: a first process (empty cache: everything compiles) and a
  second one (the first one's cache), wall and CPU (user + system) time.
* A new scene in a warm process: a process solves the tube demo (14 x 20 cells), then
  the A4 sheet ``Scene.rectangle(nx=20, ny=30)`` (1,200 triangles) with two drags;
  the first solve of that scene is timed (a size the process has not compiled), then a
  second one (all warm). Once with an empty cache ("cold") and once more with that
  run's cache ("cached": an earlier process solved the same size).

Each measurement is repeated ``--reps`` times; the table shows min and median. The
machine's load average is recorded before and after (timings on a shared machine).

Run: ``python benchmarks/bench_startup.py [--reps 3] [--tree PATH]`` (``--tree``: the
checkout whose ``shelljax`` is measured, default this one). Writes
``benchmarks/results/startup.md`` and ``startup.json``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# the warm-process scenario, run in a child; prints one JSON line
WARM_SCENE = """
import json, time
import shelljax as sj
from shelljax.demos import tube

scene, opts = tube()
sj.solve(scene, **opts)  # the process is warm: kernels for another size are compiled

def a4():
    s = sj.Scene.rectangle(nx=20, ny=30)
    return s.drag(0, (0.0, 0.0, 0.3)).drag(s.sheet.n_nodes - 1, (2.1, 3.0, 0.3))

out = {}
for run in ("first", "second"):
    c0, t0, p0 = sj.compile_count(), time.perf_counter(), time.process_time()
    r = sj.solve(a4())
    out[run] = time.perf_counter() - t0
    out[run + "_cpu"] = time.process_time() - p0
    out[run + "_traces"] = sj.compile_count() - c0
    assert r.converged, r.status
out["iterations"] = r.iterations
print(json.dumps(out))
"""


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def _loadavg() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "n/a"


def _run(args: list[str], tree: Path, cache: Path | None, timeout: float = 600) -> dict:
    """Run ``python ARGS`` with shelljax from ``tree``; wall and CPU seconds, stdout."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("SHELLJAX_")}
    env["PYTHONPATH"] = os.pathsep.join([str(tree), env.get("PYTHONPATH", "")])
    if cache is None:
        env["SHELLJAX_NO_CACHE"] = "1"
    else:
        env["SHELLJAX_CACHE_DIR"] = str(cache)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    out = subprocess.run(  # cwd: sys.path[0] of `python -m`/`-c` must not shadow the tree
        [sys.executable, *args], env=env, cwd=tree, capture_output=True, text=True, timeout=timeout
    )
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if out.returncode != 0:
        raise RuntimeError(f"{' '.join(args)} failed ({out.returncode}):\n{out.stderr[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall": wall, "cpu": cpu, "stdout": out.stdout}


def measure(tree: Path, reps: int) -> dict[str, list[float]]:
    rows: dict[str, list[float]] = {}

    def add(name: str, value: float) -> None:
        rows.setdefault(name, []).append(value)

    with tempfile.TemporaryDirectory(prefix="shelljax-bench-startup-") as tmp:
        tmp = Path(tmp)
        for i in range(reps):
            add("shelljax --help: wall", _run(["-m", "shelljax.cli", "--help"], tree, None)["wall"])
            cache = tmp / f"tube{i}"
            for which in ("first", "second"):
                r = _run(
                    ["-m", "shelljax.cli", "demo", "tube", "--out", str(tmp / f"out{i}")],
                    tree,
                    cache,
                )
                add(f"demo tube, {which} process: wall", r["wall"])
                add(f"demo tube, {which} process: CPU", r["cpu"])
            cache = tmp / f"warm{i}"
            for which in ("cold", "cached"):
                got = json.loads(_run(["-c", WARM_SCENE], tree, cache)["stdout"].splitlines()[-1])
                add(f"new A4 scene in a warm process ({which}): first solve", got["first"])
                add(f"new A4 scene in a warm process ({which}): first solve CPU", got["first_cpu"])
                add(f"new A4 scene in a warm process ({which}): traces", got["first_traces"])
                add("A4 scene, warm (second) solve", got["second"])
    return rows


def table(rows: dict[str, list[float]]) -> str:
    lines = ["| measurement | min | median | runs |", "|---|---:|---:|---:|"]
    for name, vals in rows.items():
        unit = "" if name.endswith("traces") else " s"
        lines.append(
            f"| {name} | {min(vals):.2f}{unit} | {statistics.median(vals):.2f}{unit} | {len(vals)} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=3, help="repetitions of each measurement")
    ap.add_argument("--tree", type=Path, default=ROOT, help="checkout whose shelljax is timed")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "startup")
    args = ap.parse_args(argv)
    load0 = _loadavg()
    rows = measure(args.tree.resolve(), args.reps)
    load1 = _loadavg()
    import jax  # versions for the record (after the measurements: not in their processes)

    meta = {
        "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "cpu": _cpu_name(),
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "tree": str(args.tree),
        "loadavg_before": load0,
        "loadavg_after": load1,
    }
    text = (
        "## Start-up\n\n"
        f"{meta['date']}, {meta['cpu']} ({meta['cores']} cores), Python {meta['python']}, "
        f"JAX {meta['jax']}; load average {load0} before, {load1} after "
        "(1/5/15 min; a shared machine: wall times grow with the load, CPU times less).\n\n"
        + table(rows)
        + "\n"
    )
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".md").write_text(text)
    args.out.with_suffix(".json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
