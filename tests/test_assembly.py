"""Assembled scene energy, gradient and sparse Hessian against NumPy oracles and autodiff."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import oracles as o
import pytest
import scipy.sparse as sp

import shelljax as sj
from shelljax.assembly import NNZ_MIN, capacity


def _scene():
    """A 2x3-cell sheet with every term: pin, node and surface drags, loads, gravity, crease
    (the thesis' terms, against their oracles: contact-free, its pins resting at 0)."""
    s = sj.Scene.rectangle(1.0, 1.5, nx=2, ny=3, pattern="alternating").without_self_contact()
    s = s.add_pin(sj.Handle((0.2, 0.3), size=0.08), sj.Handle((0.75, 1.2), angle=0.4, size=0.08))
    s = s.drag(0, (0.1, -0.2, 0.3)).drag((0.6, 0.8), (0.5, 0.9, 0.4), permanent=True)
    s = s.force([3, 7], (0.0, 0.2, -1.0)).with_gravity(True)
    e = s.sheet.edges[s.sheet.hinge_edges[2]]
    return s.crease(e, rest_angle=0.5, stiffness=0.3)


SCENE = _scene()
N = SCENE.sheet.n_nodes


def _state(seed: int = 0) -> np.ndarray:
    return SCENE.sheet.flat_state(0.1) + 0.05 * np.random.default_rng(seed).normal(size=(N, 3))


def _oracle(scene, x):
    """(E, g (3n,), H (3n, 3n)) of the scene assembled from the NumPy element oracles."""
    n = scene.sheet.n_nodes
    m, P = scene.material, scene.default_params()
    E, g, H = 0.0, np.zeros(3 * n), np.zeros((3 * n, 3 * n))

    def add(idx, e, ge, He=None):
        nonlocal E
        E += e
        dof = (3 * np.asarray(idx)[:, None] + np.arange(3)).ravel()
        np.add.at(g, dof, ge)
        if He is not None:
            np.add.at(H, (dof[:, None], dof[None, :]), He)  # stencils may repeat a node

    rest = scene.sheet.vertices
    for t in scene.sheet.triangles:
        r = rest[t]
        add(
            t,
            o.membrane_energy(x[t], r, m.lam, m.mu),
            o.membrane_gradient(x[t], r, m.lam, m.mu),
            o.membrane_hessian(x[t], r, m.lam, m.mu),
        )
    for i, h in enumerate(scene.sheet.hinges):
        w = o.hinge_weight(rest[h], m.kb, P["hinge_stiffness"][i])
        ra = P["rest_angle"][i]
        add(
            h,
            o.hinge_energy(x[h], w, ra),
            o.hinge_gradient(x[h], w, ra),
            o.hinge_hessian(x[h], w, ra),
        )
    sets = {s.name: s for s in scene.element_sets()}
    for name in ("pin", "drag"):
        if name not in sets:
            continue
        s = sets[name]
        for idx, w, t, k in zip(
            s.idx,
            np.asarray(s.params["w"]),
            np.asarray(s.params["target"]),
            np.asarray(s.params["k"]),
            strict=True,
        ):
            add(
                idx,
                o.spring_energy(x[idx], w, t, k),
                o.spring_gradient(x[idx], w, t, k),
                o.spring_hessian(x[idx], w, t, k),
            )
    for ld in scene.loads:
        for node in ld.nodes:
            add([node], -np.dot(ld.vector, x[node]), o.load_gradient([1.0], ld.vector))
    if scene.gravity:
        for t in scene.sheet.triangles:
            gg = o.gravity_gradient(rest[t], m.density, m.g)
            add(t, float(gg @ x[t].ravel()), gg)
    return E, g, H


def _dense_autodiff_hessian(scene, x):
    sets = scene.element_sets()

    def total(xf):
        X = xf.reshape(-1, 3)
        return sum(jnp.sum(jax.vmap(s.energy)(X[s.idx], s.params)) for s in sets)

    return np.asarray(jax.jit(jax.hessian(total))(jnp.asarray(x.ravel())))


def test_scene_builds_every_term():
    names = [s.name for s in SCENE.element_sets()]
    assert names == ["membrane", "hinge", "pin", "drag", "load", "gravity"]
    plain = sj.Scene.rectangle(1.0, 1.0, 2, 2)
    assert [s.name for s in plain.element_sets()] == ["membrane", "hinge"]  # gravity off by default


@pytest.mark.parametrize("seed", [0, 1])
def test_assembled_values_match_oracles(seed):
    x = _state(seed)
    E, g, H = SCENE.assembler.evaluate(x, "exact", eliminate=False)
    Eo, go, Ho = _oracle(SCENE, x)
    np.testing.assert_allclose(E, Eo, rtol=1e-11)
    np.testing.assert_allclose(sj.energy(SCENE, x), Eo, rtol=1e-11)
    np.testing.assert_allclose(g.ravel(), go, rtol=1e-9, atol=1e-9 * np.abs(go).max())
    np.testing.assert_allclose(
        sj.gradient(SCENE, x).ravel(), go, rtol=1e-9, atol=1e-9 * np.abs(go).max()
    )
    Hd = H.toarray()
    np.testing.assert_allclose(Hd, Ho, rtol=1e-8, atol=1e-9 * np.abs(Ho).max())
    terms = SCENE.assembler.energy_terms(x)
    assert set(terms) == {"membrane", "hinge", "pin", "drag", "load", "gravity"}
    np.testing.assert_allclose(sum(terms.values()), Eo, rtol=1e-11)


def _folded(scene, angle: float) -> np.ndarray:
    """The sheet folded rigidly by ``angle`` along its grid line y = 0.5."""
    v = scene.sheet.vertices
    x = np.column_stack([v, np.zeros(len(v))])
    up = v[:, 1] > 0.5 + 1e-12
    r = v[up, 1] - 0.5
    x[up, 1] = 0.5 + r * np.cos(angle)
    x[up, 2] = r * np.sin(angle)
    return x


@pytest.mark.parametrize("rest_angle", [0.0, 0.3])
def test_assembled_values_match_oracles_on_folds(rest_angle):
    plain = sj.Scene.rectangle(1.0, 1.5, 2, 3)
    fold = [h for h in plain.sheet.hinges if np.allclose(plain.sheet.vertices[h[:2], 1], 0.5)]
    assert len(fold) == 2
    scene = plain
    for h in fold:
        scene = scene.crease(h[:2], rest_angle=rest_angle)
    asm = scene.assembler
    for deg in (0.0, 5e-8, -5e-8, 170.0, -170.0, 179.0, -179.0):
        x = _folded(scene, np.radians(deg))
        th = sorted(abs(o.theta(x[h])) for h in scene.sheet.hinges)
        np.testing.assert_allclose(th[-2:], np.radians(abs(deg)), rtol=1e-9, atol=1e-15)
        assert max(th[:-2]) < 1e-12  # every other hinge is flat
        E, g, H = asm.evaluate(x, "exact", eliminate=False)
        Eo, go, Ho = _oracle(scene, x)
        np.testing.assert_allclose(E, Eo, rtol=1e-10, atol=1e-300, err_msg=str(deg))
        np.testing.assert_allclose(
            g.ravel(), go, rtol=1e-9, atol=1e-9 * max(np.abs(go).max(), 1e-10)
        )
        np.testing.assert_allclose(H.toarray(), Ho, rtol=1e-8, atol=1e-9 * np.abs(Ho).max())


def test_sparse_hessian_equals_dense_autodiff_and_is_symmetric():
    x = _state(2)
    H = sj.hessian(SCENE, x)
    assert isinstance(H, sp.csr_matrix) and H.shape == (3 * N, 3 * N)
    Hd = _dense_autodiff_hessian(SCENE, x)
    np.testing.assert_allclose(H.toarray(), Hd, rtol=1e-10, atol=1e-10 * np.abs(Hd).max())
    assert abs(H - H.T).max() <= 1e-12 * abs(H).max()
    # the pattern is a proper CSR: sorted, unique columns, every nonzero of the dense one present
    Hc = H.copy()
    Hc.sum_duplicates()
    assert Hc.nnz == H.nnz
    assert np.all(np.abs(Hd[H.toarray() == 0]) == 0)
    assert SCENE.assembler.nnz_cap == capacity(SCENE.assembler.nnz, NNZ_MIN) >= H.nnz


def test_central_differences_of_the_scene_energy():
    x = _state(3)
    f = lambda y: sj.energy(SCENE, y)
    g = sj.gradient(SCENE, x)
    fd = [o.central_difference_gradient(f, x, h) for h in (1e-3, 1e-4, 1e-5, 1e-6)]
    assert o.best_relative_error(g, fd) < 1e-7
    H = sj.hessian(SCENE, x).toarray()
    grad = lambda y: sj.gradient(SCENE, y).ravel()
    fdH = [o.central_difference_hessian(grad, x, h) for h in (1e-4, 1e-5, 1e-6)]
    assert o.best_relative_error(H, fdH) < 1e-6


def test_hessian_modes():
    # on membrane + hinges only: the kernels per mode are what Newton's tests reuse
    plain = sj.Scene.rectangle(1.0, 1.5, 2, 3)
    asm = plain.assembler
    x = plain.sheet.flat_state(0.3) + 0.05 * np.random.default_rng(4).normal(size=(N, 3))
    exact = asm.hessian(x, "exact").toarray()
    assert np.linalg.eigvalsh(exact).min() < -1e-6  # indefinite here, so projection matters
    for mode in ("project", "gauss-newton"):
        Hm = asm.hessian(x, mode).toarray()
        np.testing.assert_allclose(Hm, Hm.T, atol=1e-12 * np.abs(Hm).max())
        lo = np.linalg.eigvalsh(Hm).min()
        assert lo >= -1e-9 * np.abs(Hm).max(), mode
    with pytest.raises(ValueError, match="unknown Hessian mode"):
        asm.hessian(x, "newton")
    # at a stress-free state the residuals vanish and Gauss-Newton is exact
    x0 = plain.sheet.flat_state(0.0)
    np.testing.assert_allclose(
        asm.hessian(x0, "gauss-newton").toarray(), asm.hessian(x0, "exact").toarray(), atol=1e-10
    )


def test_zero_energy_and_gradient_at_rest():
    plain = sj.Scene.rectangle(1.0, 1.5, 2, 3)
    x0 = plain.sheet.flat_state(0.0)
    assert abs(sj.energy(plain, x0)) < 1e-25
    assert np.abs(sj.gradient(plain, x0)).max() < 1e-12
    # any rigid motion of the rest state is at rest too
    R = o.random_rotation(np.random.default_rng(9))
    assert abs(sj.energy(plain, x0 @ R.T + 1.0)) < 1e-24


def test_internal_energies_are_invariant_under_rigid_motions(rng):
    # membrane, hinges and pins are; drags, loads and gravity are external fields
    x = _state(6)
    before = SCENE.assembler.energy_terms(x)
    for _ in range(2):
        R, t = o.random_rotation(rng), rng.normal(size=3)
        after = SCENE.assembler.energy_terms(x @ R.T + t)
        for name in ("membrane", "hinge", "pin"):
            np.testing.assert_allclose(after[name], before[name], rtol=1e-10, err_msg=name)
        assert abs(after["drag"] - before["drag"]) > 1e-6


def test_fixed_nodes_are_eliminated():
    s = SCENE.fix([0, 5])
    x = _state(5)
    e, g, H = s.assembler.evaluate(x, "exact", eliminate=True)
    _, g_full, H_full = s.assembler.evaluate(x, "exact", eliminate=False)
    dof = np.r_[0:3, 15:18]
    free = np.setdiff1d(np.arange(3 * N), dof)
    assert np.all(g.ravel()[dof] == 0)
    np.testing.assert_array_equal(g.ravel()[free], g_full.ravel()[free])
    Hd, Hf = H.toarray(), H_full.toarray()
    np.testing.assert_array_equal(Hd[np.ix_(dof, dof)], np.eye(6))
    assert np.all(Hd[np.ix_(dof, free)] == 0) and np.all(Hd[np.ix_(free, dof)] == 0)
    np.testing.assert_array_equal(Hd[np.ix_(free, free)], Hf[np.ix_(free, free)])
    assert e == pytest.approx(sj.energy(s, x), rel=1e-13)


def test_bad_state_shape_is_refused():
    with pytest.raises(ValueError, match=r"x must have shape \(12, 3\)"):
        sj.energy(SCENE, np.zeros((11, 3)))


def test_moving_a_drag_target_reuses_the_assembler():
    s = sj.Scene.rectangle(1.0, 1.0, 3, 3).drag(0, (0.1, 0.1, 0.3)).drag(15, (0.9, 0.9, 0.2))
    asm = s.assembler
    moved = s.drag(15, (0.8, 0.7, 0.5))  # replaces the temporary drag of node 15
    assert moved.assembler.indices is asm.indices  # the model cache shares the pattern
    x = s.initial_state() + 0.01
    fresh = sj.Model(sj.Scene(moved.sheet, drags=moved.drags)).assembler
    e1, g1, H1 = moved.assembler.evaluate(x, "exact")
    e2, g2, H2 = fresh.evaluate(x, "exact")
    assert np.isclose(e1, e2, rtol=1e-14) and np.allclose(g1, g2, atol=1e-13)
    assert abs(H1 - H2).max() < 1e-10
    # a different drag structure (a new point) builds its own pattern
    other = s.drag(5, (0.5, 0.5, 0.5))
    assert other.assembler.indices is not asm.indices


def _scalar_set():
    """A toy set with scalar unknowns: per triangle, |edges|² weighted by three
    per-element scalars, which live packed three to a node after the sheet's nodes."""
    from shelljax.assembly import ElementSet

    sh = sj.Scene.rectangle(1.0, 1.0, 2, 2).sheet
    t, n = sh.triangles, sh.n_nodes
    m = len(t)
    # scalar ids of element e: its own three consecutive scalars and a neighbour's first,
    # so that scalars of one node belong to different elements
    own = 3 * n + 3 * np.arange(m)[:, None] + np.array([0, 1, 2])
    scal = np.concatenate([own, own[(np.arange(m) + 1) % m, :1], own[:, :2]], axis=1)

    def energy(x, p):
        d = jnp.stack([x[1] - x[0], x[2] - x[1], x[0] - x[2]])
        s = x[3:].reshape(-1)
        return jnp.sum((d**2).sum(1) * (1.0 + s[:3] ** 2)) + p["c"] * jnp.sum(s**3) * s[3]

    es = ElementSet("toy", energy, t, {"c": np.full(m, 0.3)}, scalars=scal)
    return es, n + m


def test_scalar_unknowns_are_single_dofs_of_the_pattern(rng):
    from shelljax.assembly import Assembler

    es, N = _scalar_set()
    asm = Assembler(N, [es])
    X = rng.normal(size=(N, 3))

    def total(flat):
        return jnp.sum(jax.vmap(es.energy)(es.local(flat.reshape(N, 3)), es.params))

    e, g, H = asm.evaluate(X, "exact", eliminate=False)
    flat = jnp.asarray(X.ravel())
    np.testing.assert_allclose(e, float(total(flat)), rtol=1e-12)
    np.testing.assert_allclose(g.ravel(), np.asarray(jax.grad(total)(flat)), rtol=1e-10)
    Hd = np.asarray(jax.hessian(total)(flat))
    np.testing.assert_allclose(H.toarray(), Hd, rtol=1e-10, atol=1e-12 * np.abs(Hd).max())
    # the pattern: exactly each element's DOF pairs and the diagonal, no 3x3 node blocks
    # around a scalar (its node-mates belong to other elements)
    want = np.zeros((3 * N, 3 * N), bool)
    for d in es.dofs():
        want[np.ix_(d, d)] = True
    want[np.diag_indices(3 * N)] = True
    got = np.zeros_like(want)
    got[H.nonzero()] = True
    Hp = sp.csr_matrix((np.ones(H.nnz), H.indices, H.indptr), shape=H.shape).toarray() > 0
    np.testing.assert_array_equal(Hp, want)
    assert H.nnz == want.sum() and got[~want].sum() == 0
    # gradient-only kernel and the translation-invariant path agree with the plain one
    e2, g2 = asm.energy_gradient(X, eliminate=False)
    np.testing.assert_allclose(g2, g, rtol=1e-12)
    es_ti = dataclasses.replace(es, translation_invariant=True)
    _, g3, H3 = Assembler(N, [es_ti]).evaluate(X, "exact", eliminate=False)
    np.testing.assert_allclose(g3, g, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(H3.toarray(), Hd, rtol=1e-9, atol=1e-12 * np.abs(Hd).max())


def test_scalar_ids_out_of_range_are_refused():
    from shelljax.assembly import Assembler

    es, N = _scalar_set()
    with pytest.raises(ValueError, match="unknown nodes"):
        Assembler(N - 1, [es])
    with pytest.raises(ValueError, match=r"\(m, 3r\)"):
        Assembler(N, [dataclasses.replace(es, scalars=es.scalars[:, :2])])


def _whole_and_chained(chain, xl, p, mode):
    from shelljax.assembly import _element_egh

    def energy(x, p):
        r = chain.residual(x, p)
        return r @ r

    whole = jax.vmap(lambda u, v: _element_egh(energy, chain.residual, mode, u, v))(xl, p)
    parts = jax.vmap(lambda u, v: _element_egh(energy, chain.residual, mode, u, v, chain=chain))(
        xl, p
    )
    return whole, parts


@pytest.mark.parametrize("mode", ["gauss-newton", "exact"])
def test_a_chained_residual_gives_the_whole_elements_derivatives(rng, mode):
    # a toy chain: two parts that overlap in one unknown and leave one untouched, a
    # nonlinear outer map; then the mid-edge model's edge heights on bent stencils
    from shelljax.assembly import Chain

    toy = Chain(
        part=lambda z, a: a * jnp.sin(z[0]) * z[1] ** 2 + jnp.exp(0.3 * z[2]),
        part_params=lambda p: p["a"],
        outer=lambda h, p: jnp.stack([h[0] * h[1], h[0] - p["c"] * h[1] ** 3]),
        dofs=((0, 1, 2), (2, 4, 5)),
    )
    xl = jnp.asarray(rng.standard_normal((5, 2, 3)))
    p = {"a": jnp.asarray(rng.standard_normal((5, 2))), "c": jnp.asarray(rng.random(5))}
    whole, parts = _whole_and_chained(toy, xl, p, mode)
    for w, c in zip(whole, parts, strict=True):
        np.testing.assert_allclose(c, w, rtol=1e-12, atol=1e-12 * float(jnp.abs(w).max()))
    assert float(jnp.abs(parts[2][:, 3]).max()) == 0.0  # unknown 3 is in no part

    # the mid-edge models' dihedral angles and edge heights on bent stencils (edge angles
    # off zero): energy and gradient against reverse mode of the energy, the Hessian
    # against Gauss-Newton's 2JᵀJ of the whole residual or central differences of the
    # gradient (differentiating the whole element twice compiles for ~15 s)
    from shelljax.assembly import gather
    from shelljax.elements import midedge, midedge_dof

    for md in (midedge, midedge_dof):
        scene = sj.Scene.rectangle(nx=4, ny=5).with_bending(md.TERM.name)
        model = scene.compile()
        X = model.full_state(scene.initial_state())
        X = X + 0.2 * rng.standard_normal(X.shape)
        es = next(s for s in model.assembler_at(X).sets if s.name == md.TERM.name)
        assert es.chain is md.CHAIN
        xl = jnp.asarray(gather(X, es.idx, es.scalars))
        p = jax.tree_util.tree_map(jnp.asarray, es.params)
        egh = jax.jit(jax.vmap(lambda u, v, md=md: md.CHAIN.egh(mode, u, v)))
        e, g, H = egh(xl, p)
        # jitted: eager, each of the references' primitives dispatches apart (~3x slower)
        e0, g0 = jax.jit(jax.vmap(jax.value_and_grad(md.energy)))(xl, p)
        np.testing.assert_allclose(e, e0, rtol=1e-12)
        np.testing.assert_allclose(g, g0, rtol=1e-10, atol=1e-12 * float(jnp.abs(g0).max()))
        if mode == "gauss-newton":
            J = jax.jit(jax.vmap(jax.jacfwd(md.residual)))(xl, p).reshape(len(xl), 3, -1)
            H0 = 2.0 * jnp.einsum("eri,erj->eij", J, J)
            np.testing.assert_allclose(H, H0, rtol=1e-10, atol=1e-12 * float(jnp.abs(H0).max()))
        else:
            d = jnp.asarray(rng.standard_normal(xl.shape))
            Hd = jnp.einsum("eij,ej->ei", H, d.reshape(len(xl), -1))
            err = []
            for h in (1e-3, 1e-4, 1e-5, 1e-6):
                gp, gm = egh(xl + h * d, p)[1], egh(xl - h * d, p)[1]
                fd = ((gp - gm) / (2 * h)).reshape(len(xl), -1)
                err.append(float(jnp.abs(fd - Hd).max() / jnp.abs(Hd).max()))
            assert min(err) < 1e-7 and err[1] < 0.05 * err[0], (md.TERM.name, err)
            sym = H.transpose(0, 2, 1)
            np.testing.assert_allclose(H, sym, atol=1e-12 * float(jnp.abs(H).max()))


@pytest.mark.parametrize("k, rows", [(4, 4), (3, 5)])
def test_psd_part_in_the_translations_complement_equals_the_full_one(rng, k, rows):
    # a translation-invariant element's Hessian Tᵀ H_d T has the translations of its k
    # node rows as exact null vectors: its PSD part, from eigendecompositions 3 smaller,
    # equals the full one (rows after k: scalar unknowns, left alone by translations)
    from shelljax.assembly import (
        _difference_map,
        _psd_projection,
        _psd_projection_invariant,
    )

    T = _difference_map(k, rows)
    Hd = rng.normal(size=(20, 3 * rows - 3, 3 * rows - 3))
    H = T.T @ (Hd + np.swapaxes(Hd, 1, 2)) @ T
    full, small = _psd_projection(H), _psd_projection_invariant(H, k)
    assert np.abs(small - full).max() <= 1e-12 * np.abs(full).max()
    assert np.linalg.eigvalsh(full).min() < 1e-9 < np.linalg.eigvalsh(H).max()  # not trivial
    assert (np.linalg.eigvalsh(H).min(1) < -1e-3).all()  # every H indefinite: projected


def _folded_pairs(bending: str = "hinge"):
    """(x, the contact assembler at x) of a 6x6 sheet with contact, its upper half folded
    back over the lower, 0.02 above it (with ``bending``'s scalar unknowns, if any, 0)."""
    sc = sj.Scene.rectangle(1.0, 1.0, 6, 6).with_self_contact(dhat=0.05).with_bending(bending)
    v = sc.sheet.vertices
    x = np.column_stack([v, np.zeros(len(v))])
    top = v[:, 1] > 0.5 + 1e-9
    x[top] = np.column_stack([v[top, 0], 1.0 - v[top, 1], np.full(top.sum(), 0.02)])
    model = sc.compile()
    x = np.vstack([x, np.zeros((model.n_aux, 3))])
    return x, model.contact.assembler(x)


def test_a_combined_like_an_earlier_one_keeps_or_grows_its_pattern_with_the_same_values():
    """``Combined(base, sets, like=earlier)``: the earlier pattern's very arrays when it
    holds every entry (fewer pairs: the linear solver keeps its analysis), grown when
    pairs are new, rebuilt when its extra entries outnumber twice the new sets' own;
    the energy, gradient and Hessian those of a fresh Combined either way, and the
    connectivity ``_key`` that of the present sets only."""
    from shelljax.assembly import Combined

    x, full = _folded_pairs()
    assert isinstance(full, Combined) and full.extra
    base = full.base

    def first(k):  # the first k pairs of each set (k < 0: all but the last -k)
        return [
            dataclasses.replace(
                s, idx=s.idx[:k], params={n: np.asarray(a)[:k] for n, a in s.params.items()}
            )
            for s in full.extra
        ]

    half = Combined(base, first(len(full.extra[-1]) // 2))
    for sets, like, grows in ((first(-2), full, False), (full.extra, half, True)):
        kept, fresh = Combined(base, sets, like=like), Combined(base, sets)
        if grows:  # like's entries and the new ones
            assert len(like._keys) < len(kept._keys)
            assert set(like._keys) | set(fresh._keys) == set(kept._keys)
        else:
            assert kept.indptr is like.indptr and kept.indices is like.indices
            assert set(fresh._keys) <= set(kept._keys)
        e0, g0, H0 = fresh.evaluate(x, "exact")
        e1, g1, H1 = kept.evaluate(x, "exact")
        assert e1 == pytest.approx(e0, rel=1e-14) and np.allclose(g1, g0, rtol=0, atol=1e-14)
        assert abs(H1 - H0).max() <= 1e-12 * abs(H0).max()
        np.testing.assert_array_equal(kept._key, fresh._key)
    # a pattern far larger than the present sets need is not kept
    one = first(1)
    big_like = Combined(base, full.extra)
    rebuilt = Combined(base, one, like=big_like)
    assert len(big_like._extra_keys) > 2 * len(Combined(base, one)._extra_keys) + 64
    assert rebuilt.nnz == Combined(base, one).nnz


def test_contact_pairs_differentiated_by_piece_equal_the_whole_energys_derivatives():
    """A :class:`Combined` differentiates each contact pair through its closest-feature
    piece (``ElementSet.cases``): energy, gradient and Hessian (exact and with the
    pairs' Hessians projected) those of the whole energy's kernels, pairs of several
    cases and inactive ones among them."""
    from shelljax.assembly import Combined

    sc = sj.Scene.rectangle(1.0, 1.0, 6, 6).with_self_contact(dhat=0.05)
    v = sc.sheet.vertices
    x = np.column_stack([v, np.zeros(len(v))])
    top = v[:, 1] > 0.5 + 1e-9  # folded back over the lower half, 0.02 above it, skewed
    x[top] = np.column_stack([v[top, 0] + 0.03, 1.0 - v[top, 1] + 0.01, np.full(top.sum(), 0.02)])
    x += np.random.default_rng(3).normal(size=x.shape) * 2e-3
    by_piece = sc.compile().contact.assembler(x)
    assert isinstance(by_piece, Combined) and all(s.cases is not None for s in by_piece.extra)
    whole = Combined(by_piece.base, [dataclasses.replace(s, cases=None) for s in by_piece.extra])
    for s in by_piece.extra:
        xl = np.asarray(s.local(x))
        case, active = s.cases.classify(xl, {k: np.asarray(a) for k, a in s.params.items()})
        assert len(np.unique(case[active])) >= 2 and not active.all(), s.name
    for mode in ("exact", "gauss-newton"):
        e0, g0, H0 = whole.evaluate(x, mode)
        e1, g1, H1 = by_piece.evaluate(x, mode)
        assert e1 == e0
        assert np.abs(g1 - g0).max() <= 1e-13 * np.abs(g0).max()
        assert abs(H1 - H0).max() <= 1e-12 * abs(H0).max()
    np.testing.assert_allclose(
        by_piece.energy_gradient(x)[1], g0, rtol=0, atol=1e-13 * abs(g0).max()
    )


def test_a_dispatched_evaluation_is_the_evaluation_and_belongs_to_its_x_and_mode():
    """``Assembler.dispatch`` launches the kernel without waiting; ``evaluate(x, mode,
    pending=...)`` then gives what a plain evaluate gives, for an Assembler and for a
    Combined over it (the contact solve's pairs found meanwhile). A pending evaluation of
    another mode or assembler is not used; one dispatched at another x is refused."""
    from shelljax.assembly import Combined

    x, comb = _folded_pairs()
    assert isinstance(comb, Combined) and comb.extra
    base = comb.base
    for asm in (base, comb):
        for mode in ("exact", "gauss-newton"):
            e0, g0, H0 = asm.evaluate(x, mode)
            for pend in (base.dispatch(x, mode), base.dispatch(x, "project")):
                e1, g1, H1 = asm.evaluate(x, mode, pending=pend)
                assert e1 == e0 and np.array_equal(g1, g0) and np.array_equal(H1.data, H0.data)
    with pytest.raises(ValueError, match="another x"):
        base.evaluate(x, "exact", pending=base.dispatch(x + 0.0, "exact"))
    with pytest.raises(ValueError, match="unknown Hessian mode"):
        base.dispatch(x, "newest")


@pytest.mark.parametrize("bending", ["hinge", "midedge_dof"])
def test_a_combineds_block_pattern_and_slots_are_its_entries_own(bending):
    """Node-stencil sets (contact pairs) find their pattern entries and Hessian slots per
    node pair (3x3 blocks); they are those of a search per entry: every entry of each
    element Hessian is in the pattern at its slot, and the entries the scene's pattern
    lacks are exactly the new ones (also beside the mid-edge directors' scalar unknowns,
    whose columns the rows of a node share)."""
    from shelljax.assembly import Combined

    _, full = _folded_pairs(bending)
    comb = Combined(full.base, full.extra)
    N = 3 * comb.n_nodes
    wanted = []
    for s, d, slots, _ in comb._parts:
        ek = (d[:, :, None] * N + d[:, None, :]).reshape(len(s), -1)
        np.testing.assert_array_equal(comb._keys[slots], ek)
        wanted.append(ek.ravel())
    wanted = np.unique(np.concatenate(wanted))
    lacking = wanted[~np.isin(wanted, full.base._dof_key)]
    np.testing.assert_array_equal(comb._extra_keys, lacking)
    assert set(comb._keys) == set(full.base._dof_key) | set(lacking)
