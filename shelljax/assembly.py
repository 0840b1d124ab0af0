"""Lifting per-element energies over index arrays and assembling them.

An :class:`ElementSet` is one element type applied to a batch of stencils. The
:class:`Assembler` builds the CSR sparsity pattern of the global Hessian once per
topology (in NumPy), and a map from every entry of every element Hessian to its CSR
slot; each evaluation then only computes element values (``jax.vmap`` of
``jax.grad`` / ``jax.hessian``) and scatters them into that fixed pattern.

Arrays are padded to capacity buckets (nodes, elements and non-zeros) so that edits
which change counts slightly (a pin added, a cut made) reuse the compiled kernels.
Padded elements repeat element 0 with a zero mask, so they stay finite.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse as sp

__all__ = ["ElementSet", "Assembler", "capacity", "compile_count", "HESSIAN_MODES"]

HESSIAN_MODES = ("exact", "project", "gauss-newton")

_COMPILES: dict[str, int] = {}


def compile_count(name: str | None = None) -> int:
    """How many element kernels have been traced (i.e. compiled) so far, for ``name`` or all."""
    if name is None:
        return sum(_COMPILES.values())
    return _COMPILES.get(name, 0)


def capacity(count: int, minimum: int = 32) -> int:
    """Capacity bucket for ``count`` items: at most 12.5 % padding, ``minimum`` at least."""
    if count <= minimum:
        return minimum
    step = 2 ** max(int(np.log2(count)) - 3, 0)
    return -(-count // step) * step


@dataclass(frozen=True, eq=False)
class ElementSet:
    """A batch of elements of one type.

    Attributes:
        name: label (used in reports and compile counts).
        energy: ``energy(x_local (k, 3), params) -> scalar``, pure JAX.
        idx: (m, k) node ids of each stencil.
        params: pytree of arrays with leading dimension m.
        residual: optional ``residual(x_local, params) -> (r,)`` with
            ``energy = |residual|²``, for Gauss–Newton Hessians.
        linear: the energy is linear in x (zero Hessian; never assembled).
    """

    name: str
    energy: Callable
    idx: np.ndarray
    params: dict
    residual: Callable | None = None
    linear: bool = False

    def __len__(self) -> int:
        return len(self.idx)

    @property
    def width(self) -> int:
        return self.idx.shape[1]


# ---------------------------------------------------------------------------- kernels
_KERNELS: dict = {}


def _kernels(es: ElementSet):
    """Jitted (energy, energy+grad, energy+grad+hessian-values) kernels for a set's type."""
    key = (es.energy, es.residual, es.name)
    if key in _KERNELS:
        return _KERNELS[key]
    energy, residual, name = es.energy, es.residual, es.name

    def _count():
        _COMPILES[name] = _COMPILES.get(name, 0) + 1

    def total(x, idx, params, mask):
        e = jax.vmap(energy)(x[idx], params)
        return jnp.sum(mask * e)

    @jax.jit
    def k_e(x, idx, params, mask):
        _count()
        return total(x, idx, params, mask)

    @jax.jit
    def k_eg(x, idx, params, mask):
        _count()
        return jax.value_and_grad(total)(x, idx, params, mask)

    def element_hessian(xl, p, mode):
        k = xl.shape[0]
        if mode == "gauss-newton" and residual is not None:
            J = jax.jacfwd(residual)(xl, p).reshape(-1, 3 * k)
            return 2.0 * J.T @ J
        H = jax.hessian(energy)(xl, p).reshape(3 * k, 3 * k)
        if mode == "exact":
            return H
        H = 0.5 * (H + H.T)
        w, V = jnp.linalg.eigh(H)
        return (V * jnp.maximum(w, 0.0)) @ V.T

    @partial(jax.jit, static_argnames=("nnz_cap", "mode"))
    def k_egh(x, idx, params, mask, slots, nnz_cap, mode):
        _count()
        E, g = jax.value_and_grad(total)(x, idx, params, mask)
        He = jax.vmap(lambda xl, p: element_hessian(xl, p, mode))(x[idx], params)
        data = (
            jnp.zeros(nnz_cap, dtype=x.dtype)
            .at[slots]
            .add((He * mask[:, None, None]).reshape(He.shape[0], -1))
        )
        return E, g, data

    _KERNELS[key] = (k_e, k_eg, k_egh)
    return _KERNELS[key]


def _pad(a: np.ndarray, cap: int) -> np.ndarray:
    a = np.asarray(a)
    if len(a) == cap:
        return a
    reps = np.repeat(a[:1], cap - len(a), axis=0)
    return np.concatenate([a, reps], axis=0)


@dataclass(eq=False)
class _Padded:
    es: ElementSet
    idx: jax.Array
    params: dict
    mask: jax.Array
    slots: jax.Array | None = None


@dataclass(eq=False)
class Assembler:
    """Energy, gradient and sparse Hessian of a sum of element sets over n nodes.

    Args:
        n_nodes: number of nodes n.
        sets: element sets; empty ones are dropped (never compiled or evaluated).
        fixed: (n,) bool, nodes held fixed; their rows and columns of the Hessian are
            replaced by the identity and their gradient entries by 0 (elimination).
        dtype: float64 (default) or float32 for the element kernels.
    """

    n_nodes: int
    sets: list[ElementSet]
    fixed: np.ndarray | None = None
    dtype: type = np.float64
    _padded: list[_Padded] = field(init=False, repr=False)

    def __post_init__(self):
        self.sets = [s for s in self.sets if len(s)]
        for s in self.sets:
            bad = (s.idx < 0) | (s.idx >= self.n_nodes)
            if bad.any():
                raise ValueError(f"element set {s.name!r} references unknown nodes")
        self.n_cap = capacity(self.n_nodes)
        fixed = np.zeros(self.n_nodes, bool) if self.fixed is None else np.asarray(self.fixed, bool)
        self.fixed = fixed
        self._build_pattern()
        self._padded = []
        for s in self.sets:
            cap = capacity(len(s))
            params = jax.tree_util.tree_map(
                lambda a, cap=cap: jnp.asarray(
                    _pad(
                        np.asarray(a, dtype=self.dtype)
                        if np.issubdtype(np.asarray(a).dtype, np.floating)
                        else np.asarray(a),
                        cap,
                    )
                ),
                s.params,
            )
            mask = np.zeros(cap, dtype=self.dtype)
            mask[: len(s)] = 1.0
            slots = None
            if not s.linear:
                slots = jnp.asarray(_pad(self._slots[id(s)], cap))
            self._padded.append(
                _Padded(
                    s,
                    jnp.asarray(_pad(s.idx, cap).astype(np.int32)),
                    params,
                    jnp.asarray(mask),
                    slots,
                )
            )

    # ------------------------------------------------------------------ pattern
    def _build_pattern(self) -> None:
        n = self.n_nodes
        rows, cols = [np.arange(n)], [np.arange(n)]  # the diagonal is always present
        for s in self.sets:
            if s.linear:
                continue
            k = s.width
            rows.append(np.repeat(s.idx, k, axis=1).ravel())
            cols.append(np.tile(s.idx, (1, k)).ravel())
        key = np.unique(np.concatenate(rows) * n + np.concatenate(cols))
        I, J = key // n, key % n
        nptr = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(np.bincount(I, minlength=n), out=nptr[1:])
        deg = np.diff(nptr)
        # DOF-level CSR: row 3I+a holds, for each neighbour J of I in order, columns 3J..3J+2
        self.nnz = 9 * len(key)
        self.nnz_cap = capacity(self.nnz)
        row_len = np.repeat(3 * deg, 3)
        indptr = np.zeros(3 * n + 1, dtype=np.int64)
        np.cumsum(row_len, out=indptr[1:])
        p = np.arange(len(key))
        a = np.arange(3)
        # slot(p, a, b) = 9 nptr[I] + 3 a deg(I) + 3 (p - nptr[I]) + b
        base = 9 * nptr[I] + 3 * (p - nptr[I])
        slot_pab = (
            base[:, None, None] + 3 * a[None, :, None] * deg[I][:, None, None] + a[None, None, :]
        )
        indices = np.empty(self.nnz, dtype=np.int32)
        indices[slot_pab.ravel()] = (
            3 * J[:, None, None] + a[None, None, :] + 0 * a[None, :, None]
        ).ravel()
        self.indptr = indptr.astype(np.int32)
        self.indices = indices
        self._key = key
        self._slot_pab = slot_pab
        self._slots = {}
        for s in self.sets:
            if s.linear:
                continue
            k = s.width
            pk = np.searchsorted(key, s.idx[:, :, None] * n + s.idx[:, None, :])  # (m, k, k)
            sl = slot_pab[pk]  # (m, k, k, 3, 3) indexed [e, la, lb, a, b]
            sl = sl.transpose(0, 1, 3, 2, 4).reshape(len(s), 3 * k, 3 * k)
            self._slots[id(s)] = sl.reshape(len(s), -1).astype(np.int32)
        dof = np.arange(3 * n)
        self.diag_slots = self._slot_of(dof, dof)
        fixed_dof = np.repeat(self.fixed, 3)
        self.fixed_dof = fixed_dof
        row_of = np.repeat(np.arange(3 * n), np.diff(indptr))
        self._fixed_entries = fixed_dof[row_of] | fixed_dof[indices]
        self._fixed_diag = self.diag_slots[fixed_dof]

    def _slot_of(self, r: np.ndarray, c: np.ndarray) -> np.ndarray:
        n = self.n_nodes
        p = np.searchsorted(self._key, (r // 3) * n + (c // 3))
        return self._slot_pab[p, r % 3, c % 3]

    # ------------------------------------------------------------------ evaluation
    def _pad_x(self, x) -> jax.Array:
        x = np.asarray(x, dtype=self.dtype)
        if x.shape != (self.n_nodes, 3):
            raise ValueError(f"x must have shape ({self.n_nodes}, 3), got {x.shape}")
        xp = np.zeros((self.n_cap, 3), dtype=self.dtype)
        xp[: self.n_nodes] = x
        return jnp.asarray(xp)

    def energy(self, x) -> float:
        """Total energy at x (n, 3)."""
        xp = self._pad_x(x)
        e = 0.0
        for p in self._padded:
            e += float(_kernels(p.es)[0](xp, p.idx, p.params, p.mask))
        return e

    def energy_terms(self, x) -> dict[str, float]:
        """Energy per element set at x."""
        xp = self._pad_x(x)
        return {
            p.es.name: float(_kernels(p.es)[0](xp, p.idx, p.params, p.mask)) for p in self._padded
        }

    def energy_gradient(self, x, eliminate: bool = True) -> tuple[float, np.ndarray]:
        """(energy, gradient (n, 3)); fixed nodes' gradient zeroed if ``eliminate``."""
        xp = self._pad_x(x)
        e, g = 0.0, np.zeros((self.n_cap, 3))
        for p in self._padded:
            ei, gi = _kernels(p.es)[1](xp, p.idx, p.params, p.mask)
            e += float(ei)
            g += np.asarray(gi)
        g = g[: self.n_nodes]
        if eliminate:
            g[self.fixed] = 0.0
        return e, g

    def evaluate(self, x, mode: str = "exact", eliminate: bool = True):
        """(energy, gradient (n, 3), Hessian CSR (3n, 3n)) at x.

        Args:
            mode: element Hessian treatment: ``"exact"``, ``"project"`` (each element
                Hessian projected onto the PSD cone) or ``"gauss-newton"`` (``2JᵀJ`` of
                each element's residual; PSD by construction).
            eliminate: apply the fixed-node elimination.
        """
        if mode not in HESSIAN_MODES:
            raise ValueError(f"unknown Hessian mode {mode!r}; use one of {HESSIAN_MODES}")
        xp = self._pad_x(x)
        e, g = 0.0, np.zeros((self.n_cap, 3))
        data = np.zeros(self.nnz_cap)
        for p in self._padded:
            k_e, k_eg, k_egh = _kernels(p.es)
            if p.es.linear:
                ei, gi = k_eg(xp, p.idx, p.params, p.mask)
            else:
                ei, gi, di = k_egh(xp, p.idx, p.params, p.mask, p.slots, self.nnz_cap, mode)
                data += np.asarray(di)
            e += float(ei)
            g += np.asarray(gi)
        g = g[: self.n_nodes]
        data = data[: self.nnz]
        if eliminate and self.fixed.any():
            g[self.fixed] = 0.0
            data[self._fixed_entries] = 0.0
            data[self._fixed_diag] = 1.0
        H = sp.csr_matrix((data, self.indices, self.indptr), shape=(3 * self.n_nodes,) * 2)
        return e, g, H

    def hessian(self, x, mode: str = "exact", eliminate: bool = False) -> sp.csr_matrix:
        """Sparse Hessian (3n, 3n) at x (exact, without elimination, by default)."""
        return self.evaluate(x, mode, eliminate)[2]
