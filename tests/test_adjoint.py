"""Implicit differentiation through the equilibrium (shelljax.adjoint) against
central finite differences of the full Newton solve."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import counted_crossings

import shelljax as sj
from shelljax.adjoint import EquilibriumError, equilibrium

GTOL = 1e-10
OPTS = {"gtol": GTOL, "hessian": "exact"}  # exact Newton: fewest kernels to compile


def _scene():
    """1x1 sheet, two bottom rows clamped, a pin, a drag, a load, gravity and a crease:
    every kind of design parameter acts on it."""
    sc = sj.Scene.rectangle(width=1.0, height=1.0, nx=4, ny=4)
    sc = sc.fix(np.arange(10))
    sc = sc.add_pin(sj.Handle((0.3, 0.8), 0.2, 0.06), sj.Handle((0.7, 0.8), 0.5, 0.06))
    sc = sc.drag(22, (0.5, 0.9, 0.25)).force([24], (0.0, 0.1, 0.08)).with_gravity()
    sc = sc.crease((11, 17), rest_angle=0.3, stiffness=2.0)
    return sc.with_material(kb=0.01, density=0.05)


SCENE = _scene()
FREE = ~SCENE.fixed_mask
W = np.random.default_rng(42).normal(size=(SCENE.sheet.n_nodes, 3))


def loss(p, x0=None):
    x = equilibrium(SCENE, p, x0, **OPTS)
    return jnp.sum(W * x**2) + jnp.sum(x[20:, 2]) ** 3


def _fd(f, p, key, d, h, x0=None):
    """Richardson-extrapolated central difference of f along d in p[key] (O(h⁴)).

    The perturbed solves start from x0 (the unperturbed x*): same equilibrium branch,
    a few Newton steps each."""

    def c(s):
        hi = dict(p, **{key: p[key] + s * d})
        lo = dict(p, **{key: p[key] - s * d})
        return (float(f(hi, x0)) - float(f(lo, x0))) / (2 * s)

    return (4 * c(h / 2) - c(h)) / 3


KEYS = [
    "rest",
    "lam",
    "mu",
    "kb",
    "kp",
    "kd",
    "density",
    "g",
    "hinge_stiffness",
    "rest_angle",
    "drag_targets",
    "pin_centers",
    "pin_angles",
    "forces",
]


@pytest.fixture(scope="module")
def grads():
    P = {k: np.asarray(v, float) for k, v in SCENE.default_params().items()}
    return P, jax.grad(loss)(P), np.asarray(equilibrium(SCENE, P, **OPTS))


@pytest.mark.parametrize("seed", [0, 1])
def test_gradient_matches_finite_differences_for_every_parameter(grads, seed):
    P, G, xs = grads
    rng = np.random.default_rng(seed)
    bad = {}
    for k in KEYS:
        d = rng.normal(size=np.shape(P[k]))
        if k == "rest":  # moving clamped nodes' rest positions is allowed but keep it mild
            d *= 0.1
        scale = max(float(np.abs(P[k]).max()), 1e-2)
        # 1e-4: the contact barrier (on by default: 2 point–triangle and 5 edge–edge
        # pairs in its band here) is C² at d̂, and steps of 1e-3 cross a pair's entry
        # there, which spoils Richardson's O(h⁴) (rest: 3e-3 off; 1e-8 at 1e-4)
        h = 1e-4 * scale / max(float(np.abs(d).max()), 1e-12)
        fd = _fd(loss, P, k, d, h, xs)
        an = float(np.sum(np.asarray(G[k]) * d))
        # relative, but to 1e-10 absolute for the tiniest: lam's (λ = 0.5 beside
        # μ = 750) is ~3e-6, and the reference itself is off by ~5e-11 there: each
        # perturbed solve stops at |g| <= GTOL, which leaves ~1.5e-10 in dx/dλ (solved to
        # round-off instead, the reference agrees with the implicit dx/dλ to 2e-12 and the
        # loss's derivative to 1e-11 absolute: the round-off of a difference of losses
        # ~1.5 over steps ~1e-4; RESULTS, 2026-12-25 (fourth))
        err = abs(an - fd) / max(abs(fd), 1e-5)
        if err > 1e-5:
            bad[k] = (an, fd, err)
    assert not bad, bad


def test_loss_on_few_nodes_and_jit_and_vjp(grads):
    xs = grads[2]
    P = {
        "kb": jnp.asarray(0.01),
        "drag_targets": jnp.asarray(SCENE.default_params()["drag_targets"]),
    }
    tip = [22, 24]

    def few(p, x0=None):
        return jnp.sum(equilibrium(SCENE, p, x0, **OPTS)[tip, 2])

    g_eager = jax.grad(few)(P)
    g_jit = jax.jit(jax.grad(few))(P)
    for k in P:
        np.testing.assert_allclose(g_jit[k], g_eager[k], rtol=1e-9, atol=1e-14)
    d = np.array([[0.3, -0.2, 0.5]])
    fd = _fd(few, {k: np.asarray(v) for k, v in P.items()}, "drag_targets", d, 1e-3, xs)
    an = float(np.sum(np.asarray(g_eager["drag_targets"]) * d))
    assert abs(an - fd) <= 1e-5 * abs(fd)
    # vjp of the full x* and jacrev on a scalar parameter agree
    x, vjp = jax.vjp(lambda p: equilibrium(SCENE, p, **OPTS), P)
    ct = np.zeros(x.shape)
    ct[tip, 2] = 1.0
    np.testing.assert_allclose(vjp(jnp.asarray(ct))[0]["kb"], g_eager["kb"], rtol=1e-10)
    J = jax.jacrev(lambda kb: equilibrium(SCENE, {"kb": kb}, **OPTS)[tip, 2])(P["kb"])
    np.testing.assert_allclose(J.sum(), g_eager["kb"], rtol=1e-8)
    # fixed nodes do not move and have no sensitivity
    np.testing.assert_allclose(np.asarray(x)[~FREE][:, 2], 0.0, atol=0)


def test_non_converged_solve_raises():
    with pytest.raises(EquilibriumError, match="did not converge"):
        jax.grad(lambda kb: equilibrium(SCENE, {"kb": kb}, hessian="exact", max_iter=2)[22, 2])(
            0.01
        )
    with pytest.raises(Exception, match="EquilibriumError"):
        jax.jit(lambda kb: equilibrium(SCENE, {"kb": kb}, hessian="exact", max_iter=2)[22, 2])(0.01)


def test_bad_parameters_are_refused():
    with pytest.raises(KeyError, match="unknown design parameters"):
        equilibrium(SCENE, {"stiffness": 1.0})
    with pytest.raises(ValueError, match="shape"):
        equilibrium(SCENE, {"rest": np.zeros((3, 2))})
    with pytest.raises(EquilibriumError, match="NaN"):
        equilibrium(SCENE, {"kb": np.nan})


def test_free_sheet_rigid_invariant_loss():
    """An unanchored pinned sheet: x* is defined up to rigid motion; a rigid-invariant
    loss (a distance) still gets the right gradient."""
    # SCENE's sheet and pin without anchors: same Hessian pattern, so no new kernels
    sc = sj.Scene(SCENE.sheet, SCENE.material, pins=SCENE.pins)

    def dist(p, x0=None):
        x = equilibrium(sc, p, x0, **OPTS)
        return jnp.sum((x[23] - x[1]) ** 2) + jnp.sum((x[20] - x[4]) ** 2)

    P = {"kb": np.float64(0.01), "pin_centers": sc.default_params()["pin_centers"]}
    G = jax.grad(dist)(P)
    xs = np.asarray(equilibrium(sc, P, **OPTS))
    d = np.random.default_rng(3).normal(size=P["pin_centers"].shape)
    # 1e-5: its pin's layers lie in order within the barrier's band since 2026-12-25
    # (fourth), and steps of 1e-3 (1e-4) move a pair across d̂, where the barrier is only
    # C²: the difference is then -0.0283 (0.05669) against 0.05663
    fd = _fd(dist, P, "pin_centers", d, 1e-5, xs)
    assert abs(float(np.sum(G["pin_centers"] * d)) - fd) <= 1e-5 * abs(fd)
    fd = _fd(dist, P, "kb", 1.0, 1e-5, xs)
    assert abs(float(G["kb"]) - fd) <= 1e-5 * abs(fd)


def test_singular_hessian_in_a_non_rigid_direction_raises():
    """No bending stiffness, flat and unstressed: the free row can move out of plane at
    no cost (a mechanism, not a rigid motion), so dx*/dθ is undefined."""
    sc = sj.Scene.rectangle(width=1.0, height=1.0, nx=2, ny=2).with_material(kb=0.0)
    sc = sc.fix([0, 1, 2, 3, 4, 5])
    x0 = sc.initial_state(0.0)
    with pytest.raises(EquilibriumError, match="singular in a non-rigid direction"):
        jax.grad(lambda mu: equilibrium(sc, {"mu": mu}, x0, hessian="exact")[7, 2])(750.0)


@pytest.mark.filterwarnings("ignore::shelljax.adjoint.GradientAccuracyWarning")
@pytest.mark.parametrize("max_iter", [1, 5, 10])
def test_max_iter_bounds_every_forward_iteration(max_iter):
    from shelljax.adjoint import last_result

    equilibrium(SCENE, {"kb": 0.011}, hessian="gauss-newton", max_iter=max_iter, throw=False)
    assert last_result(SCENE).iterations <= max_iter


def test_a_loose_forward_tolerance_warns_that_the_gradient_is_inaccurate():
    from shelljax.adjoint import GradientAccuracyWarning

    with pytest.warns(GradientAccuracyWarning, match="residual"):
        jax.grad(lambda kb: equilibrium(SCENE, {"kb": kb}, gtol=1e-1)[22, 2])(0.01)


def test_a_loss_that_moves_with_a_free_rigid_motion_is_refused():
    sc = sj.Scene(SCENE.sheet, SCENE.material, pins=SCENE.pins)  # nothing anchors it
    with pytest.raises(EquilibriumError, match="free rigid motion"):
        jax.grad(lambda kb: equilibrium(sc, {"kb": kb}, **OPTS)[5, 2])(0.01)


def test_a_pendulum_under_gravity_is_not_a_free_rigid_motion():
    """A strip hanging from one clamped line: gravity holds it (its swing has stiffness),
    so the backward pass keeps that direction and matches finite differences."""
    sc = sj.Scene.rectangle(width=1.0, height=0.4, nx=4, ny=2).with_gravity()
    sc = sc.with_material(kb=0.01, density=0.05)
    line = np.flatnonzero(sc.sheet.vertices[:, 0] < 1e-9)
    sc = sc.fix(line)
    v = sc.sheet.vertices
    x0 = np.column_stack([0.02 * v[:, 0], v[:, 1], -v[:, 0]])  # hanging, nearly
    tip = int(np.argmax(v[:, 0]))
    from shelljax.adjoint import _rigid_null_space

    m = sc.compile()
    xs = np.asarray(equilibrium(sc, x0=x0, **OPTS))
    assert _rigid_null_space(m, m.assembler, xs).shape[1] == 0

    def f(gx):
        g = jnp.stack([gx, 0.0, -9.81])
        return equilibrium(sc, {"g": g}, x0, **OPTS)[tip, 0]

    d = float(jax.grad(f)(0.5))
    h = 1e-3
    fd = float((f(0.5 + h) - f(0.5 - h)) / (2 * h))
    assert d > 0 and abs(d - fd) <= 1e-4 * abs(fd)


def test_equilibrium_from_the_flat_sheet_closes_pins_as_solve_does():
    """From the default start equilibrium closes the pins in stages as solve does: the
    same round tube (a plain Newton solve from flat lands elsewhere, E ~0.40), with
    self-contact too (contact-free closing, then contact), equal to solve's to 1e-8."""
    from shelljax.demos import tube
    from shelljax.settle import rigid_modes

    s, opts = tube()
    for scene in (s, s.with_self_contact()):
        # tight: the tube's softest mode (~2e-5 of the Hessian's scale) turns a residual
        # of 1e-10 into ~3e-8 in x
        r = sj.solve(scene, gtol=1e-11, rtol=0.0, **opts)
        eq = np.asarray(sj.equilibrium(scene, gtol=1e-11, **opts))
        assert r.converged and r.stable and counted_crossings(scene, r.x) == 0
        # the same shape: the difference less its free rigid motion (the tube holds
        # nothing; with contact the two solves drift apart by a 3e-8 rigid motion)
        d = (eq - r.x).ravel()
        R = rigid_modes(r.x)
        assert np.abs(d - R @ (R.T @ d)).max() < 1e-8
        from shelljax.adjoint import last_result

        assert last_result(scene).iterations >= r.iterations - 2  # the closing's counted
    assert sj.energy(s, np.asarray(sj.equilibrium(s, **opts))) < 0.15  # (0.1465)
