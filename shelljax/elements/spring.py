"""Zero-length spring from a point on the sheet to a fixed target (drags, anchors).

Stencil: ``(x0, ..., x_{k-1})`` with weights ``w`` (k,): the point is ``Σ wᵢ xᵢ``.
A node drag uses ``k = 1``; a drag of a surface point uses its triangle, ``k = 3``.
The same energy with target 0 and signed weights is a pin spring (:mod:`.pin`).
"""

from __future__ import annotations

import jax.numpy as jnp

__all__ = ["energy", "residual"]


def residual(x, p):
    """(3,) residual ``sqrt(k/2) (Σ wᵢ xᵢ - target)`` with ``energy = |r|²``."""
    return jnp.sqrt(0.5 * p["k"]) * (p["w"] @ x - p["target"])


def energy(x, p):
    """``k/2 |Σ wᵢ xᵢ - target|²``; x: (k, 3), p: ``w`` (k,), ``target`` (3,), ``k`` ()."""
    d = p["w"] @ x - p["target"]
    return 0.5 * p["k"] * jnp.dot(d, d)
