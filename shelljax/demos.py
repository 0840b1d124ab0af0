"""Built-in demo designs for ``shelljax demo NAME``.

Each demo is a function returning ``(scene, solve_options)``; :data:`REPORTS` holds, for
some demos, a function ``(scene, x) -> str`` printing what the demo measures. The
thesis' designs (``crown``, ``animal``, ``boat``) are the packaged scene files of
:mod:`shelljax.designs`; ``--gravity`` (:func:`with_gravity`) adds the weight of real paper to any of them.
"""

from __future__ import annotations

from .pins import Handle
from .scene import Scene

__all__ = ["DEMOS", "REPORTS", "tube", "crown", "animal", "boat", "boat_gravity", "with_gravity"]


def tube(nx: int = 14, ny: int = 20, pins: int = 15) -> tuple[Scene, dict]:
    """An A4 sheet whose two long (3.0) edges overlap by 0.16 and are glued along that
    tab into a tube: ``pins`` pins spread evenly along the tab's centre line (15: one
    every 0.2; 3: the thesis' tube, at y = 0.5, 1.5, 2.5).

    Glued at three points only, the two layers of the tab bend apart between the pins
    and cross each other at 15-38° (1-3 mm deep at A4 scale), which no paper does (the
    result says SELF-INTERSECTING); glued along its length, as a glue tab is, the layers
    cross nowhere: with self-contact the closing puts the tab's two layers in one order
    (one free end inside the other; docs/contact.md), intersection-free.
    """
    if isinstance(pins, bool) or not isinstance(pins, int) or pins < 1:
        raise ValueError(f"pins must be an integer >= 1, got {pins!r}")
    s = Scene.rectangle(nx=nx, ny=ny)
    m = 0.08
    for k in range(pins):
        y = 3.0 * (k + 0.5) / pins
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


def with_gravity(name: str, density: float | None = None) -> tuple[Scene, dict, str]:
    """Demo ``name`` with gravity on, started from its own equilibrium without gravity.

    The weightless equilibrium is solved first (the thesis ignored gravity), so the
    result shows what the weight of real paper (``density`` per unit area; default
    80 g/m² copy paper in the designs' units) does to the design. Returns ``(scene,
    solve_options, line)`` with ``line`` describing the weightless state.
    """
    from .designs import PAPER_DENSITY
    from .newton import solve

    s, opts = DEMOS[name]()
    if not s.fixed and not any(d.permanent for d in s.drags):
        raise ValueError(
            f"demo {name!r} has nothing holding it (no fixed nodes or permanent drags): "
            "under gravity it would fall forever"
        )
    res = solve(s, **opts)
    report = REPORTS.get(name)
    state = report(s, res.x).strip() if report else f"energy {res.energy:.6g}"
    line = f"without gravity: {state} ({'converged' if res.converged else 'NOT converged'})"
    g = s.with_gravity().with_material(density=PAPER_DENSITY if density is None else density)
    # falling over is a long way (the boat's mast: ~400 capped Newton steps)
    return g, {**opts, "x0": res.x, "max_iter": max(800, opts.get("max_iter", 0))}, line


def boat_gravity() -> tuple[Scene, dict]:
    """The boat with the weight of copy paper (``shelljax demo boat --gravity``)."""
    scene, opts, _ = with_gravity("boat")
    return scene, opts


def _boat_report(scene: Scene, x) -> str:
    from .designs import mast_report

    text = f"  [boat] {mast_report(scene, x)}"
    if scene.gravity:
        text += (
            "\n  [boat] the thesis ignored gravity: a paper mast 0.3 wide, held only at its foot,"
            "\n         cannot carry a sail several times its own area, so the real one fell over."
        )
    return text


DEMOS = {
    "tube": tube,
    "crown": crown,
    "animal": animal,
    "boat": boat,
    "boat_gravity": boat_gravity,
}
REPORTS = {"boat": _boat_report, "boat_gravity": _boat_report}
