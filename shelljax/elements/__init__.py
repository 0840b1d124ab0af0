"""Element types: each module has a pure energy on a local stencil and its :class:`Term`
(stencil builder, element parameters, design-parameter defaults). Energies are
``energy(x_local, params) -> scalar``; gradients and Hessians come from JAX (see
:mod:`shelljax.assembly`).

Adding an element type: one module with its energy and ``TERM``, plus one entry in
:data:`TERMS`. Self-contact is the one state-dependent term (its pairs follow the
state); :class:`shelljax.model.Model` builds it, from :mod:`.contact`.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..assembly import ElementSet
from . import (
    contact,
    gravity,
    ground,
    hinge,
    load,
    membrane,
    midedge,
    midedge_dof,
    moment,
    pin,
    spring,
)
from .base import Term, lift, tracing

__all__ = [
    "TERMS",
    "Term",
    "element_sets",
    "aux_nodes",
    "design_defaults",
    "lift",
    "tracing",
    "contact",
    "gravity",
    "ground",
    "hinge",
    "load",
    "membrane",
    "midedge",
    "midedge_dof",
    "moment",
    "pin",
    "spring",
]

#: every element type a scene can use, in assembly order
TERMS: list[Term] = [
    membrane.TERM,
    hinge.TERM,
    midedge.TERM,
    midedge_dof.TERM,
    pin.TERM,
    spring.TERM,
    load.TERM,
    moment.TERM,
    gravity.TERM,
    ground.TERM,
]


def design_defaults(scene) -> dict[str, np.ndarray]:
    """The scene's design parameters: ``rest`` (n, 2), ``rest_shape`` (n, 3) when the
    scene is curved at rest (:meth:`Scene.with_rest_shape`), and every term's defaults."""
    out = {"rest": np.array(scene.sheet.vertices)}
    if scene.rest_shape is not None:
        out["rest_shape"] = np.array(scene.rest_shape, dtype=np.float64)
    for t in TERMS:
        for k, v in t.defaults(scene).items():
            out.setdefault(k, v)
    return out


def aux_nodes(scene) -> int:
    """How many auxiliary nodes the scene's terms need (0 for most scenes).

    They follow the sheet's n nodes in the assembler's state (n + aux, 3); one term at a
    time may use them (its stencils address them from node n on), so a second such term
    is refused rather than given overlapping ids.
    """
    counts = [(t.name, c) for t in TERMS if t.aux is not None and (c := int(t.aux(scene)))]
    if len(counts) > 1:
        raise ValueError(f"terms {[n for n, _ in counts]} both need auxiliary nodes")
    return counts[0][1] if counts else 0


def element_sets(scene, params: dict | None = None) -> list[ElementSet]:
    """Element sets of ``scene`` with element parameters from design parameters ``params``.

    Pure ``jax.numpy`` in ``params`` under tracing (differentiable); concrete values go
    through NumPy and bucketed jitted maps (no eager JAX compile per new element count).
    Missing keys take the scene's values; only the terms the scene uses are built.
    """
    P = design_defaults(scene)
    if params:
        P.update(params)
    xp = jnp if tracing(P) else np
    return [s for t in TERMS if (s := t.build(scene, P, xp)) is not None]
