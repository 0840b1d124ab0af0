"""The Jupyter widget drives the same session (needs anywidget; skipped without it)."""

import pytest

import shelljax as sj

pytest.importorskip("anywidget")


def test_widget_applies_ops_and_pushes_state_and_frames():
    from shelljax.editor import EditorWidget

    w = EditorWidget(sj.Scene.rectangle(nx=3, ny=4), simulate=False)
    sent = []
    w.send = lambda content, buffers=None: sent.append(content)
    try:
        assert "export default" in w._esm and "WebGL" in w._esm
        w._on_msg(w, {"kind": "hello"}, [])
        assert [m["kind"] for m in sent][:2] == ["state", "frame"]
        msg = {"type": "add_pin", "a": {"center": [0.3, 0.5]}, "b": {"center": [1.8, 0.5]}}
        w._on_msg(w, {"kind": "op", "id": 7, "msg": msg}, [])
        reply = next(m for m in sent if m["kind"] == "reply")
        assert reply["id"] == 7 and reply["reply"]["ok"] and len(w.session.scene.pins) == 1
        last_state = [m for m in sent if m["kind"] == "state"][-1]
        assert len(last_state["state"]["pins"]) == 1
        w._on_msg(w, {"kind": "op", "id": 8, "msg": {"type": "nope"}}, [])
        bad = next(m for m in sent if m["kind"] == "reply" and m["id"] == 8)
        assert not bad["reply"]["ok"] and "unknown message type" in bad["reply"]["error"]
        assert len(w.session.scene.pins) == 1
    finally:
        w.close()


def test_widget_tells_the_page_when_the_solver_settles():
    from shelljax.editor import EditorWidget

    w = EditorWidget(sj.Scene.rectangle(nx=3, ny=4), simulate=False)
    sent = []
    w.send = lambda content, buffers=None: sent.append(content)
    try:
        w._on_msg(w, {"kind": "hello"}, [])
        s = w.session
        real, pending = s._check, []
        s._check = lambda *args: pending.append(args)  # held back, as in its own thread
        while not s.settled:
            s.step()
        w._send_updates()
        assert sent[-1]["frame"]["phase"] == "checking"
        sent.clear()
        real(*pending[0])  # the checks end: no new positions, no design change
        w._send_updates()
        frames = [m["frame"] for m in sent if m["kind"] == "frame"]
        assert frames and frames[-1]["phase"] == "settled" and frames[-1]["checks"]
    finally:
        w.close()
