"""Editor session logic without a browser: operations, undo, validation, serialisation."""

import base64
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import shelljax as sj
from shelljax.editor import SCHEMA, Session
from shelljax.editor.protocol import ProtocolError, validate

DATA = Path(__file__).resolve().parents[1] / "data"
PIN = {"a": {"center": [0.3, 0.6], "size": 0.05}, "b": {"center": [1.8, 0.6], "size": 0.05}}


def small(**kw):
    return Session(sj.Scene.rectangle(nx=4, ny=6), **kw)


def ok(s, msg):
    r = s.handle(msg)
    assert r["ok"], r
    return r


def test_drag_moves_the_node_toward_the_mouse_and_release_is_no_undo_step():
    s = small()
    target = np.array([1.0, 0.2, 0.9])
    ok(s, {"type": "drag", "node": 3, "target": target.tolist()})
    d0 = np.linalg.norm(s.x[3] - target)
    f0 = s.frame_id
    assert s.step()  # warm-started Newton, one frame per iteration
    assert s.frame_id > f0 + 1 and np.linalg.norm(s.x[3] - target) < d0 - 0.05
    if s.settled:  # converged: nothing more to do until the next edit
        assert not s.step()
    ok(s, {"type": "release", "node": 3})
    assert s.scene.drags == () and not s.history.can_undo


def test_ctrl_keeps_the_node_and_dragging_again_frees_it():
    s = small()
    ok(s, {"type": "drag", "node": 3, "target": [1.0, 0.2, 0.5]})
    ok(s, {"type": "release", "node": 3, "keep": True})
    (d,) = s.scene.drags
    assert d.permanent and d.target == (1.0, 0.2, 0.5) and s.history.can_undo
    ok(s, {"type": "drag", "node": 3, "target": [1.0, 0.2, 0.7]})
    assert [dd.permanent for dd in s.scene.drags] == [False]
    ok(s, {"type": "release", "node": 3})
    assert s.scene.drags == ()
    ok(s, {"type": "undo"})
    assert s.scene.drags[0].permanent  # undo brings the held node back


def test_pin_create_flip_rotate_move_delete_and_undo_redo():
    s = small()
    r = ok(s, {"type": "add_pin", **PIN})
    assert r["result"] == {"pin": 0} and len(s.scene.pins) == 1
    ok(s, {"type": "flip_pin", "pin": 0, "handle": "b"})
    assert s.scene.pins[0].b.flip and not s.scene.pins[0].a.flip
    ok(s, {"type": "rotate_pin", "pin": 0, "handle": "a", "angle": 0.5})
    assert s.scene.pins[0].a.angle == pytest.approx(0.5)
    ok(s, {"type": "move_pin", "pin": 0, "handle": "a", "center": [0.4, 1.0]})
    assert s.scene.pins[0].a.center == (0.4, 1.0)
    ok(s, {"type": "delete_pin", "pin": 0})
    assert s.scene.pins == ()
    for _ in range(3):
        ok(s, {"type": "undo"})
    assert s.scene.pins[0].b.flip and s.scene.pins[0].a.angle == 0.0
    ok(s, {"type": "redo"})
    assert s.scene.pins[0].a.angle == pytest.approx(0.5)
    st_ = s.state()
    assert st_["can_undo"] and st_["can_redo"]
    assert len(st_["pins"][0]["a"]["points"]) == 3


@pytest.mark.parametrize(
    "msg",
    [
        {"type": "flip_pin", "pin": 5, "handle": "a"},  # no such pin
        {"type": "add_pin", "a": {"center": [9.0, 9.0]}, "b": {"center": [1.0, 1.0]}},  # off sheet
        {"type": "move_pin", "pin": 0, "handle": "a", "center": [-1.0, 0.5]},
        {"type": "material", "mu": -1.0},
        {"type": "drag", "node": 10_000, "target": [0, 0, 0]},
        {"type": "cut", "nodes": [3]},  # a cut needs two nodes
        {"type": "load", "path": "/etc/passwd"},  # outside the editor's folder
        {"type": "redo"},
        {"type": "cut_polyline", "points": [[5.0, 5.0], [6.0, 6.0]]},  # misses the sheet
        {"type": "cut_polyline", "points": [[0.1, 0.6], [0.6, 0.6]]},  # through pin handle a
        {"type": "cut_polyline"},  # no preview drawn
        {"type": "import", "path": "/etc/passwd.svg"},  # outside the editor's folder
        {"type": "import", "path": "missing.fold"},
        {"type": "import", "path": "scene.json"},  # neither .svg nor .fold
    ],
)
def test_refused_operations_report_the_error_and_leave_the_scene_unchanged(msg, tmp_path):
    s = small(root=tmp_path)
    ok(s, {"type": "add_pin", **PIN})
    before, version = s.scene, s.version
    r = s.handle(msg)
    assert not r["ok"] and r["error"]
    assert s.scene is before and s.version == version
    # the reply carries the error; the state (what a freshly loaded page gets) does not
    assert s.last_error == r["error"] and s.state()["error"] is None


@pytest.mark.parametrize(
    "raw",
    [
        "not json",
        "[]",
        '{"type": "exec", "code": "1"}',
        '{"type": "drag", "node": 1}',
        '{"type": "drag", "node": 1, "target": [0, 0, NaN]}',
        '{"type": "drag", "node": "1", "target": [0, 0, 0]}',
        '{"type": "undo", "extra": 1}',
        '{"type": "gravity", "on": 1}',
        '{"type": "add_pin", "a": {"center": [0, 0], "evil": 1}, "b": {"center": [0, 0]}}',
        '{"type": "cut_polyline", "points": [[0, 0, 0], [1, 1, 1]]}',
        '{"type": "cut_polyline", "points": [[0, 0], [1, 1]], "snap": "no"}',
        '{"type": "cut_polyline_preview", "points": []}',
        '{"type": "import", "path": "a.svg", "format": "obj"}',
        '{"type": "import", "path": "a.svg", "edge_length": "fine"}',
    ],
)
def test_malformed_messages_are_rejected(raw):
    s = small()
    before = s.scene
    r = s.handle(raw)
    assert not r["ok"] and r["error"].startswith("rejected message")
    assert s.scene is before


@settings(max_examples=25, deadline=None)
@given(
    st.dictionaries(
        st.sampled_from(["type", "node", "pin", "target", "handle", "on", "nodes", "x"]),
        st.one_of(
            st.sampled_from(sorted(SCHEMA)),
            st.integers(-5, 5),
            st.floats(allow_nan=True),
            st.lists(st.floats(-2, 2), max_size=4),
            st.booleans(),
            st.none(),
            st.text(max_size=5),
        ),
        max_size=4,
    )
)
def test_validate_accepts_only_schema_messages(msg):
    try:
        out = validate(msg)
    except ProtocolError:
        return
    spec = SCHEMA[out["type"]]
    assert set(out) - {"type"} <= set(spec)
    assert all(k in out for k, (_, req) in spec.items() if req)


def test_cut_preview_follows_edges_and_cut_changes_topology():
    s = small()
    n0 = s.scene.sheet.n_nodes
    a, b = 2, 2 + 3 * 5  # bottom edge to the third row, same column
    path = ok(s, {"type": "cut_preview", "nodes": [a, b]})["result"]["path"]
    edges = {tuple(e) for e in s.scene.sheet.edges.tolist()}
    assert path[0] == a and path[-1] == b
    assert all(tuple(sorted(p)) in edges for p in zip(path[:-1], path[1:], strict=True))
    topo = s.topology
    ok(s, {"type": "cut"})
    assert s.scene.sheet.n_nodes > n0 and s.topology == topo + 1
    assert s.x.shape == (s.scene.sheet.n_nodes, 3) and s.state()["n_cuts"] == 1
    ok(s, {"type": "undo"})
    assert s.scene.sheet.n_nodes == n0 and s.x.shape == (n0, 3)


def test_material_gravity_bending():
    s = small()
    ok(s, {"type": "material", "mu": 300.0, "kb": 0.01})
    ok(s, {"type": "gravity", "on": True})
    ok(s, {"type": "bending", "model": "midedge"})
    st_ = s.state()
    assert st_["material"]["mu"] == 300.0 and st_["material"]["kb"] == 0.01
    assert st_["gravity"] and st_["bending"] == "midedge"
    assert not s.handle({"type": "bending", "model": "plate"})["ok"]


def test_save_and_load_round_trip(tmp_path):
    s = small(path=tmp_path / "design.json")
    ok(s, {"type": "add_pin", **PIN})
    saved = ok(s, {"type": "save"})["result"]["path"]
    assert json.loads(open(saved).read())["pins"]
    s2 = small(root=tmp_path)
    ok(s2, {"type": "load", "path": "design.json"})
    assert s2.scene.pins == s.scene.pins and s2.history.can_undo
    ok(s2, {"type": "load", "scene": json.loads(open(saved).read())})
    assert not s2.handle({"type": "save", "path": "../outside.json"})["ok"]
    out = ok(s, {"type": "export_template", "format": "svg"})["result"]["path"]
    assert out.endswith("design_template.svg") and "<svg" in open(out).read()
    assert not s2.handle({"type": "load", "scene": {"format": "nope"}})["ok"]


def test_state_and_frame_serialise():
    s = small()
    st_ = json.loads(json.dumps(s.state()))
    assert len(st_["vertices"]) == s.scene.sheet.n_nodes and st_["boundary"]
    f = s.frame()
    x = np.frombuffer(base64.b64decode(f["x"]), "<f4").reshape(-1, 3)
    np.testing.assert_allclose(x, s.x, atol=1e-6)


def test_free_cut_follows_the_drawn_polyline_and_undoes():
    s = small()
    n0, topo = s.scene.sheet.n_nodes, s.topology
    line = [[0.9, -0.01], [1.27, 1.6]]  # from the bottom edge, not along any mesh edge
    r = ok(s, {"type": "cut_polyline_preview", "points": line})
    assert r["result"] == {"points": 2} and s.state()["polyline_preview"] == line
    assert s.scene.sheet.n_nodes == n0  # a preview changes nothing
    ok(s, {"type": "cut_polyline", "snap": False})  # the previewed polyline
    v = s.scene.sheet.vertices
    assert s.topology == topo + 1 and s.x.shape == (len(v), 3)
    assert s.state()["polyline_preview"] == []  # the cut consumed the preview
    # the slit's tip is a node where it was drawn (a snapped cut ends on an old node)
    assert np.abs(v - [1.27, 1.6]).sum(1).min() < 1e-12
    assert len(s.scene.sheet.boundary_loops) == 1  # a slit from the border: one outline
    assert s.scene.sheet.n_nodes > n0
    ok(s, {"type": "undo"})
    assert s.scene.sheet.n_nodes == n0
    # snap true: the same message snaps to mesh edges instead
    ok(s, {"type": "cut_polyline", "points": line, "snap": True})
    assert np.abs(s.scene.sheet.vertices - [1.27, 1.6]).sum(1).min() > 0.1


def test_polyline_preview_is_cleared_by_cut_clear():
    s = small()
    ok(s, {"type": "cut_polyline_preview", "points": [[0.2, 0.2], [1.0, 1.0]]})
    version = s.version
    ok(s, {"type": "cut_clear"})
    assert s.state()["polyline_preview"] == [] and s.version > version
    assert not s.handle({"type": "cut_polyline"})["ok"]


@pytest.mark.parametrize(
    "name, kw",
    [
        ("square_twist.svg", {"unit_mm": 25.0, "edge_length": 0.5}),
        ("waterbomb.fold", {}),  # its own faces
        ("waterbomb.fold", {"edge_length": 0.2}),  # meshed anew
    ],
)
def test_import_crease_pattern_files(tmp_path, name, kw):
    if name.endswith(".svg"):
        pytest.importorskip("svgelements")
    shutil.copy(DATA / name, tmp_path / name)
    s = small(root=tmp_path)
    r = ok(s, {"type": "import", "path": name, **kw})
    ref = (
        sj.read_svg(DATA / name, **kw)
        if name.endswith(".svg")
        else sj.read_fold(DATA / name, **kw).scene
    )
    np.testing.assert_array_equal(s.scene.sheet.vertices, ref.sheet.vertices)
    np.testing.assert_array_equal(s.scene.sheet.triangles, ref.sheet.triangles)
    assert s.scene.creases == ref.creases and len(ref.creases) > 0
    assert r["result"] == {"n_nodes": ref.sheet.n_nodes, "n_creases": len(ref.creases)}
    assert s.x.shape == (ref.sheet.n_nodes, 3) and s.history.can_undo
    assert s.path is None  # saving still writes a scene file, never over the pattern
    ok(s, {"type": "undo"})
    assert s.scene.sheet.n_nodes == sj.Scene.rectangle(nx=4, ny=6).sheet.n_nodes


@pytest.mark.parametrize(
    "name, text, message",
    [
        ("broken.svg", "not xml <<", "not an SVG file"),
        (
            "nooutline.svg",
            '<svg xmlns="http://www.w3.org/2000/svg" width="10mm" height="10mm">'
            '<line x1="0" y1="0" x2="5" y2="5" stroke="red"/></svg>',
            "no black (outline) strokes",
        ),
        ("broken.fold", '{"vertices_coords": 3}', "vertices_coords"),
        ("notjson.fold", "{", ""),
    ],
)
def test_a_refused_pattern_file_gives_the_library_message_and_changes_nothing(
    tmp_path, name, text, message
):
    if name.endswith(".svg"):
        pytest.importorskip("svgelements")
    (tmp_path / name).write_text(text)
    s = small(root=tmp_path)
    before, version, x = s.scene, s.version, s.x.copy()
    r = s.handle({"type": "import", "path": name, "edge_length": 0.2})
    assert not r["ok"] and message in r["error"] and not r["error"].startswith("internal")
    assert s.scene is before and s.version == version and np.array_equal(s.x, x)
    assert not s.history.can_undo


def test_unit_mm_is_for_svg_files_only(tmp_path):
    shutil.copy(DATA / "waterbomb.fold", tmp_path / "w.fold")
    s = small(root=tmp_path)
    r = s.handle({"type": "import", "path": "w.fold", "unit_mm": 10.0})
    assert not r["ok"] and "SVG files only" in r["error"]
