"""Constant external force on a point of the sheet (loads; a cantilever's tip load).

Stencil: ``(x0, ..., x_{k-1})`` with weights ``w`` (k,); energy ``-f · Σ wᵢ xᵢ``.
Linear in x, so its Hessian is zero and is never assembled.
"""

from __future__ import annotations

import jax.numpy as jnp

__all__ = ["energy"]


def energy(x, p):
    """``-f · (w @ x)``; x: (k, 3), p: ``w`` (k,), ``f`` (3,)."""
    return -jnp.dot(p["f"], p["w"] @ x)
