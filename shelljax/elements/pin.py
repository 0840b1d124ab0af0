"""Pin springs (thesis 2.3): three springs between the corners of two small equal
triangles on the sheet.

Each spring is one element with stencil ``(x00, x01, x02, x10, x11, x12)``: the
triangle nodes holding corner ``p0 = Σ w0ᵢ x0ᵢ`` and those holding ``p1 = Σ w1ᵢ x1ᵢ``.
Its energy is ``kp/2 (|p0 - p1| - rest)²``; the default ``rest = 0`` is the thesis'
zero-length spring ``kp/2 |p1 - p0|²`` (the same arithmetic; compiled results agree
with the old kernel to the last bit or one ulp, as XLA fuses the two slightly differently).

``rest > 0`` is a closing continuation (:mod:`shelljax.settle`): a pin whose
corners start a gap g apart is closed the way hands close paper, by solving with
``rest = s·g`` for s going 1 → 0. A rest *length* (not a rest vector) is invariant
under rotations, so it does not prescribe from which side the two layers meet.

``offset ≠ 0`` does: the first corner is held ``offset`` over the second corner's
triangle along its unit normal (``kp/2 |d - offset·n|²``), on the side its sign says.
The closing uses it to put a glued seam's two layers in one order before contact takes
over (:meth:`shelljax.model.Model.close_free_first`); a scene's own pins have 0.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..contact_geometry import triangle_normals
from ..pins import handle_corners
from .base import Term, lift

__all__ = ["energy", "residual", "prepare", "glue_gap", "corner_heights", "TERM"]


def prepare(w0, w1, kp, rest=0.0, offset=0.0):
    """Per-spring parameters. w0, w1: (3,) barycentric weights of the two corners;
    kp: stiffness; rest: rest length (0: the thesis' zero-length pin); offset: the
    first corner's height over the second one's triangle (0: none)."""
    return {
        "w": jnp.concatenate([w0, -w1]),
        "target": jnp.zeros(3, dtype=w0.dtype),
        "k": kp,
        "rest": jnp.asarray(rest, dtype=w0.dtype),
        "offset": jnp.asarray(offset, dtype=w0.dtype),
    }


def _unit(d, rest):
    """d/|d| without a norm of a possibly zero vector on either branch (autodiff-safe).

    rest = 0 takes the constant branch, so no 1/|d| enters any derivative of a
    zero-length pin; at d = 0 with rest > 0 any unit vector gives the right energy.
    """
    dd = jnp.dot(d, d)
    pos = (dd > 0) & (rest != 0)
    e = jnp.zeros_like(d).at[0].set(1.0)
    return jnp.where(pos, d / jnp.sqrt(jnp.where(pos, dd, 1.0)), e)


def _offset(x, d, offset):
    """(3,) ``d - offset·n``, n the unit normal of the second corner's triangle ``x[3:6]``.

    A pin with an offset holds its first corner that high over the other layer, on
    the side its sign says: the closing puts glued layers in one order with it
    (:meth:`shelljax.model.Model.close_free_first`). offset = 0 takes the constant
    branch (an exact ``d``, the thesis' pin), and a degenerate triangle no NaN.
    """
    c = jnp.cross(x[4] - x[3], x[5] - x[3])
    cc = jnp.dot(c, c)
    on = (offset != 0) & (cc > 0)
    n = c / jnp.sqrt(jnp.where(on, cc, 1.0))
    return jnp.where(on, d - offset * n, d)


def residual(x, p):
    """(3,) residual ``sqrt(k/2)(e - rest·e/|e|)``, ``e`` = ``d = p0 - p1`` less the
    offset (:func:`_offset`); ``energy = |r|²``.

    |r| = sqrt(k/2)·| |e| - rest |. With rest = offset = 0 the extra terms are exact
    zeros, so r is the thesis' ``sqrt(k/2)·d`` exactly.
    """
    d = _offset(x, p["w"] @ x - p["target"], p["offset"])
    unit = _unit(d, p["rest"])
    return jnp.sqrt(0.5 * p["k"]) * (d - p["rest"] * unit)


def energy(x, p):
    """``kp/2 (|e| - rest)²``, ``e = Σ wᵢ xᵢ - target`` less the offset
    (:func:`_offset`); x: (6, 3), p: ``w`` (6,), ``target`` (3,), ``k``, ``rest``,
    ``offset`` ()."""
    d = _offset(x, p["w"] @ x - p["target"], p["offset"])
    r = d - p["rest"] * _unit(d, p["rest"])
    return 0.5 * p["k"] * jnp.dot(r, r)


def corner_heights(es, x) -> tuple[np.ndarray, np.ndarray]:
    """Per pin corner of the element set ``es`` at x (n, 3): (3P,) height of the a-corner
    over the b-corner's triangle (along its unit normal) and (3P,) ±1, whether the two
    corners' triangles face the same way."""
    idx, w = np.asarray(es.idx), np.asarray(es.params["w"])
    P = np.asarray(x, float)[idx]  # (3P, 6, 3)
    d = np.einsum("ek,ekc->ec", w, P)
    na, nb = triangle_normals(P[:, :3]), triangle_normals(P[:, 3:])
    return np.einsum("ec,ec->e", nb, d), np.where(np.einsum("ec,ec->e", na, nb) >= 0, 1.0, -1.0)


def _bary(tri_rest, q):
    """Barycentric weights (3,) of q (2,) in a rest triangle (3, 2); jnp, differentiable."""
    a, b, c = tri_rest
    T = jnp.stack([b - a, c - a], axis=1)
    l12 = jnp.linalg.solve(T, q - a)
    return jnp.concatenate([1.0 - jnp.sum(l12)[None], l12])


def _stencil(scene):
    """(3P, 6) per pin corner: the nodes of its triangle on handle a, then on handle b."""
    if not scene.pins:
        return None
    nodes = scene.sheet.triangles[scene.located_pins]  # (P, 2 handles, 3 corners, 3 nodes)
    return np.concatenate([nodes[:, 0], nodes[:, 1]], axis=2).reshape(-1, 6)


def _params(scene, idx, P, xp):
    rest = xp.asarray(P["rest"])
    nodes = scene.sheet.triangles[scene.located_pins]
    ws = []
    for i, p in enumerate(scene.pins):
        for j, h in enumerate((p.a, p.b)):
            c = handle_corners(P["pin_centers"][i, j], P["pin_angles"][i, j], h.size, h.flip, xp)
            ws.append(lift(_bary, (0, 0), rest[nodes[i, j]], c))
    W = xp.stack(ws).reshape(len(scene.pins), 2, 3, 3)
    w0, w1 = W[:, 0].reshape(-1, 3), W[:, 1].reshape(-1, 3)
    return lift(
        prepare,
        (0, 0, None, 0, 0),
        w0,
        w1,
        P["kp"],
        xp.asarray(P["pin_rest"]),
        xp.asarray(P["pin_offset"]),
    )


def _defaults(scene):
    return {
        "kp": np.float64(scene.material.kp),
        "pin_centers": np.array([[p.a.center, p.b.center] for p in scene.pins], float).reshape(
            -1, 2, 2
        ),
        "pin_angles": np.array([[p.a.angle, p.b.angle] for p in scene.pins], float).reshape(-1, 2),
        # with self-contact, glued layers lie one barrier distance d̂ apart (a glue layer)
        # rather than on each other, where the barrier would hold them off the pins
        "pin_rest": np.full(3 * len(scene.pins), glue_gap(scene)),
        "pin_offset": np.zeros(3 * len(scene.pins)),
    }


def glue_gap(scene) -> float:
    """Rest length of the scene's pin springs: d̂ with self-contact, else 0 (the thesis)."""
    return 0.0 if scene.self_contact is None else float(scene.self_contact.dhat)


TERM = Term(
    "pin",
    energy,
    stencil=_stencil,
    params=_params,
    defaults=_defaults,
    reads=("rest", "kp", "pin_centers", "pin_angles", "pin_rest", "pin_offset"),
    fields=("pins", "self_contact"),
    residual=residual,
)
