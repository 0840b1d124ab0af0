"""What an element type declares: its :class:`Term`, and the batched map it uses.

A term says how a scene uses one element type: its stencils (node ids per element,
from the scene; ``None`` or empty when the scene does not use it), the element
parameters computed from the scene's *design parameters* (pure ``jax.numpy`` or
NumPy in them, so the map is differentiable), and the design parameters it reads with
the scene's own values. :func:`shelljax.elements.element_sets` loops over
:data:`shelljax.elements.TERMS`; adding an element type is one module with its energy
and its ``TERM``, plus one entry in that list.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

import jax
import numpy as np

from ..assembly import Chain, ElementSet, capacity

__all__ = ["Term", "lift", "tracing"]


@dataclass(frozen=True)
class Term:
    """One element type as a scene uses it.

    Attributes:
        name: the element set's name (reports, compile counts, ``with_params``).
        energy: ``energy(x_local (k, 3), params) -> scalar``, pure JAX.
        stencil: ``stencil(scene) -> (m, k) int array or None``; None or m = 0: the
            scene does not use the term (nothing is built, compiled or evaluated).
        params: ``params(scene, idx, P, xp) -> pytree`` of arrays with leading dim m,
            from the design-parameter dict P; ``xp`` is ``jax.numpy`` under tracing
            (differentiable) or NumPy (concrete values: no eager JAX compiles).
        defaults: ``defaults(scene) -> {key: array}``, the design parameters the term
            reads, with the scene's values (see :meth:`Scene.default_params`).
        reads: the design-parameter keys ``params`` reads (a parameter change that
            touches none of them keeps the term's element parameters).
        fields: the scene fields ``params`` reads besides them (e.g. ``"pins"`` for
            the handles' sizes and flips); a scene differing there rebuilds the term.
        residual, linear, translation_invariant, chain: as in :class:`ElementSet`.
        aux: ``aux(scene) -> int``, the *auxiliary nodes* the term needs (extra unknowns
            that are no positions, e.g. an angle per edge, three to a node); its stencils
            address them as nodes ``n, n+1, ...`` after the sheet's n nodes. None or 0:
            none. :class:`shelljax.model.Model` carries them (users see x (n, 3) only).
        scalars: ``scalars(scene) -> (m, 3r) int array``, each stencil's scalar unknowns
            as flat state ids (``3·node + component``; :class:`ElementSet`), appended
            to its node rows as r rows of three; None: none.
    """

    name: str
    energy: Callable
    stencil: Callable
    params: Callable
    defaults: Callable = lambda scene: {}
    reads: tuple[str, ...] = ()
    fields: tuple[str, ...] = ()
    residual: Callable | None = None
    linear: bool = False
    translation_invariant: bool = False
    aux: Callable | None = None
    scalars: Callable | None = None
    chain: Chain | None = None

    def build(self, scene, P: dict, xp) -> ElementSet | None:
        """The term's element set for ``scene`` with design parameters ``P``, or None."""
        idx = self.stencil(scene)
        if idx is None or len(idx) == 0:
            return None
        idx = np.asarray(idx, dtype=np.int64)
        return ElementSet(
            self.name,
            self.energy,
            idx,
            self.params(scene, idx, P, xp),
            self.residual,
            linear=self.linear,
            translation_invariant=self.translation_invariant,
            scalars=None if self.scalars is None else np.asarray(self.scalars(scene), np.int64),
            chain=self.chain,
        )


def tracing(tree) -> bool:
    """Whether any leaf of ``tree`` is a JAX tracer (inside jit/grad)."""
    return any(isinstance(a, jax.core.Tracer) for a in jax.tree_util.tree_leaves(tree))


class _Maps:
    """Bounded cache of jitted vmaps, keyed by (function, in_axes)."""

    def __init__(self, maxsize: int = 64):
        self.maxsize = maxsize
        self._fns: OrderedDict = OrderedDict()

    def get(self, f, in_axes):
        key = (f, in_axes)
        fn = self._fns.get(key)
        if fn is None:
            fn = self._fns[key] = jax.jit(jax.vmap(f, in_axes))
            while len(self._fns) > self.maxsize:
                self._fns.popitem(last=False)
        self._fns.move_to_end(key)
        return fn


MAPS = _Maps()


def lift(f, in_axes: tuple, *args):
    """``jax.vmap(f, in_axes)(*args)``; on concrete inputs, one cached jitted call.

    The batch (axis-0 arguments) is padded to a :func:`capacity` bucket by repeating
    its first element and the result cut back as NumPy arrays, so element counts that
    change with every edit hit the same compiled map. Under tracing: a plain vmap.
    """
    if tracing(args):
        return jax.vmap(f, in_axes)(*args)
    batched = [a for a, ax in zip(args, in_axes, strict=True) if ax == 0]
    m = len(jax.tree_util.tree_leaves(batched)[0])
    cap = capacity(m)

    def pad(a):
        a = np.asarray(a)
        return np.concatenate([a, np.repeat(a[:1], cap - m, axis=0)]) if cap > m else a

    padded = [
        jax.tree_util.tree_map(pad, a) if ax == 0 else a
        for a, ax in zip(args, in_axes, strict=True)
    ]
    out = MAPS.get(f, in_axes)(*padded)
    return jax.tree_util.tree_map(lambda a: np.asarray(a)[:m], out)
