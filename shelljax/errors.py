"""The library's exceptions, in one module that imports nothing of the package.

Every refusal is one of these, with a message naming the problem; the object the
user had is unchanged.
"""

from __future__ import annotations

__all__ = ["MeshError", "SceneError", "EquilibriumError", "FactorizationError"]


class MeshError(ValueError):
    """A rest mesh (or an operation on it) is invalid; the message names the elements."""


class SceneError(ValueError):
    """An operation on a scene was refused; the scene is unchanged."""


class EquilibriumError(RuntimeError):
    """The equilibrium (or its derivative) could not be computed; the message says why."""


class FactorizationError(RuntimeError):
    """The matrix could not be factorised (singular, or not positive definite for Cholesky)."""
