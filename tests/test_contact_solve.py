"""Contact in solves: a sheet comes to rest on the table, a folded sheet pushed through
itself stops on itself (and goes through without contact), contact-set changes reuse
the compiled kernels, scenes without contact pay nothing, scene options and files."""

import functools
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import counted_crossings

import shelljax as sj
from shelljax import contact_geometry as geo
from shelljax import demos
from shelljax.elements import contact
from shelljax.newton import newton
from shelljax.settle import pin_gaps


def test_sheet_dropped_under_gravity_rests_above_the_ground():
    h = -0.3
    s = sj.Scene.rectangle(1.0, 1.0, 4, 4).with_gravity().with_ground(h, dhat=0.01)
    r = sj.solve(s, max_step=0.1)
    assert r.converged, r.summary()
    z = r.x[:, 2]
    assert z.min() > h and z.max() < h + 0.01  # resting on the table, inside the band
    assert np.all(np.isfinite(r.x))


def test_ground_step_never_goes_below():
    s = sj.Scene.rectangle(1.0, 1.0, 3, 3).with_gravity().with_ground(-0.05, dhat=0.01)
    x = s.initial_state(0.0)
    v = np.zeros_like(x)
    v[:, 2] = -2.0  # thrown at the table: x̂ = x + dt v is below it after one step
    for _ in range(4):
        x, v, r = sj.step(s, x, v, 0.05, max_step=0.1)
        assert r.converged and x[:, 2].min() > -0.05


def _folded():
    """A T-shaped sheet folded over u = 1 (U-turn of radius 0.4/π, isometric): the wide
    lower part (u <= 1, y in [0, 1]) held flat, the narrow upper part (y in [0.25,
    0.75]) over it, its free end dragged to 0.3 below the lower layer.

    The upper part is narrower so that its edges lie over the lower layer's interior:
    point–triangle contact alone then keeps the layers apart (no edge–edge crossing at
    aligned boundaries, which this model does not check).
    """
    rect = sj.Sheet.rectangle(2.0, 1.0, 10, 4)
    cen = rect.vertices[rect.triangles].mean(1)
    keep = (cen[:, 0] < 1) | ((cen[:, 1] > 0.25) & (cen[:, 1] < 0.75))
    used, tris = np.unique(rect.triangles[keep], return_inverse=True)
    s = sj.Scene(sj.Sheet(rect.vertices[used], tris.reshape(-1, 3)))
    v = s.sheet.vertices
    R = 0.4 / np.pi
    u, y = v[:, 0], v[:, 1]
    phi = np.clip((u - 1) / R, 0, np.pi)
    bend = u < 1 + np.pi * R
    x0 = np.column_stack(
        [
            np.where(u <= 1, u, np.where(bend, 1 + R * np.sin(phi), 1 - (u - 1 - np.pi * R))),
            y,
            np.where(u <= 1, 0.0, np.where(bend, R * (1 - np.cos(phi)), 2 * R)),
        ]
    )
    lower = np.flatnonzero(u <= 1 + 1e-9)
    s = s.fix(lower, x0[lower])
    for i in np.flatnonzero(np.isclose(u, 2.0)):
        s = s.drag(int(i), (x0[i, 0], y[i], -0.3))
    upper = np.flatnonzero(u > 1 + np.pi * R - 1e-9)  # over the lower layer
    return s.without_self_contact(), x0, upper


def test_folded_sheet_pushed_through_itself_stops_on_itself():
    s, x0, upper = _folded()
    free = sj.solve(s, x0, max_step=0.1)
    assert free.converged and free.x[upper, 2].min() < -0.2  # without contact: through
    sc = s.with_self_contact(dhat=0.01)
    seen = []  # every accepted iterate
    r = sj.solve(sc, x0, max_step=0.1, callback=lambda i, x, rec: seen.append(x[upper, 2].min()))
    assert r.converged, r.summary()
    # the signed distance to the (flat, held) lower layer stays positive at every
    # iterate; the dragged end rests on it, inside the barrier's band
    assert min(seen) > 0 and r.x[upper, 2].min() < 0.01
    assert max(h["contact_pairs"] for h in r.history) > 0


def test_contact_set_changes_do_not_recompile():
    s, x0, upper = _folded()
    sc = s.with_self_contact(dhat=0.01)
    solver = contact.ContactSolver(sc, sc.assembler)
    asms = []
    for near in ([2], [4], [1], list(range(len(upper)))):  # upper nodes lowered
        x = x0.copy()
        x[upper[near], 2] = 0.005
        asms.append(solver.assembler(x))
    for name in ("self_contact", "edge_contact"):  # both sets change size
        counts = [len(next(es for es in a.sets if es.name == name)) for a in asms]
        assert len(set(counts)) >= 3, (name, counts)
    assert max(len(a.sets[-1]) for a in asms) > 256  # more than one chunk
    asms[0].evaluate(x0, "exact")
    asms[0].energy_gradient(x0)
    before = sj.compile_count()
    for a in asms[1:]:
        e, g, H = a.evaluate(x0, "exact")
        assert np.isfinite(e)
        a.energy_gradient(x0)
    assert sj.compile_count() == before
    assert solver.assembler(x) is asms[-1]  # unchanged set: the same assembler
    # and the scene's own kernel is the contact-free solve's
    assert all(a.base is sc.assembler for a in asms)


@functools.cache
def _pair_derivatives(energy, active):
    """Jitted (activity, energy, jax.grad, jax.hessian) of an element energy, vmapped."""
    f = lambda xl, p: (active(xl, p), energy(xl, p), jax.grad(energy)(xl, p),
                       jax.hessian(energy)(xl, p))  # fmt: skip
    return jax.jit(jax.vmap(f))


def _pair_reference(sets, x, n):
    """(energy, gradient (n, 3), exact Hessian (3n, 3n), its per-element PSD projection,
    energy per set) of element sets summed element by element from ``jax.grad`` /
    ``jax.hessian`` of their energies: the reference for :class:`assembly.Combined`."""
    E, terms = 0.0, {}
    g, H, P = np.zeros(3 * n), np.zeros((3 * n, 3 * n)), np.zeros((3 * n, 3 * n))
    for es in sets:
        xl = jnp.asarray(es.local(x))
        act, e, ge, He = (
            np.asarray(a) for a in _pair_derivatives(es.energy, es.active)(xl, es.params)
        )
        e, ge, He = np.where(act, e, 0.0), ge.reshape(len(es), -1), He.reshape(len(es), 12, 12)
        w, V = np.linalg.eigh(He)
        Pe = (V * np.maximum(w, 0)[:, None, :]) @ np.swapaxes(V, 1, 2)
        terms[es.name] = float(e.sum())
        E += terms[es.name]
        d = es.dofs()
        for k in np.flatnonzero(act):
            g[d[k]] += ge[k]
            H[np.ix_(d[k], d[k])] += He[k]
            P[np.ix_(d[k], d[k])] += Pe[k]
    return E, g.reshape(n, 3), H, P, terms


def test_pairs_evaluated_apart_equal_the_sum_of_their_elements():
    """assembly.Combined (chunked pair kernels, derivatives of the pairs in the band
    only, host-side sum into the union pattern) against the scene's assembler plus the
    pairs summed one by one from ``jax.grad`` / ``jax.hessian``: values, gradients,
    Hessians (exact; per element projected to PSD in the other modes, IPC's treatment)
    with and without the fixed-node elimination, energy per term, connectivity. The
    folded sheet's aligned layers have exactly parallel edge pairs (zero energy) and put
    nodes exactly on closest-feature boundaries, where the Hessian jumps with each
    evaluation's rounding: Hessians are compared at a state jittered off them."""
    from shelljax.assembly import CHUNK, DERIV_CHUNK

    s, x0, upper = _folded()
    sc = s.with_self_contact(dhat=0.01)
    base = sc.assembler
    solver = contact.ContactSolver(sc, base)
    x = x0.copy()
    x[upper, 2] = 0.005
    c = solver.assembler(x)
    n = c.n_nodes
    assert max(len(es) for es in c.extra) > CHUNK > DERIV_CHUNK  # several chunks
    e0, g0, _ = base.evaluate(x, "exact", eliminate=False)
    e2, g2, _, _, terms2 = _pair_reference(c.extra, x, n)
    e1, g1, _ = c.evaluate(x, "exact", eliminate=False)
    assert e1 == pytest.approx(e0 + e2, rel=1e-13)
    np.testing.assert_allclose(g1, g0 + g2, rtol=0, atol=1e-12 * np.abs(g0 + g2).max())
    xj = x + 1e-6 * np.random.default_rng(0).standard_normal(x.shape)
    _, _, H2, P2, _ = _pair_reference(c.extra, xj, n)
    H = base.hessian(xj).toarray() + H2
    scale = abs(H).max()
    H1 = c.hessian(xj).toarray()
    assert abs(H1 - H).max() <= 1e-9 * scale and abs(H1 - H1.T).max() <= 1e-12 * scale
    # elimination: identity on the fixed rows and columns, the free block unchanged
    free = ~base.fixed_dof
    _, ge, He = c.evaluate(x, "exact")
    assert np.all(ge[base.fixed] == 0) and np.allclose(ge[~base.fixed], g1[~base.fixed])
    He = c.evaluate(xj, "exact")[2].toarray()
    assert abs(He[np.ix_(free, free)] - H[np.ix_(free, free)]).max() <= 1e-9 * scale
    np.testing.assert_array_equal(He[np.ix_(~free, ~free)], np.eye(int((~free).sum())))
    assert not He[np.ix_(~free, free)].any()
    # the other modes: the pairs' share is PSD where their exact Hessian is not
    dH = (c.hessian(xj, "gauss-newton") - base.hessian(xj, "gauss-newton")).toarray()
    assert abs(dH - P2).max() <= 1e-9 * scale
    assert np.linalg.eigvalsh(dH).min() >= -1e-9 * scale
    assert np.linalg.eigvalsh(H2).min() < -1e-3 * scale
    assert c.energy(x) == pytest.approx(e0 + e2, rel=1e-13)
    np.testing.assert_allclose(c.energy_gradient(x, eliminate=False)[1], g1, atol=1e-12 * scale)
    assert c.energy_terms(x) == pytest.approx({**base.energy_terms(x), **terms2}, rel=1e-12)
    keys = [(es.idx[:, :, None] * n + es.idx[:, None, :]).ravel() for es in c.extra]
    np.testing.assert_array_equal(c._key, np.union1d(base._key, np.concatenate(keys)))


def test_scene_without_contact_has_no_contact_set():
    s = sj.Scene.rectangle(1.0, 1.0, 3, 3).without_self_contact()
    assert not s.has_contact and s.ground is None and s.self_contact is None
    names = [es.name for es in s.element_sets()]
    assert "ground" not in names and "self_contact" not in names
    assert s.contact_assembler(s.initial_state()) is s.assembler
    r = sj.solve(s.with_gravity().fix([0, 1, 2]), max_iter=3)
    assert all("contact_pairs" not in h for h in r.history)
    g = s.with_ground(-1.0)
    assert [es.name for es in g.element_sets()][-1] == "ground"
    assert g.with_ground(None).ground is None and not g.with_ground(None).has_contact


def test_the_default_dhat_follows_the_mesh_and_is_kept():
    """d̂ defaults to DHAT_PER_EDGE times the mean rest edge: a sheet 100 times larger
    gets a d̂ 100 times larger, a mesh twice as fine half of it (an absolute 0.01 was a
    whole cell of an A4 sheet in metres at 20x30); a cut afterwards keeps the value."""
    from shelljax.scene import DHAT_PER_EDGE

    small = sj.Scene.rectangle(1.0, 1.0, 10, 10).with_self_contact().self_contact.dhat
    big = sj.Scene.rectangle(100.0, 100.0, 10, 10).with_self_contact().self_contact.dhat
    fine = sj.Scene.rectangle(1.0, 1.0, 20, 20).with_self_contact().self_contact.dhat
    assert big == pytest.approx(100 * small) and fine == pytest.approx(0.5 * small, rel=0.01)
    v = sj.Scene.rectangle(1.0, 1.0, 10, 10).sheet
    e = v.vertices[v.edges]
    assert small == pytest.approx(DHAT_PER_EDGE * np.linalg.norm(e[:, 1] - e[:, 0], axis=1).mean())
    s = sj.Scene.rectangle(1.0, 1.0, 10, 10).with_self_contact()
    assert s.cut_polyline([(0.5, 0.0), (0.5, 0.6)]).self_contact.dhat == small
    assert (
        sj.Scene.rectangle(1.0, 1.0, 10, 10).with_self_contact(dhat=0.02).self_contact.dhat == 0.02
    )


@pytest.mark.parametrize(
    "kw", [{"dhat": -0.01}, {"dhat": 0.0}, {"stiffness": np.nan}, {"stiffness": -1.0}]
)
def test_bad_contact_options_are_refused(kw):
    s = sj.Scene.rectangle(1.0, 1.0, 2, 2)
    before = s.self_contact
    with pytest.raises(sj.SceneError):
        s.with_ground(0.0, **kw)
    with pytest.raises(sj.SceneError):
        s.with_self_contact(**kw)
    with pytest.raises(sj.SceneError):
        s.with_ground(float("inf"))
    assert s.ground is None and s.self_contact == before


def test_infeasible_start_is_an_error():
    s = sj.Scene.rectangle(1.0, 1.0, 2, 2).with_ground(0.5)
    x0 = s.sheet.flat_state(0.0)  # the flat sheet at z = 0, under the table
    with pytest.raises(ValueError, match="below the ground"):
        sj.solve(s, x0)


def test_scene_files_keep_contact_and_old_files_load(tmp_path):
    s = sj.Scene.rectangle(1.0, 1.0, 2, 2).with_ground(-0.25, dhat=0.02, stiffness=50.0)
    s = s.with_self_contact(dhat=0.005)
    t = sj.load(sj.save(s, tmp_path / "c.json"))
    assert t.ground == s.ground and t.self_contact == s.self_contact
    d = json.loads((tmp_path / "c.json").read_text())
    old = {k: v for k, v in d.items() if k not in ("ground", "self_contact")}
    (tmp_path / "old.json").write_text(json.dumps(old))
    o = sj.load(tmp_path / "old.json")
    assert o.ground is None and o.self_contact is None
    for field, bad in (
        ("ground", {"height": 0.0, "dhat": -1.0}),
        ("ground", {"height": "low"}),
        ("self_contact", {"dhat": 0.01, "kappa": 3.0}),
        ("self_contact", 5),
    ):
        (tmp_path / "bad.json").write_text(json.dumps({**d, field: bad}))
        with pytest.raises(sj.SceneFileError, match=field):
            sj.load(tmp_path / "bad.json")


def test_default_start_is_lifted_above_the_ground():
    s = sj.Scene.rectangle(1.0, 1.0, 3, 3).with_gravity().with_ground(0.2, dhat=0.01)
    x0 = s.initial_state()
    assert x0[:, 2].min() >= 0.21 - 1e-12
    r = sj.solve(s)  # the plain call works from the default start
    assert r.converged, r.summary()
    assert 0.2 < r.x[:, 2].min() < 0.21  # resting inside the barrier's band


def _flaps():
    """A 2x1 sheet (10x4) folded over u = 1 (U-turn radius 0.4/π) at full width, so the
    layers' boundary edges are aligned; the U-turn held, the lower flap's end dragged up
    and the upper flap's end dragged down through each other."""
    s = sj.Scene.rectangle(2.0, 1.0, 10, 4)
    v = s.sheet.vertices
    R = 0.4 / np.pi
    u, y = v[:, 0], v[:, 1]
    phi = np.clip((u - 1) / R, 0, np.pi)
    bend = u < 1 + np.pi * R
    x0 = np.column_stack(
        [
            np.where(u <= 1, u, np.where(bend, 1 + R * np.sin(phi), 1 - (u - 1 - np.pi * R))),
            y,
            np.where(u <= 1, 0.0, np.where(bend, R * (1 - np.cos(phi)), 2 * R)),
        ]
    )
    held = np.flatnonzero((u >= 1 - 1e-9) & (u <= 1 + np.pi * R + 1e-9))
    s = s.fix(held, x0[held])
    for i in np.flatnonzero(np.isclose(u, 0.0)):
        s = s.drag(int(i), (x0[i, 0], y[i], 0.3))
    for i in np.flatnonzero(np.isclose(u, 2.0)):
        s = s.drag(int(i), (x0[i, 0], y[i], -0.3))
    return s.without_self_contact(), x0


def test_flaps_driven_through_each_other_stay_apart():
    s, x0 = _flaps()
    tri = s.sheet.triangles
    free = sj.solve(s, x0, max_step=0.1)
    assert not geo.is_intersection_free(free.x, tri, backend="numpy")  # without contact
    sc = s.with_self_contact(dhat=0.01)
    bad = []  # accepted iterates that intersect (independent exact check)
    r = sj.solve(
        sc,
        x0,
        max_step=0.1,
        max_iter=150,
        callback=lambda i, x, rec: (
            bad.append(i) if len(geo.intersecting_triangle_pairs(x, tri)) else None
        ),
    )
    assert not bad and geo.is_intersection_free(r.x, tri, backend="numpy")
    assert max(h["contact_pairs"] for h in r.history) > 0


def test_active_sets_from_the_step_bound_equal_a_fresh_detection(monkeypatch):
    """The next iterate's pairs come from the step bound's swept candidates: at every
    iterate they equal what a fresh broad phase finds."""
    s, x0 = _flaps()
    sc = s.with_self_contact(dhat=0.01)
    checked = []
    orig = contact.ContactSolver._pairs

    def spy(self, x, radius, excluded=None):
        got = orig(self, x, radius, excluded)
        if radius == self.radius and excluded is None and self._from_step(x) is not None:
            cand, self._cand = self._cand, None
            fresh = orig(self, x, radius)
            self._cand = cand
            for (p, d), (q, e) in zip(got, fresh, strict=True):
                np.testing.assert_array_equal(p, q)
                np.testing.assert_allclose(d, e, rtol=0, atol=1e-15)
            checked.append(len(got[0][0]) + len(got[1][0]))
        return got

    monkeypatch.setattr(contact.ContactSolver, "_pairs", spy)
    r = sj.solve(sc, x0, max_step=0.1, max_iter=60)
    assert len(checked) >= 10 and max(checked) > 0, (len(checked), r.summary())


def _strips():
    """Two separate strips: A (10x1 cells, 1.0 x 0.06) held flat at z = 0 along x, B
    (10x2, 1.0 x 0.2) standing in the plane x = 0.5 above A, its lower edge along y at
    z = 0.05, dragged down to z = -0.3 (A's nodes are off B's plane, B's nodes beside
    A: no node ever passes through a triangle, only B's lower edges through A)."""
    a = sj.Sheet.rectangle(1.0, 0.06, 10, 1)
    b = sj.Sheet.rectangle(1.0, 0.2, 10, 2)
    va = a.vertices
    vb = b.vertices + [0.0, 1.0]  # apart from A in the template
    sheet = sj.Sheet(np.vstack([va, vb]), np.vstack([a.triangles, b.triangles + a.n_nodes]))
    xa = np.column_stack([va[:, 0] + 0.05, va[:, 1] - 0.03, np.zeros(a.n_nodes)])
    xb = np.column_stack(
        [np.full(b.n_nodes, 0.5), b.vertices[:, 0] - 0.45, b.vertices[:, 1] + 0.05]
    )
    x0 = np.vstack([xa, xb])
    s = sj.Scene(sheet).fix(np.arange(a.n_nodes), xa)
    low = a.n_nodes + np.flatnonzero(np.isclose(b.vertices[:, 1], 0.0))
    for i in low:
        s = s.drag(int(i), (0.5, x0[i, 1], -0.3))
    return s, x0, low


def test_strips_crossing_edge_on_need_edge_edge_contact():
    s, x0, low = _strips()
    tri = s.sheet.triangles
    sc = s.with_self_contact(dhat=0.01)
    opts = {"max_step": 0.05, "max_iter": 120}
    seen = []  # whether each accepted iterate intersects
    cb = lambda i, x, rec: seen.append(not geo.is_intersection_free(x, tri, backend="numpy"))
    only_pt = contact.ContactSolver(sc, sc.assembler, edge_edge=False)
    # the low-level solver takes a contact model of one's own (here: without edge-edge)
    pt_only = newton(
        sc.assembler, sc.compile().place_fixed(x0), contact=only_pt, callback=cb, **opts
    )
    # point–triangle contact alone: B passes through A (intersecting on the way, all of
    # B below A at the end while still spanning across it)
    b = np.arange(len(x0)) >= low.min()  # the nodes of B (numbered after A)
    assert any(seen) and pt_only.x[b, 2].max() < 0
    assert pt_only.x[b, 1].min() < -0.1 and pt_only.x[b, 1].max() > 0.1
    seen.clear()
    r = sj.solve(sc, x0, callback=cb, **opts)
    assert not any(seen)
    assert np.all(np.isfinite(r.x))
    assert geo.is_intersection_free(r.x, tri, backend="numpy")
    # B's lower edge is caught on A: its middle nodes stay above, held by edge–edge pairs
    mid = low[np.abs(x0[low, 1]) < 0.1]
    assert r.x[mid, 2].min() > -0.05
    assert any(h["contact_pairs"] for h in r.history)


def test_every_entry_point_keeps_the_fold_on_itself():
    """solve, step and equilibrium simulate one model: with self-contact none of them
    lets the dragged layer pass through the held one (without it each one does)."""
    s, x0, upper = _folded()
    sc = s.with_self_contact(dhat=0.01)
    solved = sj.solve(sc, x0, max_step=0.1)
    eq = np.asarray(sj.equilibrium(sc, x0=x0, max_step=0.1))
    assert eq[upper, 2].min() > 0 and np.abs(eq - solved.x).max() < 1e-6
    assert np.asarray(sj.equilibrium(s, x0=x0, max_step=0.1))[upper, 2].min() < -0.2
    x, v = x0, np.zeros_like(x0)
    for _ in range(3):
        x, v, r = sj.step(sc, x, v, 0.5, max_step=0.1)
        assert x[upper, 2].min() > 0


def test_closing_with_self_contact_goes_contact_free_first():
    """From the flat sheet a self-contact scene is closed contact-free, then settled with
    the barrier on from that shape (crossing nowhere outside its seam): an equilibrium of the contact
    model, reported as such, each record saying its phase."""
    # README's tube
    s, opts = demos.tube()
    sc = s.with_self_contact()
    seen = []
    r = sj.solve(sc, callback=lambda it, x, rec: seen.append((it, rec["phase"])), **opts)
    assert r.converged and counted_crossings(sc, r.x) == 0 and r.stable, r.summary()
    phases = [h["phase"] for h in r.history]
    assert phases[0] == 0 and phases[-1] == 1 and phases == sorted(phases)
    assert not any("stage" in h for h in r.history if h["phase"] == 1)  # no fallback
    assert [p for _, p in seen] == phases and [i for i, _ in seen] == list(range(1, len(seen) + 1))
    assert r.iterations == len(r.history)
    m = sc.compile()
    assert np.abs(m.gradient(r.x, eliminate=True)).max() < 1e-6
    # phase 0 is the contact-free scene closed to the glue gap: the pins' springs closed
    # to d̂ (the rest length they have with contact), not to 0, so the layers meet from
    # the side they come from; the contact phase then moved it (closing with contact
    # from the start, the fallback, is the next test's)
    free = [h for h in r.history if h["phase"] == 0 and "order" not in h]
    # (then its seam's layers put in one order: solves with records marked "order")
    assert any("order" in h for h in r.history if h["phase"] == 0)
    thesis, dhat = s.without_self_contact(), sc.self_contact.dhat
    glue = thesis.compile().with_params({"pin_rest": m.params["pin_rest"]})
    closed = glue.solve(**opts)
    assert free[-1]["energy"] == pytest.approx(closed.energy, rel=1e-9)
    assert np.abs(pin_gaps(glue.assembler, closed.x) - dhat).max() < 0.2 * dhat
    # (the thesis' own closing ends with the glued points on each other)
    assert pin_gaps(thesis.assembler, sj.solve(thesis, **opts).x).max() < 0.2 * dhat
    assert abs(r.energy - free[-1]["energy"]) > 1e-6 and r.iterations > len(free)
    assert r.intersection_free and not r.seams_cross, r.summary()  # (since 2026-12-25)


def test_a_closing_that_ends_at_a_saddle_is_moved_off_it(monkeypatch):
    """tests/test_adjoint.py's sheet (two rows clamped, a pin, a drag, a load, gravity, a
    crease) closed from the exactly flat sheet: the contact-free closing never leaves
    the plane and ends at a saddle (pressed in its own plane). With self-contact the
    solve steps off it along its unstable mode and ends at a stable minimum, lower in
    energy (before 2026-12-24 (third) it got there by chance: its contact phase started
    away from equilibrium, its pins resting at d̂ after a closing to 0). Closed as the
    default does, the crease's rest angle folds the sheet out of the plane first (the
    closing's fold stage), and no closing meets the saddle: fold_first=False here."""
    from shelljax import model as model_mod

    s = sj.Scene.rectangle(width=1.0, height=1.0, nx=4, ny=4).fix(np.arange(10))
    s = s.add_pin(sj.Handle((0.3, 0.8), 0.2, 0.06), sj.Handle((0.7, 0.8), 0.5, 0.06))
    s = s.drag(22, (0.5, 0.9, 0.25)).force([24], (0.0, 0.1, 0.08)).with_gravity()
    s = s.crease((11, 17), rest_angle=0.3, stiffness=2.0).with_material(kb=0.01, density=0.05)
    folded = sj.solve(s.without_self_contact(), hessian="exact")
    assert folded.converged and folded.stable, folded.summary()
    assert min(h["stage"] for h in folded.history) == -1
    flat = sj.solve(s.without_self_contact(), hessian="exact", fold_first=False)
    assert flat.converged and not flat.stable  # the thesis' model stays on the saddle
    assert {h["stage"] for h in flat.history} == set(range(5))
    r = sj.solve(s, hessian="exact", fold_first=False)
    assert r.converged and r.stable and r.intersection_free, r.summary()
    assert r.energy < flat.energy - 1e-3
    monkeypatch.setattr(model_mod, "SADDLE_ESCAPES", 0)
    stuck = sj.solve(s, hessian="exact", fold_first=False)
    assert stuck.converged and not stuck.stable


def test_contact_free_closing_that_passes_through_falls_back_to_contact():
    """A drag closed through the held layer: the contact-free closing ends through it, so
    the scene is closed again with contact from the start, and stays on itself."""
    s, x0, upper = _folded()
    sc = s.with_self_contact(dhat=0.01)
    r = sj.solve(sc, x0, close=True, stages=2, max_step=0.1)
    assert r.converged, r.summary()
    assert r.x[upper, 2].min() > 0 and r.intersection_free
    back = [h for h in r.history if h["phase"] == 1]
    assert back and all("stage" in h for h in back)  # the fallback's closing
    assert any(h["phase"] == 0 for h in r.history)


def test_contact_solves_of_coarse_tubes_end_at_stable_minima():
    """A coarse tube, where nodes rest on another layer's edges (saddles of the barrier,
    its ``b′∇²d`` along the edge): the contact solve (positive-definite Newton matrices,
    contact Hessians projected while far, exact near the end) ends at a stable minimum
    crossing nowhere outside its seam. This 8x12 tube with 12 pins jammed before the
    projection (E 0.246, |g| 4.2 after 200 iterations)."""
    s, opts = demos.tube(8, 12, pins=12)
    sc = s.with_self_contact()
    r = sj.solve(sc, **opts)
    assert r.converged and counted_crossings(sc, r.x) == 0 and r.stable, r.summary()
    assert r.energy < 0.16  # its tab's layers in one order (0.154; crossed in an X, 0.14)
    assert r.intersection_free
    assert any(h["hessian"] == "exact" for h in r.history if h["phase"] == 1)
    with pytest.raises(ValueError, match="definite"):
        sj.solve(sc, definite=1, **opts)


def test_verlet_list_step_bounds_are_safe_and_hold_the_next_active_pairs():
    """ContactSolver's step bound from its Verlet list (pairs within pad + skin at the
    list's state, reused while no node has moved skin/2), over a walk of small steps
    along and towards the lower layer (the list reused), a step too long for a list (bounded
    on the part the list covers, else by the swept broad phase) and more small ones: each bound is at least the swept broad phase's
    (it considers fewer far pairs) and as safe (the full bounded step is strictly
    feasible and crosses what the swept one's crosses), and every pair within the active radius at the
    new state is among the step's candidates (the next active set is found there)."""
    s, x0, upper = _folded()
    sc = s.with_self_contact(dhat=0.01)
    listed = contact.ContactSolver(sc, sc.assembler)
    swept = contact.ContactSolver(sc, sc.assembler)
    swept._listed = lambda x, dx, pad: None
    tris = listed.triangles
    rng = np.random.default_rng(3)
    x = x0.copy()
    x[upper, 2] = 0.012
    h = listed.skin / 0.25
    builds = used = 0
    for k in range(14):
        scale = 2.0 * h if k == 9 else 0.04 * h  # step 9 too long for the whole list
        dx = np.zeros_like(x)  # the upper layer slid along and pressed down, wobbling
        dx[upper] = 0.2 * scale * rng.standard_normal(x[upper].shape)
        dx[upper, 1] += scale
        dx[upper, 2] -= 0.3 * scale
        before = listed._list
        a, b = listed.step_limit(x, dx), swept.step_limit(x, dx)
        assert a >= b * (1 - 1e-12) and a > 0
        builds += listed._list is not before
        used += listed._list is before and k != 9
        xn = x + a * dx
        swept.check(xn)  # strictly feasible (a start: listed keeps its list)
        # (this rough walk folds the sheet's own neighbourhood into itself either way)
        crossing = {tuple(p) for p in geo.intersecting_triangle_pairs(x + b * dx, tris)}
        assert {tuple(p) for p in geo.intersecting_triangle_pairs(xn, tris)} == crossing
        pt, _ = geo.point_triangle_pairs(xn, tris, listed.radius, listed.excluded, listed.nodes)
        ee, _ = geo.edge_edge_pairs(xn, listed.edges, listed.radius, listed.excluded)
        for kind, now in (("pt", pt), ("ee", ee)):
            cand = {tuple(p) for p in listed._cand[1][kind]}
            assert {tuple(p) for p in now} <= cand
        x = x + 0.5 * a * dx
    assert builds >= 2 and used >= 8


def test_a_contact_solve_takes_the_same_steps_whatever_ran_before_it():
    """Designs solved again in the same process, after others of the same topology, give
    the same iterates to the last bit (the contact solver's Verlet list, candidates and
    kept pattern start afresh with each solve): a sweep's worker, a notebook and the
    editor get what a fresh process gets (a Dask sweep's second run on the same workers
    differed by 3e-10 while the pattern was kept across solves)."""
    from shelljax.sweep import grid, sweep

    scene, opts = demos.tube(6, 8, pins=3)
    params = grid(kb=[6e-4, 1.2e-3], **{"pin1.b": [(2.02, 1.5), (2.02, 1.7)]})
    first = sweep(scene, params, solve_options=opts, progress=False)
    again = sweep(scene, params[:2], solve_options=opts, progress=False)
    for r, s in zip(first[:2], again, strict=True):
        assert r["status"] == s["status"] == "converged"
        assert r["iterations"] == s["iterations"]
        np.testing.assert_array_equal(r["x"], s["x"])


def test_a_long_step_is_bounded_on_the_part_the_verlet_list_covers(monkeypatch):
    """A step far longer than the list's skin (the upper layer, 0.012 over the lower,
    pressed 0.3 down through it): the list covers the step's first part and the impact
    lies inside it, so the bound is the swept broad phase's own (to round-off) and no
    sheet-wide swept broad phase runs; the bounded step crosses nothing."""
    s, x0, upper = _folded()
    sc = s.with_self_contact(dhat=0.01)
    listed = contact.ContactSolver(sc, sc.assembler)
    swept = contact.ContactSolver(sc, sc.assembler)
    swept._listed = lambda x, dx, pad: None
    x = x0.copy()
    x[upper, 2] = 0.012
    dx = np.zeros_like(x)
    dx[upper, 2] = -0.3
    assert 0.3 > 4 * listed.skin  # too long for the whole step to be listed
    b = swept.step_limit(x, dx)
    calls = []
    real = contact.safe_step

    def counted(*args, **kw):
        calls.append(kw.get("pairs") is not None)
        return real(*args, **kw)

    monkeypatch.setattr(contact, "safe_step", counted)
    a = listed.step_limit(x, dx)
    assert calls == [True]  # the list's part alone
    assert a == pytest.approx(b, rel=1e-9) and 0 < a < 0.04
    listed.check(x + a * dx)
    assert not len(geo.intersecting_triangle_pairs(x + a * dx, listed.triangles))


def test_the_lips_of_a_cut_leave_out_only_what_is_within_dhat_at_rest():
    """Across a cut only what is within d̂ at rest is left out of contact: a node on one
    lip and a triangle a cell away on the other side (0.1 apart at rest) meet, and at
    rest no pair is in the band (the lips coincide: their pairs are excluded exactly).

    (Until 2026-12-22 the rest-close pairs joined the node-pair keys, whose 1-ring rule
    "a node and any corner" then left the lip's node out of contact with every triangle
    at its twin's 1-ring.)"""
    sc = sj.Scene.rectangle(1.0, 1.0, 10, 10).cut_polyline([(0.5, 0.0), (0.5, 0.6)])
    sc = sc.with_self_contact(dhat=0.01)
    cs = sc.compile().contact
    v = sc.sheet.vertices
    x = sc.sheet.flat_state(0.0)
    lip = np.flatnonzero((np.abs(v[:, 0] - 0.5) < 1e-9) & (np.abs(v[:, 1] - 0.3) < 1e-9))
    c = v[sc.sheet.triangles].mean(1)
    far = np.flatnonzero((c[:, 0] > 0.6) & (c[:, 0] < 0.7) & (np.abs(c[:, 1] - 0.3) < 0.06))
    assert len(lip) == 2 and len(far)  # the lip's node and its twin; a triangle a cell on
    # the left lip's copy (its triangles left of the cut): the triangle is on the other side
    left = [i for i in lip if (c[(sc.sheet.triangles == i).any(1), 0] < 0.5).all()]
    assert len(left) == 1
    i, t = left[0], int(far[0])
    y = x.copy()
    y[i] = [c[t, 0], c[t, 1], 0.5 * cs.dhat]  # hovering d̂/2 over the triangle
    # (the barrier of contact.point_triangle_energy would act here: nothing excludes it)
    pairs, _ = contact.point_triangle_pairs(y, cs.triangles, cs.dhat, cs.excluded)
    assert any((p == [i, t]).all() for p in pairs), (i, t)
    # at rest: nothing within d̂ (the coincident lips' pairs, both kinds, excluded)
    assert not len(contact.point_triangle_pairs(x, cs.triangles, cs.dhat, cs.excluded)[0])
    assert not len(contact.edge_edge_pairs(x, cs.edges, cs.dhat, cs.excluded)[0])
    assert len(contact.edge_edge_pairs(x, cs.edges, cs.dhat)[0])


def test_a_hinge_folded_past_flat_stops_on_its_neighbour():
    """Two triangles on a hinge a-b, (a, b, c) and (b, a, d) with (a, b, d) held flat, c
    folded up to 90° and dragged to below the held triangle: c must fold through the
    held triangle to get there (its mirror over a-b lies inside it). With self-contact
    the barrier between c and (b, a, d), which share two nodes but not c, stops it on
    the triangle, at every iterate; without contact the hinge folds through.

    (Until 2026-12-22 a node's 1-ring neighbours were excluded from contact: a and b
    are c's, so the pair was never seen and the hinge folded through with contact on.)
    """
    v = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 0.5], [0.5, -0.8]])
    s = sj.Scene(sj.Sheet(v, np.array([[0, 1, 2], [1, 0, 3]]))).without_self_contact()
    x0 = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.0, 0.5], [0.5, -0.8, 0.0]])
    s = s.fix([0, 1, 3], x0[[0, 1, 3]]).drag(2, (0.5, -0.5, -0.1))
    free = sj.solve(s, x0)
    assert free.converged and free.x[2, 2] < -0.05  # through the held triangle
    sc = s.with_self_contact(dhat=0.01)
    seen = []
    r = sj.solve(sc, x0, callback=lambda i, x, rec: seen.append(x[2, 2]))
    assert r.converged, r.summary()
    assert min(seen) > 0 and r.x[2, 2] < 0.01 and r.x[2, 1] == pytest.approx(-0.5, abs=0.01)
    assert max(h["contact_pairs"] for h in r.history) > 0


def _lip_scene(lift: float = 0.05):
    """Two triangles whose lips a-b and a'-b' coincide at rest (a cut sheet in small):
    (a', b', d) held flat, (a, b, c) lifted by ``lift`` and shifted over it, b and c
    held, a dragged to below (a', b', d). Returns (scene, start)."""
    v = np.array([[0, 0], [1, 0], [0.5, 0.5], [0, 0], [1, 0], [0.5, -0.8]], float)
    s = sj.Scene(sj.Sheet(v, np.array([[0, 1, 2], [4, 3, 5]]))).without_self_contact()
    x0 = np.zeros((6, 3))
    x0[:, :2] = v
    x0[:3] += (0.3, -0.2, lift)
    return s.fix([1, 2, 3, 4, 5], x0[1:]).drag(0, (0.3, -0.2, -0.1)), x0


def test_the_lips_of_a_cut_once_apart_do_not_pass_through_each_other():
    """Node a and triangle (a', b', d) touch at rest (a' is a's copy), so the pair is
    held out of contact there; 0.05 apart at the start it is released, and the barrier
    stops a on the triangle at every iterate. (Until 2026-12-22 such pairs were left out
    for good: a went through, 4 iterations, self-intersecting.) Solved again from the
    rest shape, where the lips touch, the same model holds them anew."""
    s, x0 = _lip_scene()
    free = sj.solve(s, x0)
    assert free.converged and free.x[0, 2] < -0.05 and not free.intersection_free
    m = s.with_self_contact(dhat=0.01).compile()
    # a and b against (a', b', d), a' and b' against (a, b, c): keys node·2 + triangle
    assert m.contact.lips.held()[0].tolist() == [1, 3, 6, 8]
    seen = []
    r = m.solve(x0, callback=lambda i, x, rec: seen.append(x[0, 2]))
    assert r.converged and r.intersection_free, r.summary()
    assert min(seen) > 0 and r.x[0, 2] < 0.01
    assert m.contact.lips.held()[0].size == 0 and m.contact.lips.held()[1].size == 0
    rest = np.zeros((6, 3))
    rest[:, :2] = s.sheet.vertices
    x = m.place_fixed(rest)  # b, c held where they are: a and a' touch again
    m.contact.check(x)  # a solve's first step (raised "node 0 touches triangle 1" unheld)
    assert 1 in m.contact.lips.held()[0]
    assert m.solve(x).converged


def test_a_lip_over_the_other_within_dhat_is_in_contact():
    """Lifted d̂/2 only (never apart by d̂), a is over the face of (a', b', d): released
    there (apart by more than LIP_OVER·d̂), it stops on the triangle. (Held until apart
    by d̂, it went through: the lips that slid over each other in the animal head.)"""
    s, x0 = _lip_scene(lift=0.005)
    seen = []
    r = (
        s.with_self_contact(dhat=0.01)
        .compile()
        .solve(x0, callback=lambda i, x, rec: seen.append(x[0, 2]))
    )
    assert r.converged and r.intersection_free, r.summary()
    assert min(seen) > 0 and r.x[0, 2] < 0.005


def test_equilibrium_with_a_lip_resting_on_the_other_is_solve_and_differentiates():
    """a rests on (a', b', d) by the barrier of a released lip pair: equilibrium equals
    solve, and the height it rests at, differentiated in the drag's target, equals
    central differences of the contact-aware forward solve (each from the start, where
    the pair is released again)."""
    import jax
    import jax.numpy as jnp

    s, x0 = _lip_scene()
    sc = s.with_self_contact(dhat=0.01)
    r = sj.solve(sc, x0, gtol=1e-11, rtol=0.0)
    eq = np.asarray(sj.equilibrium(sc, x0=x0, gtol=1e-11))
    assert r.converged and 0 < r.x[0, 2] < 0.01
    assert np.abs(eq - r.x).max() < 1e-8

    def height(z):
        t = jnp.array([[0.3, -0.2, 0.0]]) + jnp.array([[0.0, 0.0, 1.0]]) * z
        return sj.equilibrium(sc, {"drag_targets": t}, x0, gtol=1e-11)[0, 2]

    d, h = float(jax.grad(height)(-0.1)), 1e-4
    fd = float((height(-0.1 + h) - height(-0.1 - h)) / (2 * h))
    assert d > 0 and abs(d - fd) <= 1e-4 * abs(fd), (d, fd)


def test_the_energy_of_a_state_with_a_lip_resting_on_the_other_is_the_solves():
    """A model that never solved (fresh: every lip held) looks at the solved state with
    the lips released there (a over the face of (a', b', d)): the same energy and
    gradient as the solve's, and looking does not release them."""
    from shelljax.model import Model

    s, x0 = _lip_scene()
    sc = s.with_self_contact(dhat=0.01)
    r = sc.compile().solve(x0)
    fresh = Model(sc)
    assert r.energy - s.compile().energy(r.x) > 1e-3  # the resting pair's barrier
    assert fresh.energy(r.x) == pytest.approx(r.energy, rel=1e-12)
    assert np.abs(fresh.gradient(r.x, eliminate=True)).max() < 1e-8
    assert fresh.contact.lips.held()[0].size == 4  # as it was


def test_implicit_euler_steps_keep_the_lips_a_solve_or_step_released():
    """Each `Model.step` solves with the model's contact solver rebased on its inertia
    term, sharing the lips: the first step brings a onto (a', b', d) (within d̂ of it),
    and the steps after keep the pair in contact. (With a solver of its own each step
    held it again and a passed through in the second step: z -0.033.)"""
    s, x0 = _lip_scene()
    m = s.with_self_contact(dhat=0.01).compile()
    x, v = x0.copy(), np.zeros_like(x0)
    for _ in range(6):
        x, v, r = m.step(x, v, 0.05)
        assert r.converged and 0 < x[0, 2] < 0.01, x[0]


def test_restarts_with_contact_close_contact_free_again_before_closing_with_contact():
    """With self-contact a closing's restarts are of its contact-free phase: the thesis'
    three-pin tube crosses itself from every start, so both contact-free tries are made
    (restart 0 and 1); then its seam is put in order, the tab's layers between the pins
    mended too (they are the pins' glue-map counterparts, beyond the handles' regions),
    and the contact phase starts from that shape: a round tube, intersection-free.
    (Until 2026-12-25 (fourth) the contact closing from flat followed: E 0.934, a
    crumpled tube; before, every restart paid that contact closing.)"""
    three, opts = demos.tube(8, 12, pins=3)
    r = three.with_self_contact().compile().solve(restarts=1, **opts)
    assert r.status.converged and r.intersection_free and r.stable, r.summary()
    assert r.energy < 0.2, r.summary()  # (the 12-pin tube of this mesh: ~0.15)
    # (the closing's tries; then the solves putting its seam in order, with "order")
    closing = [rec for rec in r.history if rec["phase"] == 0 and "order" not in rec]
    assert {rec["restart"] for rec in closing} == {0, 1}
    assert any("order" in rec for rec in r.history if rec["phase"] == 0)
    contact = [rec for rec in r.history if rec["phase"] == 1]
    assert contact and not any("stage" in rec or "restart" in rec for rec in contact)
    glued, opts = demos.tube(8, 12, pins=12)  # closes apart off its seam at once: no restart
    r = glued.with_self_contact().compile().solve(restarts=2, **opts)
    assert counted_crossings(glued, r.x) == 0 and r.stable
    assert all("restart" not in rec for rec in r.history)


def test_self_contact_is_on_by_default_and_can_be_switched_off(tmp_path):
    """Every new scene has self-contact (d̂ from its mesh); without_self_contact gives the
    thesis' model; files keep what the scene had, and a file without the field (written
    before contact existed) stays contact-free."""
    from shelljax.scene import DHAT_PER_EDGE, SelfContact

    s = sj.Scene.rectangle(1.0, 1.0, 10, 10)
    assert s.self_contact == SelfContact(DHAT_PER_EDGE * s.rest_edge_length, 100.0)
    assert s.has_contact and "self_contact" not in [es.name for es in s.element_sets()]
    off = s.without_self_contact()
    assert off.self_contact is None and s.with_self_contact(False).self_contact is None
    assert s.cut_polyline([(0.5, 0.0), (0.5, 0.6)]).self_contact == s.self_contact
    assert sj.load(sj.save(s, tmp_path / "on.json")).self_contact == s.self_contact
    assert sj.load(sj.save(off, tmp_path / "off.json")).self_contact is None
    d = json.loads((tmp_path / "on.json").read_text())
    (tmp_path / "rel.json").write_text(json.dumps({**d, "self_contact": {"stiffness": 50.0}}))
    assert sj.load(tmp_path / "rel.json").self_contact == SelfContact(s.self_contact.dhat, 50.0)


def _rolled(nx=8, ny=6):
    """A 1 x 0.6 sheet rolled into a closed cylinder: its x = 0 and x = 1 columns on
    each other (every pair along the seam at distance 0)."""
    s = sj.Scene.rectangle(1.0, 0.6, nx, ny)
    v = s.sheet.vertices
    a = 2 * np.pi * v[:, 0]
    r = 1.0 / (2 * np.pi)
    x = np.stack([r * np.sin(a), v[:, 1], r * (1 - np.cos(a))], 1)
    left, right = np.flatnonzero(v[:, 0] < 1e-9), np.flatnonzero(v[:, 0] > 1 - 1e-9)
    x[right] = x[left]  # exactly (sin 2π is not 0 in floating point)
    return s, x


def test_a_start_touching_itself_is_held_like_a_cut_lip():
    """The seam of a sheet rolled shut touches itself at the start, where no barrier can
    act: those pairs are held out of contact (like a cut's lips) until apart, instead
    of refusing the start; without holding, the start is an error."""
    s, x0 = _rolled()
    m = s.compile()
    with pytest.raises(ValueError, match="touches"):
        m.contact.check(x0, hold=False)
    held_before = [k.size for k in m.contact.lips.held()]
    m.contact.check(x0)
    held = m.contact.lips.held()
    assert held[0].size > held_before[0] and held[1].size > held_before[1]
    r = m.solve(x0, max_step=0.1, max_iter=400)
    assert r.converged and r.intersection_free and r.stable, r.summary()
    # the roll opens: the seam's pairs, apart by more than d̂, are let in again
    v = s.sheet.vertices
    left, right = np.flatnonzero(v[:, 0] < 1e-9), np.flatnonzero(v[:, 0] > 1 - 1e-9)
    gap = np.linalg.norm(r.x[left] - r.x[right], axis=1)
    assert gap.min() > s.self_contact.dhat
    assert m.contact.lips.held()[0].size == held_before[0]


def test_an_iterates_list_distances_are_computed_once_and_never_stale(monkeypatch):
    """The Verlet list's pair distances at an iterate serve both the pairs found there
    (the assembler) and the bound of the step from there: computed once per iterate, and
    anew at the next one; the sets and bounds equal those of a solver computing them
    every time."""
    s, x0, upper = _folded()
    sc = s.with_self_contact(dhat=0.01)
    solver = contact.ContactSolver(sc, sc.assembler)
    fresh = contact.ContactSolver(sc, sc.assembler)
    fresh._list_distances = lambda x: (
        geo.pt_distances(x, fresh._list.pt, fresh.triangles),
        geo.ee_distances(x, fresh._list.ee, fresh.edges),
    )
    calls = []
    real = contact.pt_distances
    monkeypatch.setattr(contact, "pt_distances", lambda *a: calls.append(len(a[1])) or real(*a))
    x = x0.copy()
    x[upper, 2] = 0.012
    dx = np.zeros_like(x)
    dx[upper, 1] = 0.02 * solver.skin
    dx[upper, 2] = -0.002
    for _ in range(3):
        a = solver.step_limit(x, dx)
        assert a == fresh.step_limit(x, dx) and a > 0
        x = x + a * dx
        calls.clear()
        asm, ref = solver.assembler(x), fresh.assembler(x)
        assert calls == [len(solver._list.pt)]  # once, for the new iterate
        for u, v in zip(asm.extra, ref.extra, strict=True):
            np.testing.assert_array_equal(u.idx, v.idx)
        calls.clear()
        solver.step_limit(x, dx)
        assert calls == []  # the bound from x reuses them


def _boat_counted():
    """The boat solved from flat with a callback: (result, its ``order`` records), the
    ordering solves counted in phase 0 (iterations, history, the callback's count going
    on) and nothing through its table."""
    s, opts = demos.boat()
    seen = []
    r = sj.solve(s, callback=lambda it, x, rec: seen.append(it), **opts)
    order = [h for h in r.history if "order" in h]
    assert order and all(h["phase"] == 0 for h in order)
    assert r.iterations == len(r.history) == len(seen) and seen == list(range(1, len(seen) + 1))
    assert r.x[~s.fixed_mask, 2].min() > s.ground.height
    return r, order


def test_the_boats_seams_are_mended_in_order_on_its_table_and_counted():
    """The boat: its flaps' corners stand on its table; the mend raises nodes there
    (never lowers one under the table's gap), and the seams' ordering solves are
    counted."""
    r, _ = _boat_counted()
    assert r.converged and r.stable and r.intersection_free, r.summary()


def test_seams_that_cannot_be_put_in_order_are_counted_and_settled_from_the_closing(monkeypatch):
    """Where neither the mend nor the closing in order ends free of crossings (both made
    to fail here, on the boat: no mend, and the closing in order stopped by its budget
    of iterations), the contact phase starts from the contact-free closing's own state,
    and every solve tried is counted."""
    from shelljax import model as model_mod
    from shelljax import settle

    monkeypatch.setattr(settle, "untangle_seams", lambda *a, **k: None)
    monkeypatch.setattr(model_mod, "ORDER_CLOSING_BUDGET", 0.05)  # 8 iterations here
    r, order = _boat_counted()
    assert r.converged and r.stable and r.seams_cross, r.summary()
    # the closing in order (the last solve tried) stopped at its budget, and counted
    closing = [h for h in r.history if h["phase"] == 0 and "order" not in h]
    last = max(h["order"] for h in order)
    tried = [h for h in order if h["order"] == last]
    assert len(tried) == int(0.05 * len(closing)) + 1
    # the contact phase went on from the closing's own state (its last stage's end),
    # not from an ordering solve's
    assert closing[-1]["stage"] == 4 and not any("stage" in h for h in r.history if h["phase"] == 1)


def test_a_closing_in_order_that_crumples_the_design_is_not_kept():
    """The three-pin tube with its middle pin's b end moved 0.2 along the tab (a pin of
    another glue map, on its own seam): the mend cannot finish and the closing in
    order ends crumpled (E 3.35, 4.6x the contact-free solve in order); that start is
    refused, its contact phase counted as one more try, and the contact phase goes on
    from the closing's own state (E 0.30, crossing along the seams, and flagged)."""
    from shelljax.model import ORDER_ENERGY
    from shelljax.sweep import edit

    three, opts = demos.tube(6, 8, pins=3)
    s = edit(three, **{"pin1.b": (2.02, 1.7)})
    r = sj.solve(s, **opts)
    assert r.converged and r.stable and r.energy < 0.5, r.summary()
    assert r.seams_cross, r.summary()
    order = [h for h in r.history if "order" in h]
    last = max(h["order"] for h in order)
    tried = [h for h in order if h["order"] == last]
    closed = [h for h in order if h["order"] == last - 1]
    assert any("stage" in h for h in closed)  # the closing in order, then its contact phase
    assert tried[-1]["energy"] > ORDER_ENERGY * min(h["energy"] for h in order if "stage" not in h)
    assert r.iterations == len(r.history)
