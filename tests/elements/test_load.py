"""Constant loads: linear energy ``-f·Σ wᵢ xᵢ``; gradient ``-wᵢ f``, zero Hessian."""

import jax
import jax.numpy as jnp
import numpy as np
import oracles as o
from conftest import FD_STEPS

from shelljax.elements import load

_energy = jax.jit(jax.vmap(load.energy))
_grad = jax.jit(jax.vmap(jax.grad(load.energy)))
_hess = jax.jit(jax.vmap(jax.hessian(load.energy)))


def _loads(seed: int, b: int = 4, k: int = 3):
    r = np.random.default_rng(seed)
    p = {"w": jnp.asarray(r.dirichlet(np.ones(k), size=b)), "f": jnp.asarray(r.normal(size=(b, 3)))}
    return p, r.normal(size=(b, k, 3))


def test_gradient_matches_oracle_and_hessian_is_zero():
    p, x = _loads(0)
    g, H = np.asarray(_grad(x, p)), np.asarray(_hess(x, p))
    for i in range(len(x)):
        np.testing.assert_allclose(g[i].ravel(), o.load_gradient(p["w"][i], p["f"][i]), atol=1e-15)
    assert np.all(H == 0)


def test_energy_is_work_of_the_force():
    p, x = _loads(1)
    E = np.asarray(_energy(x, p))
    pts = np.einsum("bk,bkj->bj", np.asarray(p["w"]), x)
    np.testing.assert_allclose(E, -np.sum(np.asarray(p["f"]) * pts, axis=1), rtol=1e-13)


def test_central_differences():
    p, x = _loads(2, b=1)
    f = lambda y: float(_energy(y[None], p)[0])
    g = np.asarray(_grad(x, p)[0]).ravel()
    assert (
        o.best_relative_error(
            g, [o.central_difference_gradient(f, x[0], h).ravel() for h in FD_STEPS]
        )
        < 1e-8
    )


def test_rigid_motion_covariance(rng):
    # an external field is not invariant, but rotating it with the body leaves only the
    # work of the translation: E(Rx + t; Rf) = E(x; f) - Rf·t Σw
    p, x = _loads(3)
    R, t = o.random_rotation(rng), rng.normal(size=3)
    pm = {**p, "f": jnp.asarray(np.asarray(p["f"]) @ R.T)}
    expect = np.asarray(_energy(x, p)) - (np.asarray(pm["f"]) @ t) * np.asarray(p["w"]).sum(1)
    np.testing.assert_allclose(np.asarray(_energy(x @ R.T + t, pm)), expect, rtol=1e-11)
    assert np.all(np.isfinite(np.asarray(_grad(np.full_like(x, 1e300), p))))
