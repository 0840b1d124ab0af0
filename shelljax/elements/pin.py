"""Pin springs (thesis 2.3): three zero-length springs between the corners of two
small equal triangles on the sheet.

Each spring is one element with stencil ``(x00, x01, x02, x10, x11, x12)``: the
triangle nodes holding corner ``p0 = Σ w0ᵢ x0ᵢ`` and those holding ``p1 = Σ w1ᵢ x1ᵢ``.
Its energy is the spring energy with signed weights ``(w0, -w1)`` and target 0:
``kp/2 |p1 - p0|²``.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..pins import handle_corners
from . import spring
from .base import Term, lift

__all__ = ["energy", "residual", "prepare", "TERM"]


def prepare(w0, w1, kp):
    """Per-spring parameters. w0, w1: (3,) barycentric weights of the two corners."""
    return {"w": jnp.concatenate([w0, -w1]), "target": jnp.zeros(3, dtype=w0.dtype), "k": kp}


energy = spring.energy
residual = spring.residual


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
    return lift(prepare, (0, 0, None), W[:, 0].reshape(-1, 3), W[:, 1].reshape(-1, 3), P["kp"])


def _defaults(scene):
    return {
        "kp": np.float64(scene.material.kp),
        "pin_centers": np.array([[p.a.center, p.b.center] for p in scene.pins], float).reshape(
            -1, 2, 2
        ),
        "pin_angles": np.array([[p.a.angle, p.b.angle] for p in scene.pins], float).reshape(-1, 2),
    }


TERM = Term(
    "pin",
    energy,
    stencil=_stencil,
    params=_params,
    defaults=_defaults,
    reads=("rest", "kp", "pin_centers", "pin_angles"),
    fields=("pins",),
    residual=residual,
)
