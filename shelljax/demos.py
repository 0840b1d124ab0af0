"""Built-in demo designs for ``shelljax demo NAME``.

Each demo is a function returning ``(scene, solve_options)``.
"""

from __future__ import annotations

from .pins import Handle
from .scene import Scene

__all__ = ["DEMOS", "tube"]


def tube(nx: int = 14, ny: int = 20) -> tuple[Scene, dict]:
    """An A4 sheet whose two long (3.0) edges are pinned together into a tube (three pins)."""
    s = Scene.rectangle(nx=nx, ny=ny)
    m = 0.08
    for y in (0.4, 1.5, 2.6):
        s = s.add_pin(Handle((m, y), size=0.05), Handle((2.1 - m, y), size=0.05))
    return s, {"max_step": 0.1}


DEMOS = {"tube": tube}
