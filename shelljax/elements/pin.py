"""Pin springs (thesis 2.3): three zero-length springs between the corners of two
small equal triangles on the sheet.

Each spring is one element with stencil ``(x00, x01, x02, x10, x11, x12)``: the
triangle nodes holding corner ``p0 = Σ w0ᵢ x0ᵢ`` and those holding ``p1 = Σ w1ᵢ x1ᵢ``.
Its energy is the spring energy with signed weights ``(w0, -w1)`` and target 0:
``kp/2 |p1 - p0|²``.
"""

from __future__ import annotations

import jax.numpy as jnp

from . import spring

__all__ = ["energy", "residual", "prepare"]


def prepare(w0, w1, kp):
    """Per-spring parameters. w0, w1: (3,) barycentric weights of the two corners."""
    return {"w": jnp.concatenate([w0, -w1]), "target": jnp.zeros(3, dtype=w0.dtype), "k": kp}


energy = spring.energy
residual = spring.residual
