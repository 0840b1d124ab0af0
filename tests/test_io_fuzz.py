"""Seeded mutants of real scene files: each loads to a valid scene or raises SceneFileError.

The mutants come from the packaged designs (shelljax/designs/*.json) and from a small
scene that uses every field: random deletions, type swaps, huge/negative/non-finite
numbers, deep nesting, truncation, repeated keys and lists made longer or shorter.
"""

import copy
import json
import random
import re
import time
from importlib import resources

import numpy as np
import pytest

import shelljax as sj
from shelljax import io
from shelljax.io import from_dict, to_dict
from shelljax.mesh import SurfacePoint

DESIGNS = sorted(
    p.name for p in resources.files("shelljax.designs").iterdir() if p.name.endswith(".json")
)
N_MUTANTS = {"small": 150, **{name: 60 for name in DESIGNS}}

# a message starts with the file's path (unreadable text) or a JSON path: name(.name|[i])*
_FIELD = re.compile(r"^(scene file|[a-z_]+(\.\w+|\[\d+\])*|/\S+): \S")


def _small_scene_text() -> str:
    s = sj.Scene.rectangle(nx=4, ny=6)
    s = s.add_pin(sj.Handle((0.3, 0.4), angle=0.2), sj.Handle((1.8, 0.4), flip=True))
    s = s.drag(3, (0.1, 0.2, 0.3)).drag(SurfacePoint(5, (0.2, 0.3, 0.5)), (1, 1, 1), True)
    s = s.fix([0, 1]).force([5, 6], (0.0, 0.0, -0.5)).with_gravity()
    s = s.crease(s.sheet.edges[s.sheet.hinge_edges][3], 0.3, 2.0).with_bending("midedge")
    s = s.with_ground(-1.0).with_self_contact().cut([2, 7, 12])
    return json.dumps(to_dict(s, solve={"max_step": 0.1, "hessian": "exact", "max_iter": 50}))


def _source(name: str) -> str:
    if name == "small":
        return _small_scene_text()
    return resources.files("shelljax.designs").joinpath(name).read_text()


def _paths(v, path=()):
    """Every (path, value) in a JSON document."""
    yield path, v
    if isinstance(v, dict):
        for k, t in v.items():
            yield from _paths(t, path + (k,))
    elif isinstance(v, list):
        for i, t in enumerate(v):
            yield from _paths(t, path + (i,))


def _set(doc, path, value):
    parent = doc
    for p in path[:-1]:
        parent = parent[p]
    parent[path[-1]] = value


_NUMBERS = [0, -1, 1, -1e-300, 5e-324, 1e300, -1e300, 1e15, 2**31, 2**63 - 1, -(2**63), 0.5]
_LITERALS = [
    "1e400",
    "-1e400",
    "NaN",
    "Infinity",
    "-Infinity",
    str(10**400),
    str(2**63),
    "1" * 5000,
]
_SWAPS = [None, True, False, "x", "", [], {}, [1, 2, 3], {"kind": "mesh"}, [[0, 0]], 3.5, 7]


def _mutant(text: str, rng: random.Random) -> str:
    """One random mutation of a scene file's text."""
    doc = json.loads(text)
    paths = [p for p, _ in _paths(doc) if p]
    kind = rng.choice(
        ["delete", "swap", "number", "literal", "deep", "truncate", "dupkey", "length", "twice"]
    )
    if kind == "truncate":
        return text[: rng.randrange(len(text))]
    path = rng.choice(paths)
    if kind == "delete":
        parent = doc
        for p in path[:-1]:
            parent = parent[p]
        del parent[path[-1]]
    elif kind == "swap":
        _set(doc, path, copy.deepcopy(rng.choice(_SWAPS)))
    elif kind == "number":
        nums = [p for p, v in _paths(doc) if p and isinstance(v, (int, float))]
        _set(doc, rng.choice(nums or paths), rng.choice(_NUMBERS))
    elif kind in ("literal", "deep"):
        token = "__MUTANT__"
        _set(doc, path, token)
        if kind == "literal":
            value = rng.choice(_LITERALS)
        else:
            depth = rng.choice([17, 40, 900, 100_000])
            value = "[" * depth + "]" * depth
        return json.dumps(doc).replace(json.dumps(token), value, 1)
    elif kind == "dupkey":
        objs = [p for p, v in _paths(doc) if isinstance(v, dict) and v]
        target = rng.choice(objs)
        obj = doc
        for p in target:
            obj = obj[p]
        key = rng.choice(list(obj))
        token = "__DUP__"
        obj[token] = rng.choice(_SWAPS + [obj[key]])
        return json.dumps(doc).replace(json.dumps(token), json.dumps(key), 1)
    elif kind == "length":
        lists = [p for p, v in _paths(doc) if p and isinstance(v, list)]
        if not lists:
            return json.dumps(doc)
        target = rng.choice(lists)
        lst = doc
        for p in target:
            lst = lst[p]
        if lst and rng.random() < 0.5:
            lst.pop(rng.randrange(len(lst)))
        else:
            lst.append(copy.deepcopy(rng.choice(lst)) if lst else 0)
    elif kind == "twice":  # a record repeated (duplicate fixed node, crease, pin, drag)
        recs = [k for k in ("pins", "drags", "fixed", "loads", "creases", "cuts") if doc.get(k)]
        if recs:
            k = rng.choice(recs)
            doc[k].append(copy.deepcopy(rng.choice(doc[k])))
    return json.dumps(doc)


def _check_valid(scene) -> None:
    """A loaded scene is one the API could have made: representable and consistent."""
    d = to_dict(scene)
    again, _ = from_dict(json.loads(json.dumps(d)))
    assert to_dict(again) == d
    for k, v in scene.default_params().items():
        assert np.all(np.isfinite(v)), k
    scene.located_pins  # noqa: B018  (every pin handle locates)


@pytest.mark.parametrize("name", list(N_MUTANTS))
def test_mutants_load_or_raise_scene_file_error(name, tmp_path, monkeypatch):
    # small limits keep every sheet small (and exercise the limits themselves)
    monkeypatch.setattr(io, "MAX_NODES", 2_000)
    monkeypatch.setattr(io, "MAX_TRIANGLES", 4_000)
    monkeypatch.setattr(io, "MAX_RECORDS", 500)
    monkeypatch.setattr(io, "MAX_CUT_WORK", 20_000)
    text = _source(name)
    io.load_with_options(_write(tmp_path / "base.json", text))  # the source itself loads
    rng = random.Random(f"shelljax-io-fuzz-{name}")
    outcomes = {"loaded": 0, "refused": 0}
    t0 = time.perf_counter()
    for i in range(N_MUTANTS[name]):
        p = _write(tmp_path / f"m{i}.json", _mutant(text, rng))
        try:
            scene, opts = io.load_with_options(p)
        except sj.SceneFileError as e:
            msg = str(e)
            assert _FIELD.match(msg), msg
            outcomes["refused"] += 1
            continue
        # anything else (RecursionError, IndexError, OverflowError, ...) fails the test
        _check_valid(scene)
        assert set(opts) <= set(io.SOLVE_OPTIONS)
        outcomes["loaded"] += 1
    assert outcomes["refused"] > N_MUTANTS[name] // 3, outcomes
    assert outcomes["loaded"] > 0, outcomes
    assert time.perf_counter() - t0 < 60


def _write(path, text):
    path.write_text(text)
    return path
