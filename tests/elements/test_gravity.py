"""Gravity: lumped area density, a third of each triangle's weight per corner."""

import jax
import jax.numpy as jnp
import numpy as np
import oracles as o
from conftest import FD_STEPS

from shelljax.elements import gravity

G = np.array([0.0, 0.0, -9.81])
_prepare = jax.jit(jax.vmap(gravity.prepare, (0, None, None)))
_energy = jax.jit(jax.vmap(gravity.energy))
_grad = jax.jit(jax.vmap(jax.grad(gravity.energy)))
_hess = jax.jit(jax.vmap(jax.hessian(gravity.energy)))


def _tris(seed: int, b: int = 4):
    r = np.random.default_rng(seed)
    rest = np.array([[0.0, 0.0], [1.0, 0.0], [0.3, 0.9]]) + 0.1 * r.normal(size=(b, 3, 2))
    return rest, r.normal(size=(b, 3, 3))


def test_gradient_matches_oracle_and_hessian_is_zero():
    rest, x = _tris(0)
    p = _prepare(jnp.asarray(rest), 2.5, jnp.asarray(G))
    g, H = np.asarray(_grad(x, p)), np.asarray(_hess(x, p))
    for i in range(len(x)):
        np.testing.assert_allclose(g[i].ravel(), o.gravity_gradient(rest[i], 2.5, G), rtol=1e-13)
    assert np.all(H == 0)


def test_energy_is_weight_times_height():
    rest, x = _tris(1)
    p = _prepare(jnp.asarray(rest), 1.0, jnp.asarray(G))
    area = np.array(
        [0.5 * np.linalg.det(np.column_stack([r[1] - r[0], r[2] - r[0]])) for r in rest]
    )
    np.testing.assert_allclose(
        np.asarray(_energy(x, p)), 9.81 * area * x[:, :, 2].mean(1), rtol=1e-13
    )


def test_central_differences():
    rest, x = _tris(2, b=1)
    p = _prepare(jnp.asarray(rest), 1.0, jnp.asarray(G))
    f = lambda y: float(_energy(y[None], p)[0])
    g = np.asarray(_grad(x, p)[0]).ravel()
    assert (
        o.best_relative_error(
            g, [o.central_difference_gradient(f, x[0], h).ravel() for h in FD_STEPS]
        )
        < 1e-8
    )


def test_rigid_motion_covariance(rng):
    # rotating the field with the body: only the lift of the centroid changes the energy
    rest, x = _tris(3)
    p = _prepare(jnp.asarray(rest), 1.0, jnp.asarray(G))
    R, t = o.random_rotation(rng), rng.normal(size=3)
    pm = _prepare(jnp.asarray(rest), 1.0, jnp.asarray(R @ G))
    expect = np.asarray(_energy(x, p)) - np.asarray(p["mass"]) * float((R @ G) @ t)
    np.testing.assert_allclose(np.asarray(_energy(x @ R.T + t, pm)), expect, rtol=1e-11)
