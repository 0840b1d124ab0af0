"""Discrete-shells hinge bending (thesis 2.2; Grinspun et al. 2003, Tamstorf 2013).

Stencil: ``(x0, x1, x2, x3)``: ``x0, x1`` on the edge; triangles ``(x0, x1, x2)`` and
``(x1, x0, x3)`` counter-clockwise in the rest plane. ``θ`` is the signed dihedral
angle: 0 when flat, negative when ``x2`` and ``x3`` fold towards the rest normal ``+n``
(both wings up), positive when they fold towards ``-n`` — the sign of Tamstorf's
``∇x2 θ = -n̂1/h01`` (checked against the oracle in ``tests/oracles.py``).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .base import Term, lift

__all__ = [
    "energy",
    "residual",
    "prepare",
    "prepare_curved",
    "stencil",
    "dihedral_angle",
    "hinge_of_edges",
    "bending_defaults",
    "TERM",
]


def _cross(a, b):
    return jnp.stack(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def dihedral_angle(x):
    """Signed bend angle θ in (-π, π] of a hinge x: (4, 3), via ``atan2``.

    Finite with finite derivatives for every configuration with non-degenerate
    triangles, flat and nearly folded ones included; a collapsed triangle (zero
    normal) gives θ = 0 with zero gradient instead of NaN.
    """
    e, a, b = x[1] - x[0], x[2] - x[0], x[3] - x[0]
    # atan2(sin, cos) with both scaled by |n1||n2| (n1 = e×a, n2 = b×e): no normalisation.
    # Expanded by n1×n2 = -e (e×a)·b and Lagrange's n1·n2 = (e·a)(e·b) - |e|²(a·b), which
    # is the same angle as the cross/dot form but compiles to a ~2.5x cheaper Hessian.
    ee = jnp.dot(e, e)
    # sqrt has an infinite derivative at 0: guard it so a collapsed edge gives 0, not NaN
    le = jnp.where(ee > 0, jnp.sqrt(jnp.where(ee > 0, ee, 1.0)), 0.0)
    s = -le * jnp.dot(_cross(e, a), b)
    c = jnp.dot(e, a) * jnp.dot(e, b) - ee * jnp.dot(a, b)
    ok = s * s + c * c > 1e-300
    return jnp.where(ok, jnp.arctan2(jnp.where(ok, s, 0.0), jnp.where(ok, c, 1.0)), 0.0)


def prepare(rest, kb, stiffness=1.0, rest_angle=0.0):
    """Per-hinge parameters from rest corners.

    Args:
        rest: (4, 2) rest stencil; kb: global bending stiffness; stiffness: per-hinge
            factor (fold lines < 1); rest_angle: θ̄ (creases).
    Returns:
        dict with ``weight = kb·stiffness·3|ē₀|²/Ā`` and ``rest_angle``.
    """
    e0 = rest[1] - rest[0]
    a1 = rest[1] - rest[0], rest[2] - rest[0]
    a2 = rest[3] - rest[0], rest[1] - rest[0]
    area = 0.5 * (a1[0][0] * a1[1][1] - a1[0][1] * a1[1][0]) + 0.5 * (
        a2[0][0] * a2[1][1] - a2[0][1] * a2[1][0]
    )
    return {"weight": kb * stiffness * 3.0 * jnp.dot(e0, e0) / area, "rest_angle": rest_angle}


def prepare_curved(rest, kb, stiffness=1.0, rest_angle=0.0):
    """:func:`prepare` for a 3D rest stencil (4, 3): the weight from the rest triangles'
    own edge length and areas, and the rest angle ``θ̄ = θ(rest) + rest_angle`` (a crease
    folds the curved rest shape further)."""
    e0 = rest[1] - rest[0]
    n1 = _cross(e0, rest[2] - rest[0])
    n2 = _cross(rest[3] - rest[0], e0)
    area = 0.5 * (jnp.sqrt(jnp.dot(n1, n1)) + jnp.sqrt(jnp.dot(n2, n2)))
    return {
        "weight": kb * stiffness * 3.0 * jnp.dot(e0, e0) / area,
        "rest_angle": dihedral_angle(rest) + rest_angle,
    }


def residual(x, p):
    """(1,) residual ``sqrt(w)(θ - θ̄)`` with ``energy = r²``."""
    return (jnp.sqrt(p["weight"]) * (dihedral_angle(x) - p["rest_angle"]))[None]


def energy(x, p):
    """``kb 3|ē₀|²/Ā (θ - θ̄)²`` of one hinge; x: (4, 3)."""
    return p["weight"] * (dihedral_angle(x) - p["rest_angle"]) ** 2


def stencil(sheet) -> np.ndarray:
    """(h, 4) the sheet's hinge stencils."""
    return np.asarray(sheet.hinges)


def hinge_of_edges(sheet, edges) -> np.ndarray:
    """(k,) hinge id (row of ``sheet.hinges``) of each node pair (k, 2); -1 if not interior."""
    e = np.sort(np.asarray(edges, np.int64).reshape(-1, 2), axis=1)
    n = sheet.n_nodes
    key = sheet.edges[sheet.hinge_edges]
    k = key[:, 0] * n + key[:, 1]  # sorted (edges are sorted lexicographically)
    q = e[:, 0] * n + e[:, 1]
    if not len(k):
        return -np.ones(len(q), np.int64)
    i = np.minimum(np.searchsorted(k, q), len(k) - 1)
    return np.where(k[i] == q, i, -1)


def bending_defaults(scene) -> dict:
    """Design parameters of bending (both models): ``kb``; per hinge ``hinge_stiffness``
    and ``rest_angle`` (h,), from the scene's creases."""
    h = len(scene.sheet.hinges)
    stiff, rest_angle = np.ones(h), np.zeros(h)
    if scene.creases:
        ids = hinge_of_edges(scene.sheet, [c.edge for c in scene.creases])
        for c, i in zip(scene.creases, ids, strict=True):
            if i >= 0:
                stiff[i], rest_angle[i] = c.stiffness, c.rest_angle
    return {
        "kb": np.float64(scene.material.kb),
        "hinge_stiffness": stiff,
        "rest_angle": rest_angle,
    }


def _params(scene, idx, P, xp):
    curved = "rest_shape" in P
    rest = xp.asarray(P["rest_shape"] if curved else P["rest"])
    return lift(
        prepare_curved if curved else prepare,
        (0, None, 0, 0),
        rest[idx],
        P["kb"],
        xp.asarray(P["hinge_stiffness"]),
        xp.asarray(P["rest_angle"]),
    )


TERM = Term(
    "hinge",
    energy,
    stencil=lambda scene: stencil(scene.sheet) if scene.bending == "hinge" else None,
    params=_params,
    defaults=bending_defaults,
    reads=("rest", "rest_shape", "kb", "hinge_stiffness", "rest_angle"),
    fields=("rest_shape",),
    residual=residual,
    translation_invariant=True,
)
