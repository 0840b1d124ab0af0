"""Moment loads: the rotation they measure, its branch, derivatives, and the roll-up of a
strip into a full circle by an end moment (exact clamp)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import shelljax as sj
from shelljax.elements import moment
from shelljax.errors import SceneError


def _rot(axis, t):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(t) * K + (1 - np.cos(t)) * K @ K


def _element(rng, ref=0.0):
    rest = np.array([[0.0, 0.0, 0.0], [1.0, 0.1, 0.0], [0.2, 0.9, 0.0]]) + 0.1 * rng.normal(
        size=(3, 3)
    )
    axis = np.array([0.1, -1.0, 0.05])
    axis /= np.linalg.norm(axis)
    return rest, axis, moment.prepare(jnp.asarray(rest), jnp.asarray(axis), 0.7, ref)


def test_angle_is_the_rotation_about_the_axis_and_ignores_twist():
    rng = np.random.default_rng(0)
    rest, axis, p = _element(rng)
    assert float(moment.angle(jnp.asarray(rest), p)) == pytest.approx(0.0, abs=1e-12)
    c = rest.mean(0)
    for t in (0.3, 1.5, 3.0, -2.5):
        x = (rest - c) @ _rot(axis, t).T + c + [0.2, -0.1, 0.4]
        assert float(moment.angle(jnp.asarray(x), p)) == pytest.approx(t, abs=1e-12)
    # a twist about the triangle's cross fibre (here turned half over) changes nothing
    E = rest[1:] - rest[0]
    fibre = np.asarray(p["ab"]) @ E
    cross = np.cross(np.cross(E[0], E[1]), fibre)
    x = (rest - c) @ _rot(cross, np.pi * 0.999).T + c
    assert float(moment.angle(jnp.asarray(x), p)) == pytest.approx(0.0, abs=1e-9)


def test_reference_picks_the_branch():
    rng = np.random.default_rng(1)
    rest, axis, _ = _element(rng)
    c = rest.mean(0)
    x = jnp.asarray((rest - c) @ _rot(axis, 2 * np.pi - 0.2).T + c)  # 0.2 short of a turn
    for ref, want in ((0.0, -0.2), (5.0, 2 * np.pi - 0.2), (4 * np.pi, 4 * np.pi - 0.2)):
        p = moment.prepare(jnp.asarray(rest), jnp.asarray(axis), 0.7, ref)
        assert float(moment.angle(x, p)) == pytest.approx(want, abs=1e-12)


def test_gradient_and_hessian_match_finite_differences():
    rng = np.random.default_rng(2)
    rest, axis, p = _element(rng, ref=1.0)
    x = rest @ _rot(axis, 1.2).T + 0.05 * rng.normal(size=(3, 3))
    f = jax.jit(lambda y: moment.energy(y, p))
    g = np.asarray(jax.grad(f)(jnp.asarray(x)))
    H = np.asarray(jax.hessian(f)(jnp.asarray(x))).reshape(9, 9)
    np.testing.assert_allclose(H, H.T, atol=1e-12)
    d = rng.normal(size=(3, 3))
    for eps in (1e-4, 1e-5, 1e-6):
        fd = (f(jnp.asarray(x + eps * d)) - f(jnp.asarray(x - eps * d))) / (2 * eps)
        assert float(fd) == pytest.approx(float(np.sum(g * d)), rel=1e-6, abs=1e-10)
    gp = np.asarray(jax.grad(f)(jnp.asarray(x + 1e-6 * d)))
    gm = np.asarray(jax.grad(f)(jnp.asarray(x - 1e-6 * d)))
    np.testing.assert_allclose((gp - gm).ravel() / 2e-6, H @ d.ravel(), rtol=1e-5, atol=1e-8)


def _roll(nx, clamp="edge", bending="midedge"):
    L, W = 1.0, 0.1
    s = sj.Scene.strip(L, W, nx, 2, clamp=clamp).with_bending(bending).with_material(lam=0.0)
    # contact-free: the full circle's end comes back onto the clamp, which self-contact
    # (on by default) would hold d̂ away from the exact circle
    s = s.without_self_contact()
    v = s.sheet.vertices
    end = np.flatnonzero(np.isclose(v[:, 0], L))
    D = 6 * s.material.kb  # the mid-edge rigidity (elements.midedge.rigidity, nu = 0)
    s = s.moment(end, (0, -1, 0), 2 * np.pi * D * W / L)  # curvature 2π/L: a full turn
    res, stages = s.compile().ramp_moments(steps=8, check=False)
    assert res.status.converged and len(stages) == 8
    P = res.x[v[:, 0] >= 0][:, [0, 2]]  # the free strip in its bending plane
    A = np.column_stack([2 * P, np.ones(len(P))])
    c = np.linalg.lstsq(A, (P**2).sum(1), rcond=None)[0]
    radius = np.sqrt(c[2] + c[0] ** 2 + c[1] ** 2)
    spread = np.linalg.norm(P - c[:2], axis=1).std() / radius
    gap = np.linalg.norm(res.x[end][:, [0, 2]], axis=1).max()  # the end back at the clamp
    return radius * 2 * np.pi / L - 1, spread, gap, np.abs(res.x[:, 1] - v[:, 1]).max()


def test_end_moment_rolls_a_strip_into_a_full_circle():
    err, spread, gap, drift = _roll(20)
    assert abs(err) < 0.01  # radius L/2π within 1 % at 20 cells
    assert spread < 1e-5 and drift < 1e-6  # a circle, in its plane
    # the end comes back to the clamp point, up to the sagitta h²κ/8 of the polygon
    h = 1.0 / 19.5
    assert gap < 0.2 * h and gap == pytest.approx(h**2 * 2 * np.pi / 8, rel=0.1)


def test_scene_moment_checks_and_strip_clamps():
    s = sj.Scene.strip(1.0, 0.2, 4, 2)
    v = s.sheet.vertices
    assert np.isclose(v[:, 0].min(), -0.5 / 3.5) and np.isclose(v[:, 0].max(), 1.0)
    assert {round(float(v[n, 0]), 9) for n, _ in s.fixed} == {
        round(-0.5 / 3.5, 9),
        round(0.5 / 3.5, 9),
    }
    rows = sj.Scene.strip(1.0, 0.2, 4, 2, clamp="rows")
    assert {round(float(rows.sheet.vertices[n, 0]), 9) for n, _ in rows.fixed} == {0.0, 0.25}
    assert not sj.Scene.strip(1.0, 0.2, 4, 2, clamp=None).fixed
    with pytest.raises(SceneError, match="clamp must be"):
        sj.Scene.strip(1.0, 0.2, 4, 2, clamp="tight")
    end = np.flatnonzero(np.isclose(v[:, 0], 1.0))
    with pytest.raises(SceneError, match="join no boundary edge"):
        s.moment([end[0], 7], (0, 1, 0), 1.0)
    with pytest.raises(SceneError, match="must not be zero"):
        s.moment(end, (0, 0, 0), 1.0)
    with pytest.raises(SceneError, match="normal to the sheet"):
        s.moment(end, (0, 0, 2), 1.0)
    with pytest.raises(SceneError, match="magnitude must be finite"):
        s.moment(end, (0, 1, 0), np.inf)
    m = s.moment(end, (0, 3, 0), 1.5)
    assert m.moments[0].axis == (0.0, 1.0, 0.0) and m.moments[0].magnitude == 1.5
    # the moment is a design parameter, and a scene without one ramps as a plain solve
    assert m.default_params()["moment_magnitudes"].tolist() == [1.5]
    res, stages = s.compile().ramp_moments(steps=3)
    assert len(stages) == 1 and res.converged


def test_moments_round_trip_through_scene_files(tmp_path):
    s = sj.Scene.strip(1.0, 0.2, 4, 2)
    end = np.flatnonzero(np.isclose(s.sheet.vertices[:, 0], 1.0))
    m = s.moment(end, (0, -1, 0), 0.01)
    back = sj.load(sj.save(m, tmp_path / "m.json"))
    assert back.moments == m.moments
    x = m.initial_state() + 0.01
    assert sj.energy(back, x) == sj.energy(m, x)
    d = sj.io.to_dict(m)
    assert d["version"] == 2
    d["moments"][0]["nodes"] = [0, 6]  # joined by an interior diagonal, no boundary edge
    with pytest.raises(sj.SceneFileError, match=r"moments\[0\]: "):
        sj.io.from_dict(d)
