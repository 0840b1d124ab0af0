"""Sparse symmetric linear solves for Newton steps.

Backends: ``"splu"`` (SciPy SuperLU with a symmetric minimum-degree ordering; always
available), ``"cholmod"`` (scikit-sparse, if installed) and ``"pardiso"`` (pypardiso,
if installed). ``"auto"`` takes the fastest one that imports.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

__all__ = ["factorize", "available_backends", "FactorizationError"]


class FactorizationError(RuntimeError):
    """The matrix could not be factorised (singular, or not positive definite for Cholesky)."""


def _has(mod: str) -> bool:
    try:
        __import__(mod)
        return True
    except Exception:
        return False


def available_backends() -> list[str]:
    out = []
    if _has("sksparse.cholmod"):
        out.append("cholmod")
    if _has("pypardiso"):
        out.append("pardiso")
    out.append("splu")
    return out


def _splu(A: sp.csr_matrix) -> Callable:
    try:
        lu = spla.splu(
            A.tocsc(),
            permc_spec="MMD_AT_PLUS_A",
            diag_pivot_thresh=0.0,
            options={"SymmetricMode": True},
        )
    except RuntimeError as e:  # "Factor is exactly singular"
        raise FactorizationError(str(e)) from None
    return lu.solve


def _cholmod(A: sp.csr_matrix) -> Callable:
    from sksparse.cholmod import CholmodNotPositiveDefiniteError, cholesky

    try:
        f = cholesky(A.tocsc())
    except CholmodNotPositiveDefiniteError as e:
        raise FactorizationError(str(e)) from None
    return f


def _pardiso(A: sp.csr_matrix) -> Callable:
    import os

    import pypardiso

    solver = pypardiso.PyPardisoSolver(mtype=11)
    # pypardiso searches sys.prefix for mkl_rt on every new solver (about a second);
    # pointing its environment variable at the library it found makes later ones instant
    os.environ.setdefault("PYPARDISO_MKL_RT", solver.libmkl._name)
    solver.factorize(A)
    return lambda b: solver.solve(A, b)


_BACKENDS = {"splu": _splu, "cholmod": _cholmod, "pardiso": _pardiso}


def factorize(A: sp.csr_matrix, backend: str = "auto") -> Callable[[np.ndarray], np.ndarray]:
    """Factorise sparse A (N, N); returns ``solve(b) -> x``.

    Raises:
        FactorizationError: A is singular (or, for CHOLMOD, not positive definite).
    """
    if backend == "auto":
        backend = available_backends()[0]
    if backend not in _BACKENDS:
        raise ValueError(f"unknown linear solver {backend!r}; available: {available_backends()}")
    solve = _BACKENDS[backend](A)

    def checked(b):
        x = solve(b)
        if not np.all(np.isfinite(x)):
            raise FactorizationError("linear solve produced non-finite values")
        return x

    return checked
