"""Gravity on a triangle of area density ρ, lumped to its corners (a third each).

Stencil: ``(x0, x1, x2)``, the triangle. Energy ``-ρ Ā g · (x0 + x1 + x2)/3``.
Linear in x; its Hessian is zero and is never assembled.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..restshape import triangle_frame
from . import membrane
from .base import Term, lift

__all__ = ["energy", "prepare", "stencil", "TERM"]

stencil = membrane.stencil


def prepare(rest, density, g):
    """Per-triangle parameters. rest: (3, 2); density: area density; g: (3,) gravity."""
    d1, d2 = rest[1] - rest[0], rest[2] - rest[0]
    area = 0.5 * (d1[0] * d2[1] - d1[1] * d2[0])
    return {"mass": density * area, "g": g}


def prepare_curved(rest, density, g):
    """:func:`prepare` for a 3D rest triangle (3, 3) (its own area)."""
    return prepare(triangle_frame(rest), density, g)


def energy(x, p):
    """Potential energy of the lumped masses; x: (3, 3)."""
    return -p["mass"] * jnp.dot(p["g"], jnp.mean(x, axis=0))


def _params(scene, idx, P, xp):
    if "rest_shape" in P:
        rest = xp.asarray(P["rest_shape"])
        return lift(prepare_curved, (0, None, None), rest[idx], P["density"], xp.asarray(P["g"]))
    rest = xp.asarray(P["rest"])
    return lift(prepare, (0, None, None), rest[idx], P["density"], xp.asarray(P["g"]))


def _defaults(scene):
    m = scene.material
    return {"density": np.float64(m.density), "g": np.array(m.g)}


TERM = Term(
    "gravity",
    energy,
    stencil=lambda scene: stencil(scene.sheet) if scene.gravity else None,
    params=_params,
    defaults=_defaults,
    reads=("rest", "rest_shape", "density", "g"),
    fields=("rest_shape",),
    linear=True,
)
