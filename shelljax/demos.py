"""Built-in demo designs for ``shelljax demo NAME``.

Each demo is a function returning ``(scene, solve_options)``; :data:`REPORTS` holds, for
some demos, a function ``(scene, x) -> str`` printing what the demo measures. The
thesis' designs (``crown``, ``animal``, ``boat``) are the packaged scene files of
:mod:`shelljax.designs`; ``boat_gravity`` is the boat with the weight of real paper.
"""

from __future__ import annotations

from .pins import Handle
from .scene import Scene

__all__ = ["DEMOS", "REPORTS", "tube", "crown", "animal", "boat", "boat_gravity"]


def tube(nx: int = 14, ny: int = 20) -> tuple[Scene, dict]:
    """An A4 sheet whose two long (3.0) edges are pinned together into a tube (three pins)."""
    s = Scene.rectangle(nx=nx, ny=ny)
    m = 0.08
    for y in (0.4, 1.5, 2.6):
        s = s.add_pin(Handle((m, y), size=0.05), Handle((2.1 - m, y), size=0.05))
    return s, {"max_step": 0.1}


def crown() -> tuple[Scene, dict]:
    """The thesis' paper crown (zigzag strip pinned into a ring), from ``designs/crown.json``."""
    from .designs import design

    return design("crown")


def animal() -> tuple[Scene, dict]:
    """The thesis' animal (goat-like) head, from ``designs/animal_head.json``."""
    from .designs import design

    return design("animal_head")


def boat() -> tuple[Scene, dict]:
    """The thesis' boat with a large sail (no gravity, as in the thesis), ``designs/boat.json``."""
    from .designs import design

    return design("boat")


_UPRIGHT: dict[str, str] = {}


def boat_gravity() -> tuple[Scene, dict]:
    """The boat with the weight of copy paper, solved from the boat's equilibrium without it.

    Solves the weightless boat first (its mast stands) and starts from there, so the
    printed report compares the mast with and without gravity.
    """
    from .designs import PAPER_DENSITY, design, mast_report
    from .newton import solve

    s, opts = design("boat")
    res = solve(s, **opts)
    _UPRIGHT["boat_gravity"] = (
        f"{mast_report(s, res.x)} ({'converged' if res.converged else 'NOT converged'})"
    )
    g = s.with_gravity().with_material(density=PAPER_DENSITY)
    # falling over is a long way: ~400 capped Newton steps
    return g, {**opts, "x0": res.x, "max_iter": 800}


def _boat_report(scene: Scene, x) -> str:
    from .designs import mast_report

    return f"  [boat] {mast_report(scene, x)}"


def _boat_gravity_report(scene: Scene, x) -> str:
    from .designs import mast_report

    return (
        f"  [boat] without gravity: {_UPRIGHT.get('boat_gravity', '(not solved)')}\n"
        f"  [boat] with gravity:    {mast_report(scene, x)}\n"
        "  [boat] the thesis ignored gravity: a paper mast 0.3 wide, held only at its foot,\n"
        "         cannot carry a sail several times its own area, so the real one fell over."
    )


DEMOS = {
    "tube": tube,
    "crown": crown,
    "animal": animal,
    "boat": boat,
    "boat_gravity": boat_gravity,
}
REPORTS = {"boat": _boat_report, "boat_gravity": _boat_gravity_report}
