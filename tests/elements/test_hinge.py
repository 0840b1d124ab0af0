"""Hinge bending: JAX derivatives against Tamstorf's hand-derived ones (thesis 2.2)."""

import jax
import jax.numpy as jnp
import numpy as np
import oracles as o
import pytest
from conftest import FD_STEPS

from shelljax.elements import hinge

REST = np.array([[0.0, 0.0], [1.0, 0.0], [0.4, 0.8], [0.7, -0.9]])
WEIGHT = o.hinge_weight(REST, kb=1.0)

_theta_grad = jax.jit(jax.vmap(jax.grad(hinge.dihedral_angle)))
_theta_hess = jax.jit(jax.vmap(jax.hessian(hinge.dihedral_angle)))
_theta = jax.jit(jax.vmap(hinge.dihedral_angle))
_energy = jax.jit(jax.vmap(hinge.energy))
_grad = jax.jit(jax.vmap(jax.grad(hinge.energy)))
_hess = jax.jit(jax.vmap(jax.hessian(hinge.energy)))


def _cases():
    """name -> (x (4, 3), rest angle)."""
    rng = np.random.default_rng(7)
    cases = {}
    for seed in range(4):
        r = np.random.default_rng(seed)
        x = o.hinge_config(r.uniform(-2.5, 2.5)) + 0.15 * r.normal(size=(4, 3))
        cases[f"random{seed}"] = (x, 0.0)
        cases[f"random{seed}_rest"] = (x, r.uniform(-1.0, 1.0))
    cases["flat"] = (o.hinge_config(0.0), 0.0)
    cases["flat_rest"] = (o.hinge_config(0.0), 0.6)
    for a in (5e-7, -5e-7, 1e-9):
        x = o.hinge_config(a)
        x[:, :2] += 1e-3 * rng.normal(size=(4, 2))  # in-plane jitter keeps |θ| tiny
        cases[f"near_flat{a:g}"] = (x, 0.0)
    for deg in (170.0, -170.0, 179.0, -179.0):
        cases[f"fold{deg:g}"] = (o.hinge_config(np.radians(deg)), 0.0)
        cases[f"fold{deg:g}_rest"] = (o.hinge_config(np.radians(deg)), np.radians(deg) / 2)
    return cases


CASES = _cases()
NAMES = list(CASES)
X = np.stack([CASES[k][0] for k in NAMES])
PARAMS = {
    "weight": jnp.full(len(NAMES), WEIGHT),
    "rest_angle": jnp.asarray([CASES[k][1] for k in NAMES]),
}


def test_cases_cover_the_required_angles():
    th = np.array([o.theta(x) for x in X])
    near = [n for n in NAMES if n.startswith("near_flat")]
    assert all(0 < abs(th[NAMES.index(n)]) < 1e-6 for n in near)
    assert th[NAMES.index("flat")] == 0.0
    np.testing.assert_allclose(th[NAMES.index("fold-179")], -np.radians(179.0), rtol=1e-12)


def test_prepare_weight_and_stiffness():
    p = hinge.prepare(jnp.asarray(REST), 0.0008, 0.25, 0.3)
    np.testing.assert_allclose(float(p["weight"]), o.hinge_weight(REST, 0.0008, 0.25), rtol=1e-13)
    assert float(p["rest_angle"]) == 0.3


def test_theta_matches_normalised_normals():
    np.testing.assert_allclose(np.asarray(_theta(X)), [o.theta(x) for x in X], atol=1e-14)


def test_theta_gradient_and_hessian_match_tamstorf():
    g, H = np.asarray(_theta_grad(X)).reshape(-1, 12), np.asarray(_theta_hess(X))
    for i, name in enumerate(NAMES):
        go, Ho = o.theta_gradient(X[i]), o.theta_hessian(X[i])
        np.testing.assert_allclose(g[i], go, rtol=1e-9, atol=1e-11, err_msg=name)
        np.testing.assert_allclose(
            H[i].reshape(12, 12), Ho, rtol=1e-8, atol=1e-9 * np.abs(Ho).max(), err_msg=name
        )


def test_energy_gradient_and_hessian_match_oracle():
    E, g, H = (np.asarray(f(X, PARAMS)) for f in (_energy, _grad, _hess))
    for i, name in enumerate(NAMES):
        w, ra = WEIGHT, CASES[name][1]
        np.testing.assert_allclose(E[i], o.hinge_energy(X[i], w, ra), rtol=1e-12, atol=1e-300)
        go, Ho = o.hinge_gradient(X[i], w, ra), o.hinge_hessian(X[i], w, ra)
        np.testing.assert_allclose(
            g[i].ravel(), go, rtol=1e-9, atol=1e-10 * max(np.abs(go).max(), 1e-12), err_msg=name
        )
        Hi = H[i].reshape(12, 12)
        np.testing.assert_allclose(Hi, Ho, rtol=1e-8, atol=1e-9 * np.abs(Ho).max(), err_msg=name)
        np.testing.assert_allclose(Hi, Hi.T, atol=1e-12 * np.abs(Hi).max(), err_msg=name)


@pytest.mark.parametrize(
    "name", ["random0_rest", "random2", "near_flat5e-07", "fold170_rest", "fold-179", "flat_rest"]
)
def test_central_differences(name):
    i = NAMES.index(name)
    p = jax.tree_util.tree_map(lambda a: a[i : i + 1], PARAMS)
    f = lambda x: float(_energy(x[None], p)[0])
    grad = lambda x: np.asarray(_grad(x[None], p)[0]).ravel()
    g, H = grad(X[i]), np.asarray(_hess(X[i][None], p)[0]).reshape(12, 12)
    fd_g = [o.central_difference_gradient(f, X[i], h).ravel() for h in FD_STEPS]
    fd_H = [o.central_difference_hessian(grad, X[i], h) for h in FD_STEPS]
    assert o.best_relative_error(g, fd_g) < 1e-7
    assert o.best_relative_error(H, fd_H) < 1e-7


def test_zero_energy_and_gradient_at_rest():
    x = o.hinge_config(0.0)
    p = {"weight": jnp.asarray([WEIGHT]), "rest_angle": jnp.asarray([0.0])}
    assert float(_energy(x[None], p)[0]) == 0.0
    assert np.all(np.asarray(_grad(x[None], p)) == 0.0)
    # a crease at rest in its folded rest angle is also stress-free
    x = o.hinge_config(0.7)
    p = {"weight": jnp.asarray([WEIGHT]), "rest_angle": jnp.asarray([o.theta(x)])}
    assert abs(float(_energy(x[None], p)[0])) < 1e-28
    assert np.abs(np.asarray(_grad(x[None], p))).max() < 1e-13


def test_rigid_motion_invariance(rng):
    R = np.stack([o.random_rotation(rng) for _ in X])
    t = rng.normal(size=(len(X), 1, 3))
    Xm = np.einsum("bij,bkj->bki", R, X) + t
    np.testing.assert_allclose(np.asarray(_theta(Xm)), np.asarray(_theta(X)), atol=1e-12)
    np.testing.assert_allclose(
        np.asarray(_energy(Xm, PARAMS)), np.asarray(_energy(X, PARAMS)), rtol=1e-10, atol=1e-14
    )
    # the gradient rotates with the hinge
    g, gm = np.asarray(_grad(X, PARAMS)), np.asarray(_grad(Xm, PARAMS))
    np.testing.assert_allclose(gm, np.einsum("bij,bkj->bki", R, g), atol=1e-9)


def test_finite_at_extremes():
    base = o.hinge_config(0.4)
    collapsed = base.copy()
    collapsed[2] = 0.5 * (base[0] + base[1])  # x2 on the edge: zero-area triangle
    point = base.copy()
    point[2] = base[0]  # x2 on top of x0
    folded = o.hinge_config(np.pi)  # completely folded, x3 on x2's side
    edge = base.copy()
    edge[1] = base[0]  # the hinge edge itself collapsed
    Xe = np.stack([collapsed, point, folded, edge])
    p = {"weight": jnp.full(4, WEIGHT), "rest_angle": jnp.zeros(4)}
    for f in (_energy, _grad, _hess):
        assert np.all(np.isfinite(np.asarray(f(Xe, p))))
    assert abs(o.theta(folded)) == pytest.approx(np.pi)
