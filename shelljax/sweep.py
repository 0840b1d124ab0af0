"""Design studies: one solve per parameter set, serially, on local processes or on Dask.

::

    from shelljax.sweep import grid, sweep
    res = sweep(scene, grid(kb=[4e-4, 8e-4, 1.6e-3], **{"pin0.b": [(2.02, 0.4), (2.02, 0.6)]}),
                solve_options={"max_step": 0.1}, executor="processes", out="runs/kb")
    res.to_dataframe()                  # one row per parameter set, in input order

Two kinds of task:

* **scene sweep** ``sweep(scene, params, apply=edit, measure=None)``: each parameter set
  ``p`` makes a variant ``apply(scene, **p)`` (default :func:`edit`, a small vocabulary of
  material constants and pin moves), which is solved with ``solve_options``;
  ``measure(variant, x) -> dict`` adds shape measures to the record.
* **function sweep** ``sweep(fn, params, scene=None)``: ``fn(scene, **p)`` (or ``fn(**p)``
  without a scene) returns a :class:`~shelljax.newton.Result`, a ``(Result, dict)`` pair,
  a dict of values or a number.

Every task gives one record (a dict; :data:`RECORD_FIELDS`), in input order. A task that
raises is recorded with its error's type and message and the others go on. With ``out``,
each record is written as it finishes to ``out/<key>.json`` (atomically: temp file +
rename); the key hashes the scene's JSON, the parameters, the solver options and the
task's functions, so a sweep run again with the same ``out`` reuses what finished and
runs only the rest (``resume=True``).

Executors: ``"serial"`` (this process), ``"processes"`` (a spawn-context process pool),
``"dask"`` (an embedded ``dask.distributed.LocalCluster``), a ``dask.distributed.Client``
or a scheduler address (``"tcp://host:8786"``). Scenes travel as their versioned scene
JSON (:func:`shelljax.io.to_dict`), never as pickles of their internals. A worker keeps its
compiled kernels (:mod:`shelljax.assembly` caches them per process, shapes bucketed), so
variants of one topology compile once per worker; this module sets nothing that changes
JAX's compilation cache (spawned workers inherit the environment). A worker that dies
(killed, out of memory, a crash in native code) has its task re-run on another worker,
up to ``retries`` times (Dask: the scheduler's ``allowed-failures``, which an embedded
cluster sets to ``retries``, and ``Client.submit(retries=)``; processes: a fresh pool).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import pickle
import socket
import sys
import tempfile
import time
import traceback
import warnings
from collections import OrderedDict
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

import numpy as np

__all__ = ["sweep", "grid", "edit", "Results", "load_results", "task_key", "RECORD_FIELDS"]

RECORD_FIELDS = {
    "index": "position of the parameter set in the input",
    "key": "hash of scene JSON, parameters, solver options and task functions (file name)",
    "params": "the parameter set (JSON-native: tuples become lists)",
    "status": "the solver's status (newton.STATUS), 'done' for a task returning no Result, "
    "'error' for a task that raised, 'lost' when its workers kept dying",
    "converged": "Result.converged, or None",
    "iterations": "Result.iterations, or None",
    "energy": "Result.energy, or None",
    "grad_norm": "Result.grad_norm, or None",
    "values": "dict of measures (from measure or the function), possibly empty",
    "x": "(n, 3) equilibrium positions, or None (keep_x=False, no Result, error)",
    "error": "None, or {'type', 'message', 'traceback'}",
    "time": "seconds the task ran on its worker",
    "compiles": "kernel traces during the task (0 once a worker has compiled a topology)",
    "worker": "'host:pid' of the process that ran it",
    "cached": "whether this run read the record from out instead of running it",
}
_FORMAT = "shelljax-sweep-record"
_KEY_VERSION = 1
_MATERIAL = ("lam", "mu", "kb", "kp", "kd", "density", "g")


# ------------------------------------------------------------------ parameter sets
def grid(**axes: Sequence) -> list[dict]:
    """Every combination of the axes' values as a list of dicts, the last axis fastest.

    ``grid(kb=[1, 2], mu=[3, 4])`` -> ``[{kb: 1, mu: 3}, {kb: 1, mu: 4}, {kb: 2, mu: 3}, ...]``.
    Keys that are not identifiers go through a dict: ``grid(**{"pin0.a": [(0.1, 0.4)]})``.
    """
    if not axes:
        raise ValueError("grid: give at least one axis, e.g. grid(kb=[4e-4, 8e-4])")
    for name, vals in axes.items():
        if isinstance(vals, (str, bytes, Mapping)) or not isinstance(vals, (Sequence, np.ndarray)):
            raise ValueError(f"grid axis {name!r}: expected a list of values, got {vals!r}")
        if len(vals) == 0:
            raise ValueError(f"grid axis {name!r} is empty")
    names = list(axes)
    return [dict(zip(names, combo, strict=True)) for combo in itertools.product(*axes.values())]


def edit(scene, **p):
    """The default ``apply`` of a scene sweep: a new scene with the edits ``p``.

    Vocabulary:

    * ``lam``, ``mu``, ``kb``, ``kp``, ``kd``, ``density``, ``g``: material constants
      (:meth:`Scene.with_material`);
    * ``"pin<i>.a"`` / ``"pin<i>.b"``: (x, y) new template centre of a pin handle
      (:meth:`Scene.move_pin`); ``"pin<i>.a.angle"``: rotate that handle by an angle in
      radians (:meth:`Scene.rotate_pin`);
    * ``gravity`` (bool), ``bending`` (``"hinge"``, ``"midedge"`` or ``"midedge_dof"``).

    Raises:
        ValueError: an unknown key (naming it); SceneError from the scene's operations.
    """
    mat = {k: p[k] for k in _MATERIAL if k in p}
    out = scene.with_material(**mat) if mat else scene
    for k, v in p.items():
        if k in _MATERIAL:
            continue
        if k == "gravity":
            out = out.with_gravity(bool(v))
        elif k == "bending":
            out = out.with_bending(v)
        elif k.startswith("pin"):
            parts = k[3:].split(".")
            if len(parts) not in (2, 3) or not parts[0].isdigit() or parts[1] not in ("a", "b"):
                raise ValueError(
                    f"edit: {k!r}: pin keys are 'pin<i>.a', 'pin<i>.b', 'pin<i>.a.angle'"
                )
            i, side = int(parts[0]), parts[1]
            if len(parts) == 2:
                out = out.move_pin(i, side, tuple(float(c) for c in v))
            elif parts[2] == "angle":
                out = out.rotate_pin(i, side, float(v))
            else:
                raise ValueError(f"edit: {k!r}: unknown pin property {parts[2]!r} (use 'angle')")
        else:
            raise ValueError(
                f"edit: unknown parameter {k!r}; known: {', '.join(_MATERIAL)}, gravity, "
                "bending, pin<i>.a, pin<i>.b, pin<i>.a.angle (or pass apply=)"
            )
    return out


def _canon(v, where: str):
    """JSON-native, deterministic form of a parameter value (for hashing and records)."""
    if v is None or isinstance(v, (bool, str)):
        return v
    if isinstance(v, (int, np.integer)) and not isinstance(v, np.bool_):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, (float, np.floating)):
        f = float(v)
        if not math.isfinite(f):
            raise ValueError(f"{where}: non-finite number {f}")
        return f
    if isinstance(v, np.ndarray):
        return _canon(v.tolist(), where)
    if isinstance(v, (list, tuple)):
        return [_canon(t, f"{where}[{i}]") for i, t in enumerate(v)]
    if isinstance(v, Mapping):
        out = {}
        for k, t in v.items():
            if not isinstance(k, str):
                raise ValueError(f"{where}: keys must be strings, got {k!r}")
            out[k] = _canon(t, f"{where}[{k!r}]")
        return out
    raise ValueError(
        f"{where}: cannot use a {type(v).__name__} as a parameter (numbers, strings, bools, "
        "lists and dicts of them, NumPy arrays)"
    )


def _name(f) -> str | None:
    if f is None:
        return None
    return f"{getattr(f, '__module__', '?')}.{getattr(f, '__qualname__', type(f).__name__)}"


def task_key(scene_json: str | None, params: Mapping, task: Mapping) -> str:
    """Hex key of one task: SHA-256 of the scene JSON, parameters and task description."""
    blob = json.dumps(
        {"v": _KEY_VERSION, "scene": scene_json, "params": params, "task": task},
        sort_keys=True,
        separators=(",", ":"),
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:32]


# ------------------------------------------------------------------ the task (runs on workers)
_SCENES: OrderedDict = OrderedDict()  # scene JSON sha -> Scene, per worker process


def _scene(sha: str, text: str):
    """The scene of a scene JSON, parsed once per worker (scenes are immutable values)."""
    if sha in _SCENES:
        _SCENES.move_to_end(sha)
        return _SCENES[sha]
    from .io import from_dict

    scene = from_dict(json.loads(text))[0]
    _SCENES[sha] = scene
    while len(_SCENES) > 4:
        _SCENES.popitem(last=False)
    return scene


def _values(v, where: str) -> dict:
    if not isinstance(v, Mapping):
        raise TypeError(f"{where} must return a dict of values, got {type(v).__name__}")
    out = {}
    for k, t in v.items():
        if not isinstance(k, str):
            raise TypeError(f"{where}: value names must be strings, got {k!r}")
        out[k] = (
            t.tolist()
            if isinstance(t, np.ndarray)
            else t.item()
            if isinstance(t, np.generic)
            else t
        )
    json.dumps(out)  # a value JSON cannot hold fails here, inside the task: recorded
    return out


def _run_task(spec: dict) -> dict:
    """Run one task; returns its record. User exceptions become an error record."""
    from .assembly import compile_count
    from .newton import Result, solve

    rec = {
        "status": "error",
        "converged": None,
        "iterations": None,
        "energy": None,
        "grad_norm": None,
        "values": {},
        "x": None,
        "error": None,
    }
    c0 = compile_count()
    t0 = time.perf_counter()
    try:
        scene = None if spec["scene"] is None else _scene(*spec["scene"])
        p = spec["call_params"]
        if spec["fn"] is not None:
            out = spec["fn"](scene, **p) if scene is not None else spec["fn"](**p)
            res, vals = None, {}
            if isinstance(out, Result):
                res = out
            elif isinstance(out, tuple) and len(out) == 2 and isinstance(out[0], Result):
                res, vals = out[0], _values(out[1], "the function")
            elif isinstance(out, Mapping):
                vals = _values(out, "the function")
            elif isinstance(out, (int, float, np.number)) and not isinstance(out, bool):
                vals = {"value": float(out)}
            else:
                raise TypeError(
                    "a sweep function must return a Result, (Result, dict), a dict or a "
                    f"number; got {type(out).__name__}"
                )
        else:
            variant = spec["apply"](scene, **p)
            res = solve(variant, **spec["solve_options"])
            vals = (
                {}
                if spec["measure"] is None
                else _values(spec["measure"](variant, res.x), "measure")
            )
        rec["values"] = vals
        if res is None:
            rec["status"] = "done"
        else:
            rec.update(
                status=res.status,
                converged=bool(res.converged),
                iterations=int(res.iterations),
                energy=float(res.energy),
                grad_norm=float(res.grad_norm),
                x=np.array(res.x, dtype=np.float64) if spec["keep_x"] else None,
            )
    except Exception as e:  # noqa: BLE001  (recorded; KeyboardInterrupt still stops)
        rec.update(
            status="error",
            converged=None,
            iterations=None,
            energy=None,
            grad_norm=None,
            values={},
            x=None,
            error={
                "type": type(e).__name__,
                "message": str(e),
                "traceback": traceback.format_exc(limit=20),
            },
        )
    rec["time"] = time.perf_counter() - t0
    rec["compiles"] = compile_count() - c0
    rec["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    return rec


def _worker_init(started=None) -> None:
    """Process-pool initializer: import shelljax (and JAX) before the first task arrives.

    ``started``: a shared counter of workers that got this far (past the spawn bootstrap).
    """
    import shelljax  # noqa: F401

    if started is not None:
        with started.get_lock():
            started.value += 1


# ------------------------------------------------------------------ results
class Results(Sequence):
    """The records of a sweep in input order (a sequence of dicts; :data:`RECORD_FIELDS`)."""

    def __init__(self, records: list[dict]):
        self.records = records

    def __len__(self) -> int:
        return len(self.records)

    def __getitem__(self, i):
        return self.records[i]

    def __iter__(self) -> Iterator[dict]:
        return iter(self.records)

    def __repr__(self) -> str:
        st: dict[str, int] = {}
        for r in self.records:
            st[r["status"]] = st.get(r["status"], 0) + 1
        return (
            f"Results({len(self)} records: {', '.join(f'{k} {v}' for k, v in sorted(st.items()))})"
        )

    @property
    def errors(self) -> list[dict]:
        """Records of tasks that raised or were lost."""
        return [r for r in self.records if r["error"] is not None]

    def rows(self) -> list[dict]:
        """Flat rows: parameters and values as columns (values ``value:NAME`` on a clash)."""
        rows = []
        for r in self.records:
            row = {"index": r["index"]}
            row.update(r["params"])
            for k in ("status", "converged", "iterations", "energy", "grad_norm"):
                row[k] = r[k]
            for k, v in r["values"].items():
                row[f"value:{k}" if k in row else k] = v
            row["error"] = (
                None if r["error"] is None else f"{r['error']['type']}: {r['error']['message']}"
            )
            row["time"] = r["time"]
            row["cached"] = r["cached"]
            rows.append(row)
        return rows

    def to_dataframe(self):
        """A ``pandas.DataFrame`` of :meth:`rows` (needs pandas: ``pip install "shelljax[sweep]"``)."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError(
                'to_dataframe needs pandas: pip install "shelljax[sweep]" (or use Results.rows())'
            ) from None
        return pd.DataFrame(self.rows()).set_index("index")


def _write_json(path: Path, obj) -> None:
    text = json.dumps(obj)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _stored(rec: dict) -> dict:
    d = {k: v for k, v in rec.items() if k not in ("cached", "index")}
    d["format"] = _FORMAT
    if d["x"] is not None:
        d["x"] = np.asarray(d["x"]).tolist()  # repr floats: read back bit for bit
    return d


def _read_record(path: Path, key: str) -> dict | None:
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as e:
        warnings.warn(
            f"sweep: ignoring unreadable record {path} ({e}); the task runs again", stacklevel=3
        )
        return None
    if not isinstance(d, dict) or d.get("format") != _FORMAT or d.get("key") != key:
        warnings.warn(
            f"sweep: ignoring {path}: not this task's record; the task runs again", stacklevel=3
        )
        return None
    d.pop("format")
    if d.get("x") is not None:
        d["x"] = np.asarray(d["x"], dtype=np.float64)
    return d


def load_results(out) -> Results:
    """The records a sweep wrote to ``out`` (those finished so far), in input order."""
    out = Path(out)
    manifest = json.loads((out / "sweep.json").read_text(encoding="utf-8"))
    records = []
    for i, (key, params) in enumerate(zip(manifest["keys"], manifest["params"], strict=True)):
        r = _read_record(out / f"{key}.json", key)
        if r is not None:
            r.update(index=i, params=params, cached=True)
            records.append(r)
    return Results(records)


# ------------------------------------------------------------------ executors
def _lost(reason: str, message: str) -> dict:
    return {
        "status": "lost",
        "converged": None,
        "iterations": None,
        "energy": None,
        "grad_norm": None,
        "values": {},
        "x": None,
        "error": {"type": reason, "message": message, "traceback": ""},
        "time": 0.0,
        "compiles": 0,
        "worker": None,
    }


def _run_serial(specs, done):
    for key, spec in specs.items():
        done(key, _run_task(spec))


def _run_processes(specs, done, workers, retries):
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    todo = list(specs)
    deaths = dict.fromkeys(todo, 0)
    while todo:
        started = ctx.Value("i", 0)
        pool = ProcessPoolExecutor(
            max_workers=workers, mp_context=ctx, initializer=_worker_init, initargs=(started,)
        )
        broken = False
        try:
            running: dict = {}
            # at most `workers` in flight, so the tasks in flight when a worker dies are
            # the ones running (a queued task is not blamed for a crash)
            while (todo or running) and not broken:
                while todo and len(running) < workers:
                    k = todo.pop(0)
                    running[pool.submit(_run_task, specs[k])] = k
                finished, _ = wait(running, return_when=FIRST_COMPLETED)
                for f in finished:
                    k = running.pop(f)
                    try:
                        done(k, f.result())
                    except BrokenProcessPool:
                        broken = True
                        running[f] = k  # handled with the others below
            if broken:
                wait(running)
                if started.value == 0:
                    # not a task's fault: charging the tasks would restart pools in vain
                    raise RuntimeError(
                        "executor='processes': the worker processes died while starting, "
                        "before running a task (see their messages above). Under the spawn "
                        "start method each worker imports the main script: guard its sweep "
                        "with `if __name__ == '__main__':`."
                    )
                for f, k in running.items():
                    if f.done() and f.exception() is None:
                        done(k, f.result())
                        continue
                    deaths[k] += 1
                    if deaths[k] > retries:
                        done(
                            k,
                            _lost(
                                "WorkerLost", f"a worker process died running it {deaths[k]} times"
                            ),
                        )
                    else:
                        todo.insert(0, k)
        finally:
            pool.shutdown(wait=not broken, cancel_futures=True)


def _run_dask(specs, done, client, retries):
    import uuid

    from dask.distributed import as_completed

    # keys unique to this sweep: a key re-used right after an earlier sweep released
    # it can meet that release on the scheduler (its data dropped: "lost dependencies")
    run = uuid.uuid4().hex[:8]
    scenes = {}
    for spec in specs.values():
        if spec["scene"] is not None and spec["scene"][0] not in scenes:
            # sent once to every worker, not with every task
            scenes[spec["scene"][0]] = client.scatter([spec["scene"]], broadcast=True, hash=False)[
                0
            ]
    futures = {}
    for k, spec in specs.items():
        s = dict(spec)
        if s["scene"] is not None:
            s["scene"] = scenes[s["scene"][0]]
        f = client.submit(
            _run_task, s, key=f"shelljax-sweep-{k}-{run}", retries=retries, pure=False
        )
        futures[f] = k
    try:
        for f in as_completed(futures):
            k = futures[f]
            try:
                done(k, f.result())
            except Exception as e:  # noqa: BLE001  (KilledWorker and such: infrastructure)
                done(k, _lost(type(e).__name__, str(e)))
    finally:
        # on an interrupt, pending tasks stop; either way the cluster forgets this sweep
        client.cancel(list(futures) + list(scenes.values()))


class _Progress:
    def __init__(self, total: int, cb):
        self.total, self.cb, self.n, self.err = total, cb, 0, 0
        self.t0 = time.perf_counter()
        self.last = 0.0

    def __call__(self, rec: dict) -> None:
        self.n += 1
        self.err += rec["error"] is not None
        if callable(self.cb):
            self.cb(self.n, self.total, rec)
            return
        now = time.perf_counter()
        if self.n < self.total and now - self.last < 2.0:
            return
        self.last = now
        rate = self.n / max(now - self.t0, 1e-9) * 60
        print(
            f"sweep: {self.n}/{self.total} done, {self.err} errors, {rate:.1f} tasks/min",
            file=sys.stderr,
            flush=True,
        )


# ------------------------------------------------------------------ the sweep
def sweep(
    fn_or_scene,
    params: Sequence[Mapping],
    *,
    scene=None,
    apply: Callable | None = None,
    measure: Callable | None = None,
    executor="serial",
    workers: int | None = None,
    out=None,
    resume: bool = True,
    retries: int = 2,
    progress: bool | Callable[[int, int, dict], None] = True,
    solve_options: Mapping | None = None,
    keep_x: bool = True,
) -> Results:
    """Run a solve (or a function) for every parameter set; records in input order.

    Args:
        fn_or_scene: a :class:`~shelljax.scene.Scene` or a scene file path (scene sweep:
            ``apply(scene, **p)``, solved with ``solve_options``, then
            ``measure(variant, x) -> dict``), or a function (``fn(scene, **p)``, or
            ``fn(**p)`` when ``scene`` is None; returns a Result, (Result, dict), a
            dict or a number). Functions must be importable (module level) for
            ``"processes"``; Dask also sends them by value (cloudpickle).
        params: a list of dicts with string keys (:func:`grid` builds one); values
            numbers, strings, bools, lists, dicts or arrays.
        scene: the scene a function sweep passes to ``fn``.
        apply: ``apply(scene, **p) -> Scene`` (default :func:`edit`).
        measure: ``measure(variant, x (n, 3)) -> dict`` of JSON-able values.
        executor: ``"serial"``, ``"processes"``, ``"dask"`` (embedded LocalCluster of
            ``workers`` processes), a ``dask.distributed.Client``, or a scheduler address.
        workers: worker processes for ``"processes"`` and ``"dask"`` (default
            ``os.cpu_count()``).
        out: folder for one ``<key>.json`` record per task (and ``sweep.json``, the
            list of keys); None keeps records in memory only.
        resume: reuse records found in ``out`` (a task whose worker was lost is not
            stored, so it runs again).
        retries: how many times a task whose worker died is run again elsewhere.
        progress: print a line to stderr every few seconds, or call
            ``progress(done, total, record)`` after each task; False for silence.
        solve_options: keyword arguments of :func:`shelljax.solve` (default: the scene
            file's ``solve`` options for a path, else none).
        keep_x: keep each equilibrium ``x`` in its record.
    Returns:
        :class:`Results`.
    Raises:
        ValueError / TypeError: bad arguments (nothing runs); ImportError: a Dask
        executor without dask installed.
    """
    from .io import SceneFileError, load_with_options, to_dict
    from .scene import Scene

    file_opts = {}
    if isinstance(fn_or_scene, (str, os.PathLike)):
        fn_or_scene, file_opts = load_with_options(fn_or_scene)
    if isinstance(fn_or_scene, Scene):
        if scene is not None:
            raise ValueError("sweep(scene, ...): do not also pass scene=")
        base, fn = fn_or_scene, None
        apply = edit if apply is None else apply
        if not callable(apply):
            raise TypeError(f"apply must be callable, got {apply!r}")
        if measure is not None and not callable(measure):
            raise TypeError(f"measure must be callable, got {measure!r}")
        opts = dict(file_opts if solve_options is None else solve_options)
    elif callable(fn_or_scene):
        if apply is not None or measure is not None or solve_options is not None:
            raise ValueError(
                "apply, measure and solve_options belong to scene sweeps; a function sweep's "
                "function does its own solving"
            )
        base, fn, opts = scene, fn_or_scene, {}
        if base is not None and not isinstance(base, Scene):
            raise TypeError(f"scene must be a Scene, got {type(base).__name__}")
    else:
        raise TypeError(
            f"sweep: expected a Scene, a scene file path or a function, got {type(fn_or_scene).__name__}"
        )
    if isinstance(params, Mapping) or not isinstance(params, Sequence):
        raise TypeError("params must be a list of dicts (grid(**axes) builds one)")
    if not isinstance(retries, int) or isinstance(retries, bool) or retries < 0:
        raise ValueError(f"retries must be an integer >= 0, got {retries!r}")
    if workers is not None and (
        not isinstance(workers, int) or isinstance(workers, bool) or workers < 1
    ):
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    canon = []
    for i, p in enumerate(params):
        if not isinstance(p, Mapping):
            raise TypeError(f"params[{i}]: expected a dict, got {type(p).__name__}")
        canon.append(_canon(p, f"params[{i}]"))
    canon_opts = _canon(opts, "solve_options")

    scene_spec = None
    text = None
    if base is not None:
        try:
            text = json.dumps(to_dict(base), sort_keys=True)
        except SceneFileError as e:
            raise ValueError(
                f"the scene cannot be written as a scene file, so cannot travel: {e}"
            ) from None
        scene_spec = (hashlib.sha256(text.encode()).hexdigest(), text)
    task = {
        "fn": _name(fn),
        "apply": _name(apply),
        "measure": _name(measure),
        "solve": canon_opts,
        "keep_x": bool(keep_x),
    }
    keys = [task_key(text, p, task) for p in canon]
    specs: dict[str, dict] = {}
    for k, p in zip(keys, params, strict=True):
        specs.setdefault(
            k,
            {
                "scene": scene_spec,
                "fn": fn,
                "apply": apply,
                "measure": measure,
                "call_params": dict(p),
                "solve_options": opts,
                "keep_x": bool(keep_x),
            },
        )

    kind, client, own = _executor(executor, workers, retries)
    if kind == "processes":
        try:
            pickle.dumps(next(iter(specs.values()), None))
        except Exception as e:  # noqa: BLE001
            raise TypeError(
                "executor='processes' sends tasks by pickle: fn, apply and measure must be "
                f"module-level functions (not lambdas or local functions): {e}"
            ) from None

    folder = None
    results: dict[str, dict] = {}
    if out is not None:
        folder = Path(out)
        folder.mkdir(parents=True, exist_ok=True)
        _write_json(folder / "sweep.json", {"keys": keys, "params": canon, "task": task})
        if resume:
            for k in specs:
                r = _read_record(folder / f"{k}.json", k)
                if r is not None:
                    results[k] = {**r, "cached": True}
    pending = {k: s for k, s in specs.items() if k not in results}
    report = _Progress(len(specs), progress) if progress else None
    if report is not None:
        for r in results.values():
            report(r)

    def done(k: str, rec: dict) -> None:
        rec["key"] = k
        rec["cached"] = False
        results[k] = rec
        # a lost task says nothing about the task itself: not stored, so a resumed sweep
        # runs it again
        if folder is not None and rec["status"] != "lost":
            _write_json(folder / f"{k}.json", _stored(rec))
        if report is not None:
            report(rec)

    try:
        if not pending:
            pass
        elif kind == "serial":
            _run_serial(pending, done)
        elif kind == "processes":
            _run_processes(pending, done, workers or os.cpu_count() or 1, retries)
        else:
            if client is None:
                client = _make_client(executor, workers, retries)
            _run_dask(pending, done, client, retries)
    finally:
        if own and client is not None:
            cluster = getattr(client, "cluster", None)
            client.close()
            if executor == "dask" and cluster is not None:
                cluster.close()
    records = []
    for i, (k, p) in enumerate(zip(keys, canon, strict=True)):
        r = dict(results[k])
        r.update(index=i, key=k, params=p)
        if r["x"] is not None:
            r["x"] = np.array(r["x"])  # records of repeated parameter sets do not share arrays
        records.append({f: r.get(f) for f in RECORD_FIELDS})
    return Results(records)


def _executor(executor, workers, retries):
    """(kind, client or None, whether the sweep owns (closes) the client)."""
    if isinstance(executor, str) and executor in ("serial", "processes"):
        return executor, None, False
    if isinstance(executor, str):
        # an unknown name is a typo whether or not Dask is installed: say so first
        if not (executor == "dask" or "://" in executor or ":" in executor):
            raise ValueError(
                f"unknown executor {executor!r}: use 'serial', 'processes', 'dask', a "
                "dask.distributed.Client or a scheduler address such as 'tcp://host:8786'"
            )
        try:
            import dask.distributed  # noqa: F401
        except ImportError:
            raise ImportError(
                f'executor={executor!r} needs Dask: pip install "shelljax[sweep]"'
            ) from None
        return "dask", None, True
    try:
        from dask.distributed import Client
    except ImportError:
        Client = None
    if Client is not None and isinstance(executor, Client):
        return "dask", executor, False
    raise ValueError(f"unknown executor {executor!r}")


def _make_client(executor: str, workers, retries):
    import dask
    from dask.distributed import Client, LocalCluster

    if executor != "dask":
        return Client(executor)
    # a worker that dies mid-task has its task rescheduled up to allowed-failures times;
    # a saturation of 1 sends a worker only the task it runs (a default of 1.1 rounds
    # up to 2 on a 1-thread worker, and a death would count against the queued task too)
    cfg = {
        "distributed.scheduler.allowed-failures": retries,
        "distributed.scheduler.worker-saturation": 1.0,
    }
    with dask.config.set(cfg):
        cluster = LocalCluster(
            n_workers=workers or os.cpu_count() or 1,
            threads_per_worker=1,  # XLA and the sparse solvers bring their own threads
            processes=True,
            dashboard_address=None,
        )
    return Client(cluster)
