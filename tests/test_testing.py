"""shelljax.testing: the checks pass on correct derivatives and catch wrong ones."""

import jax
import jax.numpy as jnp
import numpy as np

import shelljax as sj
from shelljax.elements import hinge, membrane
from shelljax.testing import check_gradient, check_hessian, check_scene


def _triangle(seed=0):
    rng = np.random.default_rng(seed)
    rest = np.array([[0.0, 0.0], [1.0, 0.1], [0.2, 0.9]])
    p = membrane.prepare(jnp.asarray(rest), 0.5, 7.5)
    x = np.column_stack([rest, np.zeros(3)]) + 0.1 * rng.normal(size=(3, 3))
    return x, p


def test_correct_gradient_and_hessian_pass():
    x, p = _triangle()
    rg = check_gradient(membrane.energy, x, p)
    rh = check_hessian(membrane.energy, x, p, steps=(1e-4, 1e-5, 1e-6))
    assert rg.ok(1e-7) and rh.ok(1e-6), (str(rg), str(rh))
    assert set(rg.errors) == {1e-3, 1e-4, 1e-5, 1e-6, 1e-7}
    xh = np.array([[0, 0, 0], [1, 0, 0], [0.4, 0.8, 0.1], [0.6, -0.7, 0.2]], float)
    ph = {"weight": 0.3, "rest_angle": 0.1}
    assert check_gradient(hinge.energy, xh, ph).ok(1e-7)
    assert check_hessian(hinge.energy, xh, ph, steps=(1e-4, 1e-5)).ok(1e-6)


def test_wrong_hand_written_derivatives_are_caught():
    x, p = _triangle(1)
    g = jax.grad(membrane.energy)

    def wrong_grad(x, p):  # a typo-sized error in one component
        return g(x, p).at[1, 2].multiply(1.01)

    rep = check_gradient(membrane.energy, x, p, grad_fn=wrong_grad)
    assert not rep.ok(1e-6)
    assert rep.best_error > 1e-5
    hs = jax.hessian(membrane.energy)
    rep = check_hessian(membrane.energy, x, p, hess_fn=lambda x, p: 0.98 * hs(x, p))
    assert not rep.ok(1e-6)


def test_wrong_autodiff_rule_is_caught():
    @jax.custom_jvp
    def energy(x, p):
        return p * jnp.sum(x**3)

    @energy.defjvp
    def _jvp(primals, tangents):
        x, p = primals
        dx, _ = tangents
        return energy(x, p), jnp.sum(3.0 * p * x**2 * dx) * 1.05  # wrong by 5 %

    rep = check_gradient(energy, np.ones((2, 3)) * 0.7, 2.0)
    assert not rep.ok(1e-3)
    assert "best" in str(rep)


def test_check_scene_reports_every_set_and_the_scene():
    sc = sj.Scene.rectangle(width=1.0, height=1.0, nx=2, ny=2).drag(8, (1.0, 1.0, 0.2))
    sc = sc.force([4], (0.0, 0.0, 0.1))
    x = sc.initial_state(0.3) + 0.01 * np.random.default_rng(0).normal(size=(9, 3))
    reps = check_scene(sc, x, steps=(1e-4, 1e-5, 1e-6))
    assert set(reps) == {
        "membrane gradient",
        "membrane hessian",
        "hinge gradient",
        "hinge hessian",
        "drag gradient",
        "drag hessian",
        "load gradient",
        "scene gradient",
        "scene hessian",
    }
    bad = [str(r) for r in reps.values() if not r.ok(1e-6)]
    assert not bad, bad
