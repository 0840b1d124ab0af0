"""Small immutable value types of a scene, solver statuses, and the one state check.

Imports nothing of the package but :mod:`.errors`, so every other module may use it.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from .errors import SceneError
from .mesh import SurfacePoint

__all__ = [
    "Drag",
    "Load",
    "Crease",
    "Moment",
    "Ground",
    "SelfContact",
    "Status",
    "as_state",
    "finite",
    "positive",
    "vec3",
]


def finite(v, what: str) -> float:
    """``v`` as a float; :class:`SceneError` naming ``what`` unless a finite number."""
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise SceneError(f"{what} must be a number, got {v!r}")
    if not np.isfinite(v):
        raise SceneError(f"{what} must be finite, got {v}")
    return float(v)


def positive(v, what: str) -> float:
    """``v`` as a float; :class:`SceneError` unless finite and > 0."""
    v = finite(v, what)
    if not v > 0:
        raise SceneError(f"{what} must be finite and > 0, got {v}")
    return v


def vec3(v, what: str) -> tuple[float, float, float]:
    """``v`` as 3 floats; :class:`SceneError` unless 3 finite numbers."""
    a = np.asarray(v, dtype=float).ravel()
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise SceneError(f"{what} must be 3 finite numbers, got {v!r}")
    return tuple(float(t) for t in a)


def as_state(x, n_nodes: int, what: str = "x") -> np.ndarray:
    """x as a float64 (n, 3) array; ``ValueError`` naming the problem unless a finite state.

    The one check of a state's shape and values (solvers, adjoint, export, cuts).
    """
    x = np.asarray(x, dtype=np.float64)
    if x.shape != (n_nodes, 3):
        raise ValueError(f"{what} must have shape ({n_nodes}, 3), got {x.shape}")
    if not np.all(np.isfinite(x)):
        bad = np.flatnonzero(~np.isfinite(x).all(1))
        raise ValueError(f"{what} has NaN or Inf coordinates at nodes {bad[:10].tolist()}")
    return x


class Status(StrEnum):
    """Why a solve stopped; compares equal to its string (``res.status == "converged"``)."""

    CONVERGED = "converged"
    CONVERGED_ROUNDOFF = "converged_roundoff"
    MAX_ITERATIONS = "max_iterations"
    LINE_SEARCH_FAILED = "line_search_failed"
    STALLED = "stalled"
    NON_FINITE = "non_finite"

    @property
    def converged(self) -> bool:
        return self in (Status.CONVERGED, Status.CONVERGED_ROUNDOFF)

    @property
    def message(self) -> str:
        return _MESSAGES[self]


_MESSAGES = {
    Status.CONVERGED: "gradient norm below tolerance",
    Status.CONVERGED_ROUNDOFF: (
        "energy can no longer decrease within round-off; gradient within 1e3 of the "
        "tolerance or 1e4 below its start"
    ),
    Status.MAX_ITERATIONS: "iteration limit reached",
    Status.LINE_SEARCH_FAILED: "no step along the Newton direction decreased the energy",
    Status.STALLED: "neither energy nor gradient norm improved over the last iterations",
    Status.NON_FINITE: "energy or gradient became NaN or Inf",
}


@dataclass(frozen=True)
class Drag:
    """Zero-length spring from a node (int) or a surface point to a 3D target.

    ``permanent`` marks the thesis' CTRL-drag (kept after release).
    """

    point: int | SurfacePoint
    target: tuple[float, float, float]
    permanent: bool = False


@dataclass(frozen=True)
class Load:
    """Constant force ``vector`` (3,) on each of ``nodes``."""

    nodes: tuple[int, ...]
    vector: tuple[float, float, float]


@dataclass(frozen=True)
class Moment:
    """A moment ``magnitude`` about the unit ``axis`` (3,) on the boundary edges joining
    ``nodes`` (see :meth:`Scene.moment`): conservative, potential ``-magnitude · φ`` with φ
    the rotation of the edges' triangles about the fixed axis."""

    nodes: tuple[int, ...]
    axis: tuple[float, float, float]
    magnitude: float

    def __post_init__(self):
        a = np.asarray(self.axis, dtype=float)
        if a.shape != (3,) or not np.all(np.isfinite(a)) or abs(np.linalg.norm(a) - 1) > 1e-9:
            raise SceneError(f"a moment's axis must be a unit 3-vector, got {self.axis!r}")
        if not np.isfinite(self.magnitude):
            raise SceneError(f"a moment's magnitude must be finite, got {self.magnitude!r}")


@dataclass(frozen=True)
class Crease:
    """Per-edge bending override: rest angle θ̄ (radians) and stiffness factor."""

    edge: tuple[int, int]
    rest_angle: float = 0.0
    stiffness: float = 1.0

    def __post_init__(self):
        if not (
            np.isfinite(self.rest_angle) and np.isfinite(self.stiffness) and self.stiffness >= 0
        ):
            raise SceneError("crease rest angle must be finite and stiffness >= 0")


@dataclass(frozen=True)
class Ground:
    """A table at z = ``height``: a log barrier per free node (:mod:`.elements.contact`).

    dhat: activation distance d̂ (sheet units); stiffness: κ, scaled per node by its
    rest area (a pressure scale; the resting gap under a load q per area is where
    κ|b'(d)| = q).
    """

    height: float = 0.0
    dhat: float = 0.01
    stiffness: float = 100.0

    def __post_init__(self):
        object.__setattr__(self, "height", finite(self.height, "ground height"))
        object.__setattr__(self, "dhat", positive(self.dhat, "ground dhat"))
        object.__setattr__(self, "stiffness", positive(self.stiffness, "ground stiffness"))


@dataclass(frozen=True)
class SelfContact:
    """Self-contact barrier (:mod:`.elements.contact`).

    dhat: activation distance d̂, or None: relative to the mesh (a :class:`~.scene.Scene`
    given one sets ``DHAT_PER_EDGE`` times its mean rest edge length); stiffness: κ,
    scaled per pair by the node's rest area.
    """

    dhat: float | None = None
    stiffness: float = 100.0

    def __post_init__(self):
        if self.dhat is not None:
            object.__setattr__(self, "dhat", positive(self.dhat, "self-contact dhat"))
        object.__setattr__(self, "stiffness", positive(self.stiffness, "self-contact stiffness"))
