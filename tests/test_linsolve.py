"""Linear solves for Newton steps: every installed backend, shifts, pattern reuse,
indefinite and singular matrices, and the hybrid Hessian treatment that relies on them."""

import numpy as np
import pytest
import scipy.sparse as sp

import shelljax as sj
from shelljax.demos import tube
from shelljax.linsolve import FactorizationError, Factorizer, available_backends, factorize

BACKENDS = available_backends()
CHOLESKY = [b for b in BACKENDS if b in ("pardiso", "cholmod")]

SCENE = sj.Scene.rectangle(nx=3, ny=4)
ASM = SCENE.assembler


def _hessian(seed: int, mode: str = "gauss-newton") -> sp.csr_matrix:
    rng = np.random.default_rng(seed)
    x = SCENE.initial_state() + 0.05 * rng.normal(size=(SCENE.sheet.n_nodes, 3))
    return ASM.evaluate(x, mode)[2]


def _spd(seed: int) -> sp.csr_matrix:
    H = _hessian(seed)
    H.data[ASM.diag_slots] += 1e-3 * H.diagonal().mean()  # lift the rigid modes
    return H


def test_auto_is_the_first_available_and_splu_is_always_there():
    assert BACKENDS[-1] == "splu"
    assert Factorizer("auto").backend == BACKENDS[0]


@pytest.mark.parametrize("backend", BACKENDS)
def test_solves_spd_systems_to_round_off(backend, rng):
    A = _spd(0)
    b = rng.normal(size=A.shape[0])
    x = factorize(A, backend)(b)
    ref = np.linalg.solve(A.toarray(), b)
    assert np.abs(x - ref).max() <= 1e-8 * np.abs(ref).max()


@pytest.mark.parametrize("backend", BACKENDS)
def test_shift_is_added_to_a_copy_and_pattern_reuse_stays_correct(backend, rng):
    fac = Factorizer(backend, spd=True)
    b = rng.normal(size=3 * SCENE.sheet.n_nodes)
    for seed in (1, 2, 3):  # same pattern, new values: the analysis is reused
        A = _spd(seed)
        before = A.data.copy()
        shift = 0.1 * seed * A.diagonal().mean()
        x = fac(A, shift)(b)
        assert np.array_equal(A.data, before)
        ref = np.linalg.solve(A.toarray() + shift * np.eye(A.shape[0]), b)
        assert np.abs(x - ref).max() <= 1e-8 * np.abs(ref).max()


@pytest.mark.skipif("pardiso" not in BACKENDS, reason="pypardiso not installed")
def test_a_replaced_pardiso_factorisation_refuses_to_solve():
    fac = Factorizer("pardiso")
    old = fac(_spd(1))
    fac(_spd(2))
    with pytest.raises(FactorizationError, match="replaced"):
        old(np.ones(3 * SCENE.sheet.n_nodes))


@pytest.mark.skipif("pardiso" not in BACKENDS, reason="pypardiso not installed")
@pytest.mark.parametrize("spd", [True, False])
def test_pardiso_refines_as_many_steps_as_asked(spd, rng):
    # pypardiso starts with iparm(1) = 0: PARDISO's first call replaced every iparm set
    # before it by its defaults, so refine=0 still refined twice (iparm(7): steps done)
    b = rng.normal(size=3 * SCENE.sheet.n_nodes)
    for refine in (0, 1, 2):
        fac = Factorizer("pardiso", spd=spd, refine=refine)
        for seed in (1, 2):  # the first factorisation and one on the analysed pattern
            x = fac(_spd(seed))(b)
            assert fac._impl.solver.get_iparm(7) == refine
            ref = np.linalg.solve(_spd(seed).toarray(), b)
            assert np.abs(x - ref).max() <= 1e-8 * np.abs(ref).max()


@pytest.mark.parametrize("backend", CHOLESKY)
def test_cholesky_refuses_indefinite_matrices_when_spd_is_asked(backend):
    A = _spd(4)
    A.data[ASM.diag_slots[5]] = -10.0 * np.abs(A.data).max()
    with pytest.raises(FactorizationError):
        Factorizer(backend, spd=True)(A)


@pytest.mark.parametrize("backend", BACKENDS)
def test_definite_factorizer_refuses_indefinite_matrices_on_every_backend(backend, rng):
    """``definite=True`` (Newton's ``definite``) raises unless A + shift·I is positive
    definite, SuperLU included (its pivots' signs are the inertia), and solves once the
    shift makes it so."""
    n = 12
    M = rng.normal(size=(n, n))
    A = sp.csr_matrix(M @ M.T - 2.0 * np.abs(M @ M.T).max() * np.diag(np.r_[1.0, np.zeros(n - 1)]))
    lam = np.linalg.eigvalsh(A.toarray()).min()
    assert lam < 0
    fac = Factorizer(backend, definite=True)
    with pytest.raises(FactorizationError):
        fac(A)
    with pytest.raises(FactorizationError):
        fac(A, 0.5 * abs(lam))
    b = rng.normal(size=n)
    shift = 2.0 * abs(lam)
    x = fac(A, shift)(b)
    assert np.allclose((A.toarray() + shift * np.eye(n)) @ x, b, atol=1e-9)
    # the plain one factorises the indefinite matrix
    x = Factorizer(backend)(A)(b)
    assert np.allclose(A @ x, b, atol=1e-8 * np.linalg.cond(A.toarray()))


@pytest.mark.parametrize("backend", BACKENDS)
def test_factorize_handles_symmetric_indefinite_matrices(backend, rng):
    n = 12
    M = rng.normal(size=(n, n))
    A = sp.csr_matrix(M + M.T + np.diag(np.linspace(-5, 5, n)))
    b = rng.normal(size=n)
    x = factorize(A, backend)(b)
    assert np.abs(A @ x - b).max() <= 1e-8 * np.abs(b).max() * np.linalg.cond(A.toarray())


def test_exactly_singular_matrix_is_a_clear_error():
    A = sp.csr_matrix(np.diag([1.0, 0.0, 2.0]))
    A.eliminate_zeros()
    with pytest.raises(FactorizationError, match="diagonal"):
        factorize(A, "splu")
    B = sp.csr_matrix(np.array([[1.0, 1.0], [1.0, 1.0]]))
    with pytest.raises(FactorizationError):
        factorize(B, "splu")


def test_unknown_backend_is_refused():
    with pytest.raises(ValueError, match="unknown linear solver"):
        Factorizer("umfpack")


def test_hybrid_switches_to_the_exact_hessian_and_converges_quadratically_to_a_minimum():
    scene, opts = tube(6, 8)
    scene = scene.without_self_contact()  # the hybrid's own switch, on the thesis' model
    hy = sj.solve(scene, hessian="hybrid", gtol=1e-9, rtol=0.0, close=False, **opts)
    assert hy.converged, hy.summary()
    modes = [h["hessian"] for h in hy.history]
    assert modes[0] == "gauss-newton" and modes[-1] == "exact"
    # the exact tail converges quadratically: its last steps cut |g| by orders of magnitude
    g = [h["grad_norm"] for h in hy.history if h["hessian"] == "exact"]
    assert len(g) >= 2 and g[-1] < 1e-3 * g[0]
    H = scene.assembler.hessian(hy.x, "exact").toarray()
    w = np.linalg.eigvalsh(0.5 * (H + H.T))
    assert w.min() >= -1e-8 * w.max()  # a minimum, not a saddle


def test_unknown_hessian_treatment_is_refused():
    with pytest.raises(ValueError, match="unknown Hessian treatment"):
        sj.solve(SCENE, hessian="newton")


@pytest.mark.skipif("pardiso" not in BACKENDS, reason="pypardiso not installed")
def test_mkls_threads_sleep_after_small_pardiso_systems_and_spin_after_large_ones(monkeypatch):
    """Up to SLEEP_DOFS unknowns MKL's OpenMP threads sleep as soon as PARDISO returns
    (they would hold the second core for 200 ms); above, they keep the runtime's default;
    a KMP_BLOCKTIME of the user's is left alone."""
    from shelljax import linsolve

    monkeypatch.delenv("KMP_BLOCKTIME", raising=False)
    fac = Factorizer("pardiso")
    fac(_spd(1))
    omp = linsolve._openmp(fac._impl.solver.libmkl._name)
    if omp is None:
        pytest.skip("MKL without Intel's OpenMP runtime")
    lib, default = omp
    assert lib.kmp_get_blocktime() == 0
    n = linsolve.SLEEP_DOFS + 1
    big = sp.diags(
        [np.full(n - 1, -1.0), np.full(n, 4.0), np.full(n - 1, -1.0)], [-1, 0, 1]
    ).tocsr()
    x = Factorizer("pardiso")(big)(np.ones(n))
    assert np.abs(big @ x - 1.0).max() < 1e-10
    assert lib.kmp_get_blocktime() == default
    monkeypatch.setenv("KMP_BLOCKTIME", "7")
    lib.kmp_set_blocktime(7)
    Factorizer("pardiso")(_spd(2))
    assert lib.kmp_get_blocktime() == 7
    lib.kmp_set_blocktime(default)
