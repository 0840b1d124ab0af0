"""Contact barriers: IPC log barrier, ground and point–triangle energies against finite
differences, in every closest-feature case; zero beyond d̂, +inf at contact, no NaN."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import FD_STEPS

from shelljax import contact_geometry as geo
from shelljax.elements import contact
from shelljax.testing import check_gradient, check_hessian

TRI = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.2, 0.9, 0.0]])
DHAT = 0.5
# a point for each closest-feature case, at distance ~0.1-0.3 from TRI (within DHAT)
POINTS = {
    "face": [0.4, 0.3, 0.2],
    "edge01": [0.5, -0.15, 0.1],
    "edge12": [0.75, 0.55, -0.1],
    "edge20": [-0.1, 0.5, 0.15],
    "vertex0": [-0.15, -0.1, 0.1],
    "vertex1": [1.2, -0.1, -0.05],
    "vertex2": [0.2, 1.15, 0.1],
}
P = {"k": jnp.float64(2.0), "dhat": jnp.float64(DHAT)}


def _x(name, rng=None):
    x = np.vstack([POINTS[name], TRI])
    if rng is not None:  # a generic rigid placement: nothing aligned with the axes
        Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        x = x @ Q.T + rng.normal(size=3)
    return x


def _brute_distance(x, n=400):
    """Distance of x[0] to triangle x[1:] by dense barycentric sampling (upper bound)."""
    u, v = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    m = u + v <= 1
    q = x[1] + u[m, None] * (x[2] - x[1]) + v[m, None] * (x[3] - x[1])
    return np.sqrt(((q - x[0]) ** 2).sum(1)).min()


@pytest.mark.parametrize("name", list(POINTS))
def test_point_triangle_distance_and_case(name, rng):
    x = _x(name, rng)
    s, case = contact.point_triangle_distance2(jnp.asarray(x))
    assert contact.CASES[int(case)] == name
    d_ref = _brute_distance(x)
    assert np.sqrt(float(s)) <= d_ref + 1e-12
    assert np.sqrt(float(s)) == pytest.approx(d_ref, abs=5e-3)
    # host (NumPy) and kernel (JAX) versions agree
    s_np, case_np = geo.pt_distance2(x[0], x[1], x[2], x[3])
    assert int(case_np) == int(case) and float(s_np) == pytest.approx(float(s), rel=1e-12)


_E = jax.jit(jax.vmap(contact.point_triangle_energy, (0, None)))
_G = jax.jit(jax.vmap(jax.grad(contact.point_triangle_energy), (0, None)))
_H = jax.jit(jax.vmap(jax.hessian(contact.point_triangle_energy), (0, None)))


def _fd_errors(X, steps):
    """Per case and step: relative errors of JAX gradient and Hessian vs central FD.

    All cases and coordinates in one batched call per step (one compile in all).
    """
    c, k = len(X), X[0].size
    g = np.asarray(_G(X, P)).reshape(c, k)
    H = np.asarray(_H(X, P)).reshape(c, k, k)
    E = np.eye(k).reshape(k, 4, 3)
    err_g, err_h = np.zeros((c, len(steps))), np.zeros((c, len(steps)))
    for j, h in enumerate(steps):
        Xp = (X[:, None] + h * E[None]).reshape(-1, 4, 3)
        Xm = (X[:, None] - h * E[None]).reshape(-1, 4, 3)
        fd_g = (np.asarray(_E(Xp, P)) - np.asarray(_E(Xm, P))).reshape(c, k) / (2 * h)
        fd_h = (np.asarray(_G(Xp, P)) - np.asarray(_G(Xm, P))).reshape(c, k, k) / (2 * h)
        err_g[:, j] = np.linalg.norm(fd_g - g, axis=1) / np.linalg.norm(g, axis=1)
        err_h[:, j] = np.linalg.norm(fd_h - H, axis=(1, 2)) / np.linalg.norm(H, axis=(1, 2))
    return err_g, err_h, H


def test_point_triangle_energy_fd_in_every_case(rng):
    names = list(POINTS)
    X = np.stack([_x(n, rng) for n in names])
    assert np.all(np.asarray(_E(X, P)) > 0)
    err_g, err_h, H = _fd_errors(X, FD_STEPS)
    for i, n in enumerate(names):
        assert err_g[i].min() < 1e-8, (n, err_g[i])
        assert err_h[i].min() < 1e-7, (n, err_h[i])
        assert (err_g[i] < 1e-5).sum() >= 3, (n, err_g[i])  # good over several steps
        np.testing.assert_allclose(H[i], H[i].T, atol=1e-10 * np.abs(H[i]).max())
    # the shelljax.testing helper agrees on one case
    assert check_gradient(contact.point_triangle_energy, X[0], P, FD_STEPS).ok(1e-7)


def test_point_triangle_energy_rigid_invariance(rng):
    for name in POINTS:
        x = _x(name)
        Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        y = x @ Q.T + rng.normal(size=3)
        e0 = float(contact.point_triangle_energy(x, P))
        assert float(contact.point_triangle_energy(y, P)) == pytest.approx(e0, rel=1e-10)
        g = np.asarray(jax.grad(contact.point_triangle_energy)(x, P))
        np.testing.assert_allclose(g.sum(0), 0.0, atol=1e-10 * np.abs(g).max())


def test_ground_energy_fd():
    p = {"k": 3.0, "height": -0.2, "dhat": 0.1}
    for z in (-0.19, -0.15, -0.11):
        x = np.array([[0.3, -0.4, z]])
        assert float(contact.ground_energy(x, p)) > 0
        assert check_gradient(contact.ground_energy, x, p, FD_STEPS).ok(1e-7)
        assert check_hessian(contact.ground_energy, x, p, FD_STEPS).ok(1e-6)


def test_barrier_zero_beyond_dhat_and_c2_there():
    b = contact.barrier
    db, ddb = jax.grad(b), jax.grad(jax.grad(b))
    for d in (0.5, 0.5 + 1e-9, 0.7, 10.0):
        assert float(b(d, 0.5)) == 0 and float(db(d, 0.5)) == 0 and float(ddb(d, 0.5)) == 0
    # C² at d̂: value, slope and curvature all go to 0 from inside
    d = 0.5 - 1e-6
    assert abs(float(b(d, 0.5))) < 1e-17
    assert abs(float(db(d, 0.5))) < 1e-11
    assert abs(float(ddb(d, 0.5))) < 1e-4  # b'' ~ 12 (d̂ - d)/d̂
    x = _x("face")
    x[0, 2] = 0.6  # beyond d̂ from the face
    assert float(contact.point_triangle_energy(x, P)) == 0
    assert np.all(np.asarray(jax.grad(contact.point_triangle_energy)(x, P)) == 0)


def test_barrier_grows_without_bound_and_never_nan():
    b = contact.barrier
    vals = [float(b(d, 0.5)) for d in (1e-1, 1e-3, 1e-6, 1e-12, 1e-100)]
    assert all(np.isfinite(vals)) and np.all(np.diff(vals) > 0) and vals[-1] > 50
    for d in (0.0, -1e-3, -1.0):
        assert float(b(d, 0.5)) == np.inf
        assert float(jax.grad(b)(d, 0.5)) == 0.0  # finite, not NaN
    for name, q in (("face", [0.4, 0.3, 0.0]), ("edge01", [0.5, 0.0, 0.0])):  # touching
        x = np.vstack([q, TRI])
        assert float(contact.point_triangle_energy(x, P)) == np.inf, name
        assert np.all(np.isfinite(jax.grad(contact.point_triangle_energy)(x, P))), name


def test_pairs_exclude_only_own_triangles_and_the_listed_pairs():
    import shelljax as sj

    sheet = sj.Sheet.rectangle(1.0, 1.0, 4, 4)
    x = sheet.flat_state(0.0)
    pairs, d = contact.point_triangle_pairs(x, sheet.triangles, 10.0)
    for i, t in pairs:
        assert i not in sheet.triangles[t]
    # a flat sheet of 0.25 cells: a hinge's opposite corner is a half diagonal from it
    assert d.min() == pytest.approx(0.25 / np.sqrt(2))
    # every pair of a node and a triangle it is not a corner of is found (the broad phase
    # misses nothing)
    n_all = sum(1 for i in range(sheet.n_nodes) for t in sheet.triangles if i not in t)
    assert len(pairs) == n_all
    listed = geo.Exclusions(
        np.sort(pairs[:5, 0] * len(sheet.triangles) + pairs[:5, 1]), np.zeros(0, int)
    )
    rest, _ = contact.point_triangle_pairs(x, sheet.triangles, 10.0, listed)
    assert len(rest) == n_all - 5 and not {tuple(p) for p in pairs[:5]} & set(map(tuple, rest))


def test_safe_step_stops_before_a_face_and_ground():
    x = np.vstack([[0.4, 0.3, 0.2], TRI])
    tris = np.array([[1, 2, 3]])
    ex = geo.Exclusions.none()
    nodes = np.arange(4)  # node 0 is on no triangle here
    dx = np.zeros((4, 3))
    dx[0, 2] = -1.0  # straight through the face (impact at α = 0.2)
    a = contact.safe_step(x, dx, triangles=tris, excluded=ex, nodes=nodes)
    assert 0 < a < 0.2 and a == pytest.approx(0.16, rel=1e-6)
    dx = np.zeros((4, 3))
    dx[0, :2] = [5.0, 5.0]  # sliding parallel to the face: never hits it
    assert contact.safe_step(x, dx, triangles=tris, excluded=ex, nodes=nodes) == 1.0
    g = contact.safe_step(x, -np.ones((4, 3)), ground=(np.arange(4), -0.5))
    assert g == pytest.approx(0.8 * 0.5)


# ---------------------------------------------------------------------------- edge–edge
EA = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
# an edge b for each closest-feature case against EA, at distance ~0.1-0.3 (within DHAT)
EDGES_B = {
    "edge_edge": [[0.5, -0.5, 0.2], [0.4, 0.5, 0.25]],
    "a0_edge": [[-0.2, -0.5, 0.1], [-0.25, 0.5, 0.1]],
    "a1_edge": [[1.2, -0.5, 0.1], [1.15, 0.5, -0.1]],
    "edge_b0": [[0.5, 0.2, 0.1], [0.6, 1.0, 0.3]],
    "edge_b1": [[0.6, 1.0, 0.3], [0.5, 0.2, 0.1]],
    "a0_b0": [[-0.15, -0.1, 0.05], [-0.4, -0.7, 0.3]],
    "a0_b1": [[-0.4, -0.7, 0.3], [-0.15, -0.1, 0.05]],
    "a1_b0": [[1.15, 0.1, -0.05], [1.4, 0.7, 0.3]],
    "a1_b1": [[1.4, 0.7, 0.3], [1.15, 0.1, -0.05]],
}


def _pe(x):
    """Edge–edge parameters for x (4, 3): the mollifier threshold from x as the rest."""
    la, lb = np.sum((x[1] - x[0]) ** 2), np.sum((x[3] - x[2]) ** 2)
    return {"k": 2.0, "dhat": DHAT, "eps_x": contact.MOLLIFIER_EPS * la * lb}


def _xe(name, rng=None):
    x = np.vstack([EA, EDGES_B[name]])
    if rng is not None:
        Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        x = x @ Q.T + rng.normal(size=3)
    return x


def _brute_segments(x, n=3001):
    """Distance of segments x[0]x[1], x[2]x[3]: exact distance of dense samples of each
    to the other segment (an upper bound, tight to O(h²))."""
    best = np.inf
    for p, q, a, b in ((x[0], x[1], x[2], x[3]), (x[2], x[3], x[0], x[1])):
        s = np.linspace(0, 1, n)[:, None]
        pts = p + s * (q - p)
        v = b - a
        t = np.clip((pts - a) @ v / (v @ v), 0, 1)
        best = min(best, np.sqrt(((pts - a - t[:, None] * v) ** 2).sum(1)).min())
    return best


@pytest.mark.parametrize("name", list(EDGES_B))
def test_edge_edge_distance_and_case(name, rng):
    x = _xe(name, rng)
    s, case = contact.edge_edge_distance2(jnp.asarray(x))
    assert contact.EE_CASES[int(case)] == name
    d_ref = _brute_segments(x)
    assert np.sqrt(float(s)) <= d_ref + 1e-12
    assert np.sqrt(float(s)) == pytest.approx(d_ref, abs=1e-6)
    s_np, case_np = geo.ee_distance2(x[0], x[1], x[2], x[3])
    assert int(case_np) == int(case) and float(s_np) == pytest.approx(float(s), rel=1e-12)


def test_edge_edge_distance_random_against_brute_force(rng):
    X = rng.normal(size=(300, 4, 3))
    s, case = geo.ee_distance2(X[:, 0], X[:, 1], X[:, 2], X[:, 3])
    assert len(set(case.tolist())) == 9  # every case met
    for x, si in zip(X[:60], s[:60], strict=True):
        d_ref = _brute_segments(x)
        assert np.sqrt(si) <= d_ref + 1e-12 and np.sqrt(si) == pytest.approx(d_ref, abs=1e-5)


_EE = jax.jit(jax.vmap(contact.edge_edge_energy))
_EG = jax.jit(jax.vmap(jax.grad(contact.edge_edge_energy)))
_EH = jax.jit(jax.vmap(jax.hessian(contact.edge_edge_energy)))


def _ee_fd_errors(X, Ps, steps):
    """As :func:`_fd_errors` for the edge–edge energy, per-configuration parameters."""
    c, k = len(X), X[0].size
    rep = lambda P, m: {key: np.repeat(v, m) for key, v in P.items()}
    g = np.asarray(_EG(X, Ps)).reshape(c, k)
    H = np.asarray(_EH(X, Ps)).reshape(c, k, k)
    E = np.eye(k).reshape(k, 4, 3)
    Pk = rep(Ps, k)
    err_g, err_h = np.zeros((c, len(steps))), np.zeros((c, len(steps)))
    for j, h in enumerate(steps):
        Xp = (X[:, None] + h * E[None]).reshape(-1, 4, 3)
        Xm = (X[:, None] - h * E[None]).reshape(-1, 4, 3)
        fd_g = (np.asarray(_EE(Xp, Pk)) - np.asarray(_EE(Xm, Pk))).reshape(c, k) / (2 * h)
        fd_h = (np.asarray(_EG(Xp, Pk)) - np.asarray(_EG(Xm, Pk))).reshape(c, k, k) / (2 * h)
        err_g[:, j] = np.linalg.norm(fd_g - g, axis=1) / np.linalg.norm(g, axis=1)
        err_h[:, j] = np.linalg.norm(fd_h - H, axis=(1, 2)) / np.linalg.norm(H, axis=(1, 2))
    return err_g, err_h, H


def _stack_params(xs):
    ps = [_pe(x) for x in xs]
    return {key: np.array([p[key] for p in ps]) for key in ps[0]}


def _near_parallel(angle, offset=0.2, rng=None):
    """EA and a copy rotated by ``angle`` about z, lifted by ``offset``, overlapping."""
    c, s = np.cos(angle), np.sin(angle)
    b = np.array([[0.2, 0.05, offset], [0.2 + 0.9 * c, 0.05 + 0.9 * s, offset]])
    x = np.vstack([EA, b])
    if rng is not None:
        Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        x = x @ Q.T + rng.normal(size=3)
    return x


def test_edge_edge_energy_fd_in_every_case_and_nearly_parallel(rng):
    xs = [_xe(n, rng) for n in EDGES_B]
    # nearly parallel: inside the mollifier's band (sin² < 1e-3) and just outside it
    xs += [_near_parallel(a, rng=rng) for a in (0.003, 0.01, 0.02, 0.05)]
    # near a case boundary: b's end 1e-3 past a's end (a1_edge / edge_edge switch)
    xs.append(np.vstack([EA, [[1.001, -0.5, 0.2], [1.001, 0.5, 0.2]]]))
    xs += [rng.normal(size=(4, 3)) * 0.3 for _ in range(6)]  # random placements
    X = np.stack(xs)
    Ps = _stack_params(xs)
    e = np.asarray(_EE(X, Ps))
    active = (e > 0) & np.isfinite(e)
    assert active[: len(EDGES_B) + 5].all()
    X = X[active]
    Ps = {k: v[active] for k, v in Ps.items()}
    assert len(X) >= len(EDGES_B) + 7
    err_g, err_h, H = _ee_fd_errors(X, Ps, FD_STEPS)
    for i in range(len(X)):
        assert err_g[i].min() < 1e-8, (i, err_g[i])
        assert err_h[i].min() < 1e-6, (i, err_h[i])
        assert (err_g[i] < 1e-5).sum() >= 2, (i, err_g[i])  # good over several steps
        np.testing.assert_allclose(H[i], H[i].T, atol=1e-10 * np.abs(H[i]).max())
    p0 = {k: v[0] for k, v in Ps.items()}
    assert check_gradient(contact.edge_edge_energy, X[0], p0, FD_STEPS).ok(1e-7)


def test_edge_edge_mollifier_is_c1_and_vanishes_for_parallel_edges():
    x = _near_parallel(0.0)
    p = _pe(x)
    assert float(contact.edge_edge_energy(x, p)) == 0.0  # parallel: mollified away
    g = np.asarray(jax.grad(contact.edge_edge_energy)(x, p))
    assert np.all(np.isfinite(g))
    # m and m' continuous at the threshold c = ε: energy and gradient of the angle
    eps = p["eps_x"]
    la2 = np.sum((x[1] - x[0]) ** 2) * np.sum((x[3] - x[2]) ** 2)
    theta = np.arcsin(np.sqrt(eps / la2))  # sin²θ·|a|²|b|² = ε
    f = lambda t: float(contact.edge_edge_energy(_near_parallel(t), p))
    df = lambda t, h=1e-7: (f(t + h) - f(t - h)) / (2 * h)
    jumps = []
    for dt in (1e-5, 1e-6):
        assert abs(f(theta + dt) - f(theta - dt)) < 1e-3 * f(theta)
        jumps.append(abs(df(theta + dt) - df(theta - dt)))
    # the slope's jump across the threshold shrinks linearly with the distance to it (C¹)
    assert jumps[0] > 0 and jumps[1] == pytest.approx(jumps[0] / 10, rel=0.05)
    m = lambda t: float(contact.edge_edge_mollifier(_near_parallel(t), eps))
    assert m(0.0) == 0.0 and m(theta * 1.01) == 1.0 and 0 < m(theta * 0.5) < 1


def test_edge_edge_energy_rigid_invariance_zero_beyond_dhat_inf_at_touch(rng):
    for name in EDGES_B:
        x = _xe(name)
        p = _pe(x)
        Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        y = x @ Q.T + rng.normal(size=3)
        e0 = float(contact.edge_edge_energy(x, p))
        assert e0 > 0
        assert float(contact.edge_edge_energy(y, p)) == pytest.approx(e0, rel=1e-10)
        g = np.asarray(jax.grad(contact.edge_edge_energy)(x, p))
        np.testing.assert_allclose(g.sum(0), 0.0, atol=1e-10 * np.abs(g).max())
        far = x.copy()
        far[2:, 2] += 1.0  # beyond d̂
        assert float(contact.edge_edge_energy(far, p)) == 0.0
        assert np.all(np.asarray(jax.grad(contact.edge_edge_energy)(far, p)) == 0)
    # touching: crossing edges, and parallel touching ones
    crossing = np.vstack([EA, [[0.5, -0.5, 0.0], [0.5, 0.5, 0.0]]])
    collinear = np.vstack([EA, [[0.2, 0.0, 0.0], [1.1, 0.0, 0.0]]])
    for x in (crossing, collinear):
        p = _pe(x)
        assert float(contact.edge_edge_energy(x, p)) == np.inf
        assert np.all(np.isfinite(jax.grad(contact.edge_edge_energy)(x, p)))


def _piece_checks(cases, whole, xs, ps):
    """Each x (4, 3) through its case's piece (``cases.classify``, reordered stencil):
    the whole energy's value, gradient and Hessian, mapped back to the stencil's order."""
    X = np.stack(xs)
    P = {k: np.array([p[k] for p in ps], float) for k in ps[0]}
    case, active = cases.classify(X, P)
    seen = set()
    for i, x in enumerate(xs):
        p = {k: v[i] for k, v in P.items()}
        c = int(case[i])
        perm = np.asarray(cases.perm[c])
        f = cases.energies[cases.family[c]]
        e = float(whole(jnp.asarray(x), p))
        assert bool(active[i]) == (e != 0.0)
        ep = float(f(jnp.asarray(x[perm]), p))
        assert ep == pytest.approx(e, rel=1e-13, abs=1e-300), (c, ep, e)
        g = np.asarray(jax.grad(whole)(jnp.asarray(x), p))
        gp = np.empty_like(g)
        gp[perm] = np.asarray(jax.grad(f)(jnp.asarray(x[perm]), p))
        np.testing.assert_allclose(gp, g, rtol=0, atol=1e-12 * np.abs(g).max())
        H = np.asarray(jax.hessian(whole)(jnp.asarray(x), p)).reshape(12, 12)
        Hp = np.asarray(jax.hessian(f)(jnp.asarray(x[perm]), p)).reshape(12, 12)
        d = (3 * perm[:, None] + np.arange(3)).ravel()  # piece dof j is stencil dof d[j]
        back = np.empty_like(Hp)
        back[np.ix_(d, d)] = Hp
        np.testing.assert_allclose(back, H, rtol=0, atol=1e-11 * np.abs(H).max())
        seen.add(c)
    return seen


def test_each_point_triangle_case_through_its_piece_is_the_whole_energy(rng):
    """The pieces :class:`~shelljax.assembly.Combined` differentiates a pair through
    (its case found on the host) give the whole energy's derivatives in every case."""
    xs = [_x(n, rng) for n in POINTS] + [_x(n) for n in POINTS]
    xs.append(np.vstack([[5.0, 5.0, 5.0], TRI]))  # beyond d̂: inactive
    ps = [{"k": 2.0, "dhat": DHAT}] * len(xs)
    assert _piece_checks(contact.PT_PIECES, contact.point_triangle_energy, xs, ps) == set(
        range(len(contact.CASES))
    )


def test_each_edge_edge_case_through_its_piece_is_the_whole_energy(rng):
    xs = [_xe(n, rng) for n in EDGES_B] + [_xe(n) for n in EDGES_B]
    xs += [_near_parallel(a, rng=rng) for a in (0.003, 0.05)]  # mollified, and not
    xs += [x for x in (rng.normal(size=(4, 3)) * 0.3 for _ in range(8))]
    ps = [_pe(x) for x in xs]
    assert _piece_checks(contact.EE_PIECES, contact.edge_edge_energy, xs, ps) == set(
        range(len(contact.EE_CASES))
    )
