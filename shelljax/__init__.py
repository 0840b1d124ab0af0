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
* :func:`to_fold`, :func:`write_fold`, :func:`read_fold`, :func:`with_fold_fraction` — FOLD
  origami files and crease-pattern folding (:mod:`shelljax.fold`)
"""

from __future__ import annotations

from importlib import import_module as _import_module
from importlib.util import find_spec as _find_spec
from typing import TYPE_CHECKING

from . import _config

# float64 and the compilation cache, applied when JAX is imported (not here: importing
# shelljax, e.g. for ``shelljax --help``, does not import JAX; see shelljax._config)
_config.configure()

# public name -> submodule defining it; imported on first access (PEP 562)
_EXPORTS = {
    "EquilibriumError": "adjoint",
    "default_params": "adjoint",
    "equilibrium": "adjoint",
    "Assembler": "assembly",
    "ElementSet": "assembly",
    "compile_count": "assembly",
    "CutInfo": "cut",
    "cut_sheet": "cut",
    "snap_polyline": "cut",
    "transfer_state": "cut",
    "StateRecorder": "export",
    "multiview": "export",
    "side_by_side": "export",
    "write_series": "export",
    "write_state": "export",
    "read_fold": "fold",
    "to_fold": "fold",
    "with_fold_fraction": "fold",
    "write_fold": "fold",
    "History": "history",
    "SceneFileError": "io",
    "load": "io",
    "save": "io",
    "MeshError": "mesh",
    "Sheet": "mesh",
    "SurfacePoint": "mesh",
    "Model": "model",
    "Result": "newton",
    "Status": "newton",
    "solve": "newton",
    "step": "newton",
    "Handle": "pins",
    "Pin": "pins",
    "BENDING_MODELS": "scene",
    "Crease": "scene",
    "Drag": "scene",
    "Load": "scene",
    "Material": "scene",
    "Scene": "scene",
    "SceneError": "scene",
    "export_template": "template",
}

if TYPE_CHECKING:  # the same names, eagerly, for type checkers and IDEs
    import numpy as np

    from .adjoint import EquilibriumError, default_params, equilibrium
    from .assembly import Assembler, ElementSet, compile_count
    from .cut import CutInfo, cut_sheet, snap_polyline, transfer_state
    from .export import StateRecorder, multiview, side_by_side, write_series, write_state
    from .fold import read_fold, to_fold, with_fold_fraction, write_fold
    from .history import History
    from .io import SceneFileError, load, save
    from .mesh import MeshError, Sheet, SurfacePoint
    from .model import Model
    from .newton import Result, Status, solve, step
    from .pins import Handle, Pin
    from .scene import BENDING_MODELS, Crease, Drag, Load, Material, Scene, SceneError
    from .template import export_template


def __getattr__(name: str):
    """Public names and submodules (``sj.Scene``, ``sj.newton``), imported on first use."""
    module = _EXPORTS.get(name)
    if module is None:
        if (
            not name.isidentifier()
            or name.startswith("__")
            or _find_spec(f"{__name__}.{name}") is None
        ):
            raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
        value = _import_module(f".{name}", __name__)
    else:
        value = getattr(_import_module(f".{module}", __name__), name)
    _config.configure()  # a no-op when the import hook already ran
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


__version__ = "0.1.0"


def energy(scene: Scene, x) -> float:
    """Total energy of ``scene`` at x (n, 3), contact included (``ValueError`` if x is
    not a finite (n, 3) state)."""
    return scene.compile().energy(x)


def gradient(scene: Scene, x) -> np.ndarray:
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
    "read_fold",
    "save",
    "side_by_side",
    "snap_polyline",
    "solve",
    "step",
    "to_fold",
    "transfer_state",
    "with_fold_fraction",
    "write_fold",
    "write_series",
    "write_state",
]
