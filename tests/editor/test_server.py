"""The editor's HTTP server: routes, loopback-only guards, message rejection, CLI."""

import http.client
import json
import re
import subprocess
import sys

import pytest

import shelljax as sj
from shelljax.editor import EditorServer, Session


@pytest.fixture
def server(tmp_path):
    srv = EditorServer(Session(sj.Scene.rectangle(nx=3, ny=4), root=tmp_path), simulate=False)
    srv.start()
    yield srv
    srv.stop()


def request(srv, method, path, body=None, headers=None):
    host, port = srv.server_address[:2]
    c = http.client.HTTPConnection(host, port, timeout=30)
    c.request(method, path, body=body, headers=headers or {})
    r = c.getresponse()
    data = r.read()
    c.close()
    return r.status, r.getheader("Content-Type"), data


def op(srv, msg, **headers):
    h = {"Content-Type": "application/json", **headers}
    status, _, data = request(srv, "POST", "/api/op", json.dumps(msg), h)
    return status, json.loads(data)


def test_serves_the_page_and_state(server):
    status, ctype, body = request(server, "GET", "/")
    assert status == 200 and ctype.startswith("text/html") and b"editor.js" in body
    status, ctype, body = request(server, "GET", "/editor.js")
    assert status == 200 and ctype.startswith("text/javascript") and b"getContext" in body
    page = body + request(server, "GET", "/")[2]
    assert not re.search(rb"https?://|//cdn|src=[\"']//", page)  # nothing fetched from elsewhere
    status, _, body = request(server, "GET", "/api/state")
    assert status == 200 and len(json.loads(body)["triangles"]) == 24
    assert request(server, "GET", "/../pyproject.toml")[0] == 404
    assert server.server_address[0] == "127.0.0.1"


def test_ops_apply_and_bad_requests_are_refused(server):
    s = server.session
    status, r = op(
        server, {"type": "add_pin", "a": {"center": [0.3, 0.5]}, "b": {"center": [1.8, 0.5]}}
    )
    assert status == 200 and r["ok"] and len(s.scene.pins) == 1
    before = s.scene
    assert op(server, {"type": "shell", "cmd": "rm"})[0] == 400
    assert op(server, {"type": "flip_pin", "pin": 3, "handle": "a"}) == (
        200,
        {"ok": False, "error": "no pin 3: the scene has 1 pins"},
    )
    status, _, _ = request(server, "POST", "/api/op", "type=undo", {"Content-Type": "text/plain"})
    assert status == 415
    assert op(server, {"type": "undo"}, Origin="http://evil.example")[0] == 403
    assert request(server, "GET", "/api/state", headers={"Host": "evil.example"})[0] == 403
    assert s.scene is before


def test_event_stream_sends_state_then_frame(server):
    host, port = server.server_address[:2]
    c = http.client.HTTPConnection(host, port, timeout=30)
    c.request("GET", "/api/events")
    r = c.getresponse()
    assert r.getheader("Content-Type") == "text/event-stream"
    events = []
    while len(events) < 2:
        line = r.fp.readline()
        if line.startswith(b"event:"):
            events.append(line.split()[1].decode())
    c.close()
    assert events == ["state", "frame"]


def test_cli_edit_prints_the_url_and_serves(tmp_path):
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "shelljax.cli",
            "edit",
            str(tmp_path / "new.json"),
            "--port",
            "0",
            "--no-browser",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        line = p.stdout.readline()
        assert "editor at http://127.0.0.1:" in line
        url = line.split("editor at ")[1].split()[0]
        host, port = url.split("//")[1].strip("/").split(":")
        c = http.client.HTTPConnection(host, int(port), timeout=30)
        c.request("GET", "/api/state")
        assert json.loads(c.getresponse().read())["path"].endswith("new.json")
    finally:
        p.terminate()
        p.wait(timeout=30)
