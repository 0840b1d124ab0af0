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


def _all(x, p):
    """θ, ∇θ, Hθ, E, ∇E, HE of one hinge (one compiled kernel for every comparison)."""
    th = hinge.dihedral_angle
    return (
        th(x),
        jax.grad(th)(x),
        jax.hessian(th)(x),
        hinge.energy(x, p),
        jax.grad(hinge.energy)(x, p),
        jax.hessian(hinge.energy)(x, p),
    )


_eval = jax.jit(jax.vmap(_all))
_value_and_grad = jax.jit(jax.vmap(jax.value_and_grad(hinge.energy)))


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


def _params(weights, rest_angles):
    return {"weight": jnp.asarray(weights, float), "rest_angle": jnp.asarray(rest_angles, float)}


def _run(X, P):
    return [np.asarray(a) for a in _eval(X, P)]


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
    np.testing.assert_allclose(_run(X, PARAMS)[0], [o.theta(x) for x in X], atol=1e-14)


def test_theta_gradient_and_hessian_match_tamstorf():
    _, g, H, *_ = _run(X, PARAMS)
    g = g.reshape(-1, 12)
    for i, name in enumerate(NAMES):
        go, Ho = o.theta_gradient(X[i]), o.theta_hessian(X[i])
        np.testing.assert_allclose(g[i], go, rtol=1e-9, atol=1e-11, err_msg=name)
        np.testing.assert_allclose(
            H[i].reshape(12, 12), Ho, rtol=1e-8, atol=1e-9 * np.abs(Ho).max(), err_msg=name
        )


def test_energy_gradient_and_hessian_match_oracle():
    *_, E, g, H = _run(X, PARAMS)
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


def test_central_differences():
    # every FD point of every case in one batch: one compiled kernel
    names = ["random0_rest", "random2", "near_flat5e-07", "fold170_rest", "fold-179", "flat_rest"]
    idx = [NAMES.index(n) for n in names]
    pts = np.stack([o.central_difference_points(X[i], FD_STEPS) for i in idx])  # (C,S,12,2,4,3)
    shape = pts.shape[:4]
    ra = np.broadcast_to(np.asarray(PARAMS["rest_angle"])[idx][:, None, None, None], shape)
    E, g = _value_and_grad(pts.reshape(-1, 4, 3), _params(np.full(ra.size, WEIGHT), ra.ravel()))
    E, g = np.asarray(E).reshape(shape), np.asarray(g).reshape(*shape, 12)
    _, _, _, _, g0, H0 = _run(X, PARAMS)
    for c, i in enumerate(idx):
        fd_g = o.central_differences_from_values(E[c], FD_STEPS)
        fd_H = o.central_differences_from_values(g[c], FD_STEPS)
        assert o.best_relative_error(g0[i].ravel(), fd_g) < 1e-7, names[c]
        assert o.best_relative_error(H0[i].reshape(12, 12), fd_H) < 1e-7, names[c]


def test_zero_energy_and_gradient_at_rest_and_rigid_invariance(rng):
    # rest (flat, θ̄ = 0) and a crease sitting at its folded rest angle are stress-free
    crease = o.hinge_config(0.7)
    Xr = np.stack([o.hinge_config(0.0), crease])
    Pr = _params([WEIGHT, WEIGHT], [0.0, o.theta(crease)])
    # the batch again after random rigid motions (same batch size: no recompilation)
    R = np.stack([o.random_rotation(rng) for _ in X])
    t = rng.normal(size=(len(X), 1, 3))
    Xm = np.einsum("bij,bkj->bki", R, X) + t
    Xb = np.concatenate([Xr, Xm[: len(X) - 2]])
    Pb = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b[: len(X) - 2]]), Pr, PARAMS)
    th, _, _, E, g, _ = _run(Xb, Pb)
    assert E[0] == 0.0 and np.all(g[0] == 0.0)
    assert abs(E[1]) < 1e-28 and np.abs(g[1]).max() < 1e-13
    th0, _, _, E0, g0, _ = _run(X, PARAMS)
    k = len(X) - 2
    np.testing.assert_allclose(th[2:], th0[:k], atol=1e-12)
    np.testing.assert_allclose(E[2:], E0[:k], rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(g[2:], np.einsum("bij,bkj->bki", R[:k], g0[:k]), atol=1e-9)


def test_finite_at_extremes():
    base = o.hinge_config(0.4)
    collapsed = base.copy()
    collapsed[2] = 0.5 * (base[0] + base[1])  # x2 on the edge: zero-area triangle
    point = base.copy()
    point[2] = base[0]  # x2 on top of x0
    folded = o.hinge_config(np.pi)  # completely folded, x3 on x2's side
    edge = base.copy()
    edge[1] = base[0]  # the hinge edge itself collapsed
    extremes = np.stack([collapsed, point, folded, edge])
    Xe = np.concatenate([extremes, X[4:]])  # padded to the batch size: no recompilation
    for a in _run(Xe, PARAMS):
        assert np.all(np.isfinite(a))
    assert abs(o.theta(folded)) == pytest.approx(np.pi)
