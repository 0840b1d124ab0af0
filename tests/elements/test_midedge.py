"""Mid-edge (discrete shape operator) bending: oracle-free checks.

Finite differences at several step sizes, rigid-motion invariance, zero energy and
gradient at rest, symmetric Hessians, finiteness near folded and collapsed
configurations, and the continuum plate ratios (cylinder 1, sphere 2(1+ν), saddle
2(1-ν)) on every mesh pattern and orientation.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import FD_STEPS

import shelljax as sj
from shelljax.elements import midedge

_PAD = 160  # every batch is padded to this size so that each kernel compiles once
_jit_energy = jax.jit(jax.vmap(midedge.energy))
_jit_grad = jax.jit(jax.vmap(jax.grad(midedge.energy)))
_jit_hess = jax.jit(jax.vmap(jax.hessian(midedge.energy)))


def _padded(f):
    def run(xl, params):
        m = len(xl)
        assert m <= _PAD
        pad = lambda a: jnp.concatenate([a, jnp.repeat(a[:1], _PAD - m, axis=0)])
        return f(pad(jnp.asarray(xl)), jax.tree_util.tree_map(pad, params))[:m]

    return run


_energy, _grad, _hess = (_padded(f) for f in (_jit_energy, _jit_grad, _jit_hess))


def _set(pattern="alternating", nx=4, ny=4, nu_lam=0.0, **kw):
    scene = sj.Scene.rectangle(1.0, 1.0, nx, ny, pattern).with_bending("midedge")
    if nu_lam:
        scene = scene.with_material(lam=nu_lam, mu=1.0)
    for k, v in kw.items():
        scene = getattr(scene, k)(*v)
    (es,) = [e for e in scene.element_sets() if e.name == "midedge"]
    return scene, es


def _bent(sheet, rng, amp=0.3):
    """A smooth, moderately large, non-isometric bend plus noise: (n, 3)."""
    v = sheet.vertices
    z = amp * np.sin(2.0 * v[:, 0] + 0.5) * np.cos(1.5 * v[:, 1]) + 0.02 * rng.normal(size=len(v))
    x = np.column_stack([v, z])
    x[:, :2] += 0.01 * rng.normal(size=(len(v), 2))
    return x


def _local(x, es):
    return jnp.asarray(x)[es.idx]


def test_stencil_is_the_triangle_and_its_three_opposite_vertices():
    scene, es = _set("regular", 3, 3)
    sheet = scene.sheet
    idx, has, hid = midedge.stencil(sheet)
    np.testing.assert_array_equal(idx[:, :3], sheet.triangles)
    for f in range(sheet.n_triangles):
        for i in range(3):
            a, b = sheet.triangles[f, (i + 1) % 3], sheet.triangles[f, (i + 2) % 3]
            others = [
                t
                for t in range(sheet.n_triangles)
                if t != f and a in sheet.triangles[t] and b in sheet.triangles[t]
            ]
            assert has[f, i] == float(bool(others))
            if others:
                (t,) = others
                q = set(sheet.triangles[t]) - {a, b}
                assert {idx[f, 3 + i]} == q
                assert set(sheet.hinges[hid[f, i], :2]) == {a, b}
            else:
                assert idx[f, 3 + i] == sheet.triangles[f, i] and hid[f, i] == -1


def test_rest_state_has_zero_energy_and_gradient(rng):
    scene, es = _set()
    flat = np.column_stack([scene.sheet.vertices, np.zeros(scene.sheet.n_nodes)])
    R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    for x in (flat, flat @ R.T + rng.normal(size=3)):
        xl = _local(x, es)
        assert np.abs(np.asarray(_energy(xl, es.params))).max() < 1e-20
        assert np.abs(np.asarray(_grad(xl, es.params))).max() < 1e-12


@pytest.mark.parametrize("pattern", ["alternating", "equilateral"])
def test_gradient_and_hessian_match_finite_differences(pattern, rng):
    scene, es = _set(pattern, 3, 3)
    x = _bent(scene.sheet, rng)
    xl = np.asarray(_local(x, es))
    g = np.asarray(_grad(jnp.asarray(xl), es.params))
    H = np.asarray(_hess(jnp.asarray(xl), es.params)).reshape(len(xl), 18, 18)
    d = rng.normal(size=xl.shape)
    best_g, best_h = np.inf, np.inf
    errs = []
    for h in FD_STEPS:
        ep = np.asarray(_energy(jnp.asarray(xl + h * d), es.params))
        em = np.asarray(_energy(jnp.asarray(xl - h * d), es.params))
        fd = (ep - em) / (2 * h)
        an = np.einsum("eij,eij->e", g, d)
        err = np.abs(fd - an).max() / np.abs(an).max()
        errs.append(err)
        best_g = min(best_g, err)
        gp = np.asarray(_grad(jnp.asarray(xl + h * d), es.params))
        gm = np.asarray(_grad(jnp.asarray(xl - h * d), es.params))
        fdh = ((gp - gm) / (2 * h)).reshape(len(xl), 18)
        anh = np.einsum("eij,ej->ei", H, d.reshape(len(xl), 18))
        best_h = min(best_h, np.abs(fdh - anh).max() / np.abs(anh).max())
    assert best_g < 1e-7, errs
    assert best_h < 1e-6
    # second-order convergence while truncation dominates (first two steps)
    assert errs[1] < 0.05 * errs[0]


def test_hessian_is_symmetric_and_energy_rigid_motion_invariant(rng):
    scene, es = _set("equilateral", 3, 3)
    x = _bent(scene.sheet, rng, amp=0.6)
    R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    R *= np.sign(np.linalg.det(R))  # proper rotation
    y = x @ R.T + rng.normal(size=3)
    e1, e2 = (np.asarray(_energy(_local(z, es), es.params)) for z in (x, y))
    np.testing.assert_allclose(e2, e1, rtol=1e-10, atol=1e-14)
    g1, g2 = (np.asarray(_grad(_local(z, es), es.params)) for z in (x, y))
    np.testing.assert_allclose(g2, g1 @ R.T, atol=1e-10 * np.abs(g1).max())
    H = np.asarray(_hess(_local(x, es), es.params)).reshape(-1, 18, 18)
    np.testing.assert_allclose(H, H.transpose(0, 2, 1), atol=1e-10 * np.abs(H).max())
    # the energy is a sum of squares: never negative
    assert np.all(e1 >= 0)


@pytest.mark.parametrize("pattern", ["regular", "alternating", "equilateral"])
@pytest.mark.parametrize("phi", [0.0, 0.4, np.pi / 4])
def test_constant_curvature_energy_matches_the_continuum_plate(pattern, phi):
    """Interior triangles reproduce (D/2)((1-ν)|II|² + ν tr(II)²) for any pattern/orientation."""
    lam, mu = 0.5, 1.0  # ν = 0.2: distinguishes sphere from saddle
    nu = lam / (lam + 2 * mu)
    scene = sj.Scene.rectangle(1.0, 1.0, 4, 5, pattern).with_bending("midedge")
    scene = scene.with_material(lam=lam, mu=mu)
    (es,) = [e for e in scene.element_sets() if e.name == "midedge"]
    D = 6.0 * scene.material.kb
    idx, has, _ = midedge.stencil(scene.sheet)
    inner = has.all(1)
    area = scene.sheet.areas
    v = scene.sheet.vertices - 0.5
    c, s = np.cos(phi), np.sin(phi)
    xr, yr = c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1]
    kappa = 1e-3
    for sign, ratio in ((0.0, 1.0), (1.0, 2 * (1 + nu)), (-1.0, 2 * (1 - nu))):
        x = np.column_stack([scene.sheet.vertices, 0.5 * kappa * (xr**2 + sign * yr**2)])
        E = np.asarray(_energy(_local(x, es), es.params))
        dens = E[inner].sum() / area[inner].sum() / (0.5 * D * kappa**2)
        np.testing.assert_allclose(dens, ratio, rtol=2e-3)


def test_free_edge_condition_and_exact_strip():
    """A boundary triangle recovers any curvature with κ_nn + ν κ_tt = 0 at its free edge,
    enforces that condition otherwise, and a 2-cell strip rolls exactly."""
    rest = np.array([[0.0, 0.0], [1.0, 0.1], [0.3, 0.9], [0.9, 1.0], [-0.4, 0.5], [0.6, -0.7]])
    nu = 0.3
    has = np.array([1.0, 1.0, 0.0])  # edge 2 = (v0, v1) is free
    t = (rest[1] - rest[0]) / np.linalg.norm(rest[1] - rest[0])
    n = np.array([-t[1], t[0]])

    def surface(K, amp=1e-4):
        z = 0.5 * amp * np.einsum("pi,ij,pj->p", rest, K, rest)
        return np.column_stack([rest, z])

    def recovered(K):
        S = np.asarray(midedge.shape_operator(jnp.asarray(surface(K)), jnp.asarray(rest), has, nu))
        return S / 1e-4

    # a curvature satisfying the free-edge condition: K = a tt + b(nt + tn) + c nn, c = -ν a
    a_, b_ = 1.3, -0.4
    K = a_ * np.outer(t, t) + b_ * (np.outer(n, t) + np.outer(t, n)) - nu * a_ * np.outer(n, n)
    S = recovered(K)
    np.testing.assert_allclose(np.abs(S), np.abs(K), rtol=2e-3, atol=2e-3)
    S = recovered(np.array([[1.0, 0.2], [0.2, -0.5]]))
    assert abs(n @ S @ n + nu * (t @ S @ t)) < 1e-9 * np.abs(S).max()

    scene = sj.Scene.rectangle(1.0, 0.2, 6, 2).with_bending("midedge")
    (es,) = [e for e in scene.element_sets() if e.name == "midedge"]
    v = scene.sheet.vertices
    kappa = 1e-3
    x = np.column_stack([v, 0.5 * kappa * v[:, 0] ** 2])
    E = np.asarray(_energy(_local(x, es), es.params))
    # the end columns' free edges are moment-free, so a prescribed roll is compared away
    # from them; every remaining triangle touches a long free edge or sits between two
    cx = v[scene.sheet.triangles].mean(1)[:, 0]
    mid = (cx > 1 / 6) & (cx < 5 / 6)
    D = 6.0 * scene.material.kb
    dens = E[mid].sum() / scene.sheet.areas[mid].sum()
    np.testing.assert_allclose(dens, 0.5 * D * kappa**2, rtol=1e-3)


def test_finite_near_folded_and_collapsed_configurations():
    """Folded flat (θ → ±π), crossing ±π and collapsed triangles stay finite."""
    rest = jnp.array([[0.0, 0.0], [1.0, 0.0], [0.5, 0.8], [1.1, 0.9], [-0.1, 0.8], [0.5, -0.8]])
    p = midedge.prepare(rest, jnp.ones(3), 1.0, 0.3)
    base = np.column_stack([np.asarray(rest), np.zeros(6)])
    xs = []
    for a in (np.pi - 1e-9, np.pi, -np.pi + 1e-9, np.pi - 1e-3):
        x = base.copy()
        # fold q2 (across edge v0-v1, the x axis) about that edge by angle a
        x[5] = [0.5, -0.8 * np.cos(a), -0.8 * np.sin(a)]
        xs.append(x)
    collapsed = base.copy()
    collapsed[2] = 0.5 * (collapsed[0] + collapsed[1])  # central triangle of zero area
    xs.append(collapsed)
    sliver = base.copy()
    sliver[2] = [0.5, 1e-6, 0.0]  # aspect 1e-6
    xs.append(sliver)
    X = jnp.asarray(np.stack(xs))
    P = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (len(xs),) + a.shape), p)
    for f in (_energy, _grad, _hess):
        assert np.all(np.isfinite(np.asarray(f(X, P))))
    # folded flat costs more than a quarter fold
    e = np.asarray(_energy(X, P))
    x90 = base.copy()
    x90[5] = [0.5, 0.0, -0.8]
    assert e[0] > float(midedge.energy(jnp.asarray(x90), p)) > 0


def test_scene_selects_the_model_and_refuses_unknown_ones():
    scene = sj.Scene.rectangle(1.0, 1.0, 3, 3)
    assert scene.bending == "hinge"
    names = [e.name for e in scene.element_sets()]
    assert "hinge" in names and "midedge" not in names
    mid = scene.with_bending("midedge")
    names = [e.name for e in mid.element_sets()]
    assert "midedge" in names and "hinge" not in names
    assert scene.bending == "hinge"  # unchanged
    with pytest.raises(sj.SceneError, match="bending model"):
        scene.with_bending("kirchhoff")


def test_crease_rest_angle_and_design_gradient():
    """A crease's rest angle enters through θ̄; design derivatives through rest are finite."""
    scene = sj.Scene.rectangle(1.0, 1.0, 3, 3).with_bending("midedge")
    edge = tuple(int(v) for v in scene.sheet.hinges[4, :2])
    creased = scene.crease(edge, rest_angle=0.5)
    flat = np.column_stack([scene.sheet.vertices, np.zeros(scene.sheet.n_nodes)])
    assert sj.energy(scene, flat) < 1e-25
    assert sj.energy(creased, flat) > 0.0
    assert np.abs(sj.gradient(creased, flat)).max() > 0.0

    x = jnp.asarray(flat + np.array([0.0, 0.0, 0.1]) * np.sin(3 * flat[:, :1]))

    def total(rest):
        (es,) = [e for e in creased.element_sets({"rest": rest}) if e.name == "midedge"]
        return jnp.sum(jax.vmap(es.energy)(x[es.idx], es.params))

    g = jax.grad(total)(jnp.asarray(scene.sheet.vertices))
    assert np.all(np.isfinite(np.asarray(g))) and np.abs(np.asarray(g)).max() > 0


@pytest.mark.parametrize(
    "pattern",
    [
        "regular",
        "equilateral",
        pytest.param(
            "alternating",
            marks=pytest.mark.xfail(
                strict=True,
                reason="known defect: on the alternating pattern a constant-curvature state "
                "is not in discrete equilibrium (interior forces of order D κ), see docs/accuracy.md",
            ),
        ),
    ],
)
def test_constant_curvature_is_in_equilibrium_at_interior_nodes(pattern):
    """Equilibrium patch test: no interior force at a constant-curvature state."""
    ny = 9 if pattern == "equilateral" else 8
    scene = sj.Scene.rectangle(1.0, 1.0, 8, ny, pattern).with_bending("midedge")
    (es,) = [e for e in scene.element_sets() if e.name == "midedge"]
    v = scene.sheet.vertices
    kappa = 1e-3
    x = np.column_stack([v, 0.5 * kappa * (v[:, 0] - 0.5) ** 2])
    ge = np.asarray(_grad(_local(x, es), es.params))  # (m, 6, 3) per-element gradients
    g = np.zeros((scene.sheet.n_nodes, 3))
    np.add.at(g, es.idx, ge)
    inner = np.all((v > 0.34) & (v < 0.66), axis=1)  # 2 element rings from the boundary
    assert inner.any()
    D = 6.0 * scene.material.kb
    # boundary nodes carry O(Dκ/h) forces; interior ones only the O(κ²) nonlinearity
    assert np.abs(g[inner]).max() < 1e-3 * D * kappa / 8
