"""The editor as a Jupyter widget (anywidget), over the same :class:`Session` as the page.

Needs the ``widget`` extra (``pip install "shelljax[widget]"``)::

    from shelljax.editor import EditorWidget
    w = EditorWidget(scene)     # display it; w.session.scene is the edited scene
    w.close()                   # stops the simulation thread

The page's JavaScript (``static/editor.js``) is the widget's front end; messages go
through anywidget's custom messages: ``{"kind": "op", "id", "msg"}`` from the page,
``{"kind": "reply" | "state" | "frame", ...}`` back.
"""

from __future__ import annotations

import threading
import time
from importlib import resources

try:
    import anywidget
except ImportError as e:  # optional dependency: say how to get it
    raise ImportError('the editor widget needs anywidget: pip install "shelljax[widget]"') from e

from .session import Session

__all__ = ["EditorWidget"]


class EditorWidget(anywidget.AnyWidget):
    """Jupyter editor widget.

    Args:
        scene: the scene to edit (ignored if ``session`` is given).
        session: an existing :class:`Session` to drive.
        simulate: run the continuous simulation in a background thread.
        max_rate: most frames per second sent to the page.
    """

    _esm = resources.files("shelljax.editor").joinpath("static", "editor.js").read_text()

    def __init__(
        self,
        scene=None,
        session: Session | None = None,
        simulate: bool = True,
        max_rate: float = 30.0,
        **kw,
    ):
        super().__init__(**kw)
        self.session = session if session is not None else Session(scene)
        self._stop = threading.Event()
        self._period = 1.0 / max_rate
        self._sent = (-1, -1, -1)  # (version, frame, solver info) last sent
        self._topology = -1  # the sheet the page has
        self._send_lock = threading.Lock()
        self.on_msg(self._on_msg)
        self._workers = [threading.Thread(target=self._push, daemon=True)]
        if simulate:
            self._workers.append(
                threading.Thread(target=self.session.run, args=(self._stop,), daemon=True)
            )
        for t in self._workers:
            t.start()

    def _on_msg(self, _widget, content, _buffers) -> None:
        if not isinstance(content, dict):
            return
        if content.get("kind") == "hello":
            with self._send_lock:
                self._sent, self._topology = (-1, -1, -1), -1
            self._send_updates()
        elif content.get("kind") == "op":
            reply = self.session.handle(content.get("msg"))
            self.send({"kind": "reply", "id": content.get("id"), "reply": reply})
            self._send_updates()

    def _send_updates(self) -> None:
        with self._send_lock:  # the pusher thread and message replies both send
            self._send_updates_locked()

    def _send_updates_locked(self) -> None:
        s = self.session
        with s.changed:
            v, f, i = s.version, s.frame_id, s.info_id
        if v != self._sent[0]:
            with s.changed:  # one lock: the sheet goes with its own topology
                st = s.state(sheet=s.topology != self._topology)
            self._topology = st["topology"]
            self.send({"kind": "state", "state": st})
        if (v, f, i) != self._sent:  # also when only the phase changed (settled, checks)
            self.send({"kind": "frame", "frame": s.frame()})
        self._sent = (v, f, i)

    def _push(self) -> None:
        s = self.session
        while not self._stop.is_set():
            with s.changed:
                if (s.version, s.frame_id, s.info_id) == self._sent:
                    s.changed.wait(0.5)
            if self.comm is not None:
                self._send_updates()
            time.sleep(self._period)

    def close(self) -> None:
        """Stop the simulation and close the widget."""
        self._stop.set()
        with self.session.changed:
            self.session.changed.notify_all()
        for t in self._workers[1:]:  # the simulation ends after its current iteration
            t.join(timeout=120)
        super().close()
