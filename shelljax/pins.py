"""Pin handles: small equilateral triangles on the sheet, located in the rest mesh.

A :class:`Handle` is given in template coordinates by its centre, rotation angle,
size (circumradius) and a flip flag. Its corners are ``centre + size·(cos, sin)(angle
+ 2πk/3)`` for k = 0, 1, 2; flipping swaps the order ABC → ACB, i.e. glues the other
side of the paper. A :class:`Pin` joins corner k of handle ``a`` to corner k of handle
``b`` with a zero-length spring.

Location: the centre is found with a k-d tree over triangle centroids; each corner is
then reached by walking through the mesh from the centre's triangle across interior
edges only. A walk that meets a boundary edge means the handle runs off the sheet or
straddles a cut or hole, and is refused. Because corners are reached from the centre,
a handle on a cut sheet always lands on the side its centre belongs to.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .mesh import MeshError, Sheet, SurfacePoint

__all__ = [
    "Handle",
    "Pin",
    "locate_handle",
    "handle_corners",
    "glued_handle",
    "glued_regions",
    "glued_pairs",
    "glued_seams",
]


@dataclass(frozen=True)
class Handle:
    """One end of a pin. centre: template (x, y); angle in radians; size: circumradius."""

    center: tuple[float, float]
    angle: float = 0.0
    size: float = 0.05
    flip: bool = False

    def __post_init__(self):
        c = tuple(float(v) for v in np.asarray(self.center, dtype=float).ravel())
        if len(c) != 2 or not all(np.isfinite(c)):
            raise MeshError(f"handle centre must be two finite numbers, got {self.center}")
        if not (np.isfinite(self.angle) and np.isfinite(self.size) and self.size > 0):
            raise MeshError(
                f"handle angle must be finite and size positive, got {self.angle}, {self.size}"
            )
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "angle", float(self.angle))
        object.__setattr__(self, "size", float(self.size))
        object.__setattr__(self, "flip", bool(self.flip))

    def moved(self, center) -> Handle:
        return replace(self, center=center)

    def rotated(self, angle: float) -> Handle:
        return replace(self, angle=self.angle + angle)

    def flipped(self) -> Handle:
        return replace(self, flip=not self.flip)


@dataclass(frozen=True)
class Pin:
    """Two handles glued corner to corner."""

    a: Handle
    b: Handle


def _pt(p) -> str:
    """A 2D point for messages: (0.1, 2.05), never NumPy reprs."""
    return "(" + ", ".join(f"{float(v):.6g}" for v in np.asarray(p, float).ravel()) + ")"


def handle_corners(center, angle, size, flip, xp=np):
    """(3, 2) corners of a handle (works with NumPy or ``jax.numpy`` as ``xp``)."""
    k = xp.asarray([0.0, 2.0, 1.0] if flip else [0.0, 1.0, 2.0])
    phi = angle + 2.0 * np.pi * k / 3.0
    return xp.stack([center[0] + size * xp.cos(phi), center[1] + size * xp.sin(phi)], axis=1)


def glued_handle(h: Handle, f) -> Handle:
    """The handle that ``h`` is glued onto when template point p is glued onto ``f(p)``.

    ``f``: template (2,) -> template (2,), a rotation or reflection (and translation) near
    h. The image's centre is f(h's centre), its angle that of f's image of h's first
    corner, and it is flipped where f reverses orientation (the paper turned over), so
    that a pin of the two joins each corner to its image: the seam meets untwisted.
    """
    c = handle_corners(np.asarray(h.center), h.angle, h.size, h.flip)
    img = np.array([f(p) for p in c], dtype=float)
    cen = np.asarray(f(np.asarray(h.center)), dtype=float)
    e1, e2 = img[1] - img[0], img[2] - img[0]
    flip = bool(e1[0] * e2[1] - e1[1] * e2[0] < 0)
    angle = float(np.arctan2(*(img[0] - cen)[::-1]))
    return Handle(tuple(cen), angle=angle, size=h.size, flip=flip)


def _walk(sheet: Sheet, start: int, q: np.ndarray, tol: float) -> int | None:
    """Triangle containing q reached from ``start`` across interior edges, or None."""
    et = sheet.edge_triangles
    he2e = sheet._half_edge_to_edge
    t = start
    for _ in range(4 * sheet.n_triangles + 8):
        w = sheet._barycentric(t, q)
        if w.min() >= -tol:
            return t
        k = int(np.argmin(w))  # cross the edge opposite the most negative coordinate
        # local half-edge (k+1 -> k+2) is opposite corner k
        e = he2e[3 * t + (k + 1) % 3]
        a, b = et[e]
        if b < 0:
            return None
        t = int(b if a == t else a)
    return None


def locate_handle(
    sheet: Sheet, h: Handle, tol: float = 1e-9
) -> tuple[np.ndarray, list[SurfacePoint]]:
    """Locate a handle's corners.

    Returns:
        (3, 2) corner positions and one :class:`SurfacePoint` per corner.
    Raises:
        MeshError: the centre is off the sheet, or a corner is off the sheet or
            across a cut or hole from the centre.
    """
    try:
        centre = sheet.locate(np.asarray(h.center)[None], tol=tol)[0]
    except MeshError:
        raise MeshError(f"pin handle at {_pt(h.center)} is off the sheet") from None
    corners = handle_corners(np.asarray(h.center), h.angle, h.size, h.flip)
    out = []
    for c in corners:
        t = _walk(sheet, centre.triangle, c, tol)
        if t is None:
            raise MeshError(
                f"pin handle at {_pt(h.center)} (size {h.size:.6g}) runs off the sheet or "
                f"straddles a cut or hole at corner ({c[0]:.6g}, {c[1]:.6g})"
            )
        w = np.clip(sheet._barycentric(t, c), 0.0, None)
        out.append(SurfacePoint(t, tuple(float(v) for v in w / w.sum())))
    return corners, out


def _mean_edge(sheet: Sheet) -> float:
    """Mean rest edge length of the sheet (template units)."""
    v = sheet.vertices
    return float(np.linalg.norm(np.diff(v[sheet.edges], axis=1)[:, 0], axis=1).mean())


def glued_regions(sheet: Sheet, pins) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per pin, the (m,) masks of triangles around its handles a and b that it glues.

    A triangle is in a handle's region when its centroid lies within the handle size
    plus 1.5 mean edge lengths of the handle's centre (template coordinates): the
    layers a pin pulls together at a point. Their crossing is not reported as an
    intersection where it is at round-off level only (the contact-free model's glued
    points coincide: :func:`shelljax.settle.self_intersections`), and a result crossing
    nowhere else says so (``Result.seams_cross``); self-contact does not exclude them
    (with contact the pin's springs rest at d̂ instead).
    """
    if not pins:
        return []
    tc = sheet.vertices[sheet.triangles].mean(1)
    h = _mean_edge(sheet)
    out = []
    for pin in pins:
        near = [
            np.linalg.norm(tc - np.asarray(end.center), axis=1) < end.size + 1.5 * h
            for end in (pin.a, pin.b)
        ]
        out.append((near[0], near[1]))
    return out


def _glue_map(pin: Pin) -> tuple[np.ndarray, np.ndarray]:
    """(2, 2) A and (2,) t of the template map p -> A p + t that takes handle a's
    corners onto handle b's (a rigid motion, a reflection where the paper turns over)."""
    ca = handle_corners(np.asarray(pin.a.center), pin.a.angle, pin.a.size, pin.a.flip)
    cb = handle_corners(np.asarray(pin.b.center), pin.b.angle, pin.b.size, pin.b.flip)
    M = np.linalg.solve(np.c_[ca, np.ones(3)], cb)  # (3, 2): rows A^T, then t
    return M[:2].T, M[2]


def glued_pairs(sheet: Sheet, pins, pairs, reach: float = 2.0) -> np.ndarray:
    """Which pin glues each pair of triangles, and which of them is its a-layer.

    ``pairs`` (k, 2) triangle indices. Returns (k, 3) rows ``(pin, a, b)``: the pin whose
    regions (:func:`glued_regions`) hold the pair, else the pin whose glue map
    (:func:`_glue_map`) takes one triangle's centroid within ``reach`` mean edge
    lengths of the other's (the layers a seam lays on each other, beyond its handles'
    regions), with ``a`` the triangle on its a-side; ``(-1, t, u)`` where no pin does.
    """
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    out = np.column_stack([np.full(len(pairs), -1, np.int64), pairs])
    if not pins or not len(pairs):
        return out
    tc = sheet.vertices[sheet.triangles].mean(1)
    limit = reach * _mean_edge(sheet)
    t, u = pairs.T
    todo = np.ones(len(pairs), bool)
    for i, (na, nb) in enumerate(glued_regions(sheet, pins)):
        for a, b in ((t, u), (u, t)):
            hit = todo & na[a] & nb[b]
            out[hit] = np.column_stack([np.full(hit.sum(), i), a[hit], b[hit]])
            todo &= ~hit
    best = np.full(len(pairs), np.inf)
    for i, pin in enumerate(pins):
        A, m = _glue_map(pin)
        for a, b in ((t, u), (u, t)):
            d = np.linalg.norm(tc[a] @ A.T + m - tc[b], axis=1)
            hit = todo & (d < limit) & (d < best)
            out[hit] = np.column_stack([np.full(hit.sum(), i), a[hit], b[hit]])
            best[hit] = d[hit]
    return out


def glued_seams(sheet: Sheet, pins) -> tuple[np.ndarray, np.ndarray]:
    """Which pins glue the same two layers: ((P,) seam label, (P,) reversed).

    Pins i and j are on one seam when their a handles lie on one piece of the sheet and
    i's glue map (handle a's corners onto b's: :func:`_glue_map`) takes j's a centre onto
    its b centre (``reversed``: j's ends swapped against its seam's first pin). A tab
    glued at a few points far apart is one seam; a box's tabs meeting at a corner are
    not (their maps differ). A seam's layers lie one on the other in one order, so its
    pins meet from one side.
    """
    maps = [_glue_map(p) for p in pins]
    h = _mean_edge(sheet)
    piece = sheet.components()
    where = sheet.locate(np.array([p.a.center for p in pins], float).reshape(-1, 2)) if pins else []
    part = [int(piece[w.triangle]) for w in where]
    n = len(pins)
    label = np.full(n, -1, np.int64)
    rev = np.zeros(n, bool)

    def maps_onto(k, p, q) -> bool:  # pin k's glue map takes template point p near q
        A, t = maps[k]
        return float(np.linalg.norm(A @ np.asarray(p) + t - np.asarray(q))) < 0.5 * h

    for i in range(n):
        if label[i] >= 0:
            continue
        label[i] = i
        for j in range(i + 1, n):
            if label[j] >= 0 or part[j] != part[i]:
                continue
            pa, pb = pins[j].a.center, pins[j].b.center
            if maps_onto(i, pa, pb):
                label[j] = i
            elif maps_onto(i, pb, pa):
                label[j], rev[j] = i, True
    return label, rev
