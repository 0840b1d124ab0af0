"""shelljax: differentiable thin shells for designing 3D objects from flat sheets.

Public API (explicit re-exports; submodules hold the rest):

* :class:`Sheet` — flat triangle meshes and their topology (:mod:`shelljax.mesh`)
* :class:`Scene`, :class:`Material` — immutable designs (:mod:`shelljax.scene`);
  ``BENDING_MODELS``: ``Scene.with_bending`` choices
* :class:`Handle`, :class:`Pin` — pin handles (:mod:`shelljax.pins`)
* :class:`Model` — a scene's compiled physics (``scene.compile()``; :mod:`shelljax.model`)
* :func:`solve`, :func:`step`, :class:`Result`, :class:`Status` — Newton equilibrium and
  implicit Euler
* :func:`energy`, :func:`gradient`, :func:`hessian` — the assembled scene energy
* :func:`equilibrium`, :func:`default_params`, :class:`EquilibriumError` — differentiable
  equilibrium for inverse design (:mod:`shelljax.adjoint`)
* :func:`save`, :func:`load`, :class:`SceneFileError` — scene files (:mod:`shelljax.io`)
* :class:`History` — undo/redo over scenes (:mod:`shelljax.history`)
* :func:`cut_sheet`, :func:`snap_polyline`, :func:`transfer_state`, :class:`CutInfo` — cutting
  (:mod:`shelljax.cut`)
* :func:`export_template` — printable true-scale templates (:mod:`shelljax.template`)
* :func:`side_by_side`, :func:`multiview`, :func:`write_state`, :func:`write_series`,
  :class:`StateRecorder` — pictures, meshes and time series (:mod:`shelljax.export`)
* :func:`to_fold`, :func:`write_fold` — FOLD origami files (:mod:`shelljax.fold`)
"""

from __future__ import annotations

import jax as _jax

_jax.config.update("jax_enable_x64", True)

import numpy as _np  # noqa: E402

from .adjoint import EquilibriumError, default_params, equilibrium  # noqa: E402
from .assembly import Assembler, ElementSet, compile_count  # noqa: E402
from .cut import CutInfo, cut_sheet, snap_polyline, transfer_state  # noqa: E402
from .export import (  # noqa: E402
    StateRecorder,
    multiview,
    side_by_side,
    write_series,
    write_state,
)
from .fold import to_fold, write_fold  # noqa: E402
from .history import History  # noqa: E402
from .io import SceneFileError, load, save  # noqa: E402
from .mesh import MeshError, Sheet, SurfacePoint  # noqa: E402
from .model import Model  # noqa: E402
from .newton import Result, Status, solve, step  # noqa: E402
from .pins import Handle, Pin  # noqa: E402
from .scene import BENDING_MODELS, Crease, Drag, Load, Material, Scene, SceneError  # noqa: E402
from .template import export_template  # noqa: E402

__version__ = "0.1.0"


def energy(scene: Scene, x) -> float:
    """Total energy of ``scene`` at x (n, 3), contact included (``ValueError`` if x is
    not a finite (n, 3) state)."""
    return scene.compile().energy(x)


def gradient(scene: Scene, x) -> _np.ndarray:
    """(n, 3) gradient of the total energy at x (fixed nodes included, not zeroed)."""
    return scene.compile().gradient(x)


def hessian(scene: Scene, x, mode: str = "exact"):
    """(3n, 3n) ``scipy.sparse.csr_matrix`` Hessian of the total energy at x."""
    return scene.compile().hessian(x, mode)


__all__ = [
    "BENDING_MODELS",
    "Assembler",
    "Crease",
    "CutInfo",
    "Drag",
    "EquilibriumError",
    "ElementSet",
    "Handle",
    "History",
    "Load",
    "Material",
    "MeshError",
    "Model",
    "Pin",
    "Result",
    "Scene",
    "SceneError",
    "SceneFileError",
    "StateRecorder",
    "Status",
    "Sheet",
    "SurfacePoint",
    "compile_count",
    "cut_sheet",
    "default_params",
    "energy",
    "equilibrium",
    "export_template",
    "gradient",
    "hessian",
    "load",
    "multiview",
    "save",
    "side_by_side",
    "snap_polyline",
    "solve",
    "step",
    "to_fold",
    "transfer_state",
    "write_fold",
    "write_series",
    "write_state",
]
