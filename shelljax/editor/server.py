"""A small local HTTP server for the editor (standard library only).

Routes:

* ``GET /`` and ``GET /editor.js``: the page (files in ``shelljax/editor/static``).
* ``GET /api/state``: the design (:meth:`Session.state`); ``GET /api/frame``: positions.
* ``GET /api/events``: a Server-Sent Events stream: ``state`` events when the design
  changes, ``frame`` events (positions) while the simulation runs.
* ``POST /api/op``: one message (JSON, ``Content-Type: application/json``); the reply
  is ``{"ok": ..., "error"?: ..., "result"?: ...}``.
* ``GET /api/scene.json``: the current scene file (download).

Safety: binds 127.0.0.1 by default; requests whose ``Host`` is not a loopback name, and
POSTs from another ``Origin``, are refused (a web page elsewhere cannot drive the editor).
"""

from __future__ import annotations

import json
import threading
import webbrowser
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path

from ..io import load, save
from .session import Session

__all__ = ["EditorServer", "serve"]

STATIC = {"/": ("index.html", "text/html"), "/editor.js": ("editor.js", "text/javascript")}
MAX_BODY = 8 * 1024 * 1024
LOOPBACK = ("127.0.0.1", "localhost", "[::1]")


def _static(name: str) -> bytes:
    return resources.files("shelljax.editor").joinpath("static", name).read_bytes()


class _Handler(BaseHTTPRequestHandler):
    server: EditorServer
    protocol_version = "HTTP/1.1"

    def log_message(self, fmt, *args):  # quiet: the editor prints its own URL only
        if self.server.verbose:
            super().log_message(fmt, *args)

    def _send(self, code: int, body: bytes, ctype: str = "application/json", extra=()):
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        for k, v in extra:
            self.send_header(k, v)
        self.end_headers()
        self.wfile.write(body)

    def _json(self, obj, code: int = 200):
        self._send(code, json.dumps(obj).encode())

    def _host_ok(self) -> bool:
        host = self.headers.get("Host") or ""
        name = host.split("]")[0] + "]" if host.startswith("[") else host.rsplit(":", 1)[0]
        if name not in LOOPBACK and name != self.server.server_address[0]:
            self._json({"ok": False, "error": "forbidden host"}, HTTPStatus.FORBIDDEN)
            return False
        return True

    def do_GET(self):
        if not self._host_ok():
            return
        path = self.path.split("?", 1)[0]
        s = self.server.session
        if path in STATIC:
            name, ctype = STATIC[path]
            self._send(200, _static(name), ctype + "; charset=utf-8")
        elif path == "/api/state":
            self._json(s.state())
        elif path == "/api/frame":
            self._json(s.frame())
        elif path == "/api/events":
            self._events()
        elif path == "/api/scene.json":
            self._download()
        elif path == "/favicon.ico":
            self._send(204, b"", "image/x-icon")
        else:
            self._json({"ok": False, "error": "not found"}, HTTPStatus.NOT_FOUND)

    def do_POST(self):
        if not self._host_ok():
            return
        origin = self.headers.get("Origin")
        if origin is not None and origin.split("//", 1)[-1] != self.headers.get("Host"):
            self._json({"ok": False, "error": "forbidden origin"}, HTTPStatus.FORBIDDEN)
            return
        if self.path != "/api/op":
            self._json({"ok": False, "error": "not found"}, HTTPStatus.NOT_FOUND)
            return
        if not (self.headers.get("Content-Type") or "").startswith("application/json"):
            self._json(
                {"ok": False, "error": "rejected message: Content-Type must be application/json"},
                HTTPStatus.UNSUPPORTED_MEDIA_TYPE,
            )
            return
        try:
            n = int(self.headers.get("Content-Length") or -1)
        except ValueError:
            n = -1
        if not 0 <= n <= MAX_BODY:
            self._json(
                {"ok": False, "error": "rejected message: missing or oversized body"},
                HTTPStatus.REQUEST_ENTITY_TOO_LARGE,
            )
            self.close_connection = True
            return
        reply = self.server.session.handle(self.rfile.read(n))
        code = 200 if reply["ok"] or not reply["error"].startswith("rejected") else 400
        self._json(reply, code)

    def _download(self):
        import tempfile

        with tempfile.TemporaryDirectory() as d, self.server.session._lock:
            body = save(self.server.session.scene, Path(d) / "scene.json").read_bytes()
        self._send(200, body, extra=[("Content-Disposition", 'attachment; filename="scene.json"')])

    def _events(self):
        """Server-Sent Events: ``state`` on design changes, ``frame`` on new positions."""
        s = self.server.session
        self.send_response(200)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.send_header("Connection", "close")
        self.end_headers()
        self.close_connection = True
        version = frame = topology = -1
        try:
            while not self.server.stopping.is_set():
                with s.changed:
                    if s.version == version and s.frame_id == frame:
                        s.changed.wait(1.0)
                    v, f = s.version, s.frame_id
                chunks = []
                if v != version:
                    with s.changed:  # one lock: the sheet goes with its own topology
                        st = s.state(sheet=s.topology != topology)
                    topology = st["topology"]
                    chunks.append(b"event: state\ndata: " + json.dumps(st).encode())
                    version = v
                if f != frame or chunks:
                    chunks.append(b"event: frame\ndata: " + json.dumps(s.frame()).encode())
                    frame = f
                if not chunks:
                    chunks.append(b": keep-alive")
                self.wfile.write(b"\n\n".join(chunks) + b"\n\n")
                self.wfile.flush()
        except (BrokenPipeError, ConnectionResetError, OSError):
            return


class EditorServer(ThreadingHTTPServer):
    """The editor's HTTP server plus the simulation thread of its :class:`Session`.

    Args:
        session: the session to serve.
        host, port: where to listen (port 0 picks a free one; see :attr:`url`).
        simulate: run the continuous simulation in a background thread.
    """

    daemon_threads = True
    block_on_close = False  # event streams end by themselves once `stopping` is set

    def __init__(
        self,
        session: Session,
        host: str = "127.0.0.1",
        port: int = 0,
        simulate: bool = True,
        verbose: bool = False,
    ):
        super().__init__((host, port), _Handler)
        self.session = session
        self.verbose = verbose
        self.stopping = threading.Event()
        self._workers = [threading.Thread(target=self.serve_forever, daemon=True)]
        if simulate:
            self._workers.append(
                threading.Thread(target=session.run, args=(self.stopping,), daemon=True)
            )

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        return f"http://{host}:{port}/"

    def start(self) -> EditorServer:
        """Serve (and simulate) in background threads; returns self."""
        for t in self._workers:
            t.start()
        return self

    def stop(self) -> None:
        self.stopping.set()
        with self.session.changed:
            self.session.changed.notify_all()
        self.shutdown()
        self.server_close()
        for t in self._workers[1:]:  # the simulation ends after its current iteration
            t.join(timeout=120)


def serve(
    scene=None,
    path: str | Path | None = None,
    port: int = 8765,
    host: str = "127.0.0.1",
    open_browser: bool = True,
) -> int:
    """Run the editor until Ctrl-C (``shelljax edit``): load ``path`` if it exists."""
    p = Path(path) if path is not None else None
    if scene is None and p is not None and p.exists():
        scene = load(p)
    srv = EditorServer(Session(scene, path=p), host, port).start()
    print(f"[shelljax] editor at {srv.url}  (Ctrl-C to stop)", flush=True)
    if open_browser:
        webbrowser.open(srv.url)
    try:
        threading.Event().wait()
    except KeyboardInterrupt:
        pass
    finally:
        srv.stop()
    return 0
