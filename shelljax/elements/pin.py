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

__all__ = ["energy", "residual", "prepare"]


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
