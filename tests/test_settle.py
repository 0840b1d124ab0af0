"""Closing pins in stages, the stability check and the self-intersection check."""

import numpy as np
import pytest
import scipy.sparse as sp
from conftest import (
    counted_crossings,
    settled_apart,
)

import shelljax as sj
from shelljax.demos import tube
from shelljax.settle import (
    GLUED_ROUNDOFF,
    checked_crossings,
    close_pins,
    crossing_depths,
    perturbed_start,
    pin_gaps,
    rigid_modes,
    self_intersections,
    settle,
    stability,
    untangle_seams,
)


def _cylinder(scene):
    """The tube's sheet rolled onto the circle its pins close (edges at 0.08 and 2.02)."""
    v = scene.sheet.vertices
    th = (v[:, 0] - 0.08) / 1.94 * 2 * np.pi
    R = 1.94 / (2 * np.pi)
    return np.column_stack([R * np.sin(th), v[:, 1], R * (1 - np.cos(th))])


@pytest.fixture(scope="module")
def tube_scene():
    """The coarse tube, contact-free: the closing's own mechanics (with self-contact, on
    by default, a closing is contact-free first: Model.close_free_first)."""
    s, opts = tube(nx=8, ny=10)
    return s.without_self_contact(), opts


def test_pin_rest_default_gives_the_scene_energy(tube_scene):
    # rest lengths of zero are the design itself; a rest length at the current gap
    # leaves no pin energy at all
    scene, _ = tube_scene
    x = scene.initial_state()
    asm = scene.assembler
    ps = next(s for s in asm.sets if s.name == "pin")
    zero = asm.with_params("pin", {**ps.params, "rest": np.zeros(len(ps.idx))})
    assert zero.energy(x) == asm.energy(x)
    gap = pin_gaps(asm, x)
    d = np.einsum("ek,ekc->ec", ps.params["w"], x[ps.idx])
    np.testing.assert_allclose(
        asm.energy_terms(x)["pin"], 0.5 * scene.material.kp * (d * d).sum(), rtol=1e-14
    )
    at_gap = asm.with_params("pin", {**ps.params, "rest": gap})
    assert abs(at_gap.energy_terms(x)["pin"]) < 1e-20


def test_tube_from_flat_is_round_and_intersection_free(tube_scene):
    scene, opts = tube_scene
    plain = sj.solve(scene, close=False, **opts)
    cyl = sj.solve(scene, x0=_cylinder(scene), **opts)
    assert cyl.converged and len(self_intersections(scene, cyl.x, min_angle=30)) == 0
    out = settle(scene, **opts)
    assert out.converged and out.ok, out.summary()
    assert abs(out.energy - cyl.energy) <= 0.05 * cyl.energy
    assert len(out.stages) == 5 and out.stability.n_rigid == 6
    # the plain solve from flat is the self-crossing figure-eight this module avoids
    assert plain.energy > 1.5 * cyl.energy
    assert len(self_intersections(scene, plain.x, min_angle=30)) > 0


def test_close_pins_one_stage_is_the_plain_solve(tube_scene):
    scene, opts = tube_scene
    res, stages = close_pins(scene, stages=1, **opts)
    plain = sj.solve(scene, close=False, **opts)
    assert len(stages) == 1 and res.iterations == plain.iterations
    np.testing.assert_allclose(res.x, plain.x, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="stages"):
        close_pins(scene, stages=0)


def _strip():
    """A 2 x 0.4 strip whose ends are held 0.1 closer than its length (it must buckle)."""
    s = sj.Scene.rectangle(nx=20, ny=4, width=2.0, height=0.4)
    v = s.sheet.vertices
    L, R = np.flatnonzero(v[:, 0] < 1e-9), np.flatnonzero(v[:, 0] > 2 - 1e-9)
    z = np.zeros(len(L))
    s = s.fix(L, np.column_stack([v[L, 0] + 0.05, v[L, 1], z]))
    return s.fix(R, np.column_stack([v[R, 0] - 0.05, v[R, 1], z]))


def test_stability_flags_the_flat_saddle_of_a_compressed_strip():
    s = _strip()
    flat = sj.solve(s, x0=np.column_stack([s.sheet.vertices, np.zeros(s.sheet.n_nodes)]))
    assert flat.converged and np.abs(flat.x[:, 2]).max() == 0.0  # Newton stays on the saddle
    st = stability(s.assembler, flat.x)
    assert not st.stable and st.min_eigenvalue < 0 and st.n_rigid == 0
    # the unstable mode is out of plane: the buckling direction
    assert np.abs(st.mode[:, 2]).sum() > 10 * np.abs(st.mode[:, :2]).sum()
    bent = sj.solve(s)  # from the bowl: buckled
    st2 = stability(s.assembler, bent.x)
    assert bent.converged and st2.stable and st2.min_eigenvalue > 0
    assert bent.energy < 1e-2 * flat.energy


def test_stability_removes_exactly_the_rigid_zero_modes():
    s = sj.Scene.rectangle(1.0, 1.0, 4, 4)
    x = s.initial_state(0.0)
    st = stability(s.assembler, x)
    assert st.n_rigid == 6 and st.stable and st.min_eigenvalue > 1e-6 * st.scale
    # without removal the smallest eigenvalues are the rigid zeros
    H = s.assembler.hessian(x, "exact").toarray()
    w = np.linalg.eigvalsh(H)
    assert np.abs(w[:6]).max() < 1e-8 * st.scale
    np.testing.assert_allclose(st.min_eigenvalue, w[6], rtol=1e-8)
    # one fixed node leaves three rotations; a drag spring breaks the translations only
    st1 = stability(s.fix([0]).assembler, x)
    assert st1.n_rigid == 3
    # a plain matrix with a mask gives the same as the assembler
    st3 = stability(sp.csr_matrix(H), x)
    np.testing.assert_allclose(st3.min_eigenvalue, st.min_eigenvalue, rtol=1e-8)
    Q = rigid_modes(x)
    np.testing.assert_allclose(Q.T @ Q, np.eye(6), atol=1e-12)


def test_stability_when_arpack_does_not_converge(monkeypatch):
    """Small systems take the dense eigendecomposition (ARPACK's shift-invert Lanczos
    once failed on a 3x3 sheet with random cuts, and the exception escaped `solve`);
    larger ones fall back from ARPACK's failure to the pairs it converged, then to the
    dense answer: the same smallest eigenvalue in every path."""
    import scipy.sparse.linalg as spla

    from shelljax import settle

    s = sj.Scene.rectangle(1.0, 1.0, 14, 14).fix([0, 14])  # 223 free nodes: ARPACK
    x = s.initial_state(0.05)
    ref = stability(s.assembler, x)
    assert 3 * (s.sheet.n_nodes - 2) > settle.DENSE_MAX
    monkeypatch.setattr(settle, "DENSE_MAX", 10**6)
    dense = stability(s.assembler, x)
    np.testing.assert_allclose(dense.min_eigenvalue, ref.min_eigenvalue, rtol=1e-8)
    monkeypatch.setattr(settle, "DENSE_MAX", 600)
    real = spla.eigsh
    calls = []

    def failing(A, *args, partial=True, **kw):
        calls.append(kw.get("ncv"))
        w, U = real(A, *args, **kw)
        raise spla.ArpackNoConvergence("no convergence", w if partial else w[:0], U)

    monkeypatch.setattr(spla, "eigsh", failing)
    part = stability(s.assembler, x)  # the converged pairs of the failed runs
    assert len(calls) == 2 and calls[1] > 0
    np.testing.assert_allclose(part.min_eigenvalue, ref.min_eigenvalue, rtol=1e-8)
    monkeypatch.setattr(spla, "eigsh", lambda A, *a, **kw: failing(A, *a, partial=False, **kw))
    none = stability(s.assembler, x)  # nothing converged: dense
    np.testing.assert_allclose(none.min_eigenvalue, ref.min_eigenvalue, rtol=1e-8)
    assert none.stable == ref.stable


def test_self_intersections_finds_a_crossing_and_ignores_separate_layers():
    s = sj.Scene.rectangle(1.0, 1.0, 4, 4)
    x = s.initial_state(0.0)
    assert len(self_intersections(s, x)) == 0
    # fold the last column of cells back over the first one, its edge through it
    y = x.copy()
    right = np.flatnonzero(s.sheet.vertices[:, 0] > 0.99)
    y[right, 0] = 0.1
    y[right, 2] = np.where(s.sheet.vertices[right, 1] > 0.6, 0.3, -0.3)
    hit = self_intersections(s, y)
    assert len(hit) > 0
    assert (
        np.isin(s.sheet.triangles[hit], right).any(axis=(1, 2)).all()
    )  # one side is the folded column
    # folded back above the sheet instead: no crossing
    y[right, 2] = 0.2
    assert len(self_intersections(s, y)) == 0


def test_close_pins_moves_drags_gradually_to_the_design_targets():
    s = sj.Scene.rectangle(1.0, 1.0, 4, 4).without_self_contact()
    s = s.fix([0, 1, 2, 3, 4]).drag(24, (1.0, 0.8, 0.4))
    res, stages = close_pins(s, stages=3)
    plain = sj.solve(s, close=False)
    assert len(stages) == 3 and res.converged
    # the last stage is the design itself: same equilibrium as the plain solve
    np.testing.assert_allclose(res.energy, plain.energy, rtol=1e-7)
    np.testing.assert_allclose(res.x, plain.x, atol=1e-6)
    # the first stage's target is a third of the way from the start
    first = stages[0].x[24]
    assert np.linalg.norm(first - s.initial_state()[24]) < np.linalg.norm(
        plain.x[24] - s.initial_state()[24]
    )


def test_settle_with_several_starts_keeps_an_admissible_lowest(tube_scene):
    scene, opts = tube_scene
    one = settle(scene, **opts)
    two = settle(scene, starts=2, **opts)
    assert two.ok and two.start in (0, 1)
    assert two.energy <= one.energy * (1 + 1e-9)
    assert two.iterations > one.iterations  # both starts were solved
    a, b = perturbed_start(scene, 1), perturbed_start(scene, 2)
    np.testing.assert_array_equal(a, perturbed_start(scene, 1))
    assert np.abs(a - b).max() > 1e-3 and np.array_equal(a[:, :2], b[:, :2])
    with pytest.raises(ValueError, match="starts"):
        settle(scene, starts=0)


def test_held_out_designs_from_flat():
    # designs nothing here was tuned on (shelljax.designs.held_out): a tube glued along its
    # short edges, a Möbius strip, a cone
    from shelljax.designs import held_out

    designs = held_out()
    s, opts = designs["short_tube"]
    v = s.sheet.vertices
    th = (v[:, 1] - 0.08) / 2.84 * 2 * np.pi
    R = 2.84 / (2 * np.pi)
    x0 = np.column_stack([v[:, 0], R * np.sin(th), R * (1 - np.cos(th))])
    free = s.without_self_contact()
    cyl = sj.solve(free, x0=x0)
    out = settle(free, **opts)
    assert settled_apart(free, out) and abs(out.energy - cyl.energy) <= 0.01 * cyl.energy
    plain = sj.solve(free, close=False, **opts)
    assert plain.energy > 2 * cyl.energy  # the plain solve crosses itself
    # with self-contact (the default) from flat: apart off the seam, stable, about the
    # contact-free minimum (0.0685 against 0.0697: the tab's layers rest d̂ apart)
    out = settle(s, **opts)
    assert settled_apart(s, out) and abs(out.energy - cyl.energy) <= 0.05 * cyl.energy
    outs = [out]
    # Möbius: the ends glued with the paper turned over (the map reverses orientation)
    m, opts = designs["moebius"]
    assert all(p.b.flip and not p.a.flip for p in m.pins)
    out = settle(m, **opts)
    assert settled_apart(m, out), out.summary()
    outs.append(out)
    # closed: with self-contact (the default) the glued handles rest d̂ apart
    assert pin_gaps(m.assembler, out.x).max() < 5e-3 + m.self_contact.dhat
    assert out.energy <= sj.solve(m, close=False, **opts).energy
    # a cone: a slit sheet, one lip glued 40° round onto the other side
    c, opts = designs["cone"]
    out = settle(c, **opts)
    assert settled_apart(c, out) and len(c.sheet.vertices) > 17 * 17, out.summary()
    # each seam's layers in one order (since 2026-12-25): crossing nowhere, seams too
    assert all(o.ok for o in (*outs, out)), [o.summary() for o in (*outs, out)]


def _layered_cylinder(scene, gap):
    """:func:`_cylinder` with the tab's first layer (x < 0.16) ``gap`` inside the other,
    rising to the circle over the next edge: the round tube, its layers in order."""
    x = _cylinder(scene)
    u = scene.sheet.vertices[:, 0]
    inside = gap * np.clip((0.31 - u) / 0.15, 0.0, 1.0)
    R = 1.94 / (2 * np.pi)
    c = np.array([0.0, R])  # the circle's centre in the (x, z) plane
    xz = x[:, [0, 2]] - c
    x[:, [0, 2]] = c + xz * (1 - inside / R)[:, None]
    return x


def test_a_plain_solve_from_flat_is_the_round_tube_and_says_so(tube_scene):
    """The default solve closes the pins (from the flat sheet) and checks its result;
    with self-contact (the default scene) too, where it reaches the minimum of the
    cylinder start with the tab's two layers in order (0.1536; the cylinder start with
    coinciding layers, held like a cut's lips, ends crossed at 0.1334)."""
    scene, opts = tube_scene
    res = sj.solve(scene, **opts)
    cyl = sj.solve(scene, x0=_cylinder(scene), **opts)
    assert res.converged and abs(res.energy - cyl.energy) <= 0.05 * cyl.energy
    assert counted_crossings(scene, res.x) == 0 and res.stable and res.min_eigenvalue > 0
    assert {h["stage"] for h in res.history} == set(range(5))
    plain = sj.solve(scene, close=False, **opts)
    assert counted_crossings(scene, plain.x) > 0  # the figure-eight, flagged
    assert not plain.intersection_free
    contact, opts = tube(nx=8, ny=10)
    res = sj.solve(contact, **opts)
    start = _layered_cylinder(contact, 2 * contact.self_contact.dhat)
    assert not len(self_intersections(contact, start, glued="none"))
    cyl = sj.solve(contact, x0=start, **opts)
    assert res.converged and abs(res.energy - cyl.energy) <= 0.05 * cyl.energy, res.summary()
    assert res.intersection_free and res.stable and cyl.stable and cyl.intersection_free
    closing = [h for h in res.history if h["phase"] == 0 and "order" not in h]
    assert {h["stage"] for h in closing} == set(range(5))
    assert any("order" in h for h in res.history)  # its tab's layers put in one order


def test_a_tab_glued_at_three_points_crosses_itself_and_is_flagged():
    # the thesis' tube: between its three pins the tab's two layers bend apart and cross
    # at 15-38° (the result check once left out crossings under 30°); glued along its
    # length (the demo: a pin every 0.2) no triangles cross at any angle
    three, opts = tube(14, 20, pins=3)
    r3 = sj.solve(three.without_self_contact(), **opts)
    assert r3.converged and counted_crossings(three.without_self_contact(), r3.x) > 0
    assert not r3.intersection_free, r3.summary()
    glued, opts = tube(14, 20)
    free = glued.without_self_contact()
    r = sj.solve(free, **opts)
    assert r.converged and counted_crossings(free, r.x) == 0 and r.stable, r.summary()
    # but glued or not, the seam's free ends cross at the glue line (an X), now counted
    assert not r.intersection_free and len(self_intersections(glued, r.x)) > 0
    assert len(self_intersections(glued, r.x, glued="seams")) == 0
    with pytest.raises(ValueError, match="pins must be an integer"):
        tube(pins=0)


def test_restarts_close_again_from_perturbed_starts_only_when_a_closing_crosses_itself():
    # the thesis' three-pin tube crosses itself from every start: each restart is tried
    # (from perturbed_start's bowls, as settle's starts) and the lowest energy kept
    three, opts = tube(8, 12, pins=3)
    three = three.without_self_contact()
    m = three.compile()
    r = m.solve(restarts=1, **opts)
    assert counted_crossings(three, r.x) > 0
    assert {rec["restart"] for rec in r.history} == {0, 1}
    tries = [m.solve(**opts), m.solve(perturbed_start(three, 1), close=True, **opts)]
    assert r.energy == min(t.energy for t in tries)
    assert r.iterations == sum(t.iterations for t in tries)
    # close_free_first of a contact-free scene is its closing, restarts included
    again = m.close_free_first(m.initial_state(), restarts=1, **opts)
    assert again.energy == r.energy and again.iterations == r.iterations
    # glued along its tab it closes apart off its seam at once: no restart
    glued, opts = tube(8, 12, pins=12)
    glued = glued.without_self_contact()
    r = glued.compile().solve(restarts=2, **opts)
    assert counted_crossings(glued, r.x) == 0 and r.stable
    assert all("restart" not in rec for rec in r.history)
    with pytest.raises(ValueError, match="restarts must be"):
        glued.compile().solve(restarts=-1)


def test_a_cube_net_folds_then_glues_into_a_cube_from_flat():
    # the papercraft box (shelljax.designs.cube_net): 12 fold lines at 90°, seven glue
    # tabs. Closed from flat with the pins at once it crumpled (E 25, not converged);
    # the closing folds the creases first, with the pins slack, then closes the pins
    from shelljax.designs import cube_net

    s = cube_net()
    res = sj.solve(s)
    assert res.converged and counted_crossings(s, res.x) == 0 and res.stable, res.summary()
    assert res.energy < 0.005, res.summary()
    closing = [h for h in res.history if h.get("phase") == 0 and "order" not in h]
    assert min(h["stage"] for h in closing) == -1  # folded first
    # a cube: the six face centres about their mean at ±½ along three orthogonal axes
    sheet = s.sheet
    centres = [(0.5, 1.5), (1.5, 1.5), (2.5, 1.5), (3.5, 1.5), (1.5, 2.5), (1.5, 0.5)]
    c = np.array([sheet.point_position(p, res.x) for p in sheet.locate(np.array(centres))])
    d = c - c.mean(0)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 0.5, rtol=0.03)
    opposite = [(0, 2), (1, 3), (4, 5)]  # left/right, centre/back, top/bottom
    for i, j in opposite:
        np.testing.assert_allclose(d[i] + d[j], 0.0, atol=0.03)
    axes = np.array([d[i] for i, _ in opposite]) / 0.5
    np.testing.assert_allclose(axes @ axes.T, np.eye(3), atol=0.05)
    assert pin_gaps(s.assembler, res.x).max() < 5e-3 + s.self_contact.dhat
    # its tabs meet at the corners, where one seam's mend crosses another's: the pins
    # close from the flat net with contact on, each tab on its side (since 2026-12-25
    # (fourth); records with both ``order`` and ``stage``)
    assert res.intersection_free and not res.seams_cross, res.summary()
    assert any("stage" in h for h in res.history if "order" in h)


def test_glued_layers_crossing_only_at_round_off_are_left_out_and_deeper_crossings_count():
    """The result check's rule for the layers a pin glues: coinciding (the contact-free
    model's pins pull them onto each other) they cross at round-off level and are left
    out; turned through each other at the glue, they count (until 2026-12-25 every
    crossing around a pin was left out, which passed the designs' crossed seams)."""
    s = sj.Scene.rectangle(width=2.0, height=1.0, nx=8, ny=4).without_self_contact()
    s = s.add_pin(sj.Handle((0.75, 0.5), 0.0, 0.05), sj.Handle((1.25, 0.5), 0.0, 0.05))
    v = s.sheet.vertices

    # the right half folded about x = 1 exactly onto the left (handle b onto handle a)
    flat = np.column_stack([np.where(v[:, 0] > 1.0, 2.0 - v[:, 0], v[:, 0]), v[:, 1], 0 * v[:, 1]])
    T = s.sheet.triangles
    every = self_intersections(s, flat, glued="none")
    kept = self_intersections(s, flat)
    assert len(every) > len(kept) > 0  # the glued pairs left out, the other overlaps kept
    assert crossing_depths(flat, T, every).max() <= GLUED_ROUNDOFF * s.rest_edge_length
    # the right half pushed through the left around the glued points: a crossing
    x = flat.copy()
    right = v[:, 0] > 1.0
    x[right, 2] += 0.02 * np.sin(np.pi * (v[right, 0] - 1.3) / 0.7)  # down, then up
    cross = self_intersections(s, x)
    seams = self_intersections(s, x, glued="seams")
    assert len(cross) > len(seams)  # the glued layers' crossing counts
    both = checked_crossings(s, x)  # (the result check's: both from one triangle test)
    assert np.array_equal(both[0], cross) and np.array_equal(both[1], seams)
    assert crossing_depths(x, T, cross).max() > 1e-3
    r = s.compile().solve(x, max_iter=0, check=True, close=False)
    assert r.intersection_free is False
    with pytest.raises(ValueError, match="glued must be"):
        self_intersections(s, x, glued="yes")


def _folded_through(s):
    """The right half of s folded over the left about x = 1, lifted and pushed through
    the left half around x = 0.4 (the two layers cross): x (n, 3)."""
    v = s.sheet.vertices
    x = np.column_stack([np.where(v[:, 0] > 1.0, 2.0 - v[:, 0], v[:, 0]), v[:, 1], 0 * v[:, 1]])
    right = v[:, 0] > 1.0
    x[right, 2] += 0.005 + 0.02 * np.sin(np.pi * (v[right, 0] - 1.6) / 0.8)
    return x


def test_untangle_seams_moves_glued_layers_apart_in_the_given_order():
    s = sj.Scene.rectangle(width=2.0, height=0.5, nx=8, ny=2)
    s = s.add_pin(sj.Handle((0.6, 0.25), 0.0, 0.05), sj.Handle((1.4, 0.25), 0.0, 0.05))
    x = _folded_through(s)
    assert len(self_intersections(s, x, glued="none")) > 0
    assert not len(self_intersections(s, x, glued="seams"))  # only the glued layers cross
    # order: the left (a) layer on the side of the right (b) layer's normal, which the
    # fold turned downwards: below it
    sides = np.ones(3)
    y = untangle_seams(s, x, sides, gap=0.002)
    assert y is not None and not len(self_intersections(s, y, glued="none"))
    moved = np.linalg.norm(y - x, axis=1)
    assert 0 < moved.max() < 0.03  # a local mend, not a new shape
    assert np.all(moved[s.sheet.vertices[:, 0] < 0.2] == 0)  # far from the crossing: as was
    # fixed nodes stay where the scene holds them (the other triangle of a pair moves)
    held = int(np.argmax(moved))
    f = s.fix([held])
    yf = untangle_seams(f, x, sides, gap=0.002)
    assert yf is not None and np.array_equal(yf[held], x[held])
    assert not len(self_intersections(f, yf, glued="none"))
    # a crossing of layers no pin glues is not mended: None (the caller keeps its state)
    assert untangle_seams(s.delete_pin(0), x, np.zeros(0), gap=0.002) is None
    assert untangle_seams(s, x, sides, gap=0.002, rounds=0) is None
    assert np.array_equal(x, _folded_through(s))  # the input is not changed
    # on a table just under the lower layer (within the gap): none of its nodes is
    # lowered, the layer above rises instead
    t = s.with_ground(height=-0.001)
    yt = untangle_seams(t, x, sides, gap=0.002)
    assert yt is not None and not len(self_intersections(t, yt, glued="none"))
    low = x[:, 2] < t.ground.height + 0.002
    assert np.all(yt[low, 2] >= x[low, 2]) and (yt[low, 2] > x[low, 2]).any()
