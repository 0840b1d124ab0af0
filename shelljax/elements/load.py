"""Constant external force on a point of the sheet (loads; a cantilever's tip load).

Stencil: ``(x0, ..., x_{k-1})`` with weights ``w`` (k,); energy ``-f · Σ wᵢ xᵢ``.
Linear in x, so its Hessian is zero and is never assembled.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .base import Term

__all__ = ["energy", "TERM"]


def energy(x, p):
    """``-f · (w @ x)``; x: (k, 3), p: ``w`` (k,), ``f`` (3,)."""
    return -jnp.dot(p["f"], p["w"] @ x)


def _forces(scene) -> np.ndarray:
    return np.array([ld.vector for ld in scene.loads for _ in ld.nodes], float).reshape(-1, 3)


def _stencil(scene):
    if not scene.loads:
        return None
    return np.array([n for ld in scene.loads for n in ld.nodes], dtype=np.int64).reshape(-1, 1)


TERM = Term(
    "load",
    energy,
    stencil=_stencil,
    params=lambda scene, idx, P, xp: {"w": xp.ones((len(idx), 1)), "f": xp.asarray(P["forces"])},
    defaults=lambda scene: {"forces": _forces(scene)},
    reads=("forces",),
    fields=("loads",),
    linear=True,
)
