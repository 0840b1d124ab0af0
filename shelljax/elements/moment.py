"""Moment loads: a conservative moment about a fixed axis on boundary edges (end moments).

Stencil: ``(x0, x1, x2)``, a triangle touching a loaded boundary edge (the band of such
triangles shares the moment by rest area, which spreads it evenly along the edge). The
triangle's rotation φ about the fixed unit axis ``a`` is measured on its *cross fibre*
``t = n × e``: ``n = (x1 - x0) × (x2 - x0)`` its normal and ``e = α(x1 - x0) + β(x2 - x0)``
the material fibre that lies along ``a`` at rest, so ``t`` is the direction across the
axis within the triangle. φ is the angle of ``t`` in the plane normal to ``a``, from its
rest direction ``u`` (``v = a × u``); the energy is ``-w φ``, ``w`` the triangle's share.

Why not the normal alone: twisting a strip by half a turn about its length flips the
normal, which the angle of the normal about a fixed axis counts as half a turn of
bending; a strip rolled near a full circle then twists instead. A twist turns ``n`` and
``e`` together and leaves ``t`` in place.

φ is unbounded (a strip rolled into a full circle turns its end by 2π), but a
rotation-free state knows φ only modulo 2π. Each element therefore carries a reference
angle ``ref``: ``φ = ref + atan2(t·v', t·u')`` with ``(u', v')`` the basis turned by
``ref``, exact while the end turns less than half a turn from ``ref``. Ramping the moment
up and moving ``ref`` to the current angle after each stage follows the end through any
number of turns (:meth:`shelljax.model.Model.ramp_moments`); for a fixed ``ref`` the
potential is smooth in x, so Newton and its line search see a conservative load.

In plane bending about ``a`` (an edge along the axis, as in the roll-up of a strip) the
moment turns with the end: it is the follower end moment of the shell benchmarks. Out of
that plane the axis stays fixed in space.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..errors import SceneError
from ..restshape import triangle_areas
from .base import Term, lift

__all__ = ["energy", "angle", "prepare", "stencil", "TERM"]


def _cross(a, b):
    return jnp.stack(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def prepare(rest, axis, weight, ref):
    """Per-element parameters.

    Args:
        rest: (3, 3) rest triangle; axis: (3,) unit axis; weight: its share of the
            moment; ref: reference angle (radians).
    Returns:
        dict with ``ab`` (2,) (the fibre along the axis, ``e = ab @ (x1-x0, x2-x0)``),
        ``u``, ``v`` (3,) (the rest cross fibre's direction and ``axis × u``), ``w``, ``ref``.
    """
    E = jnp.stack([rest[1] - rest[0], rest[2] - rest[0]])  # (2, 3)
    n = _cross(E[0], E[1])
    e = axis - jnp.dot(axis, n) / jnp.dot(n, n) * n  # the axis projected onto the triangle
    ab = jnp.linalg.solve(E @ E.T, E @ e)
    t = _cross(n, ab @ E)
    u = t / jnp.sqrt(jnp.dot(t, t))
    return {"ab": ab, "u": u, "v": _cross(axis, u), "w": weight, "ref": ref}


def angle(x, p):
    """The rotation φ of triangle x (3, 3) about the axis, on the branch around ``ref``."""
    E = jnp.stack([x[1] - x[0], x[2] - x[0]])
    t = _cross(_cross(E[0], E[1]), p["ab"] @ E)
    c, s = jnp.cos(p["ref"]), jnp.sin(p["ref"])
    u = c * p["u"] + s * p["v"]
    v = c * p["v"] - s * p["u"]
    tu, tv = jnp.dot(t, u), jnp.dot(t, v)
    # a fibre along the axis has no angle: zero (and a zero gradient) instead of NaN
    ok = tu * tu + tv * tv > 1e-300
    return p["ref"] + jnp.where(
        ok, jnp.arctan2(jnp.where(ok, tv, 0.0), jnp.where(ok, tu, 1.0)), 0.0
    )


def energy(x, p):
    """``-w φ``; x: (3, 3)."""
    return -p["w"] * angle(x, p)


def stencil(scene) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(idx (T, 3) triangles, moment (T,) index of the moment, share (T,) of its
    magnitude), or None without moments.

    A moment acts on the band of triangles that touch its loaded edge (the boundary
    edges joining its nodes), each by its share of the band's rest area.
    """
    if not scene.moments:
        return None
    sheet = scene.sheet
    he = sheet.boundary_half_edges
    area = triangle_areas(scene.rest_positions, sheet.triangles)
    idx, which, share = [], [], []
    for k, mo in enumerate(scene.moments):
        on = np.isin(he, np.asarray(mo.nodes)).all(axis=1)
        if not on.any():
            raise SceneError(
                f"moment {k}: nodes {list(mo.nodes)[:10]} join no boundary edge of the sheet"
            )
        t = sheet.triangles
        at = np.isin(t, np.unique(he[on]))
        band = np.flatnonzero(at.any(axis=1))
        idx.append(t[band])
        which.append(np.full(len(band), k))
        share.append(area[band] / area[band].sum())
    return np.concatenate(idx), np.concatenate(which), np.concatenate(share)


def _params(scene, idx, P, xp):
    _, which, share = stencil(scene)
    if "rest_shape" in P:
        X = xp.asarray(P["rest_shape"])
    else:
        rest = xp.asarray(P["rest"])
        X = xp.column_stack([rest, xp.zeros(len(rest))])
    axes = np.array([m.axis for m in scene.moments])[which]
    w = xp.asarray(P["moment_magnitudes"])[which] * share
    ref = xp.asarray(P["moment_reference"])
    return lift(prepare, (0, 0, 0, 0), X[idx], axes, w, ref)


def _defaults(scene):
    if not scene.moments:
        return {}
    which = stencil(scene)[1]
    return {
        "moment_magnitudes": np.array([m.magnitude for m in scene.moments], dtype=np.float64),
        "moment_reference": np.zeros(len(which)),
    }


TERM = Term(
    "moment",
    energy,
    stencil=lambda scene: None if not scene.moments else stencil(scene)[0],
    params=_params,
    defaults=_defaults,
    reads=("rest", "rest_shape", "moment_magnitudes", "moment_reference"),
    fields=("moments", "rest_shape"),
    translation_invariant=True,
)
