"""The editor's HTTP server: routes, token, strict Host/Origin, bodies, timeouts, Save, CLI.

Every test talks to a real server on 127.0.0.1 (an ephemeral port) with http.client or
raw sockets; socket timeouts keep each one bounded.
"""

import http.client
import json
import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import shelljax as sj
from shelljax.editor import EditorServer, Session

PIN = {"type": "add_pin", "a": {"center": [0.3, 0.5]}, "b": {"center": [1.8, 0.5]}}


def make(tmp_path, **kw):
    session = Session(sj.Scene.rectangle(nx=3, ny=4), path=tmp_path / "design.json")
    return EditorServer(session, simulate=False, **kw).start()


@pytest.fixture
def server(tmp_path):
    srv = make(tmp_path)
    yield srv
    srv.stop()


@pytest.fixture
def quick(tmp_path):
    """A server with a short socket timeout and few connections (timeout/limit tests)."""
    srv = make(tmp_path, request_timeout=0.5, max_connections=4)
    yield srv
    srv.stop()


def request(srv, method, path, body=None, headers=None, token=True):
    host, port = srv.server_address[:2]
    h = {"X-Shelljax-Token": srv.token} if token else {}
    h.update(headers or {})
    c = http.client.HTTPConnection(host, port, timeout=10)
    c.request(method, path, body=body, headers=h)
    r = c.getresponse()
    data = r.read()
    c.close()
    return r.status, r.getheader("Content-Type"), data


def op(srv, msg, token=True, **headers):
    h = {"Content-Type": "application/json", **headers}
    status, _, data = request(srv, "POST", "/api/op", json.dumps(msg), h, token)
    return status, json.loads(data)


def raw(srv, data: bytes, close_write: bool = False, timeout: float = 5.0) -> bytes:
    """Send ``data`` on a fresh socket; everything the server answers until it closes."""
    s = socket.create_connection(srv.server_address[:2], timeout=timeout)
    try:
        s.sendall(data)
        if close_write:
            s.shutdown(socket.SHUT_WR)
        out = b""
        while chunk := s.recv(65536):
            out += chunk
        return out
    except TimeoutError:
        return out
    finally:
        s.close()


def post_head(srv, n: int, token=True, close=True) -> bytes:
    port = srv.server_address[1]
    h = f"POST /api/op HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n"
    h += "Content-Type: application/json\r\n" + ("Connection: close\r\n" if close else "")
    if token:
        h += f"X-Shelljax-Token: {srv.token}\r\n"
    return (h + f"Content-Length: {n}\r\n\r\n").encode()


def reply(data: bytes):
    """(status, JSON body) of one raw HTTP reply."""
    assert data, "no reply: the request handler died"
    head, _, body = data.partition(b"\r\n\r\n")
    return int(head.split()[1]), json.loads(body)


def test_serves_the_page_with_its_token(server):
    status, ctype, page = request(server, "GET", "/?token=" + server.token, token=False)
    assert status == 200 and ctype.startswith("text/html") and b"editor.js" in page
    assert f'<meta name="shelljax-token" content="{server.token}">'.encode() in page
    assert request(server, "GET", "/", token=False)[0] == 403
    assert request(server, "GET", "/?token=" + "x" * 43, token=False)[0] == 403
    status, ctype, js = request(server, "GET", "/editor.js", token=False)
    assert status == 200 and ctype.startswith("text/javascript") and b"getContext" in js
    assert b"X-Shelljax-Token" in js  # every fetch sends it
    assert not re.search(rb"https?://|//cdn|src=[\"']//", js + page)  # nothing from elsewhere
    status, _, body = request(server, "GET", "/api/state")
    assert status == 200 and len(json.loads(body)["triangles"]) == 24
    assert request(server, "GET", "/../pyproject.toml")[0] == 404
    assert server.server_address[0] == "127.0.0.1"
    assert server.url == server.base_url + "?token=" + server.token
    other = make(server.session.root)  # a fresh token per server
    try:
        assert other.token != server.token and len(server.token) >= 32
    finally:
        other.stop()


def test_api_needs_the_token(server):
    s = server.session
    assert op(server, PIN, token=False) == (403, {"ok": False, "error": "missing or wrong token"})
    assert op(server, PIN, token=False, **{"X-Shelljax-Token": "0" * 43})[0] == 403
    assert op(server, PIN, token=False, **{"X-Shelljax-Token": ""})[0] == 403
    # the token in the query is for GETs (EventSource, download links) only
    h = {"Content-Type": "application/json"}
    status, _, _ = request(server, "POST", "/api/op?token=" + server.token, "{}", h, False)
    assert status == 403
    assert not s.scene.pins
    for path in ("/api/state", "/api/frame", "/api/events", "/api/scene.json"):
        assert request(server, "GET", path, token=False)[0] == 403, path
    status, _, body = request(server, "GET", "/api/scene.json?token=" + server.token, token=False)
    assert status == 200 and json.loads(body)["format"] == "shelljax-scene"
    assert op(server, PIN)[0] == 200 and len(s.scene.pins) == 1


def test_ops_apply_and_bad_requests_are_refused(server):
    s = server.session
    status, r = op(server, PIN)
    assert status == 200 and r["ok"] and len(s.scene.pins) == 1
    before = s.scene
    assert op(server, {"type": "shell", "cmd": "rm"})[0] == 400
    assert op(server, {"type": "flip_pin", "pin": 3, "handle": "a"}) == (
        200,
        {"ok": False, "error": "no pin 4: the scene has 1 pins"},  # numbered as on the page
    )
    status, _, _ = request(server, "POST", "/api/op", "type=undo", {"Content-Type": "text/plain"})
    assert status == 415
    assert s.scene is before


def test_host_and_origin_are_checked_exactly(server):
    port = server.server_address[1]
    s = server.session
    for host in (f"127.0.0.1:{port}", f"localhost:{port}", f"[::1]:{port}"):
        assert request(server, "GET", "/api/state", headers={"Host": host})[0] == 200, host
    for host in (
        f"127.0.0.1:{port}@evil.com",
        f"evil.com:{port}",
        f"127.0.0.1:{port + 1}",
        "127.0.0.1",
        f"127.0.0.1.evil.com:{port}",
        f"[::1]evil:{port}",
        "",
    ):
        assert request(server, "GET", "/api/state", headers={"Host": host})[0] == 403, host
    assert op(server, {"type": "undo"}, Origin="http://evil.example")[0] == 403
    for origin in (
        f"https://127.0.0.1:{port}",
        f"ftp://127.0.0.1:{port}",
        f"//127.0.0.1:{port}",
        f"http://127.0.0.1:{port}@evil.com",
        f"http://127.0.0.1:{port}/",
        f"http://127.0.0.1:{port + 1}",
        "null",
    ):
        assert op(server, PIN, Origin=origin)[0] == 403, origin
    assert not s.scene.pins
    assert op(server, PIN, Origin=f"http://localhost:{port}")[0] == 200


def test_bad_bodies_get_400_and_the_server_keeps_serving(server):
    s = server.session
    for body in (b'{"type": "undo\xff\xfe"}', b"\xef\xbb\xbf" + b"\xc3(", b"[" * 100_000):
        status, r = reply(raw(server, post_head(server, len(body)) + body))
        assert status == 400 and not r["ok"] and "rejected message" in r["error"], r
    for body in (b"1e99", json.dumps(json.dumps(PIN)).encode(), json.dumps("[" * 100_000).encode()):
        status, r = reply(raw(server, post_head(server, len(body)) + body))
        assert status == 400 and "JSON object" in r["error"], r
    body = b'{"type": "undo", "n": ' + b"1" * 5000 + b"}"  # int too long for Python
    assert reply(raw(server, post_head(server, len(body)) + body))[0] == 400
    assert op(server, PIN)[0] == 200 and len(s.scene.pins) == 1


def test_a_short_body_is_never_applied(quick):
    s = quick.session
    body = json.dumps(PIN).encode()
    # the client closes its side after fewer bytes than Content-Length
    status, r = reply(raw(quick, post_head(quick, len(body) + 8) + body, close_write=True))
    assert status == 400 and "shorter than its Content-Length" in r["error"]
    # the client stalls: the server times out (request_timeout=0.5) and refuses it
    t0 = time.monotonic()
    status, r = reply(raw(quick, post_head(quick, len(body) + 8) + body))
    assert status == 408 and time.monotonic() - t0 < 4
    assert not s.scene.pins
    # exactly Content-Length bytes are read: the next request follows on the connection
    two = post_head(quick, len(body), close=False) + body + post_head(quick, 17)
    two += b'{"type": "undo"}\n'
    c = socket.create_connection(quick.server_address[:2], timeout=5)
    c.sendall(two)
    f = c.makefile("rb")
    codes = []
    for _ in range(2):
        codes.append(int(f.readline().split()[1]))
        n = 0
        while (line := f.readline()) != b"\r\n":
            if line.lower().startswith(b"content-length:"):
                n = int(line.split(b":")[1])
        f.read(n)
    c.close()
    assert codes == [200, 200] and not s.scene.pins  # added, then undone


def test_body_size_and_length_limits(tmp_path):
    srv = make(tmp_path, max_body=1000)
    try:
        status, r = reply(raw(srv, post_head(srv, 1001)))  # refused before any body is read
        assert status == 413 and "1000 bytes" in r["error"]
        head = post_head(srv, 0).replace(b"Content-Length: 0\r\n", b"")
        assert reply(raw(srv, head))[0] == 411
        chunked = head.replace(b"\r\n\r\n", b"\r\nTransfer-Encoding: chunked\r\n\r\n")
        assert reply(raw(srv, chunked + b"2\r\n{}\r\n0\r\n\r\n"))[0] == 411
        for length in (b"-5", b"1e3", b"\xb2", b"9" * 5000, b"2\r\nContent-Length: 2"):
            bad = post_head(srv, 0).replace(b"Content-Length: 0", b"Content-Length: " + length)
            assert reply(raw(srv, bad + b"{}"))[0] == 411, length
        assert not srv.session.scene.pins
    finally:
        srv.stop()


def test_half_open_connections_time_out_and_threads_stay_bounded(quick):
    base = threading.active_count()
    socks, peak = [], 0
    try:
        for _ in range(40):  # half-open: a request line, then nothing
            c = socket.create_connection(quick.server_address[:2], timeout=5)
            c.sendall(b"GET /api/state HTTP/1.1\r\n")
            socks.append(c)
            peak = max(peak, threading.active_count())
        time.sleep(0.2)
        assert max(peak, threading.active_count()) <= base + 4  # max_connections=4
        # each one is answered 503 at once, or served and closed by the 0.5 s timeout
        replies = [c.recv(65536) for c in socks]
        assert all(r == b"" or r.startswith(b"HTTP/1.1 503") for r in replies), replies
        assert sum(r.startswith(b"HTTP/1.1 503") for r in replies) >= 20
        t0 = time.monotonic()
        while threading.active_count() > base and time.monotonic() - t0 < 5:
            time.sleep(0.05)
        assert threading.active_count() <= base
    finally:
        for c in socks:
            c.close()
    assert request(quick, "GET", "/api/state")[0] == 200


def test_save_writes_only_the_scene_file_or_new_json_files(server):
    root = server.session.root
    notes = root / "notes.txt"
    notes.write_text("my notes")
    other = root / "other.json"
    other.write_text('{"not": "a scene of this session"}')
    op(server, PIN)
    for path in ("notes.txt", "other.json", str(other), "new.txt", "sub"):
        if path == "sub":
            (root / "sub").mkdir()
        status, r = op(server, {"type": "save", "path": path})
        assert status == 200 and not r["ok"] and "Save writes only to" in r["error"], r
    assert notes.read_text() == "my notes"
    assert other.read_text() == '{"not": "a scene of this session"}'
    assert not (root / "new.txt").exists()
    # the scene file it was opened with (the default), and new .json files, once made
    assert op(server, {"type": "save"})[1]["ok"] and (root / "design.json").exists()
    assert op(server, {"type": "save", "path": "copy.json"})[1]["ok"]
    assert op(server, {"type": "save", "path": "copy.json"})[1]["ok"]  # its own file
    assert op(server, {"type": "save"})[1]["result"]["path"] == str(root / "copy.json")
    assert op(server, {"type": "save", "path": "design.json"})[1]["ok"]
    # a file that already existed when loaded is not the editor's to overwrite
    other.write_text((root / "copy.json").read_text())
    assert op(server, {"type": "load", "path": "other.json"})[1]["ok"]
    assert not op(server, {"type": "save"})[1]["ok"]
    assert not op(server, {"type": "save", "path": "../outside.json"})[1]["ok"]
    assert not (root.parent / "outside.json").exists()


def test_event_stream_sends_state_then_frame(server):
    host, port = server.server_address[:2]
    c = http.client.HTTPConnection(host, port, timeout=10)
    c.request("GET", "/api/events?token=" + server.token)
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
        m = re.search(r"editor at http://127\.0\.0\.1:(\d+)/\?token=([\w-]+)", line)
        assert m, line
        port, token = int(m[1]), m[2]
        c = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
        c.request("GET", "/api/state", headers={"X-Shelljax-Token": token})
        assert json.loads(c.getresponse().read())["path"].endswith("new.json")
        c.request("GET", "/api/state")
        assert c.getresponse().status == 403
    finally:
        p.terminate()
        p.wait(timeout=30)


def test_edit_a_packaged_design_by_name(tmp_path, monkeypatch):
    from shelljax.editor.server import open_design

    monkeypatch.chdir(tmp_path)
    want = sj.designs.design("crown")[0]
    scene, path, x, note, _ = open_design("crown")
    assert scene.pins == want.pins and scene.drags == want.drags and x is None
    assert path == Path("crown.json") and "packaged design crown" in note
    scene, path, _, _, opts = open_design("animal")
    stages = sj.designs.design("animal_head")[1]["stages"]  # the file's own solve options
    assert len(scene.drags) == 28 and path.name == "animal_head.json" and opts["stages"] == stages
    # once saved there, the name opens the user's file, with its stored shape
    s = Session(want, path=tmp_path / "crown.json")
    s.x[:, 2] += 0.25
    assert s.handle({"type": "save"})["ok"]
    scene, path, x, note, _ = open_design("crown")
    assert path.resolve() == tmp_path / "crown.json" and "stored shape" in note
    np.testing.assert_allclose(x, s.x)
    assert open_design("elsewhere/new.json")[0] is None  # a new file: the default sheet


def test_cli_edit_crown_serves_the_packaged_design(tmp_path):
    p = subprocess.Popen(
        [sys.executable, "-m", "shelljax.cli", "edit", "crown", "--port", "0", "--no-browser"],
        stdout=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
    )
    try:
        line = p.stdout.readline()
        m = re.search(r"editor at http://127\.0\.0\.1:(\d+)/\?token=([\w-]+)", line)
        assert m, line
        assert "packaged design crown" in p.stdout.readline()
        c = http.client.HTTPConnection("127.0.0.1", int(m[1]), timeout=60)
        c.request("GET", "/api/state", headers={"X-Shelljax-Token": m[2]})
        st = json.loads(c.getresponse().read())
        assert len(st["pins"]) == 2 and len(st["drags"]) == 14 and len(st["fixed"]) == 3
        assert st["path"].endswith("crown.json")
    finally:
        p.terminate()
        p.wait(timeout=30)


def test_event_stream_tells_when_the_solver_settles(tmp_path):
    """A settled solver changes no positions and no design: a frame event still says so."""
    session = Session(sj.Scene.rectangle(nx=3, ny=4), path=tmp_path / "d.json")
    srv = EditorServer(session, simulate=False).start()
    try:
        host, port = srv.server_address[:2]
        c = http.client.HTTPConnection(host, port, timeout=10)
        c.request("GET", "/api/events?token=" + srv.token)
        r = c.getresponse()

        deadline = time.monotonic() + 60

        def next_frame():
            while time.monotonic() < deadline:  # keep-alives come every second
                line = r.fp.readline()
                if line.startswith(b"event: frame"):
                    return json.loads(r.fp.readline().split(b"data: ", 1)[1])
            raise AssertionError("no frame event saying so within 60 s")

        assert next_frame()["phase"] == "solving"
        while not session.settled:
            session.step()
        f = next_frame()
        while f["phase"] != "settled":
            f = next_frame()
        assert f["settled"] and f["checks"]["intersection_free"] is True
        c.close()
    finally:
        srv.stop()


def test_the_template_downloads_with_its_options(server):
    status, ctype, body = request(server, "GET", "/api/template.pdf?glue_tabs=1")
    assert status == 200 and ctype == "application/pdf" and body.startswith(b"%PDF")
    status, ctype, body = request(server, "GET", "/api/template.svg?fold_hints=1")
    assert status == 200 and ctype == "image/svg+xml" and b"<svg" in body
    status, _, body = request(server, "GET", "/api/template.pdf?paper=B9")
    assert status == 400 and b"paper" in body
    assert request(server, "GET", "/api/template.pdf", token=False)[0] == 403
