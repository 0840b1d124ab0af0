"""Sparse symmetric linear solves for Newton steps.

Backends: ``"splu"`` (SciPy SuperLU with a symmetric minimum-degree ordering; always
available), ``"pardiso"`` (Intel MKL PARDISO through pypardiso: ``pip install
shelljax[fast]``, x86-64 only) and ``"cholmod"`` (scikit-sparse, if installed).
``"auto"`` takes the fastest one that imports (measured order in
``benchmarks/RESULTS.md``: PARDISO, CHOLMOD, SuperLU).

A :class:`Factorizer` factorises a sequence of matrices that share one sparsity
pattern (the Newton iterations of one scene) and keeps what depends on the pattern
only: PARDISO's symbolic analysis (fill-reducing ordering, elimination tree), the
upper-triangle selection, CHOLMOD's analysis. A diagonal ``shift`` is added to a copy
of the values, so the caller's matrix is never modified or copied.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from functools import cache

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .errors import FactorizationError

__all__ = ["factorize", "available_backends", "FactorizationError", "Factorizer"]


def _has(mod: str) -> bool:
    try:
        __import__(mod)
        return True
    except Exception:
        return False


_AVAILABLE: list[str] | None = None


def available_backends() -> list[str]:
    """Installed backends, fastest first (the first is what ``"auto"`` takes)."""
    global _AVAILABLE
    if _AVAILABLE is None:  # imports are slow (MKL): probe once per process
        out = []
        if _has("pypardiso"):
            out.append("pardiso")
        if _has("sksparse.cholmod"):
            out.append("cholmod")
        out.append("splu")
        _AVAILABLE = out
    return list(_AVAILABLE)


class _Pattern:
    """What the factorisations of one CSR pattern share: upper triangle and diagonal."""

    def __init__(self, A: sp.csr_matrix):
        n = A.shape[0]
        self.indptr, self.indices, self.n = A.indptr, A.indices, n
        rows = np.repeat(np.arange(n), np.diff(A.indptr))
        upper = rows <= A.indices  # keeps each row's column order
        self.upper = np.flatnonzero(upper)
        self.up_indptr = np.zeros(n + 1, dtype=np.int32)
        np.cumsum(np.bincount(rows[upper], minlength=n), out=self.up_indptr[1:])
        self.up_indices = A.indices[upper].astype(np.int32)
        diag = np.flatnonzero(rows == A.indices)
        if len(diag) != n:
            raise FactorizationError("the matrix pattern lacks diagonal entries")
        self.diag = diag  # slots of the diagonal in the full data
        self.up_diag = np.searchsorted(self.upper, diag)  # and in the upper data

    def same(self, A: sp.csr_matrix) -> bool:
        return A.shape[0] == self.n and (
            (A.indptr is self.indptr and A.indices is self.indices)
            or (np.array_equal(A.indptr, self.indptr) and np.array_equal(A.indices, self.indices))
        )


#: PARDISO systems up to this many unknowns let MKL's OpenMP threads sleep as soon as a
#: call returns (``kmp_set_blocktime(0)``). By default they spin for 200 ms, holding the
#: second of two cores while the host and JAX work between factorisations: the tube's pin
#: move with contact (1,953 unknowns) took 0.71-0.79 s with them spinning and 0.51-0.57 s
#: without, at half the CPU time. Contact-free Gauss–Newton iterations are the same
#: either way up to 40x60 (7,503 unknowns); at 60x90 (16,653) a factorisation took 25 ms
#: with spinning threads and 33-35 ms without, so larger systems keep the default.
#: A ``KMP_BLOCKTIME`` in the environment is left to rule.
SLEEP_DOFS = 10_000


@cache
def _openmp(mkl: str):
    """(Intel's OpenMP runtime beside the MKL library at path ``mkl``, its default
    blocktime in ms), or None where there is none (another threading layer)."""
    import ctypes

    for name in ("libiomp5.so", "libiomp5.dylib", "libiomp5md.dll"):
        for path in (os.path.join(os.path.dirname(mkl), name), name):
            try:
                lib = ctypes.CDLL(path)
                return lib, int(lib.kmp_get_blocktime())
            except (OSError, AttributeError):
                continue
    return None


class _Pardiso:
    """MKL PARDISO: symbolic analysis (phase 11) once per pattern, numeric (22) per matrix."""

    def __init__(self, pat: _Pattern, spd: bool, refine: int = 2):
        import pypardiso

        # pypardiso searches sys.prefix for mkl_rt on every new solver (about a second);
        # pointing its environment variable at the library it found makes later ones instant
        self.solver = pypardiso.PyPardisoSolver(mtype=2 if spd else -2)
        # `refine` steps of iterative refinement in the solve phase (default 2): without
        # them an exact-Newton tail stalls at |g| ~ 1e-10 on nearly singular (free rigid
        # mode) systems, where SuperLU reaches 1e-13. Set after the analysis: pypardiso
        # starts with iparm(1) = 0, so PARDISO's first call overwrites every iparm with
        # its defaults (2 refinement steps, whatever was set before)
        self.refine = int(refine)
        os.environ.setdefault("PYPARDISO_MKL_RT", self.solver.libmkl._name)
        self.pat = pat
        self.analysed = False
        self.version = 0

    def _matrix(self, data):
        p = self.pat
        return sp.csr_matrix((data, p.up_indices, p.up_indptr), shape=(p.n, p.n))

    def _call(self, phase, A, b):
        import pypardiso

        self.solver.set_phase(phase)
        omp = None if "KMP_BLOCKTIME" in os.environ else _openmp(self.solver.libmkl._name)
        if omp is not None:  # (per calling thread: set on every call)
            omp[0].kmp_set_blocktime(0 if self.pat.n <= SLEEP_DOFS else omp[1])
        try:
            # _call_pardiso is the only way pypardiso offers to run one phase alone
            return self.solver._call_pardiso(A, b)
        except pypardiso.pardiso_wrapper.PyPardisoError as e:
            raise FactorizationError(f"PARDISO: {e}") from None

    def factor(self, data_up: np.ndarray) -> Callable:
        A = self._matrix(data_up)
        A.has_sorted_indices = True
        dummy = np.zeros((self.pat.n, 1))
        if not self.analysed:
            self._call(11, A, dummy)
            self.solver.set_iparm(8, self.refine)  # (iparm now holds PARDISO's defaults)
            self.analysed = True
        self._call(22, A, dummy)
        self.version += 1
        version = self.version

        def solve(b):
            if version != self.version:
                raise FactorizationError("this factorisation was replaced by a newer one")
            return self._call(33, A, np.asarray(b, dtype=np.float64))

        return solve


def _splu(A: sp.spmatrix, definite: bool = False) -> Callable:
    try:
        lu = spla.splu(
            A,
            permc_spec="MMD_AT_PLUS_A",
            diag_pivot_thresh=0.0,
            options={"SymmetricMode": True},
        )
    except RuntimeError as e:  # "Factor is exactly singular"
        raise FactorizationError(str(e)) from None
    # symmetric permutation, no pivoting: U's diagonal is D of an LDLᵀ of PAPᵀ, whose
    # signs are A's inertia (Sylvester)
    if definite and not (lu.U.diagonal() > 0).all():
        raise FactorizationError("the matrix is not positive definite (a pivot <= 0)")
    return lu.solve


def _cholmod(A: sp.csr_matrix) -> Callable:
    from sksparse.cholmod import CholmodNotPositiveDefiniteError, cholesky

    try:
        f = cholesky(A.tocsc())
    except CholmodNotPositiveDefiniteError as e:
        raise FactorizationError(str(e)) from None
    return f


def _refined(solve: Callable, M: sp.csr_matrix, steps: int) -> Callable:
    """``solve`` followed by up to ``steps`` refinement steps against M (kept while they help)."""

    def refined(b):
        x = solve(b)
        r = b - M @ x
        rn = float(np.abs(r).max())
        for _ in range(steps):
            dx = solve(r)
            xn = x + dx
            rn_new = b - M @ xn
            m = float(np.abs(rn_new).max())
            if not m < rn:
                break
            x, r, rn = xn, rn_new, m
        return x

    return refined


class Factorizer:
    """Factorise ``A + shift·I`` for a sequence of symmetric CSR matrices A (N, N).

    Args:
        backend: ``"auto"``, ``"pardiso"``, ``"cholmod"`` or ``"splu"``.
        spd: the matrices are expected symmetric positive definite; Cholesky backends
            then raise :class:`FactorizationError` on an indefinite matrix (Newton's
            shift loop relies on that). SuperLU factorises indefinite ones either way.
        definite: raise :class:`FactorizationError` unless ``A + shift·I`` is positive
            definite, on every backend (SuperLU: a pivot <= 0; PARDISO's and CHOLMOD's
            Cholesky raise by themselves); implies ``spd``.
        refine: iterative-refinement steps per solve (2: what a round-off tail on nearly
            singular systems needs; 0: a plain solve, ~3x faster with PARDISO). PARDISO
            refines inside its solve phase; SuperLU and CHOLMOD against the shifted
            matrix here (SuperLU factorises without pivoting, so an exact-Newton tail
            on SciPy alone stalled at |g| ~ 5e-9 without it).

    Calling it returns ``solve(b) -> x``. With PARDISO one Factorizer holds one
    numeric factorisation: a solve function from an earlier call raises once a later
    call has replaced it. The symbolic analysis is redone only when the pattern changes.
    """

    def __init__(
        self, backend: str = "auto", spd: bool = False, refine: int = 2, definite: bool = False
    ):
        if backend == "auto":
            backend = available_backends()[0]
        if backend not in ("splu", "pardiso", "cholmod"):
            raise ValueError(
                f"unknown linear solver {backend!r}; available: {available_backends()}"
            )
        self.backend, self.spd, self.refine = backend, spd or definite, refine
        self.definite = definite
        self._pat: _Pattern | None = None
        self._impl = None
        self._latest: tuple[int, Callable] | None = None
        #: iterations the latest factor has served as a lagged factor (Newton's ``lag``)
        self.lag_age = 0

    def latest(self, n: int) -> Callable[[np.ndarray], np.ndarray] | None:
        """The solve of the latest factorisation if its matrix is n x n, else None."""
        if self._latest is None or self._latest[0] != n:
            return None
        return self._latest[1]

    def __call__(self, A: sp.spmatrix, shift: float = 0.0) -> Callable[[np.ndarray], np.ndarray]:
        if not sp.issparse(A) or A.format != "csr":
            A = sp.csr_matrix(A)
        if A.shape[0] != A.shape[1]:
            raise ValueError(f"matrix must be square, got {A.shape}")
        if self._pat is None or not self._pat.same(A):
            if not A.has_sorted_indices:
                A = A.sorted_indices()
            self._pat, self._impl = _Pattern(A), None
        pat = self._pat
        if self.backend == "pardiso":
            if self._impl is None:
                self._impl = _Pardiso(pat, self.spd, self.refine)
            data = A.data[pat.upper]  # a copy: the shift never touches A
            if shift:
                data[pat.up_diag] += shift
            solve = self._impl.factor(data)
        else:
            data = A.data.copy() if shift else A.data
            if shift:
                data[pat.diag] += shift
            M = sp.csr_matrix((data, pat.indices, pat.indptr), shape=A.shape)
            if self.backend == "splu":
                # A symmetric CSR matrix is its own CSC transpose: no conversion needed
                solve = _splu(
                    sp.csc_matrix((data, pat.indices, pat.indptr), shape=A.shape), self.definite
                )
            else:
                solve = _cholmod(M)
            if self.refine:
                solve = _refined(solve, M, self.refine)

        def checked(b):
            x = solve(b)
            if not np.all(np.isfinite(x)):
                raise FactorizationError("linear solve produced non-finite values")
            return x

        self._latest, self.lag_age = (A.shape[0], checked), 0
        return checked


def factorize(
    A: sp.spmatrix, backend: str = "auto", shift: float = 0.0
) -> Callable[[np.ndarray], np.ndarray]:
    """Factorise symmetric sparse ``A + shift·I`` (N, N); returns ``solve(b) -> x``.

    A may be indefinite (PARDISO then uses its symmetric-indefinite factorisation).
    For repeated factorisations of one pattern use :class:`Factorizer`.

    Raises:
        FactorizationError: A is singular (or, for CHOLMOD, not positive definite).
    """
    return Factorizer(backend)(A, shift)
