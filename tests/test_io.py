"""Scene files: exact round trips, atomic writes, clear errors for bad files."""

import dataclasses
import json
import os

import numpy as np
import pytest

import shelljax as sj
from shelljax.io import from_dict, load_with_options, to_dict
from shelljax.mesh import SurfacePoint


def _full_scene():
    s = sj.Scene.rectangle(nx=4, ny=6)
    s = s.add_pin(sj.Handle((0.3, 0.4), angle=0.2), sj.Handle((1.8, 0.4), flip=True))
    s = s.drag(3, (0.1, 0.2, 0.3)).drag((1.0, 1.3), (1.0, 1.0, 1.0), permanent=True)
    s = s.fix([0, 1]).force([5, 6], (0.0, 0.0, -0.5)).with_gravity()
    edge = s.sheet.edges[s.sheet.hinge_edges][3]
    return s.crease(edge, 0.3, 2.0).with_material(kb=0.001, g=(0.1, 0.0, -9.0))


def _x(scene, seed=0):
    rng = np.random.default_rng(seed)
    return scene.initial_state() + 0.02 * rng.normal(size=(scene.sheet.n_nodes, 3))


def _assert_same_scene(a, b):
    for f in dataclasses.fields(sj.Scene):
        if f.name == "sheet":
            np.testing.assert_array_equal(a.sheet.vertices, b.sheet.vertices)
            np.testing.assert_array_equal(a.sheet.triangles, b.sheet.triangles)
        else:
            assert getattr(a, f.name) == getattr(b, f.name), f.name


def test_round_trip_is_exact(tmp_path):
    s = _full_scene()
    p = sj.save(s, tmp_path / "scene.json", solve={"max_step": 0.1})
    t, opts = load_with_options(p)
    _assert_same_scene(s, t)
    assert opts == {"max_step": 0.1}
    x = _x(s)
    assert sj.energy(t, x) == sj.energy(s, x)
    np.testing.assert_array_equal(sj.gradient(t, x), sj.gradient(s, x))
    # saving the loaded scene gives the same file
    assert sj.save(t, tmp_path / "again.json", solve=opts).read_text() == p.read_text()


def test_every_scene_field_is_written():
    names = {f.name for f in dataclasses.fields(sj.Scene)} - {"sheet", "extras"}
    # a scene without version-2 fields is a version-1 file (older readers read it)
    d = to_dict(_full_scene())
    v2 = {"rest_shape", "moments"}
    assert names - v2 <= set(d) and not v2 & set(d)
    assert d["format"] == "shelljax-scene" and d["version"] == 1
    d = to_dict(_curved_scene().moment([0, 1], (0, 1, 0), 0.1))
    assert names <= set(d) and d["version"] == 2


def _curved_scene():
    s = _full_scene()
    v = s.sheet.vertices
    return s.with_rest_shape(np.column_stack([v, 0.1 * np.sin(v[:, 0]) * v[:, 1]]))


def test_rest_shape_round_trips_exactly(tmp_path):
    s = _curved_scene().cut([5, 6, 7])
    assert s.sheet.n_nodes > _full_scene().sheet.n_nodes  # the cut copied nodes
    back = sj.load(sj.save(s, tmp_path / "c.json"))
    _assert_same_scene(s, back)
    x = _x(s)
    assert sj.energy(back, x) == sj.energy(s, x)


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d.update(version=1), "rest_shape: is a version-2 field"),
        (lambda d: d["rest_shape"].pop(), "rest_shape: 34 points, but the sheet has 35 nodes"),
        (lambda d: d["rest_shape"][3].pop(), r"rest_shape\[3\]: expected \[x, y, z\] numbers"),
        (lambda d: d["rest_shape"][2].__setitem__(1, "a"), r"rest_shape\[2\]: expected"),
        (
            lambda d: d["rest_shape"][4].__setitem__(2, 1e300),
            r"rest_shape\[4\]\[2\]: 1e\+300 is beyond",
        ),
        (
            lambda d: d.update(rest_shape=[[0.0, 0.0, 0.0]] * 35),
            "rest_shape: degenerate rest triangles",
        ),
        (lambda d: d.update(rest_shape=5), "rest_shape: expected a list of"),
    ],
)
def test_bad_rest_shapes_are_refused_by_name(tmp_path, edit, message):
    d = to_dict(_curved_scene())
    edit(d)
    with pytest.raises(sj.SceneFileError, match=message):
        from_dict(json.loads(json.dumps(d)))


def test_rest_shape_size_is_limited(monkeypatch):
    from shelljax import io

    s = sj.Scene.rectangle(nx=2, ny=2)
    d = to_dict(s.with_rest_shape(s.initial_state()))
    monkeypatch.setattr(io, "MAX_NODES", 10)  # the 9-node template fits, 11 points do not
    d["rest_shape"] += [[0.0, 0.0, 0.0]] * 2
    with pytest.raises(sj.SceneFileError, match="rest_shape: 11 items, more than the limit of 10"):
        from_dict(d)


def test_explicit_mesh_template_round_trips(tmp_path):
    v = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.5, 0.5]])
    t = np.array([[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]])
    s = sj.Scene(sj.Sheet(v, t)).drag(SurfacePoint(1, (0.2, 0.3, 0.5)), (0.5, 0.5, 0.2))
    d = to_dict(s)
    assert d["template"]["kind"] == "mesh"
    back = sj.load(sj.save(s, tmp_path / "m.json"))
    _assert_same_scene(s, back)
    x = _x(s)
    assert sj.energy(back, x) == sj.energy(s, x)


def test_write_is_atomic_and_unwritable_values_leave_old_file(tmp_path):
    s = sj.Scene.rectangle(nx=2, ny=2)
    p = sj.save(s, tmp_path / "s.json")
    before = p.read_bytes()
    bad = dataclasses.replace(s, template={**s.template, "extra": object()})
    with pytest.raises(sj.SceneFileError, match=r"template\.extra: cannot save"):
        sj.save(bad, p)
    assert p.read_bytes() == before
    assert os.listdir(tmp_path) == ["s.json"]  # no temp files left behind
    mask = os.umask(0)
    os.umask(mask)
    assert p.stat().st_mode & 0o777 == 0o666 & ~mask  # not mkstemp's private 0600


def _bad(tmp_path, text):
    p = tmp_path / "bad.json"
    p.write_text(text if isinstance(text, str) else json.dumps(text))
    with pytest.raises(sj.SceneFileError) as e:
        sj.load(p)
    assert isinstance(e.value, ValueError)
    return str(e.value)


def test_truncated_and_garbage_files(tmp_path):
    good = json.dumps(to_dict(_full_scene()))
    assert "not valid JSON" in _bad(tmp_path, good[: len(good) // 2])
    assert "not valid JSON" in _bad(tmp_path, "")
    assert "expected a JSON object" in _bad(tmp_path, "[1, 2]")
    assert "numbers must be finite" in _bad(tmp_path, good.replace("0.3", "NaN", 1))
    (tmp_path / "bin.json").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(sj.SceneFileError, match="UTF-8"):
        sj.load(tmp_path / "bin.json")
    with pytest.raises(sj.SceneFileError, match="cannot read"):
        sj.load(tmp_path / "missing.json")


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d.update(version=3), "version 1 to 2 scene files, got version 3"),
        (lambda d: d.update(version="1"), "version: expected an integer"),
        (lambda d: d.update(format="other"), "format: expected 'shelljax-scene'"),
        (lambda d: d.pop("template"), "template: missing"),
        (lambda d: d["template"].update(kind="torus"), "template.kind"),
        (lambda d: d["template"].update(nx="4"), "template.nx: expected an integer"),
        (
            lambda d: d["pins"][0]["a"].update(center=[1, 2, 3]),
            r"pins\[0\]\.a\.center: expected 2 numbers",
        ),
        (
            lambda d: d["pins"][0]["b"].update(flip="yes"),
            r"pins\[0\]\.b\.flip: expected true or false",
        ),
        (lambda d: d["pins"][0]["b"].update(center=[9.0, 9.0]), "off the sheet"),
        (lambda d: d["pins"][0]["a"].update(size=-1), r"pins\[0\]\.a: .*size positive"),
        (
            lambda d: d["drags"][1]["point"].update(weights=[1, "x", 0]),
            r"drags\[1\]\.point\.weights\[1\]: expected a number",
        ),
        (
            lambda d: d["drags"][0].update(point=10_000),
            r"drags\[0\]\.point: unknown node ids 10000",
        ),
        (lambda d: d["drags"][0].update(point="3"), r"drags\[0\]\.point: expected"),
        (lambda d: d["fixed"][0].__setitem__(1, [0, 0]), r"fixed\[0\]\[1\]: expected 3 numbers"),
        (lambda d: d["material"].update(mu=-1.0), "material.mu must be finite"),
        (lambda d: d["material"].update(nu=0.3), "unknown field 'nu'"),
        (lambda d: d.update(gravity=1), "gravity: expected true or false"),
        (lambda d: d.update(colour="red"), "colour: unknown field"),
        (lambda d: d.update(loads={}), "loads: expected a list"),
        (lambda d: d["sheet_check"].update(n_nodes=3), "sheet_check"),
        (lambda d: d["creases"][0].update(edge=[0, 1000]), r"creases\[0\]\.edge"),
        (lambda d: d.update(solve={"max_step": "big"}), r"solve\.max_step: expected a number"),
        (lambda d: d.update(solve={"exec": "rm -rf /"}), r"solve\.exec: unknown solver option"),
    ],
)
def test_wrong_fields_are_named(tmp_path, edit, message):
    d = to_dict(_full_scene(), solve={"max_step": 0.1})
    edit(d)
    import re

    msg = _bad(tmp_path, d)
    assert re.search(message, msg), msg


def test_from_dict_does_not_touch_the_input():
    d = to_dict(_full_scene())
    snapshot = json.dumps(d)
    from_dict(d)
    assert json.dumps(d) == snapshot


def test_cut_history_is_replayed(tmp_path):
    s = sj.Scene.rectangle(nx=4, ny=6)
    s = s.cut_polyline([(0.0, 1.5), (1.05, 1.5)]).cut([2, 7, 12])
    s = s.add_pin(sj.Handle((0.3, 1.2)), sj.Handle((0.3, 1.8))).drag(s.sheet.n_nodes - 1, (0, 0, 1))
    d = to_dict(s)
    assert d["cuts"] == [list(c) for c in s.cuts] and len(d["cuts"]) == 2
    back = sj.load(sj.save(s, tmp_path / "cut.json"))
    _assert_same_scene(s, back)
    x = _x(s)
    assert sj.energy(back, x) == sj.energy(s, x)


def test_bad_cut_history_is_named(tmp_path):
    d = to_dict(sj.Scene.rectangle(nx=4, ny=6).cut_polyline([(0.0, 1.5), (1.05, 1.5)]))
    d["cuts"][0] = [0, 24]  # not along an edge
    d["sheet_check"] = None
    msg = _bad(tmp_path, d)
    assert msg.startswith("cuts[0]: "), msg


# ------------------------------------------------------------------ hostile files
def _text(d) -> str:
    return json.dumps(d)


def _refused(tmp_path, text, pattern):
    """The file is refused with a SceneFileError whose message matches ``pattern``."""
    import re

    msg = _bad(tmp_path, text)
    assert re.search(pattern, msg), msg
    return msg


def test_overflowing_numbers_are_refused_naming_the_field(tmp_path):
    good = _text(to_dict(_full_scene()))
    assert '"mu": 750.0' in good
    _refused(
        tmp_path, good.replace('"mu": 750.0', '"mu": 1e400'), r"^material\.mu: .*1e400.*finite"
    )
    _refused(tmp_path, good.replace('"mu": 750.0', '"mu": -1e999'), r"^material\.mu: ")
    d = to_dict(_full_scene())
    d["drags"][0]["target"] = "T"
    _refused(tmp_path, _text(d).replace('"T"', "[0, 1e309, 0]"), r"^drags\[0\]\.target\[1\]: ")


@pytest.mark.parametrize(
    "edit, pattern",
    [
        (
            lambda d: d["drags"][1]["point"].update(weights=[0, 0, 0]),
            r"drags\[1\]\.point\.weights: ",
        ),
        (
            lambda d: d["drags"][1]["point"].update(weights=[0.5, 0.5, 0.5]),
            r"drags\[1\]\.point\.weights: .*summing to 1",
        ),
        (lambda d: d["drags"][1]["point"].update(triangle=999), r"drags\[1\]\.point\.triangle: "),
        (lambda d: d["creases"][0].update(stiffness=-1.0), r"creases\[0\]: .*stiffness >= 0"),
        (lambda d: d["fixed"].append(d["fixed"][0]), r"fixed\[2\]\[0\]: node 0 is fixed twice"),
        (lambda d: d["creases"].append(d["creases"][0]), r"creases\[1\]\.edge: .*two creases"),
        (lambda d: d.update(bending="plate"), r"^bending: unknown bending model 'plate'"),
        (lambda d: d["solve"].update(hessian="newton"), r"^solve\.hessian: unknown Hessian"),
        (
            lambda d: d["solve"].update(max_iter=-1),
            r"^solve\.max_iter: max_iter must be an integer >= 0",
        ),
        (lambda d: d["solve"].update(gtol=-1e-9), r"^solve\.gtol: gtol must be >= 0"),
        (lambda d: d["solve"].update(max_step=0), r"^solve\.max_step: max_step must be > 0"),
        (lambda d: d["solve"].update(linear_solver="magic"), r"^solve\.linear_solver: unknown"),
        (lambda d: d["solve"].update(switch_patience=True), r"^solve\.switch_patience: expected"),
        (
            lambda d: d["loads"][0].update(nodes=[]),
            r"^loads\[0\]\.nodes: a load needs at least one",
        ),
        (lambda d: d["pins"][0]["b"].update(size=0.06), r"^pins\[0\]\.b\.size: .*equal size"),
        (lambda d: d["pins"][0]["a"].update(center=[5.0, 0.4]), r"^pins\[0\]\.a\.center: "),
        (lambda d: d["pins"][0]["a"].update(size=0.5), r"^pins\[0\]\.a: .*runs off the sheet"),
        (lambda d: d.update(ground={"height": 0.0, "dhat": -1.0}), r"^ground: ground dhat must"),
        (
            lambda d: d["drags"].append(dict(d["drags"][0], permanent=True)),
            r"^drags\[2\]\.point: drags\[0\] is a temporary drag of the same point",
        ),
        (lambda d: d["template"].update(width=1e300), r"^template\.width: .*MAX_COORD"),
        (lambda d: d["pins"][0]["a"].update(center=[1e300, 0]), r"^pins\[0\]\.a\.center\[0\]: "),
        (lambda d: d["fixed"][0].__setitem__(1, [0, -1e300, 0]), r"^fixed\[0\]\[1\]\[1\]: "),
        (lambda d: d["template"].update(nx=2**63), r"^template\.nx: .*out of range"),
        (lambda d: d["template"].update(nx=10**400), r"^template\.nx: .*401 digits.*out of range"),
        (lambda d: d["drags"][0].update(point=-(2**63) - 1), r"^drags\[0\]\.point: .*out of range"),
        (lambda d: d.update(sheet_check=[[[[1]]]]), r"^sheet_check: expected"),
        (lambda d: d["template"].update(cuts_applied="yes"), r"^template\.cuts_applied: expected"),
        (lambda d: d.update(solve=[]), r"^solve: expected an object"),
    ],
)
def test_api_rules_and_ranges_are_checked_on_load(tmp_path, edit, pattern):
    d = to_dict(_full_scene(), solve={"max_step": 0.1})
    edit(d)
    _refused(tmp_path, d, pattern)


def test_huge_mesh_coordinates_are_refused(tmp_path):
    v = [[0.0, 0.0], [1e300, 0.0], [0.0, 1e300]]
    d = {"format": "shelljax-scene", "version": 1}
    d["template"] = {"kind": "mesh", "vertices": v, "triangles": [[0, 1, 2]]}
    _refused(tmp_path, d, r"^template\.vertices\[1\]\[0\]: .*MAX_COORD")
    d["template"]["triangles"] = [[0, 1, 2**64]]
    _refused(tmp_path, d, r"^template\.triangles\[0\]\[2\]: .*out of range")
    with pytest.raises(sj.SceneFileError, match=r"^template\.triangles\[0\]: expected"):
        from_dict(d)  # Python ints, not parsed from text


def test_deep_nesting_and_repeated_keys_are_named(tmp_path):
    good = _text(to_dict(_full_scene()))
    deep = good.replace('"gravity": true', '"gravity": ' + "[" * 100_000 + "]" * 100_000)
    _refused(tmp_path, deep, r"^gravity(\[0\])+: nested more than MAX_DEPTH")
    # brackets inside strings are not nesting
    s = to_dict(sj.Scene.rectangle(nx=2, ny=2))
    s["template"]["pattern"] = "[" * 100 + '\\"{'
    _refused(tmp_path, s, r"^template: unknown pattern")
    twice = good.replace('"gravity": true', '"gravity": true, "gravity": false')
    _refused(tmp_path, twice, r"^gravity: this key appears twice")
    nested = good.replace('"kb": 0.001', '"kb": 0.001, "kb": 0.002')
    _refused(tmp_path, nested, r"^material\.kb: this key appears twice")


def test_crease_edges_are_kept_as_scene_crease_keeps_them(tmp_path):
    s = _full_scene()
    d = to_dict(s)
    d["creases"][0]["edge"] = d["creases"][0]["edge"][::-1]  # (b, a): Scene.crease sorts
    p = tmp_path / "c.json"
    p.write_text(json.dumps(d))
    back = sj.load(p)
    assert back.creases == s.creases
    x = _x(s)
    assert sj.energy(back, x) == sj.energy(s, x)


def test_null_solver_option_means_the_default(tmp_path):
    d = to_dict(_full_scene(), solve={"max_step": 0.1})
    d["solve"]["max_iter"] = None
    p = tmp_path / "n.json"
    p.write_text(json.dumps(d))
    assert load_with_options(p)[1] == {"max_step": 0.1}


def _peak_mib(fn):
    import tracemalloc

    tracemalloc.start()
    try:
        fn()
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    return peak / 2**20


def test_size_limits_are_checked_before_building(tmp_path):
    import time

    from shelljax import io

    d = to_dict(sj.Scene.rectangle(nx=2, ny=2))
    d["template"].update(nx=1000, ny=1000)  # a 1 MB-node sheet from a 400-byte file
    p = tmp_path / "big.json"
    p.write_text(json.dumps(d))
    t0 = time.perf_counter()
    with pytest.raises(sj.SceneFileError, match=r"^template: nx=1000, ny=1000 gives 1002001 nodes"):
        sj.load(p)
    assert time.perf_counter() - t0 < 1.0  # was 27 s and 1.5 GB
    peak = _peak_mib(lambda: pytest.raises(sj.SceneFileError, sj.load, p))
    assert peak < 2, f"{peak:.1f} MiB allocated before refusing"
    d["template"].update(nx=10, ny=10, pattern="equilateral")
    p.write_text(json.dumps(d))
    with pytest.raises(sj.SceneFileError, match="sheet_check"):  # under the limit: built
        sj.load(p)
    assert io._rectangle_counts(10, 10, "equilateral") == (
        sj.Sheet.rectangle(1, 1, 10, 10, "equilateral").n_nodes,
        sj.Sheet.rectangle(1, 1, 10, 10, "equilateral").n_triangles,
    )


def test_record_and_file_limits(tmp_path, monkeypatch):
    from shelljax import io

    s = _full_scene()
    d = to_dict(s)
    d["drags"] = d["drags"] * 3
    monkeypatch.setattr(io, "MAX_RECORDS", 5)
    _refused(tmp_path, d, r"^drags: 6 items, more than the limit of 5")
    d = to_dict(s)
    d["loads"][0]["nodes"] = list(range(6))
    _refused(tmp_path, d, r"^loads\[0\]\.nodes: 6 items")
    monkeypatch.setattr(io, "MAX_PINS", 0)
    _refused(tmp_path, to_dict(s), r"^pins: 1 items, more than the limit of 0")
    monkeypatch.setattr(io, "MAX_PINS", 10)
    monkeypatch.setattr(io, "MAX_CUT_WORK", 34)
    cut = to_dict(sj.Scene.rectangle(nx=4, ny=6).cut([2, 7, 12]))
    _refused(tmp_path, cut, r"^cuts: 1 cuts of a 35-node sheet: .*MAX_CUT_WORK=34")
    monkeypatch.setattr(io, "MAX_CUT_WORK", 35)
    p = tmp_path / "cut.json"
    p.write_text(json.dumps(cut))
    assert sj.load(p).cuts == ((2, 7, 12),)
    monkeypatch.setattr(io, "MAX_FILE_BYTES", p.stat().st_size - 1)
    with pytest.raises(sj.SceneFileError, match="MAX_FILE_BYTES"):
        sj.load(p)
    monkeypatch.setattr(io, "MAX_NODES", 34)
    monkeypatch.setattr(io, "MAX_FILE_BYTES", 2**20)
    _refused(tmp_path, cut, r"^template: nx=4, ny=6 gives 35 nodes, more than MAX_NODES=34")
    mesh = to_dict(sj.Scene(sj.Sheet.rectangle(nx=4, ny=6)))
    _refused(tmp_path, mesh, r"^template: the mesh has 35 nodes")


def test_many_drags_load_fast(tmp_path):
    import time

    s = sj.Scene.rectangle(2.1, 3.0, 14, 20, pattern="alternating")
    d = to_dict(s)
    n = s.sheet.n_nodes
    d["drags"] = [
        {"point": i % n, "target": [0.0, 0.0, float(i)], "permanent": True}
        if i % 2
        else {
            "point": {"triangle": i % s.sheet.n_triangles, "weights": [0.2, 0.3, 0.5]},
            "target": [0.0, 1.0, float(i)],
            "permanent": True,
        }
        for i in range(10_000)
    ]
    p = tmp_path / "drags.json"
    p.write_text(json.dumps(d))
    t0 = time.process_time()
    back = sj.load(p)
    cpu = time.process_time() - t0
    assert len(back.drags) == 10_000 and back.drags[1].point == 1
    # a guard against per-drag work growing with the file (quadratic validation took
    # minutes), not a speed target: ~0.5 s CPU here, loaded machines vary by 2x
    assert cpu < 5.0, f"{cpu:.2f} s CPU for 10k drags"


def test_the_stored_shape_round_trips_and_is_optional(tmp_path):
    s = _full_scene()
    x = _x(s)
    p = sj.save(s, tmp_path / "shape.json", state=x)
    t, opts, y = load_with_options(p, with_state=True)
    _assert_same_scene(s, t)
    np.testing.assert_array_equal(y, x)  # repr precision: exact
    assert load_with_options(p)[0].pins == s.pins  # readers that ignore it still load
    p2 = sj.save(s, tmp_path / "plain.json")
    assert "state" not in json.loads(p2.read_text())
    assert load_with_options(p2, with_state=True)[2] is None
    with pytest.raises(sj.io.SceneFileError, match="state"):
        to_dict(s, state=x[:-1])  # one row short
    with pytest.raises(sj.io.SceneFileError, match="state"):
        to_dict(s, state=np.full_like(x, np.nan))


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda st: st.update(version=2), r"^state\.version: .*state version 1, got 2"),
        (lambda st: st.pop("version"), r"^state: expected"),
        (lambda st: st.update(extra=1), r"^state: expected"),
        (lambda st: st["x"].pop(), r"^state\.x: \d+ positions for a sheet of \d+ nodes"),
        (lambda st: st["x"].__setitem__(2, [0.0, 1.0]), r"^state\.x\[2\]: expected \[x, y, z\]"),
        (lambda st: st["x"].__setitem__(3, [0.0, True, 1.0]), r"^state\.x\[3\]: expected"),
        (lambda st: st["x"][4].__setitem__(1, 1e300), r"^state\.x\[4\]\[1\]: .*MAX_COORD"),
        (lambda st: st.update(x="no"), r"^state\.x: expected a list"),
    ],
)
def test_a_bad_stored_shape_is_named(tmp_path, edit, message):
    s = sj.Scene.rectangle(nx=4, ny=6)
    d = to_dict(s, state=s.initial_state())
    edit(d["state"])
    with pytest.raises(sj.io.SceneFileError, match=message):
        from_dict(d)  # validated even where the caller does not ask for the shape


def test_the_stored_shape_is_counted_before_it_is_read(monkeypatch):
    s = sj.Scene.rectangle(nx=4, ny=6)  # 35 nodes
    d = to_dict(s, state=s.initial_state())
    d["state"]["x"] += [[0.0, 0.0, 0.0]] * 15
    monkeypatch.setattr(sj.io, "MAX_NODES", 40)
    with pytest.raises(sj.io.SceneFileError, match=r"^state\.x: .*40"):
        from_dict(d)
