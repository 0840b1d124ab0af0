"""Constant-strain triangle with a Saint Venant–Kirchhoff membrane energy (thesis 2.1).

Stencil: ``(x0, x1, x2)``, the triangle's corners in counter-clockwise rest order.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..restshape import triangle_frame
from .base import Term, lift

__all__ = ["energy", "residual", "prepare", "prepare_curved", "stencil", "TERM"]


def prepare(rest, lam, mu):
    """Per-element parameters from rest corners.

    Args:
        rest: (3, 2) rest corners; lam, mu: Lamé parameters (scalars).
    Returns:
        dict with ``Dm_inv`` (2, 2), ``area`` (), ``lam``, ``mu``.
    """
    Dm = jnp.stack([rest[1] - rest[0], rest[2] - rest[0]], axis=1)
    det = Dm[0, 0] * Dm[1, 1] - Dm[0, 1] * Dm[1, 0]
    Dm_inv = jnp.array([[Dm[1, 1], -Dm[0, 1]], [-Dm[1, 0], Dm[0, 0]]]) / det
    return {"Dm_inv": Dm_inv, "area": 0.5 * det, "lam": lam, "mu": mu}


def prepare_curved(rest, lam, mu):
    """:func:`prepare` for a 3D rest triangle (3, 3): measured against its own metric."""
    return prepare(triangle_frame(rest), lam, mu)


def green_strain(x, p):
    """(2, 2) Green strain ``E = (FᵀF - I)/2`` with ``F = Ds Dm⁻¹`` (3, 2)."""
    Ds = jnp.stack([x[1] - x[0], x[2] - x[0]], axis=1)
    F = Ds @ p["Dm_inv"]
    return 0.5 * (F.T @ F - jnp.eye(2, dtype=x.dtype))


def residual(x, p):
    """(4,) residual r with ``energy = |r|²`` (used for a Gauss–Newton Hessian)."""
    E = green_strain(x, p)
    a = p["area"]
    tr = E[0, 0] + E[1, 1]
    sl, sm = jnp.sqrt(0.5 * a * p["lam"]), jnp.sqrt(a * p["mu"])
    return jnp.stack([sl * tr, sm * E[0, 0], sm * E[1, 1], sm * jnp.sqrt(2.0) * E[0, 1]])


def energy(x, p):
    """StVK energy ``A (λ/2 tr(E)² + μ tr(EᵀE))`` of one triangle; x: (3, 3)."""
    E = green_strain(x, p)
    tr = E[0, 0] + E[1, 1]
    return p["area"] * (0.5 * p["lam"] * tr**2 + p["mu"] * jnp.sum(E * E))


def stencil(sheet) -> np.ndarray:
    """(m, 3) node ids: the sheet's triangles."""
    return np.asarray(sheet.triangles)


def _params(scene, idx, P, xp):
    if "rest_shape" in P:  # curved at rest: the 3D rest triangles' metric
        rest = xp.asarray(P["rest_shape"])
        return lift(prepare_curved, (0, None, None), rest[idx], P["lam"], P["mu"])
    rest = xp.asarray(P["rest"])
    return lift(prepare, (0, None, None), rest[idx], P["lam"], P["mu"])


def _defaults(scene):
    m = scene.material
    return {"lam": np.float64(m.lam), "mu": np.float64(m.mu)}


TERM = Term(
    "membrane",
    energy,
    stencil=lambda scene: stencil(scene.sheet),
    params=_params,
    defaults=_defaults,
    reads=("rest", "rest_shape", "lam", "mu"),
    fields=("rest_shape",),
    residual=residual,
    translation_invariant=True,
)
