"""Lifting per-element energies over index arrays and assembling them.

An :class:`ElementSet` is one element type applied to a batch of stencils. The
:class:`Assembler` builds the CSR sparsity pattern of the global Hessian once per
topology (in NumPy), and a map from every entry of every element Hessian to its CSR
slot; each evaluation then only computes element values (``jax.vmap`` of JAX
derivatives of the element energy) and scatters them into that fixed pattern.

Speed and compile time (see ``benchmarks/RESULTS.md``): each element set is evaluated
by its element type's jitted kernel per mode, dispatched one after another (JAX runs
them asynchronously; one host transfer per evaluation), the gradient passed through
them in turn. A scene with one term more than one already compiled (a first drag or
pin in the editor) compiles that term's kernels only: one kernel fused over all of a
scene's terms recompiled all of them for every new combination of terms (a first drag
on the demo tube: 11 s, now 1.6 s). Element Hessians are symmetric, so only their upper
triangles are scattered (into the upper triangle of the pattern, by one small kernel per
set; XLA's scatter-add measured faster here than ``np.bincount`` or a sorted segment
sum) and mirrored by one gather. Energy and gradient come out of the
same forward-over-reverse pass as the Hessian (``jacfwd`` of ``value_and_grad``), and in
Gauss–Newton mode out of the residual's Jacobian (``E = |r|²``, ``g = 2Jᵀr``,
``H = 2JᵀJ``), so no element is evaluated twice.

Arrays are padded to capacity buckets (nodes, elements and non-zeros) so that edits
which change counts slightly (a pin added, a cut made) reuse the compiled kernels.
Padded elements repeat element 0 with a zero mask, so they stay finite.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache, partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse as sp

__all__ = [
    "Cases",
    "Chain",
    "ElementSet",
    "Assembler",
    "Combined",
    "capacity",
    "compile_count",
    "gather",
    "HESSIAN_MODES",
]

HESSIAN_MODES = ("exact", "project", "gauss-newton")

_COMPILES: dict[str, int] = {}


def compile_count(name: str | None = None) -> int:
    """How many times element kernels of set ``name`` (or of all sets) have been traced.

    A trace is a compilation: each element type's kernels (energy; energy+gradient;
    energy, gradient and Hessian per mode) count once per new shape of its padded
    arrays (the small scatters that add the sets' values together are not counted).
    """
    if name is None:
        return sum(_COMPILES.values())
    return _COMPILES.get(name, 0)


#: the Hessian pattern's smallest capacity (entries): a 10x10 sheet's (7k) fits in it
NNZ_MIN = 8192


def capacity(count: int, minimum: int = 256) -> int:
    """Capacity bucket for ``count`` items: at most 12.5 % padding, ``minimum`` at least.

    The floor makes every small scene (up to 256 nodes and 256 elements of each type,
    the sheets of most notebooks and tests) run the same compiled kernels: padding costs
    microseconds there, a compile seconds."""
    if count <= minimum:
        return minimum
    step = 2 ** max(int(np.log2(count)) - 3, 0)
    return -(-count // step) * step


@dataclass(frozen=True)
class Chain:
    """A residual that factors through scalar parts: ``r(x) = outer(h, p)``,
    ``hⱼ = part(z[dofs[j]], pⱼ)`` with ``z = x_local.ravel()`` (scalar rows included).

    Element derivatives then come from the parts' own small derivatives by the chain
    rule: with ``E(h) = |outer(h)|²`` and ``Jₕ = ∂h/∂z``, ``g = ∇E Jₕ``, the exact
    Hessian ``Jₕᵀ ∇²E Jₕ + Σⱼ ∂E/∂hⱼ ∇²hⱼ`` and Gauss–Newton's ``2JᵀJ`` with
    ``J = (∂outer/∂h) Jₕ``: the same values as differentiating ``|r|²`` whole
    (tests/test_assembly.py), at a fraction of the compile and evaluation time when each
    part sees a fraction of the stencil (``"midedge_dof"``: three edge heights on 13 of
    its 21 unknowns; exact kernel compile 14.8 → 3.0 s, exact evaluate at 60x90 ~1000 →
    ~390 ms; benchmarks/RESULTS.md).

    Attributes:
        part: ``part(zq (q,), pp) -> scalar``, pure JAX.
        part_params: ``part_params(params) -> pytree`` with leading dimension P.
        outer: ``outer(h (P,), params) -> (r,)``, pure JAX.
        dofs: (P, q) local flat unknowns of each part, as nested tuples (hashable).
        nodes: how many leading 3-vectors of a part's unknowns are node positions it
            depends on only through their differences (a translation-invariant part):
            its derivatives are then taken in those differences, 3 fewer tangents
            (0: none).
    """

    part: Callable
    part_params: Callable
    outer: Callable
    dofs: tuple[tuple[int, ...], ...]
    nodes: int = 0

    def parts(self, x, p):
        """h (P,): every part of one stencil x_local (k + r, 3)."""
        z = jnp.reshape(x, (-1,))
        return jax.vmap(self.part)(z[np.asarray(self.dofs)], self.part_params(p))

    def residual(self, x, p):
        """``r`` (r,) of one stencil x_local (k + r, 3)."""
        return self.outer(self.parts(x, p), p)

    def egh(self, mode: str, x, p):
        """(e, g (k + r, 3), H (D, D)) of one stencil, ``mode`` "gauss-newton" or "exact"."""
        z = jnp.reshape(x, (-1,))
        D, P = z.size, len(self.dofs)
        dofs = np.asarray(self.dofs)
        zp, pp = z[dofs], self.part_params(p)
        part, T = self.part, None
        if self.nodes:
            T = jnp.asarray(_flat_difference_map(self.nodes, dofs.shape[1]), z.dtype)
            zp = zp @ T.T
            part = lambda d, a: self.part(jnp.concatenate([jnp.zeros(3, d.dtype), d]), a)  # noqa: E731
        if mode == "exact":
            h, hg, hH = jax.vmap(
                lambda zq, a: (
                    part(zq, a),
                    jax.grad(part)(zq, a),
                    jax.jacfwd(jax.jacfwd(part))(zq, a),
                )
            )(zp, pp)
            if T is not None:
                hH = T.T @ hH @ T
        else:
            h, hg = jax.vmap(lambda zq, a: (part(zq, a), jax.grad(part)(zq, a)))(zp, pp)
        if T is not None:
            hg = hg @ T
        Jh = jnp.zeros((P, D), z.dtype).at[np.arange(P)[:, None], dofs].set(hg)
        A, r = jax.jacfwd(lambda v: (self.outer(v, p), self.outer(v, p)), has_aux=True)(h)
        J = A @ Jh
        if mode == "exact":
            # the outer map's own curvature, then Σⱼ (∂E/∂hⱼ) ∇²hⱼ placed by one gather (a
            # constant map into the parts' Hessians, with a trailing zero for the entries
            # no part touches): XLA's CPU scatter into (D, D) measured 1.4x slower
            Hh = jax.hessian(lambda v: jnp.sum(self.outer(v, p) ** 2))(h)
            H = Jh.T @ Hh @ Jh
            lam = 2.0 * (A.T @ r)
            flat = jnp.concatenate([hH.reshape(P, -1), jnp.zeros((P, 1), z.dtype)], axis=1)
            H = H + (lam[:, None] * jnp.take_along_axis(flat, _part_map(self.dofs, D), 1)).sum(
                0
            ).reshape(D, D)
        else:
            H = 2.0 * J.T @ J
        return r @ r, (2.0 * (r @ J)).reshape(x.shape), H


@cache
def _flat_difference_map(m: int, q: int) -> np.ndarray:
    """T (q - 3, q): the flat unknowns' node 3-vectors 1..m-1 minus node 0, the rest kept."""
    T = np.zeros((q - 3, q))
    T[: 3 * (m - 1), :3] = -np.tile(np.eye(3), (m - 1, 1))
    T[: 3 * (m - 1), 3 : 3 * m] = np.eye(3 * (m - 1))
    T[3 * (m - 1) :, 3 * m :] = np.eye(q - 3 * m)
    return T


@cache
def _part_map(dofs: tuple, D: int) -> np.ndarray:
    """(P, D·D) for each part, the flat index into its (q, q) Hessian (q·q where none)."""
    q = len(dofs[0])
    G = np.full((len(dofs), D * D), q * q)
    for j, dj in enumerate(dofs):
        for a, ia in enumerate(dj):
            for b, ib in enumerate(dj):
                G[j, ia * D + ib] = a * q + b
    return G


@dataclass(frozen=True, eq=False)
class Cases:
    """An energy defined piecewise by a case found from the positions (a closest-feature
    case), differentiated piece by piece: a :class:`Combined` classifies its elements on
    the host and runs one kernel per piece, where a kernel of the whole energy evaluates
    (and differentiates) every case and selects one.

    Attributes:
        classify: ``classify(xl (m, k, 3), params) -> (case (m,) int, active (m,) bool)``,
            NumPy: each element's case at its local state, and whether its energy and
            derivatives can be nonzero there.
        energies: (F,) piece energies ``energy(x_local (k, 3), params) -> scalar``, pure
            JAX, each over a stencil reordered by ``perm``.
        family: (C,) the piece of each case.
        perm: (C, k) the stencil rows in the piece's order: where an element's case is c,
            its energy equals ``energies[family[c]](x_local[perm[c]], params)``, with
            the same derivatives.
    """

    classify: Callable
    energies: tuple
    family: tuple
    perm: tuple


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
        translation_invariant: energy (and residual) depend on x only through
            ``x[1:] - x[0]``; derivatives are then taken with respect to those k-1
            differences and mapped back (3 fewer forward tangents: the membrane
            Hessian ~2x, the hinge's ~1.4x cheaper).
        active: optional ``active(x_local, params) -> bool``, pure JAX: where False the
            element's energy and all its derivatives vanish (a barrier beyond its
            activation distance); a :class:`Combined` then differentiates the other
            elements only (with ``cases``, those ``cases.classify`` finds active).
        scalars: optional (m, 3r) *scalar unknowns* of each stencil, as flat ids into
            the state (row-major, ``3·node + component``); they come after the k node
            rows as r rows of three (x_local is (k + r, 3)). Unlike a node row, each is
            one degree of freedom of the pattern: it couples to the stencil's other
            unknowns only, not to the other components of its node (e.g. the
            ``"midedge_dof"`` edge angles, three to an auxiliary node).
        chain: optional :class:`Chain` whose ``residual`` is ``residual``: element
            derivatives then come from its parts (same values, cheaper).
        cases: optional :class:`Cases` of a piecewise energy: a :class:`Combined`
            differentiates each element through its piece (and takes its activity from
            ``cases.classify``); energies are evaluated whole.
    """

    name: str
    energy: Callable
    idx: np.ndarray
    params: dict
    residual: Callable | None = None
    linear: bool = False
    translation_invariant: bool = False
    active: Callable | None = None
    scalars: np.ndarray | None = None
    chain: Chain | None = None
    cases: Cases | None = None

    def __len__(self) -> int:
        return len(self.idx)

    @property
    def width(self) -> int:
        """k, the stencil's node rows (scalar rows not counted)."""
        return self.idx.shape[1]

    @property
    def n_dofs(self) -> int:
        """D = 3k + 3r, the local unknowns of one stencil."""
        return 3 * self.width + (0 if self.scalars is None else self.scalars.shape[1])

    def dofs(self) -> np.ndarray:
        """(m, 3k + 3r) global degree-of-freedom ids of each stencil's local unknowns."""
        d = (3 * np.asarray(self.idx)[:, :, None] + np.arange(3)).reshape(len(self), -1)
        return d if self.scalars is None else np.concatenate([d, self.scalars], axis=1)

    def local(self, x):
        """(m, k + r, 3) local states from x (N, 3) (NumPy or JAX)."""
        return gather(x, self.idx, self.scalars)


def gather(x, idx, scalars=None):
    """(m, k + r, 3) stencil states: ``x[idx]`` followed by the scalar unknowns'
    ``x.flat[scalars]`` in rows of three (see :class:`ElementSet`)."""
    xl = x[idx]
    if scalars is None:
        return xl
    xp = np if isinstance(x, np.ndarray) else jnp
    xs = xp.reshape(x, (-1,))[scalars].reshape(scalars.shape[0], -1, 3)
    return xp.concatenate([xl, xs], axis=1)


# ---------------------------------------------------------------------------- kernels
def _on_differences(f):
    """``f(x (k, 3), p)`` as a function of ``d = x[1:] - x[0]`` (x[0] put at the origin)."""
    return lambda d, p: f(jnp.concatenate([jnp.zeros((1, 3), d.dtype), d]), p)


def _difference_map(k: int, rows: int) -> np.ndarray:
    """T (3(rows - 1), 3 rows) with ``T x = (x[1:k] - x[0], x[k:])``: node rows to their
    differences from node 0; scalar rows (k and after) unchanged."""
    T = np.zeros((3 * (rows - 1), 3 * rows))
    T[: 3 * (k - 1), : 3 * k] = np.kron(np.hstack([-np.ones((k - 1, 1)), np.eye(k - 1)]), np.eye(3))
    T[3 * (k - 1) :, 3 * k :] = np.eye(3 * (rows - k))
    return T


def _psd_projection(H: np.ndarray) -> np.ndarray:
    """(..., n, n) symmetric parts of H with negative eigenvalues clamped to 0 (NumPy).

    On the host, batched: XLA's CPU eigh (a LAPACK custom call parallelised over the
    intra-op pool) deadlocked the 2-core pool when two ran at once inside one kernel
    (reproduced: the tube hung within 300 ``"project"`` evaluates).
    """
    H = np.asarray(H)
    w, V = np.linalg.eigh(0.5 * (H + np.swapaxes(H, -1, -2)))
    return ((V * np.maximum(w, 0.0)[..., None, :]) @ np.swapaxes(V, -1, -2)).astype(H.dtype)


@cache
def _translation_complement(k: int, rows: int) -> np.ndarray:
    """Q (3·rows, 3·rows - 3) with orthonormal columns spanning the complement of the
    translations of the k node rows of a stencil (its scalar rows kept)."""
    ones = np.ones((k, 1)) / np.sqrt(k)
    u, _, _ = np.linalg.svd(ones, full_matrices=True)
    Q = np.zeros((3 * rows, 3 * rows - 3))
    Q[: 3 * k, : 3 * (k - 1)] = np.kron(u[:, 1:], np.eye(3))
    Q[3 * k :, 3 * (k - 1) :] = np.eye(3 * (rows - k))
    return Q


def _psd_projection_invariant(H: np.ndarray, k: int) -> np.ndarray:
    """:func:`_psd_projection` of (m, D, D) Hessians whose translations of the k node
    rows are exact null vectors (a translation-invariant element's ``Tᵀ H_d T``).

    The same values, from eigendecompositions 3 smaller: with Q an orthonormal basis of
    the translations' complement, ``H = Q (QᵀHQ) Qᵀ`` exactly, so ``H₊ = Q (QᵀHQ)₊ Qᵀ``
    (12x12 → 9x9 for a contact pair: half the time of NumPy's batched eigh).
    """
    Q = _translation_complement(k, H.shape[-1] // 3)
    return Q @ _psd_projection(Q.T @ H @ Q) @ Q.T


def _element_egh(
    energy, residual, mode, xl, p, translation_invariant=False, nodes=None, chain=None
):
    """(e, g (k, 3), H (3k, 3k)) of one element, all from one JAX derivative pass.

    ``nodes``: how many leading rows of xl (k, 3) are node positions (the rest are
    scalar unknowns, which translations leave alone); None: all. ``chain``: a
    :class:`Chain` of the residual (its parts' derivatives replace the whole element's
    for the Gauss–Newton and exact Hessians).
    """
    if chain is not None and mode != "project":  # (projection: in the element's own basis)
        return chain.egh(mode, xl, p)
    k = xl.shape[0]
    z0 = xl
    T = None
    if translation_invariant:
        # d = T x (node rows minus node 0): derivatives in d, g = Tᵀ g_d, H = Tᵀ H_d T
        kn = k if nodes is None else nodes
        energy = _on_differences(energy)
        residual = None if residual is None else _on_differences(residual)
        z0 = jnp.concatenate([xl[1:kn] - xl[0], xl[kn:]])
        T = jnp.asarray(_difference_map(kn, k), xl.dtype)
    n = z0.size
    if mode == "gauss-newton" and residual is not None:
        J, r = jax.jacfwd(lambda z: (residual(z, p), residual(z, p)), has_aux=True)(z0)
        J = J.reshape(-1, n)
        if T is not None:
            J = J @ T
        return r @ r, (2.0 * (r @ J)).reshape(k, 3), 2.0 * J.T @ J

    def vg(z):
        e, g = jax.value_and_grad(energy)(z, p)
        return g, (e, g)

    H, (e, g) = jax.jacfwd(vg, has_aux=True)(z0)
    H = H.reshape(n, n)
    if mode == "project":
        # In the edge differences when translation invariant: the eigendecomposition is
        # 3 smaller, and Tᵀ H₊ T stays PSD (the translations are its exact null space)
        H = jax.pure_callback(
            _psd_projection, jax.ShapeDtypeStruct(H.shape, H.dtype), H, vmap_method="broadcast_all"
        )
    if T is not None:
        H = T.T @ H @ T
        g = (g.reshape(-1) @ T).reshape(k, 3)
    return e, g, H


_KERNELS: dict = {}


def _value_and_grad(energy, xl, p):
    return jax.value_and_grad(energy)(xl, p)


@cache
def _jitted(f, *args, **kw):
    """``jax.jit(partial(f, *args, **kw))``, one per argument set (per-element functions).

    Inside the element-set kernels this is a nested jit: its trace depends on one element's
    shapes only, so JAX reuses it for every element count (a new capacity bucket then
    re-traces only the batched outer kernel); XLA inlines it, so the compiled code is
    the same.
    """
    return jax.jit(partial(f, *args, **kw)) if args or kw else jax.jit(f)


def _add_gradient(g, idx, sc, mask, ge):
    """g (n_cap, 3) plus the masked element gradients ge (m, k + r, 3) at their stencils."""
    k = idx.shape[1]
    g = g.at[idx].add(mask[:, None, None] * ge[:, :k])
    if sc is None:
        return g
    gs = mask[:, None] * ge[:, k:].reshape(sc.shape)
    return g.reshape(-1).at[sc].add(gs).reshape(g.shape)


@jax.jit
def _scatter_upper(data, up_slots, vals):
    """data (U,) plus an element set's upper-triangle Hessian values at their slots."""
    return data.at[up_slots].add(vals)


@jax.jit
def _mirrored(data, full_of_upper):
    """The full pattern's values (nnz_cap,) from its upper triangle's (U,)."""
    return data[full_of_upper]


def _set_kernels(key: tuple):
    """Jitted (energy, energy+gradient, energy+gradient+Hessian values) of one element
    set, keyed by its functions and name only: their shapes are the set's own padded
    arrays and the padded nodes, so a scene with one term more or less (a first pin, a
    drag, gravity) compiles only that term's kernels (and the scatters', which take
    milliseconds), not all of its terms again."""
    if key in _KERNELS:
        return _KERNELS[key]
    energy, residual, name, linear, invariant, chain = key

    def _count():
        _COMPILES[name] = _COMPILES.get(name, 0) + 1

    @jax.jit
    def k_e(x, idx, sc, params, mask):
        _count()
        return jnp.sum(mask * jax.vmap(_jitted(energy))(gather(x, idx, sc), params))

    # the gradient g (n_cap, 3) goes through each set's kernel in turn: the sums of the
    # sets' contributions at a node are then added in one order, whichever sets a scene has
    @jax.jit
    def k_eg(x, g, idx, sc, params, mask):
        _count()
        e, ge = jax.vmap(_jitted(_value_and_grad, energy))(gather(x, idx, sc), params)
        return jnp.sum(mask * e), _add_gradient(g, idx, sc, mask, ge)

    @partial(jax.jit, static_argnames=("mode",))
    def k_egh(x, g, idx, sc, params, mask, local, weight, mode):
        _count()
        egh = _jitted(
            _element_egh,
            energy,
            residual,
            mode,
            translation_invariant=invariant,
            nodes=idx.shape[1],
            chain=chain,
        )
        e, ge, He = jax.vmap(egh)(gather(x, idx, sc), params)
        vals = He.reshape(He.shape[0], -1)[:, local] * mask[:, None]
        if weight is not None:
            vals = vals * weight
        return jnp.sum(mask * e), _add_gradient(g, idx, sc, mask, ge), vals

    _KERNELS[key] = (k_e, k_eg, k_egh)
    return _KERNELS[key]


def _set_list_kernels(sets: tuple[ElementSet, ...]):
    """(energy, energy+gradient, energy+gradient+Hessian) of a set list, from each set's
    own kernels (:func:`_set_kernels`): scenes that share a term share its compiled
    code (shapes are bucketed by :func:`capacity`).

    The sets' kernels are dispatched one after another (JAX runs them asynchronously)
    and their sums taken in set order; the Hessian's upper-triangle values are scattered
    into the pattern by one small kernel per set, then mirrored.
    """
    kernels = [
        (
            _set_kernels(
                (s.energy, s.residual, s.name, s.linear, s.translation_invariant, s.chain)
            ),
            s.linear,
        )
        for s in sets
    ]

    def k_e(x, arrays):
        parts = [k[0](x, *a) for (k, _), a in zip(kernels, arrays, strict=True)]
        return sum((float(e) for e in parts), 0.0)

    def k_eg(x, arrays):
        E, g = 0.0, jnp.zeros_like(x)
        for (k, _), a in zip(kernels, arrays, strict=True):
            e, g = k[1](x, g, *a)
            E = E + e
        return E, g

    def k_egh(x, arrays, slots, full_of_upper, nnz_up_cap, mode):
        E, g = 0.0, jnp.zeros_like(x)
        data = jnp.zeros(nnz_up_cap, dtype=x.dtype)
        for (k, linear), a, sl in zip(kernels, arrays, slots, strict=True):
            if linear:  # zero Hessian: energy and gradient only
                e, g = k[1](x, g, *a)
            else:
                local, up_slots, weight = sl
                e, g, vals = k[2](x, g, *a, local, weight, mode=mode)
                data = _scatter_upper(data, up_slots, vals)
            E = E + e
        return E, g, _mirrored(data, full_of_upper)

    return k_e, k_eg, k_egh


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
    scalars: jax.Array | None
    params: dict
    mask: jax.Array
    slots: tuple | None = None  # (local upper entries, upper CSR slots, weights or None)


def _in_sorted(keys: np.ndarray, table: np.ndarray) -> np.ndarray:
    """(len(keys),) whether each key is in the sorted array ``table``."""
    if not len(table):
        return np.zeros(len(keys), bool)
    return table[np.minimum(np.searchsorted(table, keys), len(table) - 1)] == keys


def _unique(a: np.ndarray) -> np.ndarray:
    """Sorted unique values of an int array (sort-based: ~5x faster here than NumPy 2's
    hash-based ``np.unique`` on millions of pattern keys)."""
    a = np.sort(a)
    keep = np.empty(a.size, bool)
    keep[:1] = True
    np.not_equal(a[1:], a[:-1], out=keep[1:])
    return a[keep]


def _block_keys(pairs: np.ndarray, n: int) -> np.ndarray:
    """(P, 3, 3) DOF keys ``r·3n + c`` of the 3x3 blocks of node pairs ``I·n + J`` (P,)."""
    I, J = pairs // n, pairs % n
    a = np.arange(3)
    return (3 * I[:, None, None] + a[:, None]) * (3 * n) + 3 * J[:, None, None] + a


def _block_slots(keys: np.ndarray, indptr: np.ndarray, pk: np.ndarray, n: int) -> np.ndarray:
    """(m, 9k²) CSR slots of the element Hessians (3k, 3k) of stencils whose node pairs
    are ``pk`` (m, k, k) (``I·n + J``), in a pattern (sorted DOF keys, row pointers)
    holding their whole 3x3 blocks, whose three rows of a node have the same columns
    (every term couples a node's three DOFs alike): one search per node pair, at the
    block's first row; the others sit as far into their rows."""
    N = 3 * n
    I, J = pk // n, pk % n
    first = np.searchsorted(keys, 3 * I * N + 3 * J) - indptr[3 * I]  # (m, k, k) column rank
    ab = np.arange(3)
    m, k = pk.shape[:2]
    # (m, k, 3, k, 3): node p's DOF a against node q's DOF b
    rows = indptr[3 * I[:, :, None, :, None] + ab[None, None, :, None, None]]
    slots = rows + first[:, :, None, :, None] + ab[None, None, None, None, :]
    return slots.reshape(m, 9 * k * k)


def _node_pairs(sets, n: int) -> np.ndarray:
    """Sorted unique ``I·n + J`` of every pair of node rows of the sets' stencils, with
    the diagonal: the dense 3×3 blocks of the pattern."""
    keys = [np.arange(n, dtype=np.int64) * (n + 1)]
    for s in sets:
        idx = np.asarray(s.idx, dtype=np.int64)
        keys.append((idx[:, :, None] * n + idx[:, None, :]).ravel())
    return _unique(np.concatenate(keys))


def _scalar_pairs(s: ElementSet, N: int) -> np.ndarray:
    """DOF keys ``r·N + c`` of the entries of set s that involve a scalar unknown."""
    d = s.dofs()
    kn = 3 * s.width
    sc = d[:, kn:]
    parts = [
        (sc[:, :, None] * N + d[:, None, :]).ravel(),  # scalar rows, every column
        (d[:, :kn, None] * N + sc[:, None, :]).ravel(),  # node rows, scalar columns
    ]
    return np.concatenate(parts)


class Pending(NamedTuple):
    """An :meth:`Assembler.dispatch`: the kernel's outputs (JAX arrays, still being
    computed; None without sets) for ``assembler`` at ``x`` in Hessian ``mode``."""

    assembler: Assembler
    x: np.ndarray
    mode: str
    outputs: tuple | None


@dataclass(eq=False)
class Assembler:
    """Energy, gradient and sparse Hessian of a sum of element sets over n nodes.

    Args:
        n_nodes: number of nodes n.
        sets: element sets; empty ones are dropped (never compiled or evaluated).
        fixed: (n,) bool, nodes held fixed; their rows and columns of the Hessian are
            replaced by the identity and their gradient entries by 0 (elimination).
        dtype: float64 (default) or float32 for the element kernels (results are
            returned in float64 either way).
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
            if s.scalars is not None:
                sc = np.asarray(s.scalars)
                if sc.ndim != 2 or len(sc) != len(s) or sc.shape[1] % 3:
                    raise ValueError(f"element set {s.name!r}: scalars must be (m, 3r)")
                bad = bad.any() | ((sc < 0) | (sc >= 3 * self.n_nodes)).any()
            if np.any(bad):
                raise ValueError(f"element set {s.name!r} references unknown nodes")
        self.n_cap = capacity(self.n_nodes)
        fixed = np.zeros(self.n_nodes, bool) if self.fixed is None else np.asarray(self.fixed, bool)
        self.fixed = fixed
        self._build_pattern()
        self._padded = []
        # Host arrays go to the device with jax.device_put: jnp.asarray of a NumPy array
        # compiles an identity kernel per new shape (~10 ms each, ~15 per assembler)
        for s in self.sets:
            cap = capacity(len(s))
            params = jax.tree_util.tree_map(
                lambda a, cap=cap: jax.device_put(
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
                slots = self._upper_slots(s, cap)
            scalars = None
            if s.scalars is not None:
                scalars = jax.device_put(_pad(s.scalars, cap).astype(np.int32))
            self._padded.append(
                _Padded(
                    s,
                    jax.device_put(_pad(s.idx, cap).astype(np.int32)),
                    scalars,
                    params,
                    jax.device_put(mask),
                    slots,
                )
            )
        self._kernels = _set_list_kernels(tuple(self.sets))
        self._arrays = tuple((p.idx, p.scalars, p.params, p.mask) for p in self._padded)
        self._slot_arrays = tuple(p.slots for p in self._padded)

    # ------------------------------------------------------------------ pattern
    def _dof_keys(self, sets) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(node pairs, their DOF-row starts (P, 3) or None, sorted DOF keys) of ``sets``.

        Node rows couple as dense 3×3 blocks; scalar unknowns (:class:`ElementSet`)
        add single entries. Without scalars the DOF keys come out sorted by
        construction (each row holds, per neighbour J in order, columns 3J..3J+2)."""
        n = self.n_nodes
        N = 3 * n
        key = _node_pairs(sets, n)
        I = key // n
        nptr = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(np.bincount(I, minlength=n), out=nptr[1:])
        deg = np.diff(nptr)
        p = np.arange(len(key))
        a = np.arange(3)
        # position of (3I+a, 3J+b) in the sorted block keys: 9 nptr[I] + 3 a deg(I)
        # + 3 (p - nptr[I]) + b
        start = 9 * nptr[I][:, None] + 3 * a[None, :] * deg[I][:, None] + 3 * (p - nptr[I])[:, None]
        keys = np.empty(9 * len(key), dtype=np.int64)
        pos = (start[:, :, None] + a[None, None, :]).ravel()
        keys[pos] = _block_keys(key, n).ravel()
        scal = [_scalar_pairs(s, N) for s in sets if s.scalars is not None]
        if scal:
            keys = _unique(np.concatenate([keys, *scal]))
            start = None
        return key, start, keys

    def _build_pattern(self) -> None:
        n = self.n_nodes
        N = 3 * n
        hess = [s for s in self.sets if not s.linear]
        key, start, keys = self._dof_keys(hess)
        self.nnz = len(keys)
        self.nnz_cap = capacity(self.nnz, minimum=NNZ_MIN)
        row_of = (keys // N).astype(np.int32)
        indptr = np.zeros(N + 1, dtype=np.int64)
        np.cumsum(np.bincount(row_of, minlength=N), out=indptr[1:])
        self.indptr = indptr.astype(np.int32)
        self.indices = (keys % N).astype(np.int32)
        self._key = key  # node pairs (connectivity)
        self._dof_key = keys
        if start is None:
            I, J = key // n, key % n
            start = np.searchsorted(keys, (3 * I[:, None] + np.arange(3)) * N + 3 * J[:, None])
        self._block_start = start
        dof = np.arange(N)
        self.diag_slots = self._slot_of(dof, dof)
        fixed_dof = np.repeat(self.fixed, 3)
        self.fixed_dof = fixed_dof
        self._fixed_entries = fixed_dof[row_of] | fixed_dof[self.indices]
        self._fixed_diag = self.diag_slots[fixed_dof]
        # Upper triangle (row <= col) numbering: element Hessians are scattered there
        # only, and every full slot reads its value from its upper twin.
        upper = row_of <= self.indices
        up_id = np.cumsum(upper) - 1
        twin = self._slot_of(self.indices, row_of)  # slot of the transposed entry
        self.full_of_upper = np.where(upper, up_id, up_id[twin]).astype(np.int32)
        self.nnz_upper = int(upper.sum())
        # (nnz + 3n)/2 entries: bucketed through the existing caps so that it adds no
        # recompilation trigger of its own
        self.nnz_upper_cap = (self.nnz_cap + 3 * self.n_cap) // 2
        self._row_of = row_of
        self._full_of_upper_j = jax.device_put(_pad(self.full_of_upper, self.nnz_cap))

    def _slot_of(self, r: np.ndarray, c: np.ndarray) -> np.ndarray:
        """CSR slots of the entries (r, c) (DOF ids; each must be in the pattern)."""
        return np.searchsorted(self._dof_key, np.asarray(r, np.int64) * (3 * self.n_nodes) + c)

    def element_slots(self, s: ElementSet, local: np.ndarray | None = None) -> np.ndarray:
        """(m, L) CSR slots of local entries ``local`` (flat ids into the element
        Hessian (D, D), D = 3k + 3r; default all D²) of each element of set ``s``."""
        D = s.n_dofs
        local = np.arange(D * D) if local is None else np.asarray(local)
        la, lb = local // D, local % D
        kn = 3 * s.width
        nodes = (la < kn) & (lb < kn)
        out = np.empty((len(s), len(local)), dtype=np.int64)
        if nodes.any():  # node-row pairs: dense blocks, their row starts known
            n, idx = self.n_nodes, np.asarray(s.idx, np.int64)
            ia, ib = la[nodes], lb[nodes]
            pk = np.searchsorted(self._key, idx[:, ia // 3] * n + idx[:, ib // 3])
            out[:, nodes] = self._block_start[pk, ia % 3] + ib % 3
        if not nodes.all():
            d = s.dofs()
            out[:, ~nodes] = self._slot_of(d[:, la[~nodes]], d[:, lb[~nodes]])
        return out

    def _upper_slots(self, s: ElementSet, cap: int):
        kk = s.n_dofs
        la, lb = np.triu_indices(kk)
        local = la * kk + lb
        full = self.element_slots(s, local)
        up = self.full_of_upper[full]
        # Two local DOFs on one global DOF (a stencil repeating a node, e.g. touching
        # pin handles): the off-diagonal pair lands on a diagonal entry and counts twice.
        dup = (la != lb)[None, :] & (self._row_of[full] == self.indices[full])
        weight = None
        if dup.any():
            weight = jax.device_put(_pad(np.where(dup, 2.0, 1.0).astype(self.dtype), cap))
        return (
            jax.device_put(local.astype(np.int32)),
            jax.device_put(_pad(up, cap).astype(np.int32)),
            weight,
        )

    # ------------------------------------------------------------------ evaluation
    def with_params(self, name: str, params: dict) -> Assembler:
        """A copy sharing pattern and kernels, with set ``name``'s params replaced.

        ``params`` must have the set's keys and shapes (a new value per element, same
        element count), so nothing is rebuilt or recompiled; e.g. a time step's
        inertia targets.
        """
        i = next((i for i, p in enumerate(self._padded) if p.es.name == name), None)
        if i is None:
            raise KeyError(f"no element set {name!r} in this assembler")
        old = self._padded[i]
        if jax.tree_util.tree_structure(params) != jax.tree_util.tree_structure(old.es.params):
            raise ValueError(f"params of {name!r} must have keys {sorted(old.es.params)}")
        for k, a in params.items():
            if np.shape(a) != np.shape(old.es.params[k]):
                raise ValueError(
                    f"params[{k!r}] of {name!r} must have shape {np.shape(old.es.params[k])}"
                )
        cap = len(old.mask)
        padded = jax.tree_util.tree_map(
            lambda a: jax.device_put(_pad(np.asarray(a, dtype=self.dtype), cap)), params
        )
        es = dataclasses.replace(old.es, params=params)
        new = copy.copy(self)
        new._padded = list(self._padded)
        new._padded[i] = dataclasses.replace(old, es=es, params=padded)
        new.sets = [p.es for p in new._padded]
        new._arrays = tuple((p.idx, p.scalars, p.params, p.mask) for p in new._padded)
        return new

    def _pad_x(self, x) -> jax.Array:
        x = np.asarray(x, dtype=self.dtype)
        if x.shape != (self.n_nodes, 3):
            raise ValueError(f"x must have shape ({self.n_nodes}, 3), got {x.shape}")
        xp = np.zeros((self.n_cap, 3), dtype=self.dtype)
        xp[: self.n_nodes] = x
        return jax.device_put(xp)

    def energy(self, x) -> float:
        """Total energy at x (n, 3)."""
        if not self.sets:
            return 0.0
        return float(self._kernels[0](self._pad_x(x), self._arrays))

    def energy_terms(self, x) -> dict[str, float]:
        """Energy per element set at x."""
        xp = self._pad_x(x)
        out = {}
        for p in self._padded:
            e = _set_list_kernels((p.es,))[0](xp, ((p.idx, p.scalars, p.params, p.mask),))
            out[p.es.name] = out.get(p.es.name, 0.0) + float(e)
        return out

    def energy_gradient(self, x, eliminate: bool = True) -> tuple[float, np.ndarray]:
        """(energy, gradient (n, 3)); fixed nodes' gradient zeroed if ``eliminate``."""
        if not self.sets:
            return 0.0, np.zeros((self.n_nodes, 3))
        e, g = self._kernels[1](self._pad_x(x), self._arrays)
        g = np.array(g[: self.n_nodes], dtype=np.float64)
        if eliminate:
            g[self.fixed] = 0.0
        return float(e), g

    def evaluate(
        self, x, mode: str = "exact", eliminate: bool = True, pending: Pending | None = None
    ):
        """(energy, gradient (n, 3), Hessian CSR (3n, 3n)) at x.

        Args:
            mode: element Hessian treatment: ``"exact"``, ``"project"`` (each element
                Hessian projected onto the PSD cone) or ``"gauss-newton"`` (``2JᵀJ`` of
                each element's residual; PSD by construction).
            eliminate: apply the fixed-node elimination.
            pending: this assembler's :meth:`dispatch` at this x and mode (its kernel
                already running), else the evaluation is dispatched here.
        """
        if pending is None or pending.assembler is not self or pending.mode != mode:
            pending = self.dispatch(x, mode)
        elif pending.x is not x:
            raise ValueError("pending: dispatched at another x")
        n = self.n_nodes
        if pending.outputs is not None:
            e, g, data = pending.outputs
            e = float(e)
            g = np.array(np.asarray(g)[:n], dtype=np.float64)
            data = np.array(np.asarray(data)[: self.nnz], dtype=np.float64)
        else:
            e, g, data = 0.0, np.zeros((n, 3)), np.zeros(self.nnz)
        if eliminate and self.fixed.any():
            g[self.fixed] = 0.0
            data[self._fixed_entries] = 0.0
            data[self._fixed_diag] = 1.0
        H = sp.csr_matrix((data, self.indices, self.indptr), shape=(3 * n, 3 * n))
        H.has_sorted_indices = True  # the pattern lists each row's columns in order
        return e, g, H

    def dispatch(self, x, mode: str = "exact") -> Pending:
        """Launch :meth:`evaluate`'s kernel at x without waiting for it (JAX dispatches
        asynchronously): the host can work meanwhile (a contact solve finds the next
        iterate's pairs) and pass the result to ``evaluate(x, mode, pending=...)``."""
        if mode not in HESSIAN_MODES:
            raise ValueError(f"unknown Hessian mode {mode!r}; use one of {HESSIAN_MODES}")
        out = None
        if self.sets:
            out = self._kernels[2](
                self._pad_x(x),
                self._arrays,
                self._slot_arrays,
                self._full_of_upper_j,
                nnz_up_cap=self.nnz_upper_cap,
                mode=mode,
            )
        return Pending(self, x, mode, out)

    def hessian(self, x, mode: str = "exact", eliminate: bool = False) -> sp.csr_matrix:
        """Sparse Hessian (3n, 3n) at x (exact, without elimination, by default)."""
        return self.evaluate(x, mode, eliminate)[2]


@cache
def _permuted(energy: Callable) -> Callable:
    """``energy`` over a reordered stencil, as an energy of the set's stencil:
    ``(xl (k, 3), {"perm": (k,), "p": params}) -> energy(xl[perm], params)``, so that its
    derivatives come in the set's order (one wrapper per piece: its kernels compile once)."""

    def reordered(xl, pp):
        return energy(xl[pp["perm"]], pp["p"])

    return reordered


@cache
def _chunk_kernels(energy, residual, name, linear, invariant, nodes, active):
    """Jitted (energy, energy+gradient, energy+gradient+Hessian, activity) of one chunk of
    :data:`CHUNK` elements, ``(xl (C, k + r, 3), params (C, ...))`` → per element values.

    One shape per element type, whatever the element count (the Hessian exact: these
    sets have no Gauss–Newton treatment): the sets of a
    :class:`Combined` compile once in a process (and once ever, with the persistent
    compilation cache)."""

    def counted(f):
        def g(*a):
            _COMPILES[name] = _COMPILES.get(name, 0) + 1
            return f(*a)

        return jax.jit(g)

    k_e = counted(jax.vmap(energy))
    k_eg = counted(jax.vmap(partial(_value_and_grad, energy)))
    k_egh = None
    if not linear:
        egh = partial(
            _element_egh, energy, residual, "exact", translation_invariant=invariant, nodes=nodes
        )
        k_egh = counted(jax.vmap(egh))
    k_act = None if active is None else counted(jax.vmap(active))
    return k_e, k_eg, k_egh, k_act


def _chunked(xl: np.ndarray, params, sel: np.ndarray | None, size: int):
    """(rows, xl (size, ...), params) of each chunk of ``size`` of the elements ``sel``
    (default all) of local states xl (m, ...) and params (leading dimension m); the last
    chunk padded with copies of its first element."""
    sel = np.arange(len(xl)) if sel is None else sel
    for lo in range(0, len(sel), size):
        rows = sel[lo : lo + size]
        take = lambda a, rows=rows: _pad(a[rows], size)
        yield rows, take(xl), jax.tree_util.tree_map(take, params)


def _summed(index: list, values: list, size: int) -> np.ndarray:
    """(size,) float64 sums of the concatenated ``values`` at the concatenated ``index``."""
    if not index:
        return np.zeros(size)
    return np.bincount(np.concatenate(index), np.concatenate(values), minlength=size).astype(float)


#: elements per call of a :class:`Combined`'s energy and activity kernels
CHUNK = 256
#: elements per call of its derivative kernels: their cost is linear in the chunk
#: above ~64 elements (point–triangle 8-14 µs, edge–edge ~21 µs an element with the
#: Hessian), and a few dozen active pairs is the usual case (the crown: ~40), where
#: a padded 256-chunk tripled the contact iteration's kernel time
DERIV_CHUNK = 64


class Combined:
    """An assembler plus element sets that change between iterates (contact pairs).

    Assembled into one :class:`Assembler` with the scene's terms, every new size of the
    changing sets recompiled the fused kernel of *all* terms, or, with capacity buckets,
    every bucket crossed (the tube's first contact solve: 44 compiles, 93 s). Here the
    scene's terms keep their assembler (pattern and kernel built once, shared with
    contact-free solves) and the changing sets are evaluated in fixed chunks of
    :data:`CHUNK` elements by kernels compiled once per element type; their
    gradients and Hessians are added on the host (``np.bincount``) into the union of
    the two patterns (the base's sorted keys with the sets' few new entries merged in).

    Args:
        base: the assembler of the fixed terms (its ``fixed`` mask holds for the sets).
        sets: element sets over the same unknowns.
        like: an earlier Combined over the same base whose pattern to keep (the same
            arrays when it holds every new entry; grown by them while its extra entries
            stay within twice the new sets' own): the linear solvers then keep their
            analysis across the iterates of a contact solve.

    Offers what solvers use of an :class:`Assembler`: ``energy``, ``energy_terms``,
    ``energy_gradient``, ``evaluate``, ``hessian``, ``sets``, ``n_nodes``, ``fixed``,
    ``fixed_dof``, ``nnz``, ``diag_slots`` and the node-pair connectivity ``_key``.
    """

    def __init__(self, base: Assembler, sets: list[ElementSet], like: Combined | None = None):
        self.base = base
        self.n_nodes, self.dtype = base.n_nodes, base.dtype
        self.fixed, self.fixed_dof = base.fixed, base.fixed_dof
        self.extra = [s for s in sets if len(s)]
        self.sets = list(base.sets) + self.extra
        n, N = self.n_nodes, 3 * self.n_nodes
        # sets of node stencils (contact pairs) couple whole 3x3 blocks: their entries and
        # slots are found per node pair, 9x fewer searches than per entry
        blocks = all(s.scalars is None for s in self.extra)
        dofs, ekeys, pkeys, bkeys = [], [], [base._key], []
        for s in self.extra:
            idx = np.asarray(s.idx, np.int64)
            if idx.min() < 0 or idx.max() >= n:
                raise ValueError(f"element set {s.name!r} references unknown nodes")
            d = s.dofs()
            dofs.append(d)
            pk = idx[:, :, None] * n + idx[:, None, :]
            if not s.linear:
                if blocks:
                    bkeys.append(pk)
                else:
                    ekeys.append((d[:, :, None] * N + d[:, None, :]).reshape(len(s), -1))
            pkeys.append(pk.ravel())
        kb = base._dof_key
        if blocks:  # the node pairs the scene's pattern lacks, as their 3x3 blocks' entries
            kc = _unique(np.concatenate([k.ravel() for k in bkeys])) if bkeys else kb[:0]
            extra = np.sort(_block_keys(kc[~_in_sorted(kc, base._key)], n).ravel())
        else:
            kc = _unique(np.concatenate([k.ravel() for k in ekeys])) if ekeys else kb[:0]
            extra = kc[~_in_sorted(kc, kb)]  # the entries the scene's pattern lacks
        reuse = False
        if like is not None and like.base is base:
            # the pattern of `like`, grown by the new entries: pair sets change a few
            # pairs an iterate, so the pattern (and the linear solver's analysis of it)
            # mostly stays; entries of pairs no longer listed stay, as zeros, while few
            have = like._extra_keys
            held = bool(_in_sorted(extra, have).all())
            union = have if held else _unique(np.concatenate([have, extra]))
            if len(union) <= 2 * len(extra) + 64:
                reuse, extra = held, union
        if reuse:
            keys, self._map_base = like._keys, like._map_base
            self.indices, self.indptr, self.diag_slots = like.indices, like.indptr, like.diag_slots
        else:
            ins = np.searchsorted(kb, extra)
            keys = np.insert(kb, ins, extra)
            self._map_base = np.arange(len(kb)) + np.searchsorted(ins, np.arange(len(kb)), "right")
            self.indices = (keys % N).astype(np.int32)
            self.indptr = np.zeros(N + 1, dtype=np.int32)
            np.cumsum(np.bincount(keys // N, minlength=N), out=self.indptr[1:])
            dof = np.arange(N)
            self.diag_slots = np.searchsorted(keys, dof * N + dof)
        self._keys, self._extra_keys = keys, extra
        self.nnz = len(keys)
        # the node pairs the present sets couple (connectivity: not the grown pattern's)
        self._key = _unique(np.concatenate(pkeys))
        fixed_dof = self.fixed_dof
        self._parts = []
        ek = iter(bkeys if blocks else ekeys)
        for s, d in zip(self.extra, dofs, strict=True):
            slots = keep = None
            if not s.linear:
                k = next(ek)
                slots = (
                    _block_slots(keys, self.indptr, k, n) if blocks else np.searchsorted(keys, k)
                )
                keep = ~(fixed_dof[d][:, :, None] | fixed_dof[d][:, None, :]).reshape(len(s), -1)
            self._parts.append((s, d, slots, keep))

    def _chunks(
        self, s: ElementSet, x: np.ndarray, sel: np.ndarray | None = None, size: int = CHUNK
    ):
        """(rows, xl (size, k + r, 3), params) of each chunk of set s (its elements
        ``sel``, default all) at x; the last chunk padded with copies of its first element."""
        return _chunked(*self._local(s, x), sel, size)

    def _local(self, s: ElementSet, x):
        """(xl (m, k + r, 3), params) of set s at x, as NumPy arrays."""
        return np.asarray(s.local(x), dtype=self.dtype), jax.tree_util.tree_map(
            np.asarray, s.params
        )

    def _kernels(self, s: ElementSet, energy: Callable | None = None):
        """The chunk kernels of set s (of its piece ``energy``, default the whole energy)."""
        return _chunk_kernels(
            s.energy if energy is None else energy,
            s.residual if energy is None else None,
            s.name,
            s.linear,
            s.translation_invariant,
            s.width,
            s.active if energy is None else None,
        )

    def _by_piece(self, s: ElementSet, x, hess: bool):
        """(rows, outputs) of each derivative kernel call of set s (``s.cases``), every
        active element through its piece's kernel, its outputs in the set's stencil order
        (the kernels reorder the stencil themselves: :func:`_permuted`)."""
        xl, params = self._local(s, x)
        c = s.cases
        case, act = c.classify(xl, params)
        piece = np.asarray(c.family)[case]
        perm = np.asarray(c.perm)[case]  # (m, k)
        runs = []
        for f, energy in enumerate(c.energies):
            rows = np.flatnonzero(act & (piece == f))
            if not len(rows):
                continue
            pf = {"perm": perm[rows], "p": jax.tree_util.tree_map(lambda a, r=rows: a[r], params)}
            k = self._kernels(s, _permuted(energy))[2 if hess else 1]
            for j, xc, pc in _chunked(xl[rows], pf, None, DERIV_CHUNK):
                runs.append((rows[j], k(xc, pc)))
        return runs

    def _per_element(self, s: ElementSet, x, which: int = 0) -> np.ndarray:
        """(m,) each element's energy (which 0) or activity (3) at x."""
        k = self._kernels(s)[which]
        out = np.empty(len(s))
        for rows, xl, p in self._chunks(s, x):
            out[rows] = np.asarray(k(xl, p))[: len(rows)]
        return out

    def _extra_energy(self, x) -> dict[str, float]:
        out: dict[str, float] = {}
        for s, *_ in self._parts:
            out[s.name] = out.get(s.name, 0.0) + float(self._per_element(s, x).sum())
        return out

    def energy(self, x) -> float:
        """Total energy at x (n, 3)."""
        return self.base.energy(x) + sum(self._extra_energy(x).values())

    def energy_terms(self, x) -> dict[str, float]:
        """Energy per element set at x."""
        out = self.base.energy_terms(x)
        for k, v in self._extra_energy(x).items():
            out[k] = out.get(k, 0.0) + v
        return out

    def _extra(self, x, hessian: bool, eliminate: bool, project: bool = False):
        """(energy, gradient (n, 3), Hessian data over the union pattern or None);
        ``project``: each element's Hessian clamped to its PSD part."""
        N = 3 * self.n_nodes
        E = 0.0
        gi, gv, hi, hv = [], [], [], []  # one bincount each at the end, not one per chunk
        for s, d, slots, keep in self._parts:
            hess = hessian and not s.linear
            if s.cases is not None:
                runs = self._by_piece(s, x, hess)
            else:
                _, k_eg, k_egh, _ = self._kernels(s)
                sel = None
                if s.active is not None:  # derivatives of the active elements only
                    sel = np.flatnonzero(self._per_element(s, x, 3))
                # every chunk dispatched before any is read: JAX runs them while the host
                # prepares the next
                k = k_egh if hess else k_eg
                runs = [(rows, k(xl, p)) for rows, xl, p in self._chunks(s, x, sel, DERIV_CHUNK)]
            for rows, out in runs:
                m = len(rows)
                e, ge, *He = (np.asarray(a)[:m] for a in out)
                if hess:
                    w = He[0]
                    if project:
                        w = (
                            _psd_projection_invariant(w, s.width)
                            if s.translation_invariant
                            else _psd_projection(w)
                        )
                    w = w.reshape(m, -1)
                    hi.append(slots[rows].ravel())
                    hv.append((w * keep[rows] if eliminate else w).ravel())
                E += float(e.sum())
                gi.append(d[rows].ravel())
                gv.append(ge.reshape(m, -1).ravel())
        g = _summed(gi, gv, N)
        data = _summed(hi, hv, self.nnz) if hessian else None
        g = g.reshape(-1, 3)
        if eliminate:
            g[self.fixed] = 0.0
        return E, g, data

    def energy_gradient(self, x, eliminate: bool = True) -> tuple[float, np.ndarray]:
        """(energy, gradient (n, 3)); fixed nodes' gradient zeroed if ``eliminate``."""
        e0, g0 = self.base.energy_gradient(x, eliminate)
        e1, g1, _ = self._extra(x, False, eliminate)
        return e0 + e1, g0 + g1

    def evaluate(
        self, x, mode: str = "exact", eliminate: bool = True, pending: Pending | None = None
    ):
        """(energy, gradient (n, 3), Hessian CSR (3n, 3n)) at x (see :meth:`Assembler.evaluate`;
        ``pending``: the base's :meth:`Assembler.dispatch` at x).

        The sets' Hessians are exact in ``"exact"`` mode and projected per element to
        their PSD parts in the others (IPC's treatment of contact barriers)."""
        if pending is None or pending.assembler is not self.base or pending.mode != mode:
            pending = self.base.dispatch(x, mode)  # runs while the host works on the pairs
        e1, g1, data = self._extra(x, True, eliminate, project=mode != "exact")
        e0, g0, H0 = self.base.evaluate(x, mode, eliminate, pending)
        data[self._map_base] += H0.data
        N = 3 * self.n_nodes
        H = sp.csr_matrix((data, self.indices, self.indptr), shape=(N, N))
        H.has_sorted_indices = True
        return e0 + e1, g0 + g1, H

    def hessian(self, x, mode: str = "exact", eliminate: bool = False) -> sp.csr_matrix:
        """Sparse Hessian (3n, 3n) at x (exact, without elimination, by default)."""
        return self.evaluate(x, mode, eliminate)[2]
