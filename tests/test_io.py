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
    d = to_dict(_full_scene())
    names = {f.name for f in dataclasses.fields(sj.Scene)} - {"sheet"}
    assert names <= set(d)
    assert d["format"] == "shelljax-scene" and d["version"] == 1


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
        (lambda d: d.update(version=2), "version 1 scene files, got version 2"),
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
            r"drags\[0\]\.point: node 10000 does not exist",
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
