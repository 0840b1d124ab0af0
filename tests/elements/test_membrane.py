"""CST StVK membrane: JAX derivatives against the hand-derived P = F(2μE + λ tr(E) I)."""

import jax
import jax.numpy as jnp
import numpy as np
import oracles as o
from conftest import FD_STEPS

from shelljax.elements import membrane

LAM, MU = 0.5, 750.0
_energy = jax.jit(jax.vmap(membrane.energy))
_grad = jax.jit(jax.vmap(jax.grad(membrane.energy)))
_hess = jax.jit(jax.vmap(jax.hessian(membrane.energy)))
_prepare = jax.jit(jax.vmap(membrane.prepare, (0, None, None)))


def _batch(seed: int, b: int = 6, scale: float = 0.3):
    """b random CCW rest triangles (b, 3, 2) and deformed states (b, 3, 3)."""
    r = np.random.default_rng(seed)
    rest = np.array([[0.0, 0.0], [1.0, 0.0], [0.3, 0.9]]) + 0.2 * r.normal(size=(b, 3, 2))
    x = np.concatenate([rest, np.zeros((b, 3, 1))], axis=2) + scale * r.normal(size=(b, 3, 3))
    return rest, x


def test_prepare():
    rest, _ = _batch(0)
    p = _prepare(jnp.asarray(rest), LAM, MU)
    for i, r in enumerate(rest):
        Dm = np.column_stack([r[1] - r[0], r[2] - r[0]])
        np.testing.assert_allclose(np.asarray(p["Dm_inv"][i]), np.linalg.inv(Dm), rtol=1e-12)
        np.testing.assert_allclose(float(p["area"][i]), 0.5 * np.linalg.det(Dm), rtol=1e-12)


def test_energy_gradient_hessian_match_oracle():
    for seed in range(3):
        rest, x = _batch(seed)
        p = _prepare(jnp.asarray(rest), LAM, MU)
        E, g, H = (np.asarray(f(x, p)) for f in (_energy, _grad, _hess))
        for i in range(len(x)):
            np.testing.assert_allclose(E[i], o.membrane_energy(x[i], rest[i], LAM, MU), rtol=1e-12)
            go = o.membrane_gradient(x[i], rest[i], LAM, MU)
            np.testing.assert_allclose(g[i].ravel(), go, rtol=1e-10, atol=1e-10 * np.abs(go).max())
            Ho = o.membrane_hessian(x[i], rest[i], LAM, MU)
            Hi = H[i].reshape(9, 9)
            np.testing.assert_allclose(Hi, Ho, rtol=1e-10, atol=1e-10 * np.abs(Ho).max())
            np.testing.assert_allclose(Hi, Hi.T, atol=1e-12 * np.abs(Hi).max())


def test_residual_squares_to_energy():
    rest, x = _batch(3)
    p = _prepare(jnp.asarray(rest), LAM, MU)
    r = np.asarray(jax.vmap(membrane.residual)(x, p))
    np.testing.assert_allclose((r * r).sum(1), np.asarray(_energy(x, p)), rtol=1e-12)


def test_central_differences():
    rest, x = _batch(4, b=2)
    p = _prepare(jnp.asarray(rest), LAM, MU)
    for i in range(2):
        pi = jax.tree_util.tree_map(lambda a, i=i: a[i : i + 1], p)
        f = lambda y, pi=pi: float(_energy(y[None], pi)[0])
        grad = lambda y, pi=pi: np.asarray(_grad(y[None], pi)[0]).ravel()
        g, H = grad(x[i]), np.asarray(_hess(x[i][None], pi)[0]).reshape(9, 9)
        fd_g = [o.central_difference_gradient(f, x[i], h).ravel() for h in FD_STEPS]
        fd_H = [o.central_difference_hessian(grad, x[i], h) for h in FD_STEPS]
        assert o.best_relative_error(g, fd_g) < 1e-7
        assert o.best_relative_error(H, fd_H) < 1e-7


def test_zero_energy_and_gradient_at_rest(rng):
    rest, _ = _batch(5)
    p = _prepare(jnp.asarray(rest), LAM, MU)
    # at rest, and at any rigid motion of the rest triangle lifted to 3D
    x0 = np.concatenate([rest, np.zeros((len(rest), 3, 1))], axis=2)
    R = o.random_rotation(rng)
    for x in (x0, x0 @ R.T + rng.normal(size=3)):
        assert np.abs(np.asarray(_energy(x, p))).max() < 1e-24
        assert np.abs(np.asarray(_grad(x, p))).max() < 1e-11


def test_rigid_motion_invariance(rng):
    rest, x = _batch(6)
    p = _prepare(jnp.asarray(rest), LAM, MU)
    R = o.random_rotation(rng)
    xm = x @ R.T + rng.normal(size=3)
    np.testing.assert_allclose(np.asarray(_energy(xm, p)), np.asarray(_energy(x, p)), rtol=1e-11)
    np.testing.assert_allclose(
        np.asarray(_grad(xm, p)), np.asarray(_grad(x, p)) @ R.T, rtol=1e-9, atol=1e-9
    )


def test_finite_for_collapsed_and_inverted_triangles():
    rest, _ = _batch(7, b=3)
    p = _prepare(jnp.asarray(rest), LAM, MU)
    x = np.zeros((3, 3, 3))
    x[1] = [[0, 0, 0], [1, 0, 0], [2, 0, 0]]  # collinear
    x[2] = [[0, 0, 0], [1, 0, 0], [0.3, -0.9, 0]]  # inverted (mirrored)
    for f in (_energy, _grad, _hess):
        assert np.all(np.isfinite(np.asarray(f(x, p))))
    # a point-collapsed triangle is compressed, not stress-free
    assert float(_energy(x, p)[0]) > 0
