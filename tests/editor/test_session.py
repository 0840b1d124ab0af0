"""Editor session logic without a browser: operations, undo, validation, serialisation."""

import base64
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import counted_crossings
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


@pytest.mark.parametrize("lag", [0, 4])
def test_drag_frames_reuse_the_last_factorisation(lag):
    """With a lag, most frames of a drag gesture step with an earlier factorisation
    (contact-free: with self-contact a changed pair set is factorised anew)."""
    s = Session(sj.Scene.rectangle(nx=4, ny=6).without_self_contact(), iterations=1, lag=lag)
    p = s.x[3].copy()
    factorised = []
    for k in range(12):
        ok(s, {"type": "drag", "node": 3, "target": (p + [0.0, 0.0, 0.02 * k]).tolist()})
        assert s.step()
        factorised.append(s.stats["factorised"])
    assert all(factorised) if lag == 0 else sum(factorised) <= 12 // 2
    assert np.isfinite(s.x).all() and s.x[3, 2] > p[2] + 0.05  # the node follows the mouse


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


def test_drag_with_the_edge_director_model():
    """ "midedge_dof" carries edge angles inside its model: the editor sees nodes only."""
    s = small()
    ok(s, {"type": "bending", "model": "midedge_dof"})
    target = np.array([1.0, 0.2, 0.6])
    ok(s, {"type": "drag", "node": 3, "target": target.tolist()})
    d0 = np.linalg.norm(s.x[3] - target)
    assert s.step()
    assert s.x.shape == (s.scene.sheet.n_nodes, 3)
    assert np.all(np.isfinite(s.x)) and np.linalg.norm(s.x[3] - target) < d0 - 0.05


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


# ---------------------------------------------------------------- issue 16: designer's fixes
def test_a_cut_along_the_border_is_refused_and_adds_no_undo_step():
    s = small()
    before = s.scene
    for msg in (
        {"type": "cut", "nodes": [0, 4]},  # the bottom edge, node to node
        {"type": "cut_polyline", "points": [[0.0, 0.0], [1.2, 0.0]], "snap": False},
        {"type": "cut_polyline", "points": [[0.0, 0.0], [1.2, 0.0]], "snap": True},
    ):
        r = s.handle(msg)
        # the editor's words, or the library's own refusal of a free cut
        said = ("nothing to cut", "runs along no interior edge")
        assert not r["ok"] and any(w in r["error"] for w in said), (msg, r)
        assert s.scene is before and not s.history.can_undo
    ok(s, {"type": "cut", "nodes": [2, 2 + 5 * 3]})  # across the paper: cut
    assert s.scene.sheet.n_nodes > before.sheet.n_nodes and s.history.can_undo
    n = s.scene.sheet.n_nodes
    r = s.handle({"type": "cut", "nodes": [2, 2 + 5 * 3]})  # the same cut again: its sides
    assert not r["ok"] and s.scene.sheet.n_nodes == n


def test_a_pin_from_a_spot_to_itself_is_refused():
    s = small()
    r = s.handle({"type": "add_pin", "a": {"center": [1.0, 1.0]}, "b": {"center": [1.0, 1.0]}})
    assert not r["ok"] and "overlap" in r["error"] and "pin 1" in r["error"]
    r = s.handle({"type": "add_pin", "a": {"center": [1.0, 1.0]}, "b": {"center": [1.06, 1.0]}})
    assert not r["ok"] and s.scene.pins == ()
    ok(s, {"type": "add_pin", **PIN})
    r = s.handle({"type": "move_pin", "pin": 0, "handle": "b", "center": [0.32, 0.6]})
    assert not r["ok"] and "overlap" in r["error"]
    assert s.scene.pins[0].b.center == (1.8, 0.6) and s.history.current is s.scene


def test_errors_count_pins_from_one_and_print_plain_numbers():
    s = small()
    ok(s, {"type": "add_pin", **PIN})
    ok(s, {"type": "add_pin", "a": {"center": [1.07, 1.0]}, "b": {"center": [1.8, 2.6]}})
    r = s.handle({"type": "cut", "nodes": [2, 12]})  # through the second pin's handle a
    assert not r["ok"], r
    e = r["error"]
    assert "split pin 2" in e and "np." not in e and "pins=" not in e, e
    assert "move or delete the pin" in e
    r = s.handle({"type": "flip_pin", "pin": 1, "handle": "c"})  # not a protocol handle
    assert not r["ok"]
    r = s.handle({"type": "move_pin", "pin": 1, "handle": "a", "center": [5.0, 5.0]})
    assert "pin 2 handle a" in r["error"], r
    from shelljax.editor.session import user_message

    msg = "pin 0 at (np.float64(0.242527), np.float64(1.5)): dropped pins [0, 2]"
    assert user_message(msg) == "pin 1 at (0.242527, 1.5): dropped pins 1, 3"


def test_a_refused_edit_leaves_no_error_in_the_state_for_a_new_page():
    s = small()
    r = s.handle({"type": "flip_pin", "pin": 0, "handle": "a"})
    assert not r["ok"] and s.state()["error"] is None


def test_drags_are_released_and_held_one_by_one():
    s = small()
    for node, z in ((3, 0.5), (7, 0.6), (12, 0.7)):
        ok(s, {"type": "drag", "node": node, "target": [1.0, 1.0, z]})
        ok(s, {"type": "release", "node": node, "keep": True})
    st_ = s.state()["drags"]
    assert [d["node"] for d in st_] == [3, 7, 12] and all(d["permanent"] for d in st_)
    assert st_[1]["rest"] == s.scene.sheet.vertices[7].tolist()
    ok(s, {"type": "drag_permanent", "drag": 1, "permanent": False})
    assert [d.permanent for d in s.scene.drags] == [True, False, True]
    ok(s, {"type": "drag_permanent", "drag": 1})
    ok(s, {"type": "release_drag", "drag": 0})
    assert [d.point for d in s.scene.drags] == [7, 12]
    assert s.scene.drags[0].target == (1.0, 1.0, 0.6)
    ok(s, {"type": "undo"})
    assert [d.point for d in s.scene.drags] == [3, 7, 12]
    assert not s.handle({"type": "release_drag", "drag": 3})["ok"]
    ok(s, {"type": "release_all"})
    assert s.scene.drags == ()
    r = s.handle({"type": "release_all"})
    assert not r["ok"] and "no drags" in r["error"]


def test_the_default_sheet_weighs_what_paper_weighs():
    assert Session().scene.material.density == sj.designs.PAPER_DENSITY


def test_the_packaged_boat_settles_once_gravity_is_turned_on():
    """The editor's gravity toggle weighs the design as paper: the mast falls onto the table.

    (With the Material default density, 1.0, the boat had not settled after 6 minutes.)
    """
    scene, opts = sj.designs.design("boat")
    s = Session(scene, solve_options=opts)
    while s.step():
        pass
    assert s.settled and s.stats["status"] == "converged"
    ok(s, {"type": "gravity", "on": True})
    for _ in range(100):  # 20 iterations a step: ~350 iterations to rest
        if not s.step():
            break
    assert s.settled and s.stats["status"] == "converged", s.stats
    assert counted_crossings(s.scene, s.x) == 0 and s.checks["stable"], s.checks
    assert s.checks["intersection_free"] or s.checks["seams_only"], s.checks
    free = ~s.scene.fixed_mask
    assert s.x[free, 2].min() > 0.0  # on the table, not through it
    foot, tip = (s.scene.sheet.locate(np.array([p]))[0] for p in sj.designs.BOAT_MAST)
    d = s.scene.sheet.point_position(tip, s.x) - s.scene.sheet.point_position(foot, s.x)
    assert d[2] < 0.3 * np.linalg.norm(d)  # the mast lies down (it stood upright before)


def test_surface_point_drags_have_their_template_position():
    s = Session(sj.designs.design("crown")[0])
    st_ = s.state()
    assert len(st_["drags"]) == 14 and all(d["node"] is None for d in st_["drags"])
    sheet = s.scene.sheet
    for d, drag in zip(st_["drags"], s.scene.drags, strict=True):
        p = drag.point
        want = np.asarray(p.weights) @ sheet.vertices[sheet.triangles[p.triangle]]
        np.testing.assert_allclose(d["rest"], want)


def test_creases_are_in_the_state_with_their_fold_angle():
    s = Session(sj.Scene.rectangle(nx=4, ny=6).crease((6, 7), 0.5).crease((11, 12), -0.5))
    assert sorted(map(tuple, s.state()["creases"])) == [(6, 7, 0.5), (11, 12, -0.5)]


def test_settled_frames_report_the_phase_status_and_checks():
    s = small()
    ok(s, {"type": "drag", "node": 3, "target": [1.0, 0.2, 0.5]})
    ok(s, {"type": "release", "node": 3, "keep": True})
    assert s.frame()["phase"] == "solving"
    info = s.frame()["info"]
    for _ in range(20):
        s.step()
        if s.settled:
            break
    f = s.frame()
    assert f["settled"] and f["phase"] == "settled" and f["info"] > info
    assert f["status"] in ("converged", "converged_roundoff") and f["iteration"] > 0
    assert f["checks"]["intersection_free"] is True and f["checks"]["stable"] is True
    assert isinstance(f["checks"]["min_eigenvalue"], float)
    ok(s, {"type": "material", "kb": 0.01})  # an edit: solving again, no old checks
    f = s.frame()
    assert f["phase"] == "solving" and f["checks"] is None and f["iteration"] == 0


def test_the_shape_is_saved_with_the_scene_and_is_the_start_when_reopened(tmp_path):
    s = small(root=tmp_path)
    ok(s, {"type": "drag", "node": 3, "target": [1.0, 0.2, 0.5]})
    ok(s, {"type": "release", "node": 3, "keep": True})
    for _ in range(20):
        s.step()
        if s.settled:
            break
    assert np.abs(s.x[:, 2]).max() > 0.1
    ok(s, {"type": "save", "path": "shape.json"})
    data = json.loads((tmp_path / "shape.json").read_text())
    assert data["state"]["version"] == 1 and len(data["state"]["x"]) == s.scene.sheet.n_nodes
    saved = s.x.copy()
    for msg in ({"type": "load", "path": "shape.json"}, {"type": "load", "scene": data}):
        t = small(root=tmp_path)
        r = ok(t, msg)
        assert r["result"]["stored_shape"] is True
        np.testing.assert_allclose(t.x, saved)
        assert not t.settled
        t.step()  # it starts where it was: at the equilibrium already
        assert t.settled and np.abs(t.x - saved).max() < 1e-6
    # a file without a shape starts flat
    del data["state"]
    t = small(root=tmp_path)
    assert ok(t, {"type": "load", "scene": data})["result"]["stored_shape"] is False
    np.testing.assert_array_equal(t.x, t.scene.initial_state())


def test_the_phase_says_compiling_while_a_new_kind_of_scene_compiles():
    s = small()
    asm = s.scene.drag(3, (0.0, 0.0, 1.0)).compile().assembler  # a kind not compiled yet
    seen = []
    energy = asm.energy

    def spy(x):  # what a frame sent now would say
        seen.append(s.frame()["phase"])
        return energy(x)

    asm.energy = spy
    info = s.info_id
    s._warm_up(asm)
    assert seen == ["compiling"] and s.frame()["phase"] == "solving" and s.info_id >= info + 2
    seen.clear()
    s._warm_up(asm)  # compiled already: no compiling phase
    assert seen == []


def test_contact_switches_on_and_off_as_undo_steps():
    s = small()
    ok(s, {"type": "contact", "self": True})
    assert s.scene.self_contact is not None and s.state()["self_contact"]
    ok(s, {"type": "contact", "ground": True})
    assert s.scene.ground is not None and s.scene.ground.height == 0.0 and s.state()["ground"]
    v = s.version
    ok(s, {"type": "contact", "self": True})  # no change: no undo step
    assert s.version == v
    ok(s, {"type": "contact", "self": False, "ground": False})
    assert s.scene.self_contact is None and s.scene.ground is None
    ok(s, {"type": "undo"})
    assert s.scene.self_contact is not None and s.scene.ground is not None


def _settle_watching_frames(s, look, steps: int = 200) -> None:
    """Step s until settled, calling look(frame) at every published frame (each one
    notifies: what would a page get now?)."""
    notify = s.changed.notify_all

    def spy():
        look(s.frame())
        notify()

    s.changed.notify_all = spy
    for _ in range(steps):
        s.step()
        if s.settled:
            break


def test_from_the_flat_sheet_pins_close_in_stages_as_sj_solve_does(tmp_path):
    from shelljax.demos import DEMOS

    scene, _ = DEMOS["tube"]()  # flat: plain Newton folds a figure-eight (0.365)
    # contact-free: the closing's stages themselves (with self-contact the plain solve
    # does not cross but jams; the contact phase's frames: the next test but one)
    scene = scene.without_self_contact()
    s = Session(scene, root=tmp_path, solve_options={"stages": 4})
    assert s.stages == 4
    stages = set()

    def look(f):
        if f["stage"] is not None:
            stages.add(f["stage"])
            assert f["stages"] == 4

    _settle_watching_frames(s, look)
    assert s.settled and stages == {0, 1, 2, 3}
    ref = sj.solve(scene, check=False, stages=4, max_step=0.1)
    plain = sj.solve(scene, check=False, close=False, max_step=0.1)
    # the round tube of the library's own solve, not the plain solve's figure-eight
    assert sj.energy(scene, s.x) == pytest.approx(ref.energy, rel=1e-4)
    assert plain.energy > 2 * ref.energy
    ok(s, {"type": "save", "path": "tube.json"})  # the design's options go with it
    assert json.loads((tmp_path / "tube.json").read_text())["solve"] == {"stages": 4}
    ok(s, {"type": "material", "kb": 0.0009})  # an edit goes on from the shape: no stages
    stages.clear()
    while not s.settled:
        s.step()
    assert stages == set()


def test_a_net_opened_flat_folds_first_then_closes_its_pins():
    # the cube's net (coarse, contact-free): the page hears the fold stage (-1: creases
    # folding, pins slack) before the pins' stages, and the box closes as sj.solve's
    from shelljax.designs import cube_net

    scene = cube_net(edge_length=0.25).without_self_contact()
    s = Session(scene, solve_options={"stages": 3})
    seen = []

    def look(f):
        if f["stage"] is not None and (not seen or seen[-1] != f["stage"]):
            seen.append(f["stage"])

    _settle_watching_frames(s, look, steps=100)
    assert s.settled and seen == [-1, 0, 1, 2], seen
    ref = sj.solve(scene, check=False, stages=3, max_step=0.1)
    assert sj.energy(scene, s.x) == pytest.approx(ref.energy, rel=1e-6, abs=1e-12)


def test_the_closing_from_flat_restarts_as_the_design_file_says():
    # the design's "restarts" (the packaged animal head has 4): the thesis' three-pin tube
    # crosses itself from every start, so the settle closes once more from a perturbed
    # start and ends where sj.solve with the same options does
    from shelljax.demos import tube

    three, opts = tube(8, 12, pins=3)
    three = three.without_self_contact()  # (with self-contact it closes without crossing)
    s = Session(three, solve_options={"restarts": 1, "stages": 5})
    assert s.restarts == 1 and Session(three).restarts == 0
    s.check_settled = False
    while s.step():
        pass
    ref = sj.solve(three, check=False, restarts=1, **opts)
    assert {rec["restart"] for rec in ref.history} == {0, 1}
    assert s.settled and sj.energy(three, s.x) == pytest.approx(ref.energy, rel=1e-6)
    assert s.iteration == ref.iterations  # a frame for every iteration of both tries


def test_with_self_contact_the_page_hears_the_contact_free_closing_then_the_contact_phase(
    tmp_path,
):
    from shelljax.demos import DEMOS

    scene, _ = DEMOS["tube"]()
    scene = scene.with_self_contact()
    s = Session(scene, root=tmp_path)
    seen = []

    def look(f):
        if f["phase"] == "solving" and f["contact_phase"] is not None:
            seen.append((f["contact_phase"], f["stage"], f["seam_order"]))

    _settle_watching_frames(s, look)
    assert s.settled
    phases = [p for p, _, _ in seen]
    assert phases and phases[0] == 0 and phases[-1] == 1 and phases == sorted(phases)
    # the free closing's stages, then the solves putting its seam's layers in one order
    free = [(st, o) for p, st, o in seen if p == 0]
    assert all((st is None) != (o is None) for st, o in free)
    k = next(i for i, (st, _) in enumerate(free) if st is None)
    assert all(st is not None for st, _ in free[:k]) and all(st is None for st, _ in free[k:])
    assert all(o is None for p, _, o in seen if p == 1)
    # settled at an equilibrium of the contact model (pins resting at d̂), through nothing
    m = scene.compile()
    assert np.abs(m.gradient(s.x, eliminate=True)).max() < 1e-5
    assert s.checks["intersection_free"] and s.checks["stable"], s.checks
    assert s.frame()["contact_phase"] is None  # settled: no closing any more


def test_frames_carry_the_stretch_when_asked():
    s = small()
    assert "stretch" not in s.frame()
    ok(s, {"type": "view", "stretch": True})
    f = s.frame()
    dev = np.frombuffer(base64.b64decode(f["stretch"]), "<f4")
    # the start: nearly flat (a slight bump), nearly unstretched
    assert dev.shape == (s.scene.sheet.n_triangles,) and f["stretch_max"] < 1e-3
    s.x[7] += [0.0, 0.0, 0.3]  # lift a node: its triangles stretch
    lo, hi = sj.export.principal_stretches(s.scene, s.x)
    dev = np.frombuffer(base64.b64decode(s.frame()["stretch"]), "<f4")
    np.testing.assert_allclose(dev, np.maximum(hi - 1, 1 - lo), rtol=1e-6)
    assert dev.max() > 0.01 and not s.history.can_undo
    ok(s, {"type": "view", "stretch": False})
    assert "stretch" not in s.frame()


def test_export_template_with_fold_hints_and_glue_tabs(tmp_path):
    s = small(root=tmp_path)
    ok(s, {"type": "add_pin", **PIN})
    s.x[:, 2] = 0.6 * np.abs(s.scene.sheet.vertices[:, 0] - 1.05)  # folded along x = 1.05
    plain = ok(s, {"type": "export_template", "format": "svg", "path": "plain.svg"})
    hinted = ok(
        s,
        {
            "type": "export_template",
            "format": "svg",
            "path": "hinted.svg",
            "fold_hints": True,
            "glue_tabs": True,
        },
    )
    assert plain["result"]["pages"] == hinted["result"]["pages"] == 1
    a, b = (tmp_path / "plain.svg").read_text(), (tmp_path / "hinted.svg").read_text()
    assert len(b) > len(a)  # the fold line is drawn
    r = s.handle({"type": "export_template", "paper": "B9"})
    assert not r["ok"] and "paper" in r["error"]


def test_an_edit_carries_the_bent_shape_over_to_the_new_sheet():
    """A cut keeps every node where it was; a free cut's new nodes on the drawn line lie
    on the bent sheet (interpolated), not at their nearest old node."""
    s = small()
    v = s.scene.sheet.vertices
    s.x = np.column_stack([v[:, 0], np.sin(v[:, 1]), 1.0 - np.cos(v[:, 1])])  # rolled
    old = s.scene
    ok(s, {"type": "cut_preview", "nodes": [2, 2 + 3 * 5]})
    ok(s, {"type": "cut"})
    w = s.scene.sheet.vertices
    np.testing.assert_array_equal(
        s.x, np.column_stack([w[:, 0], np.sin(w[:, 1]), 1 - np.cos(w[:, 1])])
    )
    ok(s, {"type": "undo"})
    assert s.scene.sheet.n_nodes == old.sheet.n_nodes
    s.x = np.column_stack([v[:, 0], np.sin(v[:, 1]), 1.0 - np.cos(v[:, 1])])
    ok(s, {"type": "cut_polyline", "points": [[0.9, -0.01], [1.27, 1.6]], "snap": False})
    w = s.scene.sheet.vertices
    want = np.column_stack([w[:, 0], np.sin(w[:, 1]), 1.0 - np.cos(w[:, 1])])
    # interpolation in the old triangles: second-order close to the rolled surface
    assert np.abs(s.x - want).max() < 0.05


def test_the_fold_fraction_folds_every_crease_part_way_and_undoes():
    scene = sj.Scene.rectangle(nx=4, ny=6)
    edges = scene.sheet.edges[scene.sheet.hinge_edges][:6]
    for k, (a, b) in enumerate(edges):
        scene = scene.crease((int(a), int(b)), 0.8 if k % 2 else -0.6)
    s = Session(scene)
    full = [c.rest_angle for c in s.scene.creases]
    assert s.state(sheet=False)["fold_fraction"] == 1.0
    ok(s, {"type": "fold_fraction", "value": 0.25})
    assert [c.rest_angle for c in s.scene.creases] == [0.25 * a for a in full]
    assert s.state(sheet=False)["fold_fraction"] == pytest.approx(0.25)
    ok(s, {"type": "fold_fraction", "value": 0.0})  # flat, and back: the reference stays
    assert s.state(sheet=False)["fold_fraction"] == 0.0
    ok(s, {"type": "fold_fraction", "value": 1.0})
    assert [c.rest_angle for c in s.scene.creases] == full
    ok(s, {"type": "undo"})
    assert s.state(sheet=False)["fold_fraction"] == 0.0
    ok(s, {"type": "undo"})
    assert s.state(sheet=False)["fold_fraction"] == pytest.approx(0.25)
    for bad, why in ((1.5, "between 0 and 1"), (-0.1, "between 0 and 1")):
        r = s.handle({"type": "fold_fraction", "value": bad})
        assert not r["ok"] and why in r["error"], r
    assert s.state(sheet=False)["fold_fraction"] == pytest.approx(0.25)
    plain = small()
    assert plain.state(sheet=False)["fold_fraction"] is None
    r = plain.handle({"type": "fold_fraction", "value": 0.5})
    assert not r["ok"] and "no creases to fold" in r["error"], r


def test_a_settled_scene_compiles_a_first_drag_and_pin_ahead_quietly(monkeypatch):
    import threading

    import jax

    from shelljax.assembly import Assembler, compile_count
    from shelljax.model import MODELS

    s = small()
    s.step()
    s.scene.compile()
    jax.clear_caches()  # nothing of a drag or pin compiled for this sheet
    before, models = compile_count(), len(MODELS)
    phases = []
    energy = Assembler.energy

    def spy(asm, x):
        phases.append(s.frame()["phase"])
        return energy(asm, x)

    monkeypatch.setattr(Assembler, "energy", spy)
    s._warm_ahead(s.scene, threading.Event())
    monkeypatch.undo()
    assert compile_count() > before  # the guesses compiled
    assert len(phases) == 2 and "compiling" not in phases  # quietly: the page not told
    assert len(MODELS) == models  # through models of their own, not the cache
    # a first drag and a first pin now trace nothing
    after = compile_count()
    x = s.x
    pin = (sj.Handle((0.3, 0.6)), sj.Handle((1.8, 2.4)))
    for scene in (s.scene.drag(5, (0.5, 0.5, 0.3)), s.scene.add_pin(*pin)):
        asm = scene.compile().assembler
        asm.energy(x)
        asm.energy_gradient(x)
        asm.evaluate(x, "gauss-newton")
    assert compile_count() == after
    # a scene with both has nothing to guess (its own kernels, never compiled, would
    # count: a guess made anyway fails this)
    t = Session(s.scene.drag(5, (0.5, 0.5, 0.3)).add_pin(*pin))
    after = compile_count()
    t._warm_ahead(t.scene, threading.Event())
    assert compile_count() == after


@pytest.mark.parametrize("contact", [False, True])
def test_an_edit_of_a_settled_scene_settles_to_a_minimum_with_the_exact_hessian(contact):
    """The opening settle is sj.solve's (hybrid, closing in stages); an edit from a settled
    shape takes the exact Hessian made definite: the same minimum as sj.solve's from the
    same start in fewer iterations (a pin moved 0.05 on this tube: 30 against 157; at
    20x30 32 against 61; with self-contact, since 2026-12-24, 24 against the hybrid's 47,
    measured from a start whose tab crossed in an X; from one in order, 13 against 15)."""
    from shelljax.demos import tube

    scene, opts = tube(10, 15, pins=8)
    scene = scene if contact else scene.without_self_contact()
    start = sj.solve(scene, **opts).x
    s = Session(scene)
    s.check_settled = False
    s.start_from(start)
    while s.step():
        pass
    assert s.settled and not s.opening
    used = []
    # the Hessian of each iteration's frame (a settled state's stats keep the last one)
    look = lambda f: s.stats["status"] == "running" and used.append(s.stats["hessian"])  # noqa: E731
    before = s.iteration
    ok(s, {"type": "move_pin", "pin": 4, "handle": "b", "center": [2.02, 1.7375]})
    _settle_watching_frames(s, look)
    assert s.settled and s.stats["status"] == "converged"
    assert set(used) == {"exact"}, used
    moved = scene.move_pin(4, "b", (2.02, 1.7375))
    ref = sj.solve(moved, start, check=False, **opts)
    assert sj.energy(moved, s.x) == pytest.approx(ref.energy, rel=1e-8)
    # (contact-free 30 against 157 here; with self-contact 13 against 15: from a start
    # whose tab layers lie in order, since 2026-12-25; 14 against 24 from a crossed one)
    assert s.iteration - before < ref.iterations / (1 if contact else 2)
    m = moved.compile()
    res = m.solve(s.x, check=False)
    assert res.iterations <= 1  # s.x is the equilibrium
    m.check(res)
    assert res.stable and counted_crossings(moved, res.x) == 0
    # a cut (a new sheet, its state transferred) settles with the hybrid, as sj.solve
    used.clear()
    ok(s, {"type": "cut_polyline", "points": [[1.05, 3.0], [1.05, 2.6]]})
    _settle_watching_frames(s, look)
    assert s.settled and s.stats["status"] == "converged"
    assert used[0] == "gauss-newton", used
