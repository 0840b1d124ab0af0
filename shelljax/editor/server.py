"""A small local HTTP server for the editor (standard library only).

Routes:

* ``GET /?token=T``: the page (``static/index.html`` with the token ``T`` embedded);
  ``GET /editor.js``: its script.
* ``GET /api/state``: the design (:meth:`Session.state`); ``GET /api/frame``: positions.
* ``GET /api/events``: a Server-Sent Events stream: ``state`` events when the design
  changes, ``frame`` events (positions) while the simulation runs.
* ``POST /api/op``: one message (JSON, ``Content-Type: application/json``); the reply
  is ``{"ok": ..., "error"?: ..., "result"?: ...}``.
* ``GET /api/scene.json``: the current scene file, with its shape (download);
  ``GET /api/template.pdf`` / ``.svg`` (``?fold_hints=1&glue_tabs=1&paper=A4``): the
  printable template (download).

Safety (the editor is for the user who started it, on this machine):

* binds 127.0.0.1; ``Host`` must be exactly ``127.0.0.1:PORT``, ``localhost:PORT`` or
  ``[::1]:PORT`` and an ``Origin``, when sent, exactly ``http://`` + one of those, so a
  web page elsewhere (or a DNS-rebound name) cannot drive the editor;
* a random token made at start (:attr:`EditorServer.token`, in :attr:`EditorServer.url`)
  is needed for the page and every API request: ``X-Shelljax-Token`` header for
  ``POST``, header or ``?token=`` for ``GET`` (EventSource and links cannot send
  headers); without it: 403;
* bodies: exactly ``Content-Length`` bytes (at most ``max_body``: 413), UTF-8 JSON; a
  short, stalled, malformed or too deeply nested body is refused (400/408/411), never
  applied; every connection has a socket timeout and at most ``max_connections`` are
  served at once (503 beyond);
* Save writes only the scene file the editor was opened with, or new ``.json`` files
  (which it may then overwrite); see :meth:`EditorServer.save_refusal`.
"""

from __future__ import annotations

import hmac
import json
import re
import secrets
import threading
import time
import traceback
import webbrowser
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

from ..io import load_with_options, save
from .session import Session

__all__ = ["EditorServer", "serve", "open_design"]

#: names ``shelljax edit NAME`` opens as a packaged design (shelljax/designs), and aliases
DESIGN_ALIASES = {"animal": "animal_head"}

STATIC = {"/editor.js": ("editor.js", "text/javascript")}
MAX_BODY = 8 * 1024 * 1024
TOKEN_HEADER = "X-Shelljax-Token"
TOKEN_SLOT = b"{{SHELLJAX_TOKEN}}"  # in index.html; replaced by the server's token
LOOPBACK = ("127.0.0.1", "localhost", "[::1]")


def _static(name: str) -> bytes:
    return resources.files("shelljax.editor").joinpath("static", name).read_bytes()


class _BadRequest(Exception):
    """A request refused before it reaches the session: (status, message)."""

    def __init__(self, status: HTTPStatus, message: str):
        super().__init__(message)
        self.status = status


class _Handler(BaseHTTPRequestHandler):
    server: EditorServer
    protocol_version = "HTTP/1.1"

    def setup(self):
        self.timeout = self.server.request_timeout  # StreamRequestHandler sets it on the socket
        super().setup()

    def log_message(self, fmt, *args):  # quiet: the editor prints its own URL only
        if self.server.verbose:
            super().log_message(fmt, *args)

    def _send(self, code: int, body: bytes, ctype: str = "application/json", extra=()):
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Referrer-Policy", "no-referrer")  # the page's URL holds the token
        if self.close_connection:
            self.send_header("Connection", "close")
        for k, v in extra:
            self.send_header(k, v)
        self.end_headers()
        self.wfile.write(body)

    def _json(self, obj, code: int = 200):
        self._send(code, json.dumps(obj).encode())

    def _error(self, code: int, message: str):
        self._json({"ok": False, "error": message}, code)

    # ------------------------------------------------------------------ checks
    def _guard(self, query_token: bool, need_token: bool = True) -> bool:
        """Host, Origin and token checks; answers 403 and returns False on failure.

        Args:
            query_token: a ``?token=`` may stand in for the header (GETs).
            need_token: False for the public files (the script, the icon).
        """
        srv = self.server
        host = (self.headers.get("Host") or "").lower()
        if host not in srv.allowed_hosts:
            self._error(HTTPStatus.FORBIDDEN, "forbidden host")
            return False
        origin = self.headers.get("Origin")
        if origin is not None and origin.lower() not in srv.allowed_origins:
            self._error(HTTPStatus.FORBIDDEN, "forbidden origin")
            return False
        if not need_token:
            return True
        given = self.headers.get(TOKEN_HEADER)
        if given is None and query_token:
            given = parse_qs(urlsplit(self.path).query).get("token", [None])[0]
        if not srv.check_token(given):
            self._error(HTTPStatus.FORBIDDEN, "missing or wrong token")
            return False
        return True

    def _body(self) -> bytes:
        """Exactly Content-Length bytes, read within ``request_timeout``."""
        if self.headers.get("Transfer-Encoding") is not None:
            raise _BadRequest(HTTPStatus.LENGTH_REQUIRED, "send the body with a Content-Length")
        lengths = self.headers.get_all("Content-Length") or []
        # one plain decimal: two lengths could be read differently by a proxy and by us
        if len(lengths) != 1 or not re.fullmatch(r"[0-9]{1,15}", lengths[0].strip()):
            raise _BadRequest(HTTPStatus.LENGTH_REQUIRED, "missing or invalid Content-Length")
        n, limit = int(lengths[0]), self.server.max_body
        if n > limit:
            raise _BadRequest(
                HTTPStatus.REQUEST_ENTITY_TOO_LARGE, f"body over the limit of {limit} bytes"
            )
        chunks, got = [], 0
        deadline = time.monotonic() + self.server.request_timeout
        try:
            while got < n:  # one deadline for the whole body, not per packet
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError
                self.connection.settimeout(left)
                chunk = self.rfile.read1(n - got)
                if not chunk:
                    raise _BadRequest(
                        HTTPStatus.BAD_REQUEST,
                        f"body shorter than its Content-Length ({got} of {n} bytes)",
                    )
                chunks.append(chunk)
                got += len(chunk)
        except TimeoutError:
            raise _BadRequest(
                HTTPStatus.REQUEST_TIMEOUT, f"body not complete in time ({got} of {n} bytes)"
            ) from None
        finally:
            self.connection.settimeout(self.server.request_timeout)
        return b"".join(chunks)

    # ------------------------------------------------------------------ methods
    def do_GET(self):
        try:
            self._get()
        except (BrokenPipeError, ConnectionResetError, TimeoutError):
            self.close_connection = True
        except Exception as e:  # a bug: answer it, keep serving
            self._internal(e)

    def do_POST(self):
        try:
            self._post()
        except (BrokenPipeError, ConnectionResetError, TimeoutError):
            self.close_connection = True
        except Exception as e:
            self._internal(e)

    def _internal(self, e: Exception):
        traceback.print_exc()
        self.close_connection = True
        try:
            self._error(HTTPStatus.INTERNAL_SERVER_ERROR, f"internal error: {type(e).__name__}")
        except OSError:
            pass

    def _get(self):
        path = urlsplit(self.path).path
        if path in STATIC or path == "/favicon.ico":  # public: no design data in them
            if not self._guard(query_token=True, need_token=False):
                return
            if path == "/favicon.ico":
                self._send(204, b"", "image/x-icon")
            else:
                name, ctype = STATIC[path]
                self._send(200, _static(name), ctype + "; charset=utf-8")
            return
        if not self._guard(query_token=True):
            return
        s = self.server.session
        if path == "/":
            page = _static("index.html").replace(TOKEN_SLOT, self.server.token.encode())
            self._send(200, page, "text/html; charset=utf-8", [("X-Frame-Options", "DENY")])
        elif path == "/api/state":
            self._json(s.state())
        elif path == "/api/frame":
            self._json(s.frame())
        elif path == "/api/events":
            self._events()
        elif path == "/api/scene.json":
            self._download()
        elif path in ("/api/template.pdf", "/api/template.svg"):
            self._template(path.rsplit(".", 1)[1])
        else:
            self._error(HTTPStatus.NOT_FOUND, "not found")

    def _post(self):
        keep_open = not self.close_connection  # as the client asked
        self.close_connection = True  # until its body is read: refusals close the stream
        if not self._guard(query_token=False):  # a header: cross-site forms cannot set it
            return
        if self.path != "/api/op":
            self._error(HTTPStatus.NOT_FOUND, "not found")
            return
        if not (self.headers.get("Content-Type") or "").startswith("application/json"):
            self._error(
                HTTPStatus.UNSUPPORTED_MEDIA_TYPE,
                "rejected message: Content-Type must be application/json",
            )
            return
        try:
            msg = _parse(self._body())
        except _BadRequest as e:
            self._error(e.status, f"rejected message: {e}")
            return
        self.close_connection = not keep_open
        reply = self.server.apply(msg)
        code = 200 if reply["ok"] or not reply["error"].startswith("rejected") else 400
        self._json(reply, code)

    def _download(self):
        import tempfile

        s = self.server.session
        with tempfile.TemporaryDirectory() as d, s._lock:
            body = save(s.scene, Path(d) / "scene.json", state=s.x).read_bytes()
        self._send(200, body, extra=[("Content-Disposition", 'attachment; filename="scene.json"')])

    def _template(self, fmt: str):
        """The printable template as a download (``?fold_hints=1&glue_tabs=1&paper=A4``)."""
        import tempfile

        q = parse_qs(urlsplit(self.path).query)
        opts = {k: q.get(k, ["0"])[0] == "1" for k in ("fold_hints", "glue_tabs")}
        if "paper" in q:
            opts["paper"] = q["paper"][0][:40]
        with tempfile.TemporaryDirectory() as d:
            try:
                files = self.server.session.export_template(Path(d) / f"template.{fmt}", opts)
            except (ValueError, NotImplementedError) as e:
                self._error(HTTPStatus.BAD_REQUEST, str(e))
                return
            if len(files) != 1:
                self._error(
                    HTTPStatus.CONFLICT,
                    f"the template has {len(files)} pages: download it as PDF (one file)",
                )
                return
            body = Path(files[0]).read_bytes()
        ctype = "application/pdf" if fmt == "pdf" else "image/svg+xml"
        name = f"template.{fmt}"
        self._send(200, body, ctype, [("Content-Disposition", f'attachment; filename="{name}"')])

    def _events(self):
        """Server-Sent Events: ``state`` on design changes, ``frame`` on new positions."""
        s = self.server.session
        self.send_response(200)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.send_header("Connection", "close")
        self.end_headers()
        self.close_connection = True
        version = frame = topology = info = -1
        try:
            while not self.server.stopping.is_set():
                with s.changed:
                    if s.version == version and s.frame_id == frame and s.info_id == info:
                        s.changed.wait(1.0)
                    v, f, i = s.version, s.frame_id, s.info_id
                chunks = []
                if v != version:
                    with s.changed:  # one lock: the sheet goes with its own topology
                        st = s.state(sheet=s.topology != topology)
                    topology = st["topology"]
                    chunks.append(b"event: state\ndata: " + json.dumps(st).encode())
                    version = v
                # also when only the solver's phase changed (settled, compiling, checks):
                # the page's status line follows it
                if f != frame or i != info or chunks:
                    chunks.append(b"event: frame\ndata: " + json.dumps(s.frame()).encode())
                    frame, info = f, i
                if not chunks:
                    chunks.append(b": keep-alive")
                # a client that stops reading times out here (request_timeout)
                self.wfile.write(b"\n\n".join(chunks) + b"\n\n")
                self.wfile.flush()
        except OSError:
            return


def _parse(body: bytes) -> dict:
    """The JSON object of a UTF-8 body, or a 400 naming what is wrong."""
    try:
        text = body.decode("utf-8")
    except UnicodeDecodeError as e:
        raise _BadRequest(HTTPStatus.BAD_REQUEST, f"body is not UTF-8 ({e.reason})") from None
    try:
        msg = json.loads(text)
    except json.JSONDecodeError as e:
        raise _BadRequest(HTTPStatus.BAD_REQUEST, f"not JSON ({e.msg})") from None
    except RecursionError:
        raise _BadRequest(HTTPStatus.BAD_REQUEST, "JSON nested too deeply") from None
    except ValueError as e:  # e.g. an integer with more digits than Python converts
        raise _BadRequest(HTTPStatus.BAD_REQUEST, f"not usable JSON ({e})") from None
    if not isinstance(msg, dict):  # Session.handle would parse a JSON string once more
        raise _BadRequest(HTTPStatus.BAD_REQUEST, "a message must be a JSON object")
    return msg


class EditorServer(ThreadingHTTPServer):
    """The editor's HTTP server plus the simulation thread of its :class:`Session`.

    Args:
        session: the session to serve.
        host, port: where to listen (port 0 picks a free one; see :attr:`url`).
        simulate: run the continuous simulation in a background thread.
        verbose: log every request.
        token: the secret the page and API requests must carry (default: a random one).
        request_timeout: seconds a connection may stay silent (and a body may take).
        max_body: largest request body in bytes (413 beyond).
        max_connections: connections served at once; more are answered 503.
    """

    daemon_threads = True
    request_queue_size = 128  # a burst of connections is accepted (and refused 503), not dropped
    block_on_close = False  # event streams end by themselves once `stopping` is set

    def __init__(
        self,
        session: Session,
        host: str = "127.0.0.1",
        port: int = 0,
        simulate: bool = True,
        verbose: bool = False,
        *,
        token: str | None = None,
        request_timeout: float = 10.0,
        max_body: int = MAX_BODY,
        max_connections: int = 32,
    ):
        if token is not None and not re.fullmatch(r"[A-Za-z0-9_-]{16,}", token):
            raise ValueError("token must be at least 16 characters of A-Z a-z 0-9 _ -")
        if not request_timeout > 0 or max_body < 0 or max_connections < 1:
            raise ValueError(
                "need request_timeout > 0, max_body >= 0 and max_connections >= 1, got "
                f"{request_timeout}, {max_body}, {max_connections}"
            )
        super().__init__((host, port), _Handler)
        self.session = session
        self.verbose = verbose
        self.token = token if token is not None else secrets.token_urlsafe(32)
        self.request_timeout = float(request_timeout)
        self.max_body = int(max_body)
        self._slots = threading.BoundedSemaphore(max_connections)
        bound, port = self.server_address[:2]
        names = set(LOOPBACK) | ({bound} if bound not in ("", "0.0.0.0") else set())
        self.allowed_hosts = frozenset(f"{n}:{port}" for n in names)
        self.allowed_origins = frozenset("http://" + h for h in self.allowed_hosts)
        # Save may write the file the editor was opened with and the files it created
        self.opened = session.path
        self.created: set[Path] = set()
        self.stopping = threading.Event()
        self._workers = [threading.Thread(target=self.serve_forever, daemon=True)]
        if simulate:
            self._workers.append(
                threading.Thread(target=session.run, args=(self.stopping,), daemon=True)
            )

    @property
    def base_url(self) -> str:
        host, port = self.server_address[:2]
        return f"http://{host}:{port}/"

    @property
    def url(self) -> str:
        """The page's address, with the token (what ``shelljax edit`` prints and opens)."""
        return f"{self.base_url}?token={self.token}"

    def check_token(self, given: str | None) -> bool:
        return given is not None and hmac.compare_digest(given.encode(), self.token.encode())

    # ------------------------------------------------------------------ connections
    def process_request(self, request, client_address):
        if not self._slots.acquire(blocking=False):
            try:  # a fresh socket's send buffer takes this without blocking
                request.setblocking(False)
                try:  # unread input would make close() reset the connection, losing the 503
                    request.recv(65536)
                except OSError:
                    pass
                request.settimeout(1.0)
                body = b'{"ok": false, "error": "too many connections"}'
                request.sendall(
                    b"HTTP/1.1 503 Service Unavailable\r\nContent-Type: application/json\r\n"
                    b"Content-Length: %d\r\nConnection: close\r\n\r\n%s" % (len(body), body)
                )
            except OSError:
                pass
            self.shutdown_request(request)
            return
        try:
            super().process_request(request, client_address)
        except BaseException:
            self._slots.release()
            raise

    def process_request_thread(self, request, client_address):
        try:
            super().process_request_thread(request, client_address)
        finally:
            self._slots.release()

    # ------------------------------------------------------------------ messages
    def save_refusal(self, path) -> str | None:
        """Why Save may not write ``path`` (a message's ``path`` field), or None.

        Save writes the scene file the editor was opened with, a file that does not
        exist yet and ends in ``.json``, or a file this server's Save created; so a page
        cannot turn any other file in the editor's folder into a scene file.
        """
        s = self.session
        if path is not None and not isinstance(path, str):
            return None  # the session rejects the message
        try:
            p = Path(path) if path is not None else s.path
            if p is None:
                return None  # the session says: no file name given
            p = (p if p.is_absolute() else s.root / p).resolve()
            if not p.is_relative_to(s.root):
                return None  # the session says: outside the editor's folder
            allowed = p == self.opened or p in self.created
            if allowed or (not p.exists() and not p.is_symlink() and p.suffix.lower() == ".json"):
                return None
        except (OSError, ValueError):
            return None  # the session reports the same problem with the path
        mine = [q.name for q in ([self.opened] if self.opened else []) + sorted(self.created)]
        where = f"{', '.join(mine)} or " if mine else ""
        why = "exists and is not a file this editor created" if p.exists() else "is not .json"
        return f"not saved: {p.name} {why}; Save writes only to {where}a new .json file"

    def apply(self, msg) -> dict:
        """:meth:`Session.handle` one parsed message, with Save limited by :meth:`save_refusal`."""
        s = self.session
        if not (isinstance(msg, dict) and msg.get("type") == "save"):
            return s.handle(msg)
        with s._lock:  # no other Save between the check and the write
            refusal = self.save_refusal(msg.get("path"))
            if refusal is not None:
                return {"ok": False, "error": refusal}
            reply = s.handle(msg)
            if reply["ok"]:
                self.created.add(Path(reply["result"]["path"]))
            return reply

    # ------------------------------------------------------------------ life cycle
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
    """Run the editor until Ctrl-C (``shelljax edit``): open ``path`` (see :func:`open_design`)."""
    x, what, opts = None, "", {}
    if scene is None:
        scene, path, x, what, opts = open_design(path)
    session = Session(scene, path=path, solve_options=opts)
    if x is not None:
        session.start_from(x)
    srv = EditorServer(session, host, port).start()
    print(f"[shelljax] editor at {srv.url}  (Ctrl-C to stop)", flush=True)
    if what:
        print(f"[shelljax] {what}", flush=True)
    if open_browser:
        webbrowser.open(srv.url)
    try:
        threading.Event().wait()
    except KeyboardInterrupt:
        pass
    finally:
        srv.stop()
    return 0


def open_design(arg) -> tuple:
    """What ``shelljax edit ARG`` opens.

    Returns:
        (scene or None, save path, stored shape (n, 3) or None, a note for the user,
        the file's solver options (its ``stages`` close pins from the flat sheet)).


    * an existing scene file: its scene, and its stored shape (the ``state`` record) as the
      simulation's start;
    * the name of a packaged design (``crown``, ``boat``, ``animal_head``/``animal``,
      without ``.json``): ``NAME.json`` in the current folder if it exists, else the
      packaged design, which Save then writes to ``NAME.json``;
    * anything else: a new file (None: the default sheet), created by Save.

    Raises:
        SceneFileError: the file is not a valid scene file.
    """
    from ..designs import BUILDERS, design

    if arg is None:
        return None, None, None, "", {}
    p = Path(arg)
    name = DESIGN_ALIASES.get(p.name, p.name)
    if not p.exists() and p.suffix == "" and name in BUILDERS:
        mine = p.with_name(name + ".json")
        if mine.exists():
            p = mine
        else:
            scene, opts = design(name)
            return scene, mine, None, f"packaged design {name}; Save writes {mine}", opts
    if p.exists():
        scene, opts, x = load_with_options(p, with_state=True)
        note = f"opened {p}" + (" with its stored shape" if x is not None else "")
        return scene, p, x, note, opts
    return None, p, None, "", {}
