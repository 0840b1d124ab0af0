"""Newton equilibrium: quadratic convergence, hard constraints, free sheets, failures."""

import numpy as np
import pytest

import shelljax as sj
from shelljax.linsolve import available_backends
from shelljax.newton import STATUS

# Newton's own behaviour on the thesis' model: contact-free scenes (contact, on by
# default, adds its step bound and definite matrices; tests/test_contact_solve.py)
PLAIN = sj.Scene.rectangle(1.0, 1.5, 2, 3).without_self_contact()
N = PLAIN.sheet.n_nodes


def _corners_together(kb: float = 0.02) -> sj.Scene:
    """Two opposite corners dragged towards each other and up: a bent, twisted sheet."""
    s = PLAIN.with_material(kb=kb)
    return s.drag(0, (0.3, 0.4, 0.3)).drag(N - 1, (0.7, 1.1, 0.3))


@pytest.fixture(scope="module")
def corners():
    scene = _corners_together()
    # exact Hessian all the way: Gauss-Newton's linear tail stops at round-off (~1e-8) here
    res = sj.solve(scene, hessian="exact", gtol=1e-10, rtol=0.0, close=False)
    assert res.converged, res.summary()
    return scene, res


def test_result_and_history(corners):
    scene, res = corners
    assert res.status in ("converged", "converged_roundoff") and res.message == STATUS[res.status]
    assert res.iterations == len(res.history) > 0
    h = res.history
    assert {"energy", "grad_norm", "step", "time"} <= set(h[0])
    e = [r["energy"] for r in h]
    assert all(b <= a + 1e-12 * abs(a) for a, b in zip(e, e[1:], strict=False))  # line search
    assert all(0 < r["step"] <= 1 for r in h)
    assert res.energy == pytest.approx(sj.energy(scene, res.x), rel=1e-12)
    gmax = np.abs(sj.gradient(scene, res.x)).max()
    np.testing.assert_allclose(res.grad_norm, gmax, rtol=1e-6, atol=1e-14)
    assert res.grad_norm <= 1e-9 and "converged" in res.summary()
    # the solution is a bent, stretched-free shape, not the flat sheet
    assert np.ptp(res.x[:, 2]) > 0.1


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_quadratic_convergence_near_the_solution(corners, seed):
    scene, res = corners
    x0 = res.x + 1e-2 * np.random.default_rng(seed).normal(size=res.x.shape)
    r = sj.solve(scene, x0, hessian="exact", gtol=1e-12, rtol=0.0)
    assert r.converged and r.iterations <= 16, r.summary()
    g = [np.abs(sj.gradient(scene, x0)).max()] + [h["grad_norm"] for h in r.history]
    full = [h["step"] == 1.0 for h in r.history]
    # full Newton steps above round-off (~1e-11); a step the line search cut at
    # round-off level says nothing about the Hessian
    pairs = [(a, b) for a, b, f in zip(g, g[1:], full, strict=False) if f and b > 1e-11]
    assert any(a < 1e-2 and b <= 10.0 * a * a for a, b in pairs), g  # |g+| <= C |g|^2
    assert all(b <= 1e-2 * a for a, b in pairs if a < 1e-3), g  # fast contraction
    k0 = next(k for k, a in enumerate(g) if a < 1e-3)
    assert len(g) - 1 - k0 <= 6, g  # a linear tail (Gauss-Newton here) needs tens of steps
    # same equilibrium up to the free rotation about the line through the two drag targets
    assert r.energy == pytest.approx(res.energy, rel=1e-10)
    d = lambda x: np.linalg.norm(x[:, None] - x[None], axis=2)
    np.testing.assert_allclose(d(r.x), d(res.x), atol=1e-7)


def test_fixed_nodes_stay_put_and_are_eliminated():
    pos = np.array([[0.0, 0.0, 0.2], [0.5, 0.0, 0.1], [1.0, 0.0, 0.0]])
    s = PLAIN.fix([0, 1, 2], pos).drag(N - 1, (1.0, 1.2, 0.5))
    assert s.assembler.fixed_dof.sum() == 9
    x0 = s.sheet.flat_state()  # fixed nodes not yet in place: solve places them
    r = sj.solve(s, x0, gtol=1e-10, rtol=0.0)
    assert r.converged, r.summary()
    np.testing.assert_array_equal(r.x[:3], pos)
    g = sj.gradient(s, r.x)
    assert np.abs(g[3:]).max() <= 1e-9  # equilibrium of the free nodes only
    assert np.abs(g[:3]).max() > 1e-3  # the constraints carry a reaction force
    _, ge, He = s.assembler.evaluate(r.x, "gauss-newton")
    assert np.all(ge[:3] == 0)
    Hd = He.toarray()
    np.testing.assert_array_equal(Hd[:9, :9], np.eye(9))
    assert np.all(Hd[:9, 9:] == 0) and np.all(Hd[9:, :9] == 0)


@pytest.mark.parametrize("hessian", ["gauss-newton", "exact"])
def test_free_sheet_solves_without_singular_matrix(hessian):
    # no constraint at all: six rigid modes (and, when flat, soft bending modes)
    r = sj.solve(PLAIN, hessian=hessian)
    assert r.converged, r.summary()
    assert np.all(np.isfinite(r.x)) and r.energy < 1e-12


def test_non_finite_input_is_refused():
    x0 = PLAIN.initial_state()
    x0[3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN or Inf"):
        sj.solve(PLAIN, x0)
    with pytest.raises(ValueError, match=r"x0 must have shape \(12, 3\)"):
        sj.solve(PLAIN, np.zeros((5, 3)))
    with pytest.raises(sj.SceneError, match="finite"):
        PLAIN.drag(0, (np.inf, 0.0, 0.0))


def test_overflowing_energy_stops_with_non_finite_status():
    x0 = 1e100 * np.random.default_rng(1).normal(size=(N, 3))  # membrane energy ~ x^4: inf
    r = sj.solve(PLAIN, x0)
    assert not r.converged and r.status == "non_finite", r.summary()
    assert "NOT converged" in r.summary()


def test_hybrid_switches_once_the_gauss_newton_energy_stops_moving():
    # a pin of the demo tube moved by 0.05: Gauss-Newton's line search cuts its steps
    # near the new minimum, so the hybrid never saw two full steps and crawled
    from shelljax.demos import tube

    s0, opts = tube(14, 20)
    s0 = s0.without_self_contact()
    x = sj.solve(s0, **opts).x
    s1 = s0.move_pin(7, "b", (2.02, 1.55))
    kw = dict(x0=x, max_step=0.1, gtol=1e-7, rtol=0.0, max_iter=500, check=False)
    off = sj.solve(s1, switch_stall=0.0, **kw)
    on = sj.solve(s1, **kw)
    assert off.converged and on.converged
    assert abs(on.energy - off.energy) <= 1e-8 * abs(off.energy)  # the same minimum
    assert on.iterations < 0.6 * off.iterations, (on.iterations, off.iterations)
    # it switched after a Gauss-Newton run whose energy had stopped moving (a record
    # names the treatment of the next iteration: k is the last Gauss-Newton step)
    k = next(i for i, h in enumerate(on.history) if h["hessian"] == "exact")
    assert all(h["hessian"] == "gauss-newton" for h in on.history[k - 6 : k])
    run = [h["energy"] for h in on.history[k - 5 : k + 1]]
    e0 = sj.solve(s1, **{**kw, "max_iter": 0}).energy  # at x0
    assert run[0] - run[-1] <= 1e-4 * (e0 - run[-1])


def test_iteration_limit_is_reported():
    r = sj.solve(_corners_together(), max_iter=2, close=False)
    assert not r.converged and r.status == "max_iterations" and r.iterations == 2
    assert "NOT converged (max_iterations)" in r.summary()
    assert np.all(np.isfinite(r.x))


@pytest.mark.parametrize("linear_solver", [b for b in available_backends() if b != "auto"])
def test_hybrid_ends_at_round_off_instead_of_crawling(linear_solver):
    # a tolerance below round-off: the hybrid must stop (converged_roundoff), not fall
    # back to Gauss-Newton's linear tail until the iteration limit or call it stalled
    r = sj.solve(
        _corners_together(),
        gtol=1e-15,
        rtol=0.0,
        max_iter=300,
        close=False,
        linear_solver=linear_solver,
    )
    assert r.status == "converged_roundoff", r.summary()
    # the round-off floor of |g| here is ~3e-13 with either solver since the hybrid also
    # switches once Gauss-Newton's energy stops moving (switch_stall; before it: 2.7e-13
    # in 74 iterations with PARDISO, 6e-9 with SuperLU, whose Gauss-Newton tail took
    # 2^-26 steps until the stall window ended it); 1e-13 is now reached with PARDISO
    assert r.iterations < 100 and r.grad_norm < 1e-8


def test_unreachable_tolerance_stops_as_stalled_or_round_off():
    r = sj.solve(
        _corners_together(),
        hessian="gauss-newton",
        gtol=1e-15,
        rtol=0.0,
        max_iter=2000,
        close=False,
    )
    assert r.status in ("converged_roundoff", "stalled"), r.summary()
    assert r.iterations < 2000
    # and no stall detector: the limit is what stops it
    r = sj.solve(
        _corners_together(),
        hessian="gauss-newton",
        gtol=1e-15,
        rtol=0.0,
        max_iter=80,
        stall_window=0,
    )
    assert r.status in ("max_iterations", "converged_roundoff", "line_search_failed")


# ---------------------------------------------------------------------- implicit Euler
G = np.array([0.0, 0.0, -9.81])


def test_step_free_fall_is_exact():
    # a flat, unstrained sheet under gravity: every node obeys x' = x + dt v + dt² g
    s = sj.Scene.rectangle(1.0, 1.0, 3, 3).with_gravity()
    x = s.sheet.flat_state(0.0)
    v = np.zeros_like(x)
    for dt in (0.01, 0.05):
        x1, v1, r = sj.step(s, x, v, dt)
        assert r.converged, r.summary()
        np.testing.assert_allclose(x1 - x, np.broadcast_to(dt**2 * G, x.shape), atol=1e-10)
        np.testing.assert_allclose(v1, np.broadcast_to(dt * G, x.shape), atol=1e-8)


def test_step_at_rest_stays_at_rest():
    s = sj.Scene.rectangle(1.0, 1.0, 3, 3)
    x = s.sheet.flat_state(0.0)
    x1, v1, r = sj.step(s, x, np.zeros_like(x), 0.02)
    assert r.converged
    np.testing.assert_allclose(x1, x, atol=1e-12)
    np.testing.assert_allclose(v1, 0.0, atol=1e-10)


def test_step_dissipates_and_reuses_its_assembler():
    # a flap hanging from a clamped edge, released from horizontal: implicit Euler never
    # gains energy (kinetic + elastic + potential), and later steps compile nothing
    s = sj.Scene.rectangle(1.0, 0.5, 6, 3).with_material(kb=0.05).with_gravity()
    x = s.sheet.flat_state(0.0)
    s = s.fix(np.flatnonzero(s.sheet.vertices[:, 0] < 1e-9))
    v = np.zeros_like(x)
    mass = s.material.density * s.sheet.nodal_areas

    def total(x, v):
        return s.assembler.energy(x) + 0.5 * float((mass[:, None] * v * v).sum())

    e0 = total(x, v)
    x, v, r = sj.step(s, x, v, 0.02)
    asm = s.compile()._step_cache
    before = sj.compile_count()
    energies = [e0, total(x, v)]
    for _ in range(8):
        x, v, r = sj.step(s, x, v, 0.02)
        assert r.converged, r.summary()
        energies.append(total(x, v))
    assert sj.compile_count() == before and s.compile()._step_cache is asm
    assert np.all(np.diff(energies) <= 1e-9 * abs(e0) + 1e-12)
    assert x[:, 2].min() < -0.01  # it does fall
    assert np.all(np.isfinite(x))


def test_step_refuses_bad_dt():
    s = sj.Scene.rectangle(1.0, 1.0, 2, 2)
    x = s.sheet.flat_state(0.0)
    with pytest.raises(ValueError, match="dt"):
        sj.step(s, x, np.zeros_like(x), 0.0)


def test_with_params_checks_names_and_shapes():
    asm = sj.Scene.rectangle(1.0, 1.0, 2, 2).drag(0, (0, 0, 1)).assembler
    name = next(s.name for s in asm.sets if "drag" in s.name or "spring" in s.name)
    with pytest.raises(KeyError, match="no element set"):
        asm.with_params("nope", {})
    p = next(s.params for s in asm.sets if s.name == name)
    bad = {k: np.zeros((len(v) + 1,) + np.shape(v)[1:]) for k, v in p.items()}
    with pytest.raises(ValueError, match="shape"):
        asm.with_params(name, bad)


def test_a_failing_cholesky_falls_back_to_the_indefinite_factorisation(monkeypatch):
    from shelljax import linsolve

    calls = []
    real = linsolve.Factorizer.__call__

    def flaky(self, A, shift=0.0):
        calls.append(self.spd)
        if self.spd:
            raise linsolve.FactorizationError("zero pivot (simulated)")
        return real(self, A, shift)

    monkeypatch.setattr(linsolve.Factorizer, "__call__", flaky)
    r = sj.solve(_corners_together(), hessian="gauss-newton", close=False)
    assert r.converged, r.summary()
    assert calls[0] is True and calls.count(True) == 1  # tried once, then indefinite only
    assert {h["shift"] for h in r.history} == {1e-9}  # the shift did not have to grow


def test_definite_shift_goes_from_the_floor_to_its_first_try(monkeypatch):
    """Under ``definite`` a failed Cholesky at the floor shift tries
    DEFINITE_FIRST_SHIFT next, then tenfold (each try costs a factorisation)."""
    from shelljax import linsolve
    from shelljax.assembly import Assembler, ElementSet
    from shelljax.newton import DEFINITE_FIRST_SHIFT, newton

    shifts = []
    real = linsolve.Factorizer.__call__

    def spy(self, A, shift=0.0):
        shifts.append(shift / np.abs(A.diagonal()).mean())
        return real(self, A, shift)

    monkeypatch.setattr(linsolve.Factorizer, "__call__", spy)
    es = ElementSet("saddle", _saddle_energy, np.array([[0]]), {"w": np.zeros(1)})
    asm = Assembler(1, [es])
    r = newton(asm, np.array([[0.1, 1e-3, 0.0]]), hessian="exact", max_iter=1, definite=True)
    rel = np.array(shifts[:3]) / np.array([1e-9, DEFINITE_FIRST_SHIFT, 10 * DEFINITE_FIRST_SHIFT])
    assert len(shifts) >= 3 and np.allclose(rel, 1.0, rtol=1e-6), shifts
    assert r.history[0]["shift"] >= DEFINITE_FIRST_SHIFT


def _lag_scene():
    s = sj.Scene.rectangle(1.0, 1.5, 4, 6).without_self_contact()
    s = s.with_material(kb=0.02).fix([0, 1, 2, 3, 4])
    return s, s.sheet.n_nodes - 1


@pytest.mark.parametrize("backend", available_backends())
def test_lagged_factorisation_reaches_the_same_equilibrium_with_fewer_factorisations(backend):
    s, corner = _lag_scene()
    s = s.drag(corner, (1.0, 1.5, 0.1))
    opts = dict(hessian="gauss-newton", close=False, gtol=1e-6, rtol=0.0, linear_solver=backend)
    plain = sj.solve(s, **opts)
    lagged = sj.solve(s, lag=4, **opts)
    assert plain.converged and lagged.converged, (plain.summary(), lagged.summary())
    np.testing.assert_allclose(lagged.x, plain.x, atol=2e-5)  # both within gtol
    assert all(h["factorised"] for h in plain.history)
    chords = [not h["factorised"] for h in lagged.history]
    assert any(chords) and sum(chords) <= 4 * (len(chords) - sum(chords))  # at most lag each
    e = [h["energy"] for h in lagged.history]
    assert all(b <= a + 1e-12 * abs(a) for a, b in zip(e, e[1:], strict=False))  # descent


def test_the_next_solve_on_a_pattern_starts_with_the_lagged_factor():
    """A drag's next frame (a moved target) steps with the previous frame's factor."""
    s, corner = _lag_scene()
    model = s.drag(corner, (1.0, 1.5, 0.1)).compile()
    opts = dict(hessian="gauss-newton", close=False, gtol=1e-6, rtol=0.0, check=False)
    first = model.solve(model.initial_state(), lag=3, **opts)
    assert first.converged and first.history[0]["factorised"]
    moved = model.with_params({"drag_targets": np.array([[1.0, 1.5, 0.11]])})
    nxt = moved.solve(first.x, lag=3, **opts)
    assert nxt.converged and not nxt.history[0]["factorised"]
    ref = moved.solve(first.x, **opts)  # lag 0: factorises every iteration
    assert all(h["factorised"] for h in ref.history)
    np.testing.assert_allclose(nxt.x, ref.x, atol=2e-5)


def test_contact_solves_never_lag():
    s = sj.Scene.rectangle(1.0, 1.0, 3, 3).with_gravity().with_ground(-0.05, dhat=0.01)
    r = sj.solve(s, hessian="gauss-newton", lag=5, max_iter=30)
    assert r.iterations > 0 and all(h["factorised"] for h in r.history)


@pytest.mark.parametrize(
    "options, match",
    [
        ({"max_step": 0.0}, "max_step"),
        ({"max_step": -1.0}, "max_step"),
        ({"max_step": float("nan")}, "max_step"),
        ({"stall_window": -1}, "stall_window"),
        ({"max_iter": 1.5}, "max_iter"),
        ({"max_iter": True}, "max_iter"),
        ({"gtol": -1e-9}, "gtol"),
        ({"switch_after": 0}, "switch_after"),
        ({"switch_stall": -1e-5}, "switch_stall"),
        ({"switch_stall": float("inf")}, "switch_stall"),
        ({"lag": -1}, "lag"),
        ({"lag": 2.0}, "lag"),
        ({"linear_solver": "umfpack"}, "linear solver"),
        ({"hessian": "newton"}, "Hessian treatment"),
        ({"callback": 3}, "callback"),
        ({"tolerance": 1e-3}, "unknown solver options"),
    ],
)
def test_bad_solver_options_are_clear_errors(options, match):
    with pytest.raises(ValueError, match=match):
        sj.solve(PLAIN, **options)


def test_wrong_state_shapes_are_clear_errors():
    s = PLAIN.fix([0])
    with pytest.raises(ValueError, match=r"x0 must have shape"):
        sj.solve(s, x0=np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"NaN or Inf"):
        sj.energy(PLAIN, np.full((PLAIN.sheet.n_nodes, 3), np.nan))
    with pytest.raises(ValueError, match=r"must have shape"):
        sj.gradient(PLAIN, np.zeros(3))


def test_statuses_are_an_enum_that_compares_as_strings():
    res = sj.solve(PLAIN, max_iter=0)
    assert isinstance(res.status, sj.Status) and res.status == "max_iterations"
    assert res.message == sj.Status.MAX_ITERATIONS.message


def _saddle_energy(x, p):
    """``a² - b² + b⁴`` of one node's (a, b) = (x, y), plus ``z²``: a saddle at 0, minima
    at b = ±1/√2."""
    a, b, c = x[0]
    return a * a - b * b + b**4 + c * c + 0.0 * p["w"]


def test_definite_newton_does_not_stop_at_a_saddle():
    """Newton with the exact Hessian steps onto the saddle from beside it (an indefinite
    but descending direction); ``definite=True`` shifts the Hessian until it is positive
    definite and goes down to a minimum instead."""
    from shelljax.assembly import Assembler, ElementSet
    from shelljax.newton import newton

    es = ElementSet("saddle", _saddle_energy, np.array([[0]]), {"w": np.zeros(1)})
    asm = Assembler(1, [es])
    x0 = np.array([[0.1, 1e-3, 0.0]])
    plain = newton(asm, x0, hessian="exact", gtol=1e-6, rtol=0.0)
    assert plain.converged and abs(plain.x[0, 1]) < 1e-6  # at the saddle
    assert np.linalg.eigvalsh(asm.hessian(plain.x).toarray()).min() < 0
    r = newton(asm, x0, hessian="exact", gtol=1e-12, rtol=0.0, definite=True)
    assert r.converged and abs(abs(r.x[0, 1]) - np.sqrt(0.5)) < 1e-9
    assert r.energy == pytest.approx(-0.25, abs=1e-12) and plain.energy > -1e-12
    assert np.linalg.eigvalsh(asm.hessian(r.x).toarray()).min() > 0
