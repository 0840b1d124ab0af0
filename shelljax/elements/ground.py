"""A table under the sheet: one log-barrier element per free node (:mod:`.contact`).

Stencil: ``(x0,)``, one free node (fixed nodes are hard constraints, e.g. clamped on
the table). Energy ``k·b(x0_z - height)`` with ``k = κ·A`` (the node's rest area).
"""

from __future__ import annotations

import numpy as np

from .base import Term
from .contact import ground_energy

__all__ = ["TERM", "energy"]

energy = ground_energy


def _stencil(scene):
    if scene.ground is None:
        return None
    return np.flatnonzero(~scene.fixed_mask)[:, None]


def _params(scene, idx, P, xp):
    gr, free = scene.ground, idx[:, 0]
    return {
        "k": gr.stiffness * scene.rest_nodal_areas[free],
        "height": np.full(len(free), gr.height),
        "dhat": np.full(len(free), gr.dhat),
    }


TERM = Term("ground", energy, stencil=_stencil, params=_params, fields=("ground", "fixed"))
