"""The interactive editor: the template (2D) beside the simulated sheet (3D).

* :class:`Session` — plain-Python session logic (apply an operation, step the
  simulation, serialise state); testable without a browser.
* :class:`EditorServer`, :func:`serve` — a stdlib HTTP server + Server-Sent Events for
  the page in ``static/`` (``shelljax edit``).
* :class:`EditorWidget` — the same editor in Jupyter (needs the ``widget`` extra).
"""

from __future__ import annotations

from .protocol import SCHEMA, ProtocolError, validate
from .server import EditorServer, serve
from .session import Session

__all__ = [
    "EditorServer",
    "EditorWidget",
    "ProtocolError",
    "SCHEMA",
    "Session",
    "serve",
    "validate",
]


def __getattr__(name):
    if name == "EditorWidget":  # anywidget is optional: import it only when asked
        from .widget import EditorWidget

        return EditorWidget
    raise AttributeError(name)
