"""Sweeps: the same records serially, on local processes and on Dask; errors, resume, retries."""

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

from shelljax.demos import tube
from shelljax.sweep import Results, edit, grid, load_results, sweep, task_key

SCENE, OPTS = tube(6, 8, pins=3)  # the three-pin design study
# four variants of one topology (one compile per worker) and one that raises (a pin
# handle moved off the sheet)
PARAMS = grid(kb=[6e-4, 1.2e-3], **{"pin1.b": [(2.02, 1.5), (2.02, 1.7)]}) + [
    {"pin0.a": (5.0, 5.0)}
]


@pytest.fixture(scope="module", autouse=True)
def _worker_env():
    """Workers import this module to run its functions (they inherit the environment,
    the compilation cache's settings included)."""
    saved = os.environ.get("PYTHONPATH")
    here = str(Path(__file__).parent)
    os.environ["PYTHONPATH"] = os.pathsep.join([here, *filter(None, [saved])])
    yield
    if saved is None:
        os.environ.pop("PYTHONPATH", None)
    else:
        os.environ["PYTHONPATH"] = saved


def width(scene, x):
    """Cross-section width: the distance between the two pinned edges' mid nodes."""
    v = scene.sheet.vertices
    a = int(np.argmin((v[:, 0] - 0.0) ** 2 + (v[:, 1] - 1.5) ** 2))
    b = int(np.argmin((v[:, 0] - 1.05) ** 2 + (v[:, 1] - 1.5) ** 2))
    return {"width": float(np.linalg.norm(x[a] - x[b]))}


def width_and_kernels(scene, x):
    """width, and the scene's kernels traced so far in this process (the contact pairs'
    pieces apart: each compiles when a solve first meets its closest-feature case)."""
    from shelljax.assembly import compile_count

    pieces = compile_count("self_contact") + compile_count("edge_contact")
    return {**width(scene, x), "scene_kernels": compile_count() - pieces}


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    res = sweep(
        SCENE, PARAMS, measure=width_and_kernels, solve_options=OPTS, out=out, progress=False
    )
    return out, res


def _same(a: Results, b: Results):
    assert len(a) == len(b)
    for r, s in zip(a, b, strict=True):
        assert (r["index"], r["key"], r["params"], r["status"]) == (
            s["index"],
            s["key"],
            s["params"],
            s["status"],
        )
        if r["error"] is None:
            assert r["iterations"] == s["iterations"]
            assert abs(r["energy"] - s["energy"]) <= 1e-10
            assert abs(r["values"]["width"] - s["values"]["width"]) <= 1e-10
            np.testing.assert_allclose(r["x"], s["x"], rtol=0, atol=1e-10)
        else:
            assert r["error"]["type"] == s["error"]["type"]


def test_serial_records_in_input_order_with_the_error_recorded(serial):
    _, res = serial
    assert [r["index"] for r in res] == list(range(len(PARAMS)))
    assert [r["params"]["kb"] for r in res[:4]] == [6e-4, 6e-4, 1.2e-3, 1.2e-3]
    assert all(r["converged"] and r["status"] == "converged" for r in res[:4])
    assert res[0]["x"].shape == (SCENE.sheet.n_nodes, 3)
    # the variants differ: stiffer bending and moved pins change the shape
    assert len({round(r["energy"], 8) for r in res[:4]}) == 4
    bad = res[4]
    assert bad["status"] == "error" and bad["x"] is None and bad["energy"] is None
    assert bad["error"]["type"] == "SceneError" and "pin 0 handle a" in bad["error"]["message"]
    assert res.errors == [bad]
    # one topology: every task after the first reuses this process's scene kernels (a
    # moved pin's closing in order may meet a contact case the first did not: its piece
    # compiles then, 2 kernels in task 1 since 2026-12-25 (fourth))
    assert res[0]["compiles"] > 0
    assert len({r["values"]["scene_kernels"] for r in res[:4]}) == 1
    assert all(r["compiles"] == 0 for r in res[2:])
    # the same solve as by hand
    direct = __import__("shelljax").solve(edit(SCENE, **PARAMS[3]), **OPTS)
    assert res[3]["energy"] == direct.energy
    np.testing.assert_array_equal(res[3]["x"], direct.x)


def test_results_table(serial):
    pd = pytest.importorskip("pandas")
    df = serial[1].to_dataframe()
    assert isinstance(df, pd.DataFrame) and list(df.index) == list(range(len(PARAMS)))
    assert {"kb", "pin1.b", "status", "energy", "width", "error"} <= set(df.columns)
    assert df["error"].iloc[4].startswith("SceneError: ")


def test_two_local_processes_give_the_serial_records(serial):
    res = sweep(
        SCENE,
        PARAMS,
        measure=width_and_kernels,
        solve_options=OPTS,
        executor="processes",
        workers=2,
        progress=False,
    )
    _same(serial[1], res)
    assert {r["worker"] for r in res} - {serial[1][0]["worker"]}  # ran elsewhere


def test_dask_cluster_by_address_gives_the_serial_records(serial):
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        res = sweep(
            SCENE,
            PARAMS,
            measure=width_and_kernels,
            solve_options=OPTS,
            executor=cluster.scheduler_address,
            progress=False,
        )
        with distributed.Client(cluster) as client:  # and through a Client the caller holds
            # twice on one client: the second sweep's tasks and scene are its own (the
            # first one's release must not drop them)
            again = [
                sweep(
                    SCENE,
                    PARAMS[:2],
                    measure=width_and_kernels,
                    solve_options=OPTS,
                    executor=client,
                    progress=False,
                )
                for _ in range(2)
            ]
            assert client.status == "running"  # the sweep did not close the caller's client
    _same(serial[1], res)
    for a in again:
        _same(Results(serial[1][:2]), a)


def test_records_on_disk_are_reused_bit_for_bit(serial):
    out, res = serial
    files = sorted(p.name for p in out.glob("*.json"))
    assert "sweep.json" in files and len(files) == len(PARAMS) + 1
    again = sweep(
        SCENE,
        PARAMS,
        measure=width_and_kernels,
        solve_options=OPTS,
        out=out,
        progress=False,
        apply=edit,
    )
    assert all(r["cached"] for r in again)
    for r, s in zip(res, again, strict=True):
        assert r["energy"] == s["energy"] and r["values"] == s["values"]
        if r["x"] is not None:
            np.testing.assert_array_equal(r["x"], s["x"])
    assert [r["key"] for r in load_results(out)] == [r["key"] for r in res]
    # other solver options are other tasks
    other = sweep(
        SCENE,
        PARAMS[:1],
        solve_options={**OPTS, "gtol": 1e-6},
        out=out,
        progress=False,
        measure=width_and_kernels,
    )
    assert not other[0]["cached"]


CALLS = []


def counted(a, b, stop_at=None):
    CALLS.append((a, b))
    if stop_at is not None and len(CALLS) == stop_at:
        raise KeyboardInterrupt  # the user pressing Ctrl-C mid-sweep
    if a == 2 and b == 1:
        raise ZeroDivisionError("a task that fails")
    return {"y": a * 10 + b}


def test_an_interrupted_sweep_resumes_without_redoing_finished_tasks(tmp_path):
    params = grid(a=[0, 1, 2], b=[0, 1])  # 6 tasks, one raising
    CALLS.clear()
    with pytest.raises(KeyboardInterrupt):
        sweep(lambda **p: counted(**p, stop_at=4), params, out=tmp_path, progress=False)
    assert len(list(tmp_path.glob("*.json"))) == 1 + 3  # manifest and three finished tasks
    assert not list(tmp_path.glob(".*.tmp"))
    CALLS.clear()
    res = sweep(lambda **p: counted(**p, stop_at=4), params, out=tmp_path, progress=False)
    # the lambda's name is the same, so the keys are: tasks 4-6 run, now past stop_at
    assert CALLS == [(1, 1), (2, 0), (2, 1)]
    assert [r["cached"] for r in res] == [True, True, True, False, False, False]
    assert [r["values"].get("y") for r in res] == [0, 1, 10, 11, 20, None]
    assert res[5]["status"] == "error" and res[5]["error"]["type"] == "ZeroDivisionError"
    CALLS.clear()
    res = sweep(lambda **p: counted(**p, stop_at=4), params, out=tmp_path, progress=False)
    assert CALLS == [] and all(r["cached"] for r in res)  # errors are outcomes too
    CALLS.clear()
    sweep(lambda **p: counted(**p), params, out=tmp_path, resume=False, progress=False)
    assert len(CALLS) == 6


def dies_once(marker, i):
    """Kills its own worker process the first time it runs (a crash, an OOM kill)."""
    m = Path(marker)
    if i == 1 and not m.exists():
        m.write_text(str(os.getpid()))
        os._exit(1)
    if i == 3:
        os._exit(1)  # every time: given up after retries
    return {"pid": os.getpid()}


def test_a_killed_dask_worker_task_is_retried_on_another(tmp_path):
    pytest.importorskip("dask.distributed")
    import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    marker = tmp_path / "died"
    try:
        res = sweep(
            dies_once,
            [{"marker": str(marker), "i": i} for i in range(4)],
            executor="dask",
            workers=2,
            retries=1,
            progress=False,
            out=tmp_path / "out",
        )
    finally:
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    assert marker.exists() and [r["status"] for r in res] == ["done"] * 3 + ["lost"]
    assert res[1]["values"]["pid"] != int(marker.read_text())
    assert res[3]["error"]["type"] == "KilledWorker"
    # a lost task is not stored: a resumed sweep runs it again
    assert len(list((tmp_path / "out").glob("*.json"))) == 1 + 3


def test_a_dead_process_pool_worker_task_is_retried(tmp_path):
    marker = tmp_path / "died"
    res = sweep(
        dies_once,
        [{"marker": str(marker), "i": i} for i in range(3)],
        executor="processes",
        workers=2,
        retries=1,
        progress=False,
    )
    assert marker.exists() and [r["status"] for r in res] == ["done"] * 3
    assert res[1]["values"]["pid"] != int(marker.read_text())
    lost = sweep(
        dies_once,
        [{"marker": "", "i": 3}],
        executor="processes",
        workers=1,
        retries=1,
        progress=False,
    )
    assert lost[0]["status"] == "lost" and "2 times" in lost[0]["error"]["message"]


def test_grid_and_bad_input():
    assert grid(a=[1, 2], b=["x", "y"]) == [
        {"a": 1, "b": "x"},
        {"a": 1, "b": "y"},
        {"a": 2, "b": "x"},
        {"a": 2, "b": "y"},
    ]
    for bad in ({}, {"a": []}, {"a": "xy"}, {"a": 3}):
        with pytest.raises(ValueError, match="grid"):
            grid(**bad)
    with pytest.raises(TypeError, match="list of dicts"):
        sweep(SCENE, {"kb": [1e-3]})
    with pytest.raises(ValueError, match=r"params\[1\]\['kb'\]: non-finite"):
        sweep(SCENE, [{"kb": 1e-3}, {"kb": float("nan")}])
    with pytest.raises(ValueError, match="cannot use a set"):
        sweep(SCENE, [{"kb": {1, 2}}])
    with pytest.raises(ValueError, match="unknown executor"):
        sweep(SCENE, [{"kb": 1e-3}], executor="threads")
    with pytest.raises(TypeError, match="module-level functions"):
        sweep(lambda a: a, [{"a": 1}], executor="processes")
    with pytest.raises(ValueError, match="belong to scene sweeps"):
        sweep(counted, [{"a": 1, "b": 2}], solve_options={"max_step": 0.1})
    with pytest.raises(ValueError, match="retries"):
        sweep(SCENE, [], retries=-1)
    with pytest.raises(ValueError, match="unknown parameter 'colour'"):
        edit(SCENE, colour="red")
    assert len(sweep(SCENE, [], progress=False)) == 0


def test_function_sweep_values_and_duplicate_parameter_sets():
    res = sweep(
        counted, [{"a": 1, "b": 2}, {"a": 1, "b": 2}, {"a": np.int64(3), "b": 0}], progress=False
    )
    assert [r["values"]["y"] for r in res] == [12, 12, 30]
    assert res[0]["key"] == res[1]["key"] and res[2]["params"] == {"a": 3, "b": 0}
    assert json.dumps(res[2]["params"])
    k = task_key(None, {"a": 1}, {"fn": "m.f"})
    assert k != task_key(None, {"a": 2}, {"fn": "m.f"}) and len(k) == 32


def test_an_unguarded_spawn_script_gets_a_clear_error(tmp_path):
    import subprocess

    script = tmp_path / "unguarded.py"
    script.write_text(
        "from shelljax.sweep import sweep\n\n\ndef f(a):\n    return a\n\n\n"
        "sweep(f, [{'a': 1}], executor='processes', workers=1, progress=False)\n"
    )
    run = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    assert run.returncode != 0
    assert "guard its sweep with `if __name__ == '__main__':`" in run.stderr


def test_the_pin_sweep_example_writes_its_table_and_plot(tmp_path):
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "examples" / "sweep_pins.py"
    spec = importlib.util.spec_from_file_location("sweep_pins", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    res = mod.run(n_shear=2, n_spread=1, out=tmp_path, progress=False)
    assert [r["params"]["shear"] for r in res] == [-0.3, 0.3] and not res.errors
    # the shear of the glued edge sets the tube's twist: -12° and -36° here (with
    # self-contact, the default; contact-free the two were mirror images, ±, but which
    # sign is + depends on the side the tube rolls up to, and with contact the two
    # shears' closings roll up on different sides)
    twist = [r["values"]["twist_deg"] for r in res]
    assert abs(twist[0] - twist[1]) > 10.0, twist
    assert (tmp_path / "sweep_pins.png").stat().st_size > 0
    assert len((tmp_path / "sweep_pins.csv").read_text().splitlines()) == 3
    assert len(list((tmp_path / "records").glob("*.json"))) == 3


def test_a_dask_executor_without_dask_says_what_to_install(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # import raises ImportError
    with pytest.raises(ImportError, match=r"needs Dask: pip install \"shelljax\[sweep\]\""):
        sweep(SCENE, [{"kb": 1e-3}], executor="dask", progress=False)
    with pytest.raises(ValueError, match="unknown executor 'threads'"):
        sweep(SCENE, [{"kb": 1e-3}], executor="threads", progress=False)
