"""A toy element type, written as a user would add one: a spring pulling nodes to a plane.

One file: the energy, its stencil builder and its term. ``tests/test_model.py``
registers it with one list entry (``shelljax.elements.TERMS.append(TERM)``).

Stencil: ``(x0,)``, one node. Energy ``k/2 (n·x0 - c)²`` (the plane n·x = c).
The scene's data: ``scene.with_extra("plane_spring", {"nodes": [...], "normal": (3,),
"offset": c, "k": k})``.
"""

import jax.numpy as jnp
import numpy as np

from shelljax.elements import Term


def energy(x, p):
    """``k/2 (n·x0 - c)²``; x: (1, 3), p: ``normal`` (3,), ``offset`` (), ``k`` ()."""
    r = jnp.dot(p["normal"], x[0]) - p["offset"]
    return 0.5 * p["k"] * r * r


def residual(x, p):
    """(1,) ``sqrt(k/2)(n·x0 - c)``."""
    return (jnp.sqrt(0.5 * p["k"]) * (jnp.dot(p["normal"], x[0]) - p["offset"]))[None]


def _stencil(scene):
    data = scene.extra("plane_spring")
    return None if data is None else np.asarray(data["nodes"], dtype=np.int64)[:, None]


def _params(scene, idx, P, xp):
    m = len(idx)
    n = np.asarray(scene.extra("plane_spring")["normal"], float)
    return {
        "normal": xp.broadcast_to(xp.asarray(n / np.linalg.norm(n)), (m, 3)),
        "offset": xp.broadcast_to(xp.asarray(P["plane_offset"]), (m,)),
        "k": xp.full(m, float(scene.extra("plane_spring")["k"])),
    }


def _defaults(scene):
    data = scene.extra("plane_spring")
    return {"plane_offset": np.float64(0.0 if data is None else data["offset"])}


TERM = Term(
    "plane_spring",
    energy,
    stencil=_stencil,
    params=_params,
    defaults=_defaults,
    reads=("plane_offset",),
    fields=("extras",),
    residual=residual,
)
