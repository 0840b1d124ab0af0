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
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..pins import handle_corners
from .base import Term, lift

__all__ = ["energy", "residual", "prepare", "glue_gap", "TERM"]


def prepare(w0, w1, kp, rest=0.0):
    """Per-spring parameters. w0, w1: (3,) barycentric weights of the two corners;
    kp: stiffness; rest: rest length (0: the thesis' zero-length pin)."""
    return {
        "w": jnp.concatenate([w0, -w1]),
        "target": jnp.zeros(3, dtype=w0.dtype),
        "k": kp,
        "rest": jnp.asarray(rest, dtype=w0.dtype),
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


def residual(x, p):
    """(3,) residual ``sqrt(k/2)(d - rest·d/|d|)``, ``d = p0 - p1``; ``energy = |r|²``.

    |r| = sqrt(k/2)·| |d| - rest |. With rest = 0 the second term is an exact zero
    (rest·unit is an exact zero), so r is today's ``sqrt(k/2)·d`` exactly.
    """
    d = p["w"] @ x - p["target"]
    unit = _unit(d, p["rest"])
    return jnp.sqrt(0.5 * p["k"]) * (d - p["rest"] * unit)


def energy(x, p):
    """``kp/2 (|Σ wᵢ xᵢ - target| - rest)²``; x: (6, 3), p: ``w`` (6,), ``target`` (3,),
    ``k`` (), ``rest`` ()."""
    d = p["w"] @ x - p["target"]
    r = d - p["rest"] * _unit(d, p["rest"])
    return 0.5 * p["k"] * jnp.dot(r, r)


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
    return lift(prepare, (0, 0, None, 0), w0, w1, P["kp"], xp.asarray(P["pin_rest"]))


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
    reads=("rest", "kp", "pin_centers", "pin_angles", "pin_rest"),
    fields=("pins", "self_contact"),
    residual=residual,
)
