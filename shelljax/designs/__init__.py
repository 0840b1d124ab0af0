"""The thesis' three designs (section 5), built from one A4 sheet with cuts, pins and drags.

Each builder returns ``(scene, solve_options)``; the packaged scene files
``shelljax/designs/<name>.json`` are their output (``python -m shelljax.designs`` rewrites
them, and a test checks they are in sync). :func:`design` loads a packaged file.

All designs use the A4 sheet (2.1 x 3.0) on a 14 x 20 "alternating" grid: its cells
alternate diagonals, so cuts can run along both diagonal directions (zigzags).
Glued regions are given by the map between the template coordinates of the two
paper patches that end up on top of each other (:func:`glue`); the pin's second handle
is the image of the first, so its rotation and flip follow from the fold.
"""

from __future__ import annotations

from collections.abc import Callable
from importlib import resources

import numpy as np

from ..pins import Handle, glued_handle
from ..scene import Scene

__all__ = [
    "BUILDERS",
    "crown",
    "boat",
    "animal_head",
    "design",
    "glue",
    "held_out",
    "mast_report",
    "build",
]

NX, NY = 14, 20
W, H = 2.1, 3.0
SOLVE = {"max_step": 0.1}

# Copy paper: 80 g/m² and bending stiffness ~ 3e-4 N m give an elasto-gravity length
# (D / (rho g))^(1/3) ~ 7.5 cm, i.e. 0.75 sheet units (1 unit = 10 cm). The hinge
# model's plate rigidity is ~3 kb, so rho g = 3 kb / 0.75^3 in sheet units.
PAPER_DENSITY = 3 * 0.0008 / 0.75**3 / 9.81


def _sheet() -> Scene:
    # the paper's weight is part of the design (used once gravity is turned on, e.g. by
    # the editor's toggle); the Material default, 1.0, is ~1700x too heavy for paper
    return Scene.rectangle(W, H, NX, NY, pattern="alternating").with_material(density=PAPER_DENSITY)


def glue(scene: Scene, center, f: Callable, size: float = 0.04) -> Scene:
    """Pin a handle at ``center`` to its image under ``f`` (template (2,) -> template (2,)).

    ``f`` maps the template point of one paper patch to the template point of the patch
    it is glued onto; the image handle's angle and flip follow from ``f`` (a fold that
    turns the paper over flips the handle).
    """
    a = Handle(tuple(center), size=size)
    return scene.add_pin(a, glued_handle(a, f))


def _node(scene: Scene, p, inside=None) -> int:
    """Node at template point ``p``; on a cut, the copy on the side of point ``inside``."""
    v = scene.sheet.vertices
    if inside is None:
        return int(np.argmin(((v - np.asarray(p)) ** 2).sum(1)))
    tri = scene.sheet.triangles[scene.sheet.locate(np.array([inside]))[0].triangle]
    return int(tri[np.argmin(((v[tri] - np.asarray(p)) ** 2).sum(1))])


# ---------------------------------------------------------------------------- crown
def crown() -> tuple[Scene, dict]:
    """Crown: a strip with a zigzag top edge cut from the sheet, ends pinned into a ring.

    The strip is the left 0.6-0.9 of the sheet (the zigzag gives five points); the rest
    of the sheet stays on the table (three fixed nodes) and the crown stands on it: its
    bottom edge and a line 0.45 up are dragged (CTRL, permanent) onto a ring just above
    it, and two pins glue the strip's ends with an overlap of 0.2.
    """
    s = _sheet()
    dx, dy = W / NX, H / NY
    zigzag = [((4 if (j // 2) % 2 == 0 else 6) * dx, j * dy) for j in range(0, NY + 1, 2)]
    s = s.cut_polyline(zigzag)
    L = 2.8  # circumference: 3.0 minus the glued overlap
    for x in (0.15, 0.45):
        s = s.add_pin(Handle((x, 0.1), size=0.04), Handle((x, 0.1 + L), size=0.04))
    # the ring stands 0.02 above the sheet left on the table (at z = 0 the strip's bottom
    # edge would lie in that sheet's plane, inside it: 44 crossing triangle pairs)
    R, c = L / (2 * np.pi), np.array([1.5, 1.5, 0.02])
    for k in range(7):
        y = 0.1 + 0.4 * k
        phi = 2 * np.pi * (y - 0.1) / L
        for h in (0.0, 0.45):
            s = s.drag((h, y), c + [R * np.cos(phi), R * np.sin(phi), h], permanent=True)
    # Gauss-Newton throughout: trying exact steps early (switch_patience) ends in a
    # higher minimum here (0.052 against 0.023)
    s = s.fix([_node(s, p) for p in ((2.1, 0.0), (2.1, 3.0), (1.5, 1.5))])
    return s, {**SOLVE, "switch_patience": 0}


# ---------------------------------------------------------------------------- boat
BOAT_MAST = ((1.05, 1.22), (1.05, 2.98))  # template foot and tip of the mast strip (inside it)


def boat(gravity: bool = False) -> tuple[Scene, dict]:
    """Boat with a large sail.

    Hull: a tray from the lower 2.1 x 1.2 of the sheet: bottom 1.5 x 0.6 on the table
    (four fixed nodes), walls 0.3 high, corner flaps (four slits) pinned onto the long
    walls. Mast and sail: the upper 2.1 x 1.8, cut off the hull; a 0.3-wide mast strip
    in the middle carries a sail on each side from 0.3 above its foot; the mast foot
    is pinned inside a long wall at midship. Two small offcuts stay on the table, which
    the scene models (a ground at z = 0: nothing passes through it).

    With ``gravity`` the paper has A4 copy paper's weight relative to its bending
    stiffness (80 g/m², see :data:`PAPER_DENSITY`): the sail pulls the mast over.
    """
    s = _sheet()
    s = s.cut_polyline([(0.0, 1.2), (2.1, 1.2)])
    for x, y0, y1 in ((0.3, 0.0, 0.3), (1.8, 0.0, 0.3), (0.3, 1.2, 0.9), (1.8, 1.2, 0.9)):
        s = s.cut_polyline([(x, y0), (x, y1)])
    s = s.cut_polyline([(0.0, 1.5), (0.9, 1.5), (0.9, 1.2)])
    s = s.cut_polyline([(2.1, 1.5), (1.2, 1.5), (1.2, 1.2)])

    # corner flap (u, v) of the (0, 0) corner folds onto the long wall at (0.6 - v, u);
    # the other corners are its mirror images
    def corner(sx: bool, sy: bool):
        def m(p):
            x, y = p
            x, y = (W - x if sx else x), (1.2 - y if sy else y)
            u, v = 0.6 - y, x
            return np.array([W - u if sx else u, 1.2 - v if sy else v])

        return m

    for sx in (False, True):
        for sy in (False, True):
            c = (W - 0.15 if sx else 0.15, 1.05 if sy else 0.15)
            s = glue(s, c, corner(sx, sy))
    # mast foot [0.9, 1.2] x [1.2, 1.5] on the inside of the long wall [0.3, 1.8] x [0.9, 1.2]
    for c in ((0.98, 1.27), (1.12, 1.43), (0.98, 1.43)):
        s = glue(s, c, lambda p: np.asarray(p) - (0.0, 0.3))
    s = s.fix([_node(s, p) for p in ((0.3, 0.3), (1.8, 0.3), (0.3, 0.9), (1.8, 0.9))])
    offcuts = (((0.0, 1.2), (0.1, 1.23)), ((0.9, 1.2), (0.8, 1.23)), ((0.45, 1.35), None))
    for sign in (False, True):  # the two offcuts [0, 0.9] and [1.2, 2.1] x [1.2, 1.5]
        for p, q in offcuts:
            m = (lambda t: (W - t[0], t[1])) if sign else (lambda t: t)
            s = s.fix([_node(s, m(p), None if q is None else m(q))])
    # the table: without it the hull's bottom sags 5 mm through it (its walls push it down)
    # and, under gravity, the mast falls through it
    s = s.with_ground(0.0)
    if gravity:
        s = s.with_gravity()
    return s, dict(SOLVE)


def mast_report(scene: Scene, x: np.ndarray) -> str:
    """Mast tip height above the table and tilt from vertical (degrees) of a boat state x."""
    foot, tip = (scene.sheet.locate(np.array([p]))[0] for p in BOAT_MAST)
    pf, pt = scene.sheet.point_position(foot, x), scene.sheet.point_position(tip, x)
    d = pt - pf
    tilt = np.degrees(np.arctan2(np.hypot(d[0], d[1]), d[2]))
    return f"mast tip height {pt[2]:.3f}, tilt from vertical {tilt:.1f} deg"


# ---------------------------------------------------------------------------- animal head
def _rotation_between(a, b):
    """2x2 rotation turning direction a (2,) into direction b (2,)."""
    t = np.arctan2(b[1], b[0]) - np.arctan2(a[1], a[0])
    return np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])


def _roll(scene: Scene, left, right, ts) -> Scene:
    """Glue seam line ``left`` ((2,), (2,)) onto seam line ``right`` at fractions ``ts``.

    The map between the two seams is the rotation + translation taking one onto the
    other (paper rolled into a cone, the margins outside the seams overlapping).
    """
    l0, l1 = (np.asarray(p, float) for p in left)
    r0, r1 = (np.asarray(p, float) for p in right)
    R = _rotation_between(l1 - l0, r1 - r0)
    for t in ts:
        scene = glue(scene, l0 + t * (l1 - l0), lambda p: R @ (np.asarray(p) - l0) + r0)
    return scene


def _mirror(p):
    """Mirror image of a template point across the sheet's horizontal centre line."""
    return (p[0], H - p[1])


def _cone(apex, half_angle: float):
    """Isometric map template (2,) -> 3D (3,) rolling the sector about ``apex`` (2,) that
    spans ``±half_angle`` around the +x direction into a cone along +x; the sector's
    centre line lies on top of the cone, its two edges meet underneath.
    """
    A = np.asarray(apex, float)
    sin_b = 2 * half_angle / (2 * np.pi)
    cos_b = np.sqrt(1 - sin_b**2)

    def f(p):
        d = np.asarray(p, float) - A
        rho, psi = np.hypot(*d), np.arctan2(d[1], d[0])
        th = psi * np.pi / half_angle
        return np.array([A[0] + rho * cos_b, rho * sin_b * np.sin(th), rho * sin_b * np.cos(th)])

    return f


def animal_head() -> tuple[Scene, dict]:
    """A goat-like head.

    The face: the left 1.35 of the sheet rolled across into a cone (snout at x = 0), its
    seam lines (0, 0.6) -> (1.35, 0.05) and their mirror image glued under the chin, where
    the overlapping margins hang down as a beard; three rims are held on the cone by
    permanent drags. The right 0.75 is cut by six slits into two horns on top, two
    ears at the sides, a tuft between the horns and the back of the jaw; the horns' and
    ears' tips are dragged (permanently) up and back, and out and down.
    """
    s = _sheet()
    for y in (0.45, 0.9, 1.35, 1.65, 2.1, 2.55):
        s = s.cut_polyline([(W, y), (1.35, y)])
    seam = ((0.0, 0.6), (1.35, 0.05))
    s = _roll(s, seam, tuple(map(_mirror, seam)), (0.05, 0.37, 0.68, 0.97))
    (x0, y0), (x1, y1) = seam
    apex = (x0 + (H / 2 - y0) * (x1 - x0) / (y1 - y0), H / 2)
    half = float(np.arctan2(H / 2 - y1, x1 - apex[0]))
    f = _cone(apex, half)
    for x in (0.15, 0.7, 1.25):  # rims held on the cone (between the seams), as on a mould
        lo = y0 + (y1 - y0) * x / (x1 - x0) + 0.1
        for y in np.linspace(lo, H - lo, 8):
            s = s.drag((x, float(y)), f((x, y)), permanent=True)
    # horns and ears: the flaps' tips held (permanent drags) where a hand would bend
    # them: horns up, back and apart, ears out and down; each flap bends at its root
    for y_tip, direction in (
        (1.12, (0.55, -0.35, 0.75)),  # horns
        (0.67, (0.25, -0.75, -0.6)),  # ears
    ):
        for sign in (1.0, -1.0):
            yt = y_tip if sign > 0 else H - y_tip
            d = np.array(direction) * (1.0, sign, 1.0)
            root = f((x1, yt))
            tip = root + (W - 0.05 - x1) * d / np.linalg.norm(d)
            s = s.drag((W - 0.05, yt), tip, permanent=True)
    # every step stays capped, so the hybrid would crawl in Gauss-Newton (800+
    # iterations at the tolerance's edge); trying the exact Hessian after 60 converges in
    # ~180 to a lower energy with the same look (docs/solver.md)
    # closing in 4 stages, up to 4 restarts: the head's closing path is chaotic (its
    # intermediate stages pass through themselves even where the end does not; 2-20
    # stages reach energies 1.70-15.6 depending on the machine's round-off and the linear
    # solver). On 2026-12-22's machine 5 stages reached the intersection-free 1.7211
    # with PARDISO and SuperLU; on 2026-12-24's (AVX-512 EPYC) 5 stages crossed itself
    # with PARDISO at every start up to the fourth (E 3.71, 11.5, 2.84), and 4 stages reach
    # the intersection-free 1.6981 with PARDISO at the first start and with SuperLU at
    # the third (benchmarks/RESULTS.md). A closing that passes through itself is tried
    # again from perturbed starts (Model.solve's restarts), so that a machine whose
    # round-off picks a crossing path still gets the shape
    return s, {**SOLVE, "max_iter": 800, "switch_patience": 60, "stages": 4, "restarts": 4}


# ---------------------------------------------------------------------------- held out
def held_out() -> dict[str, tuple[Scene, dict]]:
    """Designs nothing in the solver was tuned on, the checks of "natural shapes from the
    flat sheet" (tests/test_settle.py, benchmarks/bench_contact.py): name -> (scene,
    solve options).

    * ``short_tube``: the A4 sheet's short edges glued onto each other, a 0.16 tab with a
      pin every 0.2 (a squat tube; the plain solve crosses itself, the closing is round:
      the cylinder start's minimum). Glued at three points only, the tab's layers cross
      between the pins (as the thesis' three-pin tube's);
    * ``moebius``: a 3 x 0.4 strip whose ends are glued with the paper turned over;
    * ``cone``: a 1 x 1 sheet slit from the middle of an edge to its centre, the left
      lip glued 40° round onto the right side (the paper overlaps: a shallow cone);
    * ``cube``: a cube's net (:func:`cube_net`), its 12 edges folded to 90° and seven
      glue tabs glued under the faces they meet (three pins each).
    """
    short = Scene.rectangle(nx=NX, ny=NY)
    for k in range(10):
        x = 0.15 + 0.2 * k
        short = short.add_pin(Handle((x, 0.08), size=0.05), Handle((x, 2.92), size=0.05))
    moebius = Scene.rectangle(3.0, 0.4, 40, 6)
    for y in (0.1, 0.3):
        moebius = glue(moebius, (0.08, y), lambda p: np.array([p[0] + 2.84, 0.4 - p[1]]), 0.04)
    cone = Scene.rectangle(1.0, 1.0, 16, 16).cut_polyline([(0.5, 0.0), (0.5, 0.5)])
    c, a = np.array([0.5, 0.5]), np.radians(40.0)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    for y in (0.08, 0.2, 0.32):
        cone = glue(cone, (0.44, y), lambda p: c + R @ (np.asarray(p) - c), size=0.04)
    return {"short_tube": (short, dict(SOLVE)), "moebius": (moebius, dict(SOLVE)),
            "cone": (cone, dict(SOLVE)), "cube": (cube_net(), dict(SOLVE))}  # fmt: skip


def cube_net(side: float = 1.0, edge_length: float | None = None, tab: float = 0.15) -> Scene:
    """A cube from its cross-shaped net: the papercraft box.

    Four faces in a row (left, centre, right, back), the top and bottom faces on the
    centre one, and a glue tab of width ``tab·side`` (tapered at 45°) on seven of the
    14 outline edges, each glued (:meth:`Scene.glue`, three pins) under the face it
    meets in the cube. The five edges between faces and the seven tabs' edges are
    fold lines (:meth:`Scene.fold_line`) folded to 90°, all the same way: closed from
    flat, the creases fold the box and the pins then close it (:meth:`Model.close`).
    ``edge_length``: of the mesh (default side/6.7: 840 triangles).
    """
    L, w = float(side), float(tab) * side
    h = L / 6.7 if edge_length is None else float(edge_length)
    P = lambda i, j: (i * L, j * L)  # noqa: E731  (the net's corners, in face units)
    ring = [P(1, 0), P(2, 0), P(2, 1), P(4, 1), P(4, 2), P(2, 2), P(2, 3), P(1, 3),
            P(1, 2), P(0, 2), P(0, 1), P(1, 1)]  # fmt: skip
    # seams: the tabbed edge (outline order) and the edge it goes under, start onto start
    seams = [((1, 0), (2, 0), (4, 1), (3, 1)), ((2, 0), (2, 1), (3, 1), (2, 1)),
             ((2, 2), (2, 3), (2, 2), (3, 2)), ((2, 3), (1, 3), (3, 2), (4, 2)),
             ((1, 3), (1, 2), (0, 2), (1, 2)), ((0, 2), (0, 1), (4, 2), (4, 1)),
             ((1, 1), (1, 0), (1, 1), (0, 1))]  # fmt: skip
    tabbed = {(P(*a), P(*b)): (P(*c), P(*d)) for a, b, c, d in seams}

    def outward(p, q):  # right of the outline's walking direction (counter-clockwise)
        d = (np.asarray(q) - np.asarray(p)) / L
        return np.array([d[1], -d[0]])

    edges = list(zip(ring, ring[1:] + ring[:1], strict=True))  # counter-clockwise
    outer = []
    for p, q in edges:
        outer.append(p)
        if (p, q) in tabbed:
            d, n = (np.asarray(q) - p) / L, outward(p, q)
            outer += [p + w * (d + n), np.asarray(q) + w * (n - d)]
    folds = [[P(1, 1), P(1, 2)], [P(2, 1), P(2, 2)], [P(3, 1), P(3, 2)],
             [P(1, 1), P(2, 1)], [P(1, 2), P(2, 2)]] + [list(e) for e in tabbed]  # fmt: skip
    from ..mesh import Sheet

    scene = Scene(Sheet.from_outline(np.array(outer), edge_length=h, lines=folds))
    for line in folds:
        scene = scene.fold_line(line, rest_angle=np.pi / 2)
    for (p, q), (c, d) in tabbed.items():
        n = 0.5 * w * outward(p, q)  # the tab's centre line
        # as far inside the face it goes under (the sheet is left of the outline)
        m = -0.5 * w * (outward(c, d) if (c, d) in edges else outward(d, c))
        a = (np.asarray(p) + n, np.asarray(q) + n)
        b = (np.asarray(c) + m, np.asarray(d) + m)
        scene = scene.glue(a, b, pins=3, size=0.05 * L)
    return scene


# ---------------------------------------------------------------------------- files
BUILDERS: dict[str, Callable[[], tuple[Scene, dict]]] = {
    "crown": crown,
    "animal_head": animal_head,
    "boat": boat,
}


def design(name: str) -> tuple[Scene, dict]:
    """(scene, solve options) of a packaged design file (``crown``, ``animal_head``, ``boat``)."""
    import json

    from ..io import from_dict

    if name not in BUILDERS:
        raise KeyError(f"unknown design {name!r}; packaged: {sorted(BUILDERS)}")
    text = resources.files(__name__).joinpath(f"{name}.json").read_text(encoding="utf-8")
    return from_dict(json.loads(text))


def build(out=None) -> list:
    """Write every design's scene file into ``out`` (default: this package's folder)."""
    from pathlib import Path

    from ..io import save

    out = Path(__file__).parent if out is None else Path(out)
    return [
        save(s, out / f"{n}.json", solve=o) for n, (s, o) in ((n, b()) for n, b in BUILDERS.items())
    ]
