"""Stability at the extremes: every case returns finite values or a clear failure status.

Degenerate, collapsed and inverted triangles; hinges folded flat, crossing ±π and exactly
flat; stiffness ratios μ/kb 1e2…1e12; pin stiffness 1e-2…1e6; sheets of size 1e-4 and
1e2; drags ten sheet sizes away; float32 assembly; Newton from a crumpled random start.
All cases use one 3x3-cell sheet (16 nodes) so the element kernels compile once; the
envelope with iteration counts is measured by ``benchmarks/bench_envelope.py``.
"""

import numpy as np
import pytest

import shelljax as sj
from shelljax.newton import STATUS, newton

MODELS = ("hinge", "midedge")
MODES = ("exact", "project", "gauss-newton")


def _scene(model="hinge", size=1.0, contact=False, **material):
    """A 3x3 sheet; the thesis' model unless ``contact`` (self-contact, the default of a
    new scene, which the extremes below check apart)."""
    s = sj.Scene.rectangle(size, size, 3, 3).with_bending(model)
    s = s if contact else s.without_self_contact()
    return s.with_material(**material) if material else s


def _flat(scene):
    return np.column_stack([scene.sheet.vertices, np.zeros(scene.sheet.n_nodes)])


def _dragged(scene, reach=0.3):
    """Two opposite corners dragged up and inwards; ``reach`` in sheet sizes."""
    L = float(np.ptp(scene.sheet.vertices[:, 0]))
    n = scene.sheet.n_nodes
    return scene.drag(0, (0.2 * L, 0.1 * L, reach * L)).drag(n - 1, (0.8 * L, 0.9 * L, reach * L))


def _assert_finite_evaluation(scene, x):
    for mode in MODES:
        e, g, H = scene.assembler.evaluate(x, mode)
        assert np.isfinite(e), mode
        assert np.all(np.isfinite(g)), mode
        assert np.all(np.isfinite(H.data)), mode


def _assert_clear(res):
    """A returned state is finite and its status is one of the documented ones."""
    assert res.status in STATUS
    assert np.all(np.isfinite(res.x))
    assert np.isfinite(res.energy) and np.isfinite(res.grad_norm)
    assert res.converged == (res.status in ("converged", "converged_roundoff"))


@pytest.mark.parametrize("model", MODELS)
def test_degenerate_collapsed_and_inverted_triangles_evaluate_finite(model):
    scene = _scene(model)
    x0 = _flat(scene)
    v = scene.sheet.vertices
    node = 5  # interior node at (1/3, 1/3)
    nb = scene.sheet.adjacency(node)
    a, b = v[nb[0]], v[nb[1]]
    states = {}
    # a neighbouring triangle squashed to aspect 1e-6: node almost on the line a-b
    for name, t in (("aspect1e-6", 1e-6), ("collapsed", 0.0), ("inverted", -0.3)):
        x = x0.copy()
        mid = 0.5 * (a + b)
        x[node, :2] = mid + t * (v[node] - mid)
        states[name] = x
    x = x0.copy()
    x[node] = x[nb[0]]  # two nodes on top of each other: several triangles collapse
    states["coincident"] = x
    for x in states.values():
        _assert_finite_evaluation(scene, x)
    # Newton from a collapsed triangle: slow (hinge) or an immediate line-search failure
    # (mid-edge); either way a finite state with a status (RESULTS.md, envelope)
    res = sj.solve(scene, states["collapsed"], max_iter=10)
    _assert_clear(res)


@pytest.mark.parametrize("model", MODELS)
def test_hinges_folded_flat_crossing_pi_and_flat(model):
    scene = _scene(model)
    x0 = _flat(scene)
    v = scene.sheet.vertices
    right = v[:, 0] > 1 / 3 + 1e-9  # fold the right part about the grid line x = 1/3
    for angle in (0.0, np.pi - 1e-9, np.pi, np.pi + 1e-3, -np.pi + 1e-9):
        x = x0.copy()
        r = v[right, 0] - 1 / 3
        x[right, 0] = 1 / 3 + r * np.cos(angle)
        x[right, 2] = r * np.sin(angle)
        _assert_finite_evaluation(scene, x)
        if angle == 0.0:
            assert abs(sj.energy(scene, x)) < 1e-25
    # Newton from a nearly flat fold unfolds it or says why it stopped
    x = x0.copy()
    a = np.radians(170.0)
    r = v[right, 0] - 1 / 3
    x[right, 0], x[right, 2] = 1 / 3 + r * np.cos(a), r * np.sin(a)
    res = sj.solve(scene, x, max_iter=100)
    _assert_clear(res)
    assert res.energy < sj.energy(scene, x)


@pytest.mark.parametrize("ratio", [1e2, 1e6, 1e12])
def test_membrane_to_bending_stiffness_ratio(ratio):
    """Converges up to μ/kb = 1e6 quickly (1e10 in ~170 iterations, see RESULTS.md);
    at 1e12 Gauss–Newton stalls, and must say so rather than return NaN."""
    kb = 0.0008
    scene = _dragged(_scene(mu=ratio * kb, kb=kb))
    res = sj.solve(scene, max_iter=100 if ratio <= 1e6 else 20)
    _assert_clear(res)
    if ratio <= 1e6:
        assert res.converged, res.summary()
    assert res.energy <= sj.energy(scene, scene.initial_state())


@pytest.mark.parametrize("kp", [1e-2, 1e2, 1e6])
def test_pin_stiffness_range(kp):
    """Soft pins converge with Gauss–Newton; from kp ~ 1e2 on it crawls (RESULTS.md) and
    the exact Hessian converges in ~50-60 iterations up to kp = 1e6."""
    scene = _scene(kp=kp).add_pin(
        sj.Handle((0.12, 0.5), size=0.05), sj.Handle((0.88, 0.5), size=0.05)
    )
    mode = "gauss-newton" if kp < 1 else "exact"
    res = sj.solve(scene, hessian=mode, max_step=0.05, max_iter=100)
    _assert_clear(res)
    assert res.converged, res.summary()
    # with self-contact: a clear status, never NaN, checked (at kp = 1e6 the contact
    # phase does not converge in 100 iterations: reported as max_iterations)
    sc = _scene(kp=kp, contact=True).add_pin(scene.pins[0].a, scene.pins[0].b)
    rc = sj.solve(sc, hessian=mode, max_step=0.05, max_iter=100)
    _assert_clear(rc)
    assert rc.intersection_free is not None and rc.stable is not None


@pytest.mark.parametrize("size", [1e-4, 1e2])
@pytest.mark.parametrize("model", MODELS)
def test_tiny_and_huge_sheets(size, model):
    scene = _dragged(_scene(model, size=size))
    res = sj.solve(scene, max_iter=200)
    _assert_clear(res)
    assert res.converged, res.summary()


def test_drag_ten_sheet_sizes_away():
    scene = _scene().drag(0, (-10.0, -10.0, 10.0))
    scene = scene.fix([scene.sheet.n_nodes - 1])
    x0 = scene.initial_state()
    res = sj.solve(scene, x0, max_iter=20)  # Gauss–Newton crawls here: a status, no NaN
    _assert_clear(res)
    assert res.energy < sj.energy(scene, x0)
    res = sj.solve(scene, x0, hessian="exact", max_iter=80)
    assert res.converged, res.summary()
    assert res.x[0, 2] > 1.0  # pulled far out along the drag
    # with self-contact: the sheet drawn out into a string touches itself; a clear
    # status (not converged in 80 iterations), finite, no iterate through itself
    sc = _scene(contact=True).drag(0, (-10.0, -10.0, 10.0)).fix([scene.sheet.n_nodes - 1])
    rc = sj.solve(sc, x0, hessian="exact", max_iter=80)
    _assert_clear(rc)
    assert rc.intersection_free and rc.energy < sj.energy(sc, x0)


@pytest.mark.parametrize("model", MODELS)
def test_float32_assembly_is_finite_and_reports_its_limit(model):
    scene = _dragged(_scene(model))
    asm = sj.Assembler(
        scene.sheet.n_nodes, scene.element_sets(), fixed=scene.fixed_mask, dtype=np.float32
    )
    x0 = scene.initial_state()
    e, g, H = asm.evaluate(x0, "gauss-newton")
    assert np.isfinite(e) and np.all(np.isfinite(g)) and np.all(np.isfinite(H.data))
    # float32 cannot reach |g| <= 1e-9: it must stop with a stated reason, near the answer
    res = newton(asm, x0, hessian="gauss-newton", max_iter=60)
    _assert_clear(res)
    assert not res.converged  # it cannot claim |g| <= 1e-9
    # it stalls 2e-2 … 6e-2 from a float64 equilibrium on this unit sheet (run to run:
    # the line search decides on float32 round-off, and which of two buckled branches
    # it nears too, so the reference is the float64 solve from where it stopped):
    # float32 is a preview precision, not a solver precision
    ref = sj.solve(scene, res.x, close=False)
    assert ref.converged
    assert np.abs(res.x - ref.x).max() < 0.25


@pytest.mark.parametrize("model", MODELS)
def test_newton_from_a_crumpled_random_start(model):
    scene = _dragged(_scene(model))
    rng = np.random.default_rng(5)
    x = _flat(scene) + 0.3 * rng.normal(size=(scene.sheet.n_nodes, 3))
    for mode in ("gauss-newton", "exact") if model == "hinge" else ("gauss-newton",):
        res = sj.solve(scene, x, hessian=mode, max_iter=100)
        _assert_clear(res)
        if mode == "gauss-newton":
            assert res.converged, res.summary()
        else:  # the exact Hessian may stall in a crumpled state, but it says so
            assert res.converged or res.message
