"""Mid-edge bending with edge director unknowns (``"midedge_dof"``).

Element checks (finite differences at several step sizes on random, flat and extreme
configurations, rigid-motion invariance, zero energy and gradient at flat and curved
rest, symmetric Hessians), the equilibrium patch test on every pattern and a jittered
Delaunay mesh (the defect of ``"midedge"``), the large-deflection cantilever against the
elastica, and the auxiliary unknowns through the model and the adjoint.
"""

import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.sparse.linalg as spla
from conftest import FD_STEPS

import shelljax as sj
from elements.test_midedge import _bent  # the same bent state as the midedge tests
from shelljax.assembly import Assembler
from shelljax.elements import midedge, midedge_dof

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from bench_accuracy import elastica  # noqa: E402  (the solve_bvp reference)

_energy = jax.jit(jax.vmap(midedge_dof.energy))
_grad = jax.jit(jax.vmap(jax.grad(midedge_dof.energy)))
_hess = jax.jit(jax.vmap(jax.hessian(midedge_dof.energy)))
K = 21  # 6 stencil nodes and 3 edge angles (one row) x 3


def _scene(pattern="alternating", nx=4, ny=4):
    return sj.Scene.rectangle(1.0, 1.0, nx, ny, pattern).with_bending("midedge_dof")


def _set(scene):
    (es,) = [e for e in scene.element_sets() if e.name == "midedge_dof"]
    return es


def _state(x, aux):
    return np.concatenate([x, np.asarray(aux).reshape(-1, 3)])


def _delaunay(jitter=0.25, edge_length=0.15, seed=3):
    """A quality Delaunay mesh of the unit square, interior nodes jittered by
    ``jitter``·h (then re-checked by Sheet)."""
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]])
    sh = sj.Sheet.from_outline(sq, edge_length=edge_length)
    v = sh.vertices.copy()
    bnd = np.zeros(len(v), bool)
    bnd[sh.edges[(sh.edge_triangles < 0).any(1)].ravel()] = True
    v[~bnd] += jitter * edge_length * np.random.default_rng(seed).uniform(-1, 1, ((~bnd).sum(), 2))
    return sj.Sheet(v, sh.triangles)


# ---------------------------------------------------------------------------- layout
def test_stencil_addresses_one_angle_per_edge_shared_by_its_two_faces():
    scene = _scene("alternating", 3, 3)
    sh = scene.sheet
    idx, scalars, has, _, sign = midedge_dof.stencil(sh)
    n, E = sh.n_nodes, len(sh.edges)
    assert idx.shape == (sh.n_triangles, 6) and scalars.shape == (sh.n_triangles, 3)
    assert midedge_dof.n_aux(sh) == -(-E // 3)
    # global edge id back from the flat state id (3n + e: aux node n + e // 3)
    eid = scalars - 3 * n
    np.testing.assert_array_equal(eid, midedge.face_edges(sh))
    # every interior edge is seen by two faces with opposite orientation signs
    for e in range(E):
        f, i = np.nonzero(eid == e)
        assert len(f) == (2 if (sh.edge_triangles[e] >= 0).all() else 1)
        if len(f) == 2:
            assert sign[f[0], i[0]] == -sign[f[1], i[1]]
    m = scene.compile()
    assert m.n_aux == midedge_dof.n_aux(sh) and m.assembler.n_nodes == n + m.n_aux


def test_other_models_have_no_auxiliary_unknowns():
    from shelljax.assembly import compile_count

    before = compile_count("midedge_dof")
    for model in ("hinge", "midedge"):
        m = sj.Scene.rectangle(1.0, 1.0, 3, 3).with_bending(model).compile()
        assert m.n_aux == 0 and m.assembler.n_nodes == m.n_nodes
        assert all(e.name != "midedge_dof" for e in m.sets)
        res = m.solve(np.column_stack([m.scene.sheet.vertices, np.zeros(m.n_nodes)]))
        assert res.aux is None
        assert m.full_state(res.x) is not None and m.full_state(res.x).shape == res.x.shape
    assert compile_count("midedge_dof") == before  # nothing of the new model compiled


# ---------------------------------------------------------------------------- element
def _configs(scene, rng):
    sh = scene.sheet
    p = midedge_dof.n_aux(sh)
    flat = np.column_stack([sh.vertices, np.zeros(sh.n_nodes)])
    bent = _bent(sh, rng)
    folded = flat.copy()  # folded nearly flat along x = 0.5: θ near ±π at the crease
    right = sh.vertices[:, 0] > 0.5
    folded[right, 0] = 1.0 - folded[right, 0] + 1e-3
    folded[right, 2] = 0.02 * (sh.vertices[right, 0] - 0.5)
    return [
        ("flat", _state(flat, 0.1 * rng.normal(size=(p, 3)))),
        ("random", _state(bent, 0.3 * rng.normal(size=(p, 3)))),
        ("extreme", _state(folded, 1.2 * rng.normal(size=(p, 3)))),
    ]


@pytest.mark.parametrize("pattern", ["alternating", "equilateral"])
def test_gradient_and_hessian_match_finite_differences(pattern, rng):
    scene = _scene(pattern, 3, 3)
    es = _set(scene)
    for name, X in _configs(scene, rng):
        xl = es.local(np.asarray(X))
        g = np.asarray(_grad(jnp.asarray(xl), es.params)).reshape(len(xl), K)
        H = np.asarray(_hess(jnp.asarray(xl), es.params)).reshape(len(xl), K, K)
        assert np.all(np.isfinite(H)), name
        d = rng.normal(size=xl.shape)
        errs, best_h = [], np.inf
        for h in FD_STEPS:
            ep = np.asarray(_energy(jnp.asarray(xl + h * d), es.params))
            em = np.asarray(_energy(jnp.asarray(xl - h * d), es.params))
            an = np.einsum("ei,ei->e", g, d.reshape(len(xl), K))
            errs.append(np.abs((ep - em) / (2 * h) - an).max() / np.abs(an).max())
            gp = np.asarray(_grad(jnp.asarray(xl + h * d), es.params)).reshape(len(xl), K)
            gm = np.asarray(_grad(jnp.asarray(xl - h * d), es.params)).reshape(len(xl), K)
            anh = np.einsum("eij,ej->ei", H, d.reshape(len(xl), K))
            best_h = min(best_h, np.abs((gp - gm) / (2 * h) - anh).max() / np.abs(anh).max())
        assert min(errs) < 1e-7, (name, errs)
        assert best_h < 1e-6, name
        assert errs[1] < 0.05 * errs[0], (name, errs)  # second order while truncation dominates
        np.testing.assert_allclose(H, H.transpose(0, 2, 1), atol=1e-10 * np.abs(H).max())


def test_energy_is_rigid_motion_invariant(rng):
    scene = _scene("equilateral", 3, 3)
    es = _set(scene)
    n = scene.sheet.n_nodes
    _, X = _configs(scene, rng)[1]
    R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    R *= np.sign(np.linalg.det(R))
    Y = X.copy()
    Y[:n] = X[:n] @ R.T + rng.normal(size=3)  # the edge angles are relative: unchanged
    e1, e2 = (np.asarray(_energy(jnp.asarray(es.local(Z)), es.params)) for Z in (X, Y))
    np.testing.assert_allclose(e2, e1, rtol=1e-10, atol=1e-14 * e1.max())
    assert np.all(e1 >= 0) and e1.max() > 0


def _cylinder(sheet, R=0.8):
    v = sheet.vertices
    a = (v[:, 0] - 0.5) / R
    return np.column_stack([R * np.sin(a), v[:, 1], R * (1 - np.cos(a))])


def _sphere(sheet, R=1.2):
    v = sheet.vertices - 0.5
    r = np.linalg.norm(v, axis=1)
    s = np.where(r > 0, np.sin(r / R) / np.where(r > 0, r, 1.0), 1.0 / R)
    return np.column_stack([R * s * v[:, 0], R * s * v[:, 1], R * (1 - np.cos(r / R))])


@pytest.mark.parametrize("rest", ["flat", "cylinder", "sphere"])
def test_rest_state_has_zero_energy_and_gradient(rest, rng):
    scene = _scene("alternating", 4, 4)
    sh = scene.sheet
    if rest == "flat":
        x = np.column_stack([sh.vertices, np.zeros(sh.n_nodes)])
    else:
        x = (_cylinder if rest == "cylinder" else _sphere)(sh)
        scene = scene.with_rest_shape(x)
    R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    R *= np.sign(np.linalg.det(R))
    y = x @ R.T + rng.normal(size=3)
    es = _set(scene)
    X = _state(y, np.zeros(3 * midedge_dof.n_aux(sh)))  # directors at the average normals
    xl = jnp.asarray(es.local(X))
    assert np.abs(np.asarray(_energy(xl, es.params))).max() < 1e-20
    assert np.abs(np.asarray(_grad(xl, es.params))).max() < 1e-12
    # through the model, membrane included; a bent state costs energy
    m = scene.compile()
    assert m.energy(y) < 1e-18 and np.abs(m.gradient(y)).max() < 1e-10
    bent = y + 0.05 * np.sin(3 * y[:, :1]) * R[:, 2]
    assert m.energy(bent) > 1e-8


def test_crease_rest_angle_and_stiffness():
    scene = _scene("regular", 3, 3)
    edge = tuple(int(v) for v in scene.sheet.hinges[4, :2])
    flat = np.column_stack([scene.sheet.vertices, np.zeros(scene.sheet.n_nodes)])
    assert scene.compile().energy(flat) < 1e-25
    creased = scene.crease(edge, rest_angle=0.5)
    assert creased.compile().energy(flat) > 0.0
    # a free hinge (stiffness 0) at its rest angle: no energy from that edge
    free = scene.crease(edge, rest_angle=0.5, stiffness=0.0)
    assert free.compile().energy(flat) < 1e-25


# ---------------------------------------------------------------------------- patch test
def _exact_aux(sheet, x, normal):
    """(a, 3) edge angles whose directors are ``normal`` (the surface's) at the edge
    midpoints, projected orthogonal to the edge."""
    idx, _, has, _, sign = midedge_dof.stencil(sheet)
    e = midedge.face_edges(sheet)
    t = sheet.triangles
    th = np.asarray(jax.vmap(midedge.edge_angles)(jnp.asarray(x)[idx])) * has
    nf = np.cross(x[t[:, 1]] - x[t[:, 0]], x[t[:, 2]] - x[t[:, 0]])
    nf /= np.linalg.norm(nf, axis=1)[:, None]
    phi = np.zeros(3 * midedge_dof.n_aux(sheet))
    for i, (j, k) in enumerate(((1, 2), (2, 0), (0, 1))):
        a, b = x[t[:, j]], x[t[:, k]]
        te = (b - a) / np.linalg.norm(b - a, axis=1)[:, None]
        N = normal(0.5 * (a + b))
        N = N - (N * te).sum(1)[:, None] * te
        # the element's ψ is the director's angle from the face normal about the edge
        # direction (positive away from the face's interior b = n × t)
        psi = -np.arctan2((N * np.cross(nf, te)).sum(1), (N * nf).sum(1))
        phi[e[:, i]] = sign[:, i] * (psi - 0.5 * th[:, i])
    return phi.reshape(-1, 3)


def _cut_mesh():
    """The regular 10x10 sheet with a free cut from (0.3, 0.35) to (0.7, 0.62), remeshed
    around it: graded, unstructured triangles on both sides of a slit inside the sheet."""
    sc = sj.Scene.rectangle(1.0, 1.0, 10, 10, "regular")
    return sc.cut_polyline([(0.3, 0.35), (0.7, 0.62)], snap=False).sheet


MESHES = {
    "regular": lambda: sj.Scene.rectangle(1.0, 1.0, 8, 8, "regular").sheet,
    "alternating": lambda: sj.Scene.rectangle(1.0, 1.0, 8, 8, "alternating").sheet,
    "equilateral": lambda: sj.Scene.rectangle(1.0, 1.0, 8, 9, "equilateral").sheet,
    "delaunay": _delaunay,
    "cut": _cut_mesh,
}


@pytest.mark.parametrize("mesh", list(MESHES))
def test_constant_curvature_is_in_equilibrium_at_interior_nodes(mesh):
    """The patch test ``"midedge"`` fails on the alternating pattern (strict xfail in
    test_midedge.py): at z = ½(κ₁x² + κ₂y²) with the boundary edges' directors at the
    surface normals, minimising over the other edge angles leaves no force at interior
    nodes (only the O(κ²) nonlinearity), on every pattern and a jittered Delaunay mesh."""
    sh = MESHES[mesh]()
    scene = sj.Scene(sh).with_bending("midedge_dof")
    n, E = sh.n_nodes, len(sh.edges)
    es = _set(scene)
    D = 6.0 * scene.material.kb
    h = float(np.sqrt(sh.areas.mean()))
    kappa = 1e-3
    c = sh.vertices.mean(0)
    bnd_e = (sh.edge_triangles < 0).any(1)
    bnd = np.zeros(n, bool)
    bnd[sh.edges[bnd_e].ravel()] = True
    # a boundary edge's director turns with its one face: holding a constant-curvature
    # state takes edge moments there, a force couple on the nodes of boundary faces
    _, _, has, _, _ = midedge_dof.stencil(sh)
    inner = np.ones(n, bool)
    inner[sh.triangles[(has == 0).any(1)].ravel()] = False
    assert inner.sum() > 0.3 * n
    asm = Assembler(n + midedge_dof.n_aux(sh), [es])
    free = np.zeros(3 * asm.n_nodes, bool)
    free[3 * n : 3 * n + E] = ~bnd_e  # the interior edges' angles
    for k1, k2 in ((1.0, 0.0), (1.0, 1.0), (1.0, -1.0)):  # cylinder, sphere, saddle
        v = sh.vertices - c
        x = np.column_stack([sh.vertices, 0.5 * kappa * (k1 * v[:, 0] ** 2 + k2 * v[:, 1] ** 2)])

        def normal(p, k1=k1, k2=k2):
            return np.column_stack(
                [-kappa * k1 * (p[:, 0] - c[0]), -kappa * k2 * (p[:, 1] - c[1]), np.ones(len(p))]
            )

        exact = _state(x, _exact_aux(sh, x, normal))
        X = exact.reshape(-1).copy()
        X[free] = 0.0  # interior directors start at the average normals
        for _ in range(3):  # Newton in the interior edge angles
            _, g, H = asm.evaluate(X.reshape(-1, 3), "exact", eliminate=False)
            X[free] -= spla.spsolve(H[free][:, free].tocsc(), g.ravel()[free])
        X = X.reshape(-1, 3)
        g = asm.energy_gradient(X, eliminate=False)[1]
        scale = D * kappa * h
        assert np.abs(g.ravel()[free]).max() < 1e-9 * scale * h  # minimised
        # the minimiser is the surface's own normal field
        np.testing.assert_allclose(X[n:], exact[n:], atol=1e-5 * kappa)
        assert np.abs(g[:n][bnd]).max() > 1.0 * scale  # boundary forces: O(Dκh)
        assert np.abs(g[:n][inner]).max() < 2e-6 * scale, (mesh, k1, k2)


# ---------------------------------------------------------------------------- convergence
def _strip(pattern, n, L=1.0, W=0.1):
    """(scene, clamped nodes, tip nodes, free length) of a cantilever strip."""
    if pattern == "delaunay":
        c = 0.1  # clamped up to a mesh line at x = c: the free length is exactly L - c
        h = L / n
        outline = np.array([[0, 0], [c, 0], [L, 0], [L, W], [c, W], [0, W]])
        sh = sj.Sheet.from_outline(outline, edge_length=h, lines=[np.array([[c, 0], [c, W]])])
        v = sh.vertices.copy()
        inner = (
            (v[:, 0] > c + 1e-9) & (v[:, 0] < L - 1e-9) & (v[:, 1] > 1e-9) & (v[:, 1] < W - 1e-9)
        )
        rng = np.random.default_rng(n)
        v[inner] += 0.15 * h * rng.uniform(-1, 1, (inner.sum(), 2))
        sh = sj.Sheet(v, sh.triangles)
        clamp = np.where(sh.vertices[:, 0] < c + 1e-9)[0]
        Lf = L - c
    else:
        sh = sj.Scene.rectangle(L, W, n, max(2, n // 5), pattern).sheet
        clamp = np.where(sh.vertices[:, 0] < 1.5 * L / n)[0]
        Lf = L - 0.5 * L / n  # two clamped node rows clamp the tangent half a cell in
    tip = np.where(sh.vertices[:, 0] > L - 1e-9)[0]
    return sj.Scene(sh).with_bending("midedge_dof"), clamp, tip, Lf


def _tip_error(pattern, n, alpha=2.0, W=0.1):
    scene, clamp, tip, Lf = _strip(pattern, n, W=W)
    D = midedge.rigidity(scene.material.kb, scene.material.lam, scene.material.mu)[0]
    EI = D * W
    x = np.column_stack([scene.sheet.vertices, np.zeros(scene.sheet.n_nodes)])
    sc = scene.fix(clamp).force(tip, (0.0, 0.0, -alpha * EI / Lf**2 / len(tip)))
    # Gauss-Newton only: one kernel to compile per mesh (the test's time is compiles)
    res = sj.solve(sc, x, max_step=0.05, hessian="gauss-newton", max_iter=400, check=False)
    assert res.converged
    assert res.x.shape == x.shape and res.aux.shape == (sc.compile().n_aux, 3)
    x = res.x
    return abs(-x[tip, 2].mean() / Lf / elastica(alpha)[1] - 1)


@pytest.mark.parametrize(
    "pattern, sizes, bound",
    [("regular", (10, 20), 2e-2), ("alternating", (10, 20), 2e-2), ("delaunay", (20, 40), 4e-2)],
)
def test_cantilever_converges_to_the_elastica(pattern, sizes, bound):
    """Large deflection (P L²/EI = 2, tip rotation ~0.7 rad): the tip error falls with
    refinement at O(h) or better on every mesh (``"midedge"`` diverges on alternating).
    Measured: regular 5.2e-3, 3.0e-3 (n = 10, 20); alternating 1.8e-3, 1.1e-3;
    jittered Delaunay 6.0e-2, 2.4e-2 (n = 20, 40: one and two cells across the strip)."""
    errs = [_tip_error(pattern, n) for n in sizes]
    assert errs[1] < 0.7 * errs[0], errs
    assert errs[1] < bound, errs


# ---------------------------------------------------------------------------- model, adjoint
def test_model_carries_the_edge_angles_and_energy_minimises_them(rng):
    scene = _scene("alternating", 4, 4)
    sh = scene.sheet
    v = sh.vertices
    clamp = np.where(v[:, 0] < 0.3)[0]
    sc = scene.fix(clamp).force(np.where(v[:, 0] > 0.99)[0], (0.0, 0.0, -1e-3))
    m = sc.compile()
    res = m.solve(np.column_stack([v, np.zeros(len(v))]))
    assert res.converged and res.x.shape == (sh.n_nodes, 3)
    assert np.abs(res.aux).max() > 0
    # warm start: a solve from the result continues from its angles (also on a model of
    # the same structure with other values); any other start has them at 0
    assert m.solve(res.x).iterations == 0
    other = m.with_params({"kb": np.float64(2 * sc.material.kb)})
    np.testing.assert_array_equal(other.full_state(res.x)[sh.n_nodes :], res.aux)
    assert not other.full_state(res.x + 1e-3)[sh.n_nodes :].any()
    # energy/gradient of x alone minimise over the angles: at the equilibrium they
    # reproduce the solve's energy and a zero free gradient (envelope theorem)
    assert m.energy(res.x) == pytest.approx(res.energy, rel=1e-9, abs=1e-15)
    g = m.gradient(res.x, eliminate=True)
    assert np.abs(g).max() < 1e-7
    # the reduced Hessian (Schur complement) matches finite differences of that gradient
    H = m.hessian(res.x, eliminate=True).toarray()
    d = rng.normal(size=res.x.shape)
    d[clamp] = 0.0
    eps = 1e-6
    fd = (m.gradient(res.x + eps * d, True) - m.gradient(res.x - eps * d, True)) / (2 * eps)
    np.testing.assert_allclose(H @ d.ravel(), fd.ravel(), atol=1e-5 * np.abs(fd).max())
    assert res.stable


def test_equilibrium_gradient_matches_finite_differences():
    """d(tip deflection)/d(kb, load) through sj.equilibrium with the edge angles eliminated."""
    scene = _scene("alternating", 6, 2)
    v = scene.sheet.vertices
    tip = np.where(v[:, 0] > 0.99)[0]
    sc = scene.fix(np.where(v[:, 0] < 0.2)[0]).force(tip, (0.0, 0.0, -2e-3))
    p0 = {
        "kb": jnp.asarray(sc.default_params()["kb"]),
        "forces": jnp.asarray(sc.default_params()["forces"]),
    }

    def loss(p):
        x = sj.equilibrium(sc, p)
        assert x.shape == (len(v), 3)
        return jnp.sum(x[tip, 2] ** 2) + 0.1 * jnp.sum(x[tip, 0])

    g = jax.grad(loss)(p0)
    for key, dirn in (("kb", np.float64(1.0)), ("forces", np.ones_like(p0["forces"]))):
        scale = float(jnp.max(jnp.abs(p0[key])))
        an = float(np.sum(np.asarray(g[key]) * dirn))
        fds = []
        for h in (1e-3, 1e-4):
            ep = loss({**p0, key: p0[key] + h * scale * dirn})
            em = loss({**p0, key: p0[key] - h * scale * dirn})
            fds.append(float(ep - em) / (2 * h * scale))
        assert abs(an) > 0
        assert min(abs(f - an) for f in fds) < 1e-5 * abs(an), (key, an, fds)


def test_contact_fixed_nodes_and_time_steps_see_nodes_only():
    """A sheet held at its centre sags onto a table; implicit steps carry the angles on."""
    sc = _scene("alternating", 6, 6).with_gravity(True).with_ground(-0.2)
    v = sc.sheet.vertices
    sc = sc.fix(np.where(np.linalg.norm(v - 0.5, axis=1) < 0.2)[0])
    m = sc.compile()
    res = m.solve()
    assert res.converged and res.intersection_free and res.stable
    assert res.x.shape == (sc.sheet.n_nodes, 3)
    assert -0.2 < res.x[:, 2].min() < -0.19  # on the table (within d̂), not through it
    x, vel = res.x, np.zeros_like(res.x)
    vel[:, 2] = 0.5  # thrown up: steps move it, and the angles follow from the last step
    for _ in range(2):
        x1, vel, r = m.step(x, vel, 0.01)
        assert r.converged and r.x.shape == x.shape and r.aux.shape == (m.n_aux, 3)
        assert np.abs(x1 - x).max() > 1e-4
        x = x1


def test_selectable_and_kept_in_scene_files(tmp_path):
    from shelljax import io

    scene = sj.Scene.rectangle(1.0, 1.0, 3, 3)
    assert set(sj.BENDING_MODELS) == {"hinge", "midedge", "midedge_dof"}
    dof = scene.with_bending("midedge_dof")
    names = {e.name for e in dof.element_sets()}
    assert "midedge_dof" in names and not names & {"hinge", "midedge"}
    io.save(dof, tmp_path / "s.json")
    assert io.load(tmp_path / "s.json").bending == "midedge_dof"
    with pytest.raises(sj.SceneError, match="bending model"):
        scene.with_bending("midedge_dofs")
