"""Zero-length spring from a point on the sheet to a fixed target (drags, anchors).

Stencil: ``(x0, ..., x_{k-1})`` with weights ``w`` (k,): the point is ``Σ wᵢ xᵢ``.
A node drag uses ``k = 1``; a drag of a surface point uses its triangle, ``k = 3``.
The same energy with target 0 and signed weights is a pin spring (:mod:`.pin`).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .base import Term

__all__ = ["energy", "residual", "drag_stencil", "TERM"]


def residual(x, p):
    """(3,) residual ``sqrt(k/2) (Σ wᵢ xᵢ - target)`` with ``energy = |r|²``."""
    return jnp.sqrt(0.5 * p["k"]) * (p["w"] @ x - p["target"])


def energy(x, p):
    """``k/2 |Σ wᵢ xᵢ - target|²``; x: (k, 3), p: ``w`` (k,), ``target`` (3,), ``k`` ()."""
    d = p["w"] @ x - p["target"]
    return 0.5 * p["k"] * jnp.dot(d, d)


def drag_stencil(scene) -> tuple[np.ndarray, np.ndarray]:
    """(d, 3) node ids and (d, 3) weights of the scene's drag points (a node: w = (1, 0, 0))."""
    idx, w = [], []
    for d in scene.drags:
        if isinstance(d.point, (int, np.integer)):
            idx.append([d.point] * 3)
            w.append((1.0, 0.0, 0.0))
        else:  # a SurfacePoint
            idx.append(scene.sheet.triangles[d.point.triangle])
            w.append(d.point.weights)
    return np.array(idx, dtype=np.int64).reshape(-1, 3), np.array(w, float).reshape(-1, 3)


def _params(scene, idx, P, xp):
    _, w = drag_stencil(scene)
    k = xp.broadcast_to(xp.asarray(P["kd"]), (len(idx),))
    return {"w": xp.asarray(w), "target": xp.asarray(P["drag_targets"]), "k": k}


def _defaults(scene):
    return {
        "kd": np.float64(scene.material.kd),
        "drag_targets": np.array([d.target for d in scene.drags], float).reshape(-1, 3),
    }


TERM = Term(
    "drag",
    energy,
    stencil=lambda scene: drag_stencil(scene)[0] if scene.drags else None,
    params=_params,
    defaults=_defaults,
    reads=("kd", "drag_targets"),
    fields=("drags",),
    residual=residual,
)
