"""Pin and drag springs (thesis 2.3): zero-length springs between barycentric points."""

import jax
import jax.numpy as jnp
import numpy as np
import oracles as o
from conftest import FD_STEPS

from shelljax.elements import pin, spring

KP = 100.0
_energy = jax.jit(jax.vmap(spring.energy))
_grad = jax.jit(jax.vmap(jax.grad(spring.energy)))
_hess = jax.jit(jax.vmap(jax.hessian(spring.energy)))


def _pins(seed: int, b: int = 5):
    """b pin springs: weights (barycentric, sum 1 each side) and 6-node states (b, 6, 3)."""
    r = np.random.default_rng(seed)
    w0, w1 = r.dirichlet(np.ones(3), size=b), r.dirichlet(np.ones(3), size=b)
    p = jax.vmap(pin.prepare, (0, 0, None))(jnp.asarray(w0), jnp.asarray(w1), KP)
    return p, w0, w1, r.normal(size=(b, 6, 3))


def test_pin_prepare_signs_and_weights():
    p, w0, w1, _ = _pins(0)
    np.testing.assert_array_equal(np.asarray(p["w"]), np.concatenate([w0, -w1], axis=1))
    assert np.all(np.asarray(p["target"]) == 0) and np.all(np.asarray(p["k"]) == KP)
    assert np.all(np.asarray(p["rest"]) == 0)


_pin_e = jax.jit(jax.vmap(pin.energy))
_pin_g = jax.jit(jax.vmap(jax.grad(pin.energy)))
_pin_h = jax.jit(jax.vmap(jax.hessian(pin.energy)))


def test_pin_rest_zero_is_the_zero_length_spring_exactly():
    # the closing continuation's parameter must cost nothing when unused: same bits
    p, _, _, x = _pins(7, b=8)
    x[0, 3:] = x[0, :3]  # a spring whose corners coincide (d = 0)
    p["w"] = p["w"].at[0].set(jnp.asarray([1.0, 0, 0, -1.0, 0, 0]))
    # the same arithmetic (rest·unit is an exact zero); XLA may fuse it differently: 1 ulp
    for f, g in ((_pin_e, _energy), (_pin_g, _grad), (_pin_h, _hess)):
        a, b = np.asarray(f(x, p)), np.asarray(g(x, p))
        np.testing.assert_allclose(a, b, rtol=3e-16, atol=3e-16 * np.abs(b).max())
    r = np.asarray(jax.vmap(pin.residual)(x, p))
    np.testing.assert_allclose(r, np.asarray(jax.vmap(spring.residual)(x, p)), rtol=3e-16)


def test_pin_rest_length():
    p, w0, w1, x = _pins(8, b=6)
    rest = np.linspace(0.1, 2.0, 6)
    p = {**p, "rest": jnp.asarray(rest)}
    E = np.asarray(_pin_e(x, p))
    res = np.asarray(jax.vmap(pin.residual)(x, p))
    for i in range(len(x)):
        gap = np.linalg.norm(w0[i] @ x[i, :3] - w1[i] @ x[i, 3:])
        np.testing.assert_allclose(E[i], 0.5 * KP * (gap - rest[i]) ** 2, rtol=1e-12)
    np.testing.assert_allclose((res * res).sum(1), E, rtol=1e-12)
    # at the rest length: no force; invariant under rotations (a length, not a vector)
    q = {
        **p,
        "rest": jnp.asarray(np.linalg.norm(np.einsum("bk,bkc->bc", np.asarray(p["w"]), x), axis=1)),
    }
    assert np.abs(np.asarray(_pin_g(x, q))).max() < 1e-10
    R = o.random_rotation(np.random.default_rng(1))
    np.testing.assert_allclose(np.asarray(_pin_e(x @ R.T, p)), E, rtol=1e-11)
    # corners coinciding with rest > 0: the right energy, finite derivatives
    y = x.copy()
    y[:, 3:] = y[:, :3]
    q = {**p, "w": jnp.tile(jnp.asarray([1.0, 0, 0, -1.0, 0, 0]), (6, 1))}
    np.testing.assert_allclose(np.asarray(_pin_e(y, q)), 0.5 * KP * rest**2, rtol=1e-12)
    assert np.all(np.isfinite(np.asarray(_pin_g(y, q))))
    assert np.all(np.isfinite(np.asarray(_pin_h(y, q))))


def test_pin_rest_length_central_differences():
    p, _, _, x = _pins(9, b=1)
    p = {**p, "rest": jnp.asarray([0.7])}
    f = lambda y: float(_pin_e(y[None], p)[0])
    grad = lambda y: np.asarray(_pin_g(y[None], p)[0]).ravel()
    g, H = grad(x[0]), np.asarray(_pin_h(x[:1], p)[0]).reshape(18, 18)
    errs = [o.central_difference_gradient(f, x[0], h).ravel() for h in FD_STEPS]
    assert o.best_relative_error(g, errs) < 1e-8
    hs = [o.central_difference_hessian(grad, x[0], h) for h in FD_STEPS]
    assert o.best_relative_error(H, hs) < 1e-8


def test_pin_matches_thesis_formulas():
    p, w0, w1, x = _pins(1)
    E, g, H = (np.asarray(f(x, p)) for f in (_energy, _grad, _hess))
    for i in range(len(x)):
        p0, p1 = w0[i] @ x[i, :3], w1[i] @ x[i, 3:]
        np.testing.assert_allclose(E[i], 0.5 * KP * np.sum((p1 - p0) ** 2), rtol=1e-13)
        # thesis: force on x0i is w0i kp (p1 - p0); the gradient is minus the force
        expect = np.concatenate([-KP * w0[i][:, None] * (p1 - p0), KP * w1[i][:, None] * (p1 - p0)])
        np.testing.assert_allclose(g[i], expect, rtol=1e-12, atol=1e-13)
        w = np.concatenate([w0[i], -w1[i]])
        np.testing.assert_allclose(g[i].ravel(), o.spring_gradient(x[i], w, 0, KP), atol=1e-12)
        np.testing.assert_allclose(
            H[i].reshape(18, 18), o.spring_hessian(x[i], w, 0, KP), atol=1e-12
        )


def test_drag_spring_matches_oracle_and_residual():
    r = np.random.default_rng(2)
    b = 4
    w = r.dirichlet(np.ones(3), size=b)
    w[0] = (1.0, 0.0, 0.0)  # a node drag
    p = {"w": jnp.asarray(w), "target": jnp.asarray(r.normal(size=(b, 3))), "k": jnp.full(b, 7.0)}
    x = r.normal(size=(b, 3, 3))
    E, g, H = (np.asarray(f(x, p)) for f in (_energy, _grad, _hess))
    res = np.asarray(jax.vmap(spring.residual)(x, p))
    for i in range(b):
        t = np.asarray(p["target"][i])
        np.testing.assert_allclose(E[i], o.spring_energy(x[i], w[i], t, 7.0), rtol=1e-13)
        np.testing.assert_allclose(g[i].ravel(), o.spring_gradient(x[i], w[i], t, 7.0), atol=1e-12)
        np.testing.assert_allclose(
            H[i].reshape(9, 9), o.spring_hessian(x[i], w[i], t, 7.0), atol=1e-12
        )
    np.testing.assert_allclose((res * res).sum(1), E, rtol=1e-12)


def test_central_differences():
    p, _, _, x = _pins(3, b=1)
    f = lambda y: float(_energy(y[None], p)[0])
    grad = lambda y: np.asarray(_grad(y[None], p)[0]).ravel()
    g, H = grad(x[0]), np.asarray(_hess(x[:1], p)[0]).reshape(18, 18)
    assert (
        o.best_relative_error(
            g, [o.central_difference_gradient(f, x[0], h).ravel() for h in FD_STEPS]
        )
        < 1e-8
    )
    assert (
        o.best_relative_error(H, [o.central_difference_hessian(grad, x[0], h) for h in FD_STEPS])
        < 1e-8
    )
    np.testing.assert_allclose(H, H.T, atol=1e-12)


def test_zero_energy_when_pinned_points_coincide():
    p, w0, w1, x = _pins(4)
    # move the second triangle so that p1 lands on p0
    x[:, 3:] += (np.einsum("bi,bij->bj", w0, x[:, :3]) - np.einsum("bi,bij->bj", w1, x[:, 3:]))[
        :, None
    ]
    assert np.abs(np.asarray(_energy(x, p))).max() < 1e-26
    assert np.abs(np.asarray(_grad(x, p))).max() < 1e-11


def test_rigid_motion_invariance(rng):
    p, _, _, x = _pins(5)
    R = o.random_rotation(rng)
    xm = x @ R.T + rng.normal(size=3)
    np.testing.assert_allclose(np.asarray(_energy(xm, p)), np.asarray(_energy(x, p)), rtol=1e-11)
    # a drag is invariant when its target moves along
    q = {"w": jnp.ones((1, 1)), "target": jnp.asarray([[0.3, -1.0, 2.0]]), "k": jnp.ones(1)}
    y = np.array([[[1.0, 2.0, 3.0]]])
    t = rng.normal(size=3)
    qm = {**q, "target": jnp.asarray(np.asarray(q["target"]) @ R.T + t)}
    np.testing.assert_allclose(
        float(_energy(y @ R.T + t, qm)[0]), float(_energy(y, q)[0]), rtol=1e-12
    )


def test_finite_when_springs_overlap_nodes():
    # both ends on the same nodes (the thesis' "summed" case) stays finite and exact
    p, w0, w1, x = _pins(6, b=1)
    x[0, 3:] = x[0, :3]
    g = np.asarray(_grad(x, p)).ravel()
    assert np.all(np.isfinite(g))
    w = np.concatenate([w0[0], -w1[0]])
    np.testing.assert_allclose(g, o.spring_gradient(x[0], w, 0, KP), atol=1e-12)


def _normal(t):
    c = np.cross(t[1] - t[0], t[2] - t[0])
    return c / np.linalg.norm(c)


def test_pin_offset_holds_the_corner_over_the_other_layer_on_its_side():
    # the closing's layer order (Model.close_free_first): energy kp/2 |d - offset·n_b|²
    p, w0, w1, x = _pins(10, b=6)
    off = np.array([0.3, -0.3, 0.05, -0.05, 1.0, -1.0])
    q = {**p, "offset": jnp.asarray(off)}
    E = np.asarray(_pin_e(x, q))
    res = np.asarray(jax.vmap(pin.residual)(x, q))
    for i in range(len(x)):
        d = w0[i] @ x[i, :3] - w1[i] @ x[i, 3:]
        e = d - off[i] * _normal(x[i, 3:])
        np.testing.assert_allclose(E[i], 0.5 * KP * e @ e, rtol=1e-12)
    np.testing.assert_allclose((res * res).sum(1), E, rtol=1e-12)
    # at rest where the a-corner stands offset high over the b-triangle, on its sign's
    # side: no force, and the other side is not a rest (an order, not a distance)
    y = x.copy()
    for i in range(len(y)):
        p1 = w1[i] @ y[i, 3:]
        shift = p1 + off[i] * _normal(y[i, 3:]) - w0[i] @ y[i, :3]
        y[i, :3] += shift  # weights sum to 1: moves the a-corner by shift
    assert np.abs(np.asarray(_pin_e(y, q))).max() < 1e-20
    assert np.abs(np.asarray(_pin_g(y, q))).max() < 1e-9
    flipped = {**q, "offset": -q["offset"]}
    np.testing.assert_allclose(np.asarray(_pin_e(y, flipped)), 2 * KP * off**2, rtol=1e-9)
    # rigid motions (the normal turns with the triangle)
    R = o.random_rotation(np.random.default_rng(2))
    np.testing.assert_allclose(np.asarray(_pin_e(x @ R.T + 0.3, q)), E, rtol=1e-10)
    H = np.asarray(_pin_h(x, q)).reshape(-1, 18, 18)
    np.testing.assert_allclose(H, np.swapaxes(H, 1, 2), atol=1e-10 * np.abs(H).max())


def test_pin_offset_central_differences_and_no_nan_when_unused_on_a_flat_triangle():
    p, _, _, x = _pins(11, b=1)
    for rest, off in ((0.0, 0.2), (0.4, -0.1)):
        q = {**p, "rest": jnp.asarray([rest]), "offset": jnp.asarray([off])}
        f = lambda y, q=q: float(_pin_e(y[None], q)[0])
        grad = lambda y, q=q: np.asarray(_pin_g(y[None], q)[0]).ravel()
        g, H = grad(x[0]), np.asarray(_pin_h(x[:1], q)[0]).reshape(18, 18)
        errs = [o.central_difference_gradient(f, x[0], h).ravel() for h in FD_STEPS]
        assert o.best_relative_error(g, errs) < 1e-8
        hs = [o.central_difference_hessian(grad, x[0], h) for h in FD_STEPS]
        assert o.best_relative_error(H, hs) < 1e-7
    # offset 0 with the b-triangle degenerate (collapsed): the thesis' pin, finite
    y = x.copy()
    y[0, 4] = y[0, 5] = y[0, 3]
    for f in (_pin_e, _pin_g, _pin_h):
        assert np.all(np.isfinite(np.asarray(f(y, p))))
    np.testing.assert_array_equal(np.asarray(_pin_e(y, p)), np.asarray(_energy(y, p)))
