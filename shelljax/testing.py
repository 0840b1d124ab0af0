"""Gradient and Hessian checks for energy terms, for users' own CI.

Finite differences at several step sizes, each compared with the derivative under
test; the report keeps the error per step and the best one (truncation error falls
with the step, round-off grows, so the best step is somewhere in between).

* :func:`check_gradient` / :func:`check_hessian`: one element energy
  ``energy(x_local (k, 3), params) -> scalar`` against ``jax.grad`` /
  ``jax.hessian`` of it, or against a hand-written ``grad_fn`` / ``hess_fn``.
* :func:`check_scene`: every element set of a scene and the whole scene, through the
  assembler (so scattering into the global gradient and CSR Hessian is checked too).

Example::

    rep = check_gradient(my_energy, x_local, params)
    assert rep.ok(1e-6), rep
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import jax
import numpy as np

from .assembly import Assembler

__all__ = ["CheckReport", "check_gradient", "check_hessian", "check_scene"]

STEPS = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7)


@dataclass
class CheckReport:
    """Relative errors of a derivative against central differences.

    Attributes:
        name: what was checked.
        errors: {step: relative error}.
        best_error, best_step: the smallest error and its step.
    """

    name: str
    errors: dict[float, float] = field(default_factory=dict)

    @property
    def best_step(self) -> float:
        return min(self.errors, key=self.errors.get)

    @property
    def best_error(self) -> float:
        return self.errors[self.best_step]

    def ok(self, tol: float = 1e-6) -> bool:
        """Whether the best relative error is at most ``tol`` (and finite)."""
        return bool(np.isfinite(self.best_error) and self.best_error <= tol)

    def __str__(self) -> str:
        steps = ", ".join(f"{h:.0e}: {e:.1e}" for h, e in self.errors.items())
        return f"{self.name}: best {self.best_error:.2e} at h={self.best_step:.0e} ({steps})"


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    """|a - b| / max(|b|, |a|, tiny); inf if anything is not finite."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        return float("inf")
    den = max(np.linalg.norm(b), np.linalg.norm(a), 1e-300)
    return float(np.linalg.norm(a - b) / den)


def _directions(shape, n: int, seed: int) -> np.ndarray:
    d = np.random.default_rng(seed).normal(size=(n,) + tuple(shape))
    return d / np.linalg.norm(d.reshape(n, -1), axis=1).reshape((n,) + (1,) * len(shape))


def check_gradient(
    energy_fn: Callable,
    x,
    params,
    steps: Sequence[float] = STEPS,
    grad_fn: Callable | None = None,
    name: str = "gradient",
) -> CheckReport:
    """Check the gradient of ``energy_fn(x, params)`` at x (k, 3) coordinate by coordinate.

    Args:
        grad_fn: ``grad_fn(x, params) -> (k, 3)`` under test; default ``jax.grad``
            of ``energy_fn``.
        steps: finite-difference steps, relative to ``max(1, max|x|)``.
    """
    x = np.asarray(x, float)
    g = np.asarray((grad_fn or jax.grad(energy_fn))(x, params), float)
    f = jax.jit(energy_fn)
    scale = max(1.0, float(np.abs(x).max()))
    rep = CheckReport(name)
    for h0 in steps:
        h = h0 * scale
        fd = np.zeros(x.size)
        for i in range(x.size):
            e = np.zeros(x.size)
            e[i] = h
            e = e.reshape(x.shape)
            fd[i] = (float(f(x + e, params)) - float(f(x - e, params))) / (2 * h)
        rep.errors[h0] = _rel(g.ravel(), fd)
    return rep


def check_hessian(
    energy_fn: Callable,
    x,
    params,
    steps: Sequence[float] = STEPS,
    hess_fn: Callable | None = None,
    name: str = "hessian",
) -> CheckReport:
    """Check the Hessian (3k, 3k) of ``energy_fn`` at x (k, 3) by central differences of
    ``jax.grad``; ``hess_fn(x, params)`` under test defaults to ``jax.hessian``."""
    x = np.asarray(x, float)
    k = x.size
    H = np.asarray((hess_fn or jax.hessian(energy_fn))(x, params), float).reshape(k, k)
    grad = jax.jit(jax.grad(energy_fn))
    scale = max(1.0, float(np.abs(x).max()))
    rep = CheckReport(name)
    for h0 in steps:
        h = h0 * scale
        fd = np.zeros((k, k))
        for i in range(k):
            e = np.zeros(k)
            e[i] = h
            e = e.reshape(x.shape)
            gp = np.asarray(grad(x + e, params)).ravel()
            gm = np.asarray(grad(x - e, params)).ravel()
            fd[:, i] = (gp - gm) / (2 * h)
        rep.errors[h0] = _rel(H, fd)
    return rep


def _check_assembler(
    asm: Assembler, x: np.ndarray, steps, n_dirs: int, seed: int, name: str
) -> tuple[CheckReport, CheckReport]:
    """Directional checks of the assembled gradient and Hessian (no elimination)."""
    _, g, H = asm.evaluate(x, "exact", eliminate=False)
    D = _directions(x.shape, n_dirs, seed)
    scale = max(1.0, float(np.abs(x).max()))
    rg, rh = CheckReport(f"{name} gradient"), CheckReport(f"{name} hessian")
    for h0 in steps:
        h = h0 * scale
        dg, fdg, hd, fdh = [], [], [], []
        for d in D:
            dg.append(float(np.sum(g * d)))
            fdg.append((asm.energy(x + h * d) - asm.energy(x - h * d)) / (2 * h))
            gp = asm.energy_gradient(x + h * d, eliminate=False)[1]
            gm = asm.energy_gradient(x - h * d, eliminate=False)[1]
            hd.append(H @ d.ravel())
            fdh.append(((gp - gm) / (2 * h)).ravel())
        # directional derivatives are scaled by |g| (they may vanish for some d)
        den = max(float(np.linalg.norm(g)), 1e-300)
        rg.errors[h0] = (
            float(np.linalg.norm(np.subtract(dg, fdg)) / den)
            if np.all(np.isfinite(fdg))
            else float("inf")
        )
        rh.errors[h0] = _rel(np.concatenate(hd), np.concatenate(fdh))
    return rg, rh


def check_scene(
    scene,
    x,
    params: dict | None = None,
    steps: Sequence[float] = STEPS,
    n_dirs: int = 3,
    seed: int = 0,
) -> dict[str, CheckReport]:
    """Check every element set of ``scene`` and the whole scene at x (n, 3).

    The assembled gradient and Hessian are compared with central differences of the
    assembled energy and gradient along ``n_dirs`` random unit directions.

    Returns:
        {"<set> gradient": report, "<set> hessian": report, ..., "scene gradient",
        "scene hessian"}; linear sets (loads, gravity) have no Hessian entry.
    """
    x = np.asarray(x, float)
    sets = scene.element_sets(params)
    n = scene.sheet.n_nodes
    out: dict[str, CheckReport] = {}
    for s in sets:
        rg, rh = _check_assembler(Assembler(n, [s]), x, steps, n_dirs, seed, s.name)
        out[rg.name] = rg
        if not s.linear:
            out[rh.name] = rh
    rg, rh = _check_assembler(Assembler(n, sets), x, steps, n_dirs, seed, "scene")
    out[rg.name], out[rh.name] = rg, rh
    return out
