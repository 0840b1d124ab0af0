"""Curved rest shapes: zero energy at rest, the rest metric and curvature, the rest
geometry helpers, cuts, files and the print template's refusal."""

import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import shelljax as sj
from shelljax import restshape
from shelljax.assembly import Assembler
from shelljax.elements import midedge
from shelljax.errors import SceneError
from shelljax.mesh import Sheet


def cylinder(v, R=1.0):
    """(n, 3) template v (n, 2) wrapped isometrically (arc length) onto a cylinder of radius R."""
    return np.column_stack([R * np.sin(v[:, 0] / R), v[:, 1], R * (1 - np.cos(v[:, 0] / R))])


def sphere(v, R=1.5):
    """(n, 3) template v (n, 2) mapped onto a sphere of radius R (azimuthal equidistant)."""
    v = v - v.mean(0)
    r = np.linalg.norm(v, axis=1)
    s = np.where(r > 0, R * np.sin(r / R) / np.where(r > 0, r, 1.0), 1.0)
    return np.column_stack([v * s[:, None], R * (1 - np.cos(r / R))])


def _delaunay():
    a = 2 * np.pi * np.arange(24) / 24
    return sj.Scene(Sheet.from_outline(0.6 * np.column_stack([np.cos(a), np.sin(a)]), [], 0.15))


SCENES = {
    "regular": lambda: sj.Scene.rectangle(1.0, 1.2, 6, 7, "regular"),
    "alternating": lambda: sj.Scene.rectangle(1.0, 1.2, 6, 7, "alternating"),
    "equilateral": lambda: sj.Scene.rectangle(1.0, 1.2, 6, 7, "equilateral"),
    "delaunay": _delaunay,
}


@pytest.mark.parametrize("bending", ["hinge", "midedge", "midedge_dof"])
@pytest.mark.parametrize("shape", [cylinder, sphere, lambda v: cylinder(v[:, ::-1], 0.7)])
@pytest.mark.parametrize("mesh", list(SCENES))
def test_shell_at_rest_has_zero_energy_and_gradient(mesh, shape, bending):
    base = SCENES[mesh]().with_bending(bending).with_gravity(False)
    X = shape(base.sheet.vertices)
    sc = base.with_rest_shape(X)
    m = sc.compile()
    scale = base.compile().energy(X)  # the flat sheet's energy at X: far from zero
    assert scale > 1e-4
    assert abs(m.energy(X)) < 1e-12 * scale
    assert np.abs(m.gradient(X)).max() < 1e-9
    # every elastic term is measured against the rest shape: bending alone is zero too
    # and grows when the shape moves away from it
    names = {s.name for s in m.sets}
    assert {"membrane", bending} <= names
    rng = np.random.default_rng(0)
    assert m.energy(X + 1e-3 * rng.normal(size=X.shape)) > 1e-8 * scale


def test_flat_rest_shape_is_the_template():
    """A rest shape equal to the template (rotated in space) gives the template's energies."""
    rng = np.random.default_rng(1)
    for bending in ("hinge", "midedge", "midedge_dof"):
        sc = sj.Scene.rectangle(1.0, 1.0, 4, 5, "alternating").with_bending(bending)
        sc = sc.crease(sc.sheet.edges[sc.sheet.hinge_edges][7], 0.3)
        Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        Q *= np.sign(np.linalg.det(Q))  # a rotation (orientation kept)
        X = sc.rest_positions @ Q.T + [0.3, -0.2, 0.5]
        curved = sc.with_rest_shape(X)
        x = sc.initial_state() + 0.05 * rng.normal(size=X.shape)
        e0 = sc.compile().energy(x)
        e1 = curved.compile().energy(x @ Q.T + [0.3, -0.2, 0.5])
        assert e1 == pytest.approx(e0, rel=1e-9)


def test_develop_keeps_the_intrinsic_geometry():
    rng = np.random.default_rng(2)
    X = rng.normal(size=(6, 3))
    has = jnp.array([1.0, 1.0, 0.0])
    V = np.asarray(restshape.develop_patch(jnp.asarray(X), has))
    d3 = np.linalg.norm(X[:, None] - X[None], axis=2)
    d2 = np.linalg.norm(V[:, None] - V[None], axis=2)
    np.testing.assert_allclose(d2[:3, :3], d3[:3, :3], rtol=1e-12)
    for i, (j, k) in enumerate(((1, 2), (2, 0), (0, 1))):
        if has[i]:  # a neighbour keeps its distances to its edge's ends, on the far side
            np.testing.assert_allclose(d2[3 + i, [j, k]], d3[3 + i, [j, k]], rtol=1e-12)
            e, o = V[k] - V[j], V[j]
            side = [e[0] * (p[1] - o[1]) - e[1] * (p[0] - o[0]) for p in (V[3 + i], V[i])]
            assert side[0] * side[1] < 0
        else:
            np.testing.assert_array_equal(V[3 + i], V[i])
    T = V[:3]
    assert (T[1, 0] - T[0, 0]) * (T[2, 1] - T[0, 1]) - (T[1, 1] - T[0, 1]) * (T[2, 0] - T[0, 0]) > 0


@pytest.mark.parametrize("pattern", ["regular", "alternating", "equilateral"])
def test_bending_measures_the_change_of_curvature(pattern):
    """A cylinder of radius 1 at rest bent to radius 2 (isometrically): the mid-edge energy
    approaches the plate's ``A D/2 Δκ²`` with refinement, and the hinge energy is the
    flat sheet's at the same change of curvature."""
    errs = []
    for n in (6, 12, 24):
        sc = sj.Scene.rectangle(1.0, 1.0, n, n, pattern).with_bending("midedge")
        v = sc.sheet.vertices
        m = sc.with_rest_shape(cylinder(v, 1.0)).compile()
        D, _ = midedge.rigidity(sc.material.kb, sc.material.lam, sc.material.mu)
        bend = next(s for s in m.sets if s.name == "midedge")
        e = Assembler(sc.sheet.n_nodes, [bend]).energy(cylinder(v, 2.0))
        errs.append(abs(e / (0.5 * D * 0.5**2) - 1))
    assert errs[2] < errs[1] < errs[0] and errs[2] < 0.05
    # hinge: the rest angles are subtracted, so R=1 -> R=2 costs what flat -> Δκ = 1/2 does
    sc = sj.Scene.rectangle(1.0, 1.0, 12, 12, pattern)
    v = sc.sheet.vertices

    def hinge(s, x):
        return Assembler(
            s.sheet.n_nodes, [t for t in s.compile().sets if t.name == "hinge"]
        ).energy(x)

    e_curved = hinge(sc.with_rest_shape(cylinder(v, 1.0)), cylinder(v, 2.0))
    assert e_curved == pytest.approx(hinge(sc, cylinder(v, 2.0)), rel=0.02)


def test_rest_shape_design_gradient_matches_finite_differences():
    sc = sj.Scene.rectangle(1.0, 1.0, 3, 3, "alternating").with_bending("midedge")
    X = sphere(sc.sheet.vertices, 2.0)
    sc = sc.with_rest_shape(X).with_gravity()
    x = jnp.asarray(cylinder(sc.sheet.vertices, 1.5))

    def total(rest):
        sets = sc.element_sets({"rest_shape": rest})
        return sum(jnp.sum(jax.vmap(s.energy)(x[s.idx], s.params)) for s in sets)

    g = np.asarray(jax.jit(jax.grad(total))(jnp.asarray(X)))
    total = jax.jit(total)  # eager, each primitive dispatches apart (~20 s in the suite)
    rng = np.random.default_rng(3)
    d = rng.normal(size=X.shape)
    for eps in (1e-5, 1e-6):  # the energy's third derivatives are large: small steps
        fd = (total(jnp.asarray(X + eps * d)) - total(jnp.asarray(X - eps * d))) / (2 * eps)
        assert float(fd) == pytest.approx(float(np.sum(g * d)), rel=1e-5)


def test_masses_use_the_rest_areas():
    sc = sj.Scene.rectangle(1.0, 1.0, 6, 6).with_gravity()
    X = sphere(sc.sheet.vertices, 0.8)
    curved = sc.with_rest_shape(X)
    area = restshape.triangle_areas(X, sc.sheet.triangles).sum()
    assert abs(area - sc.sheet.area) > 0.03 * sc.sheet.area  # the cap's area is not the template's
    np.testing.assert_allclose(curved.rest_nodal_areas.sum(), area, rtol=1e-12)
    grav = next(s for s in curved.compile().sets if s.name == "gravity")
    f = -Assembler(sc.sheet.n_nodes, [grav]).energy_gradient(X)[1].sum(0)
    np.testing.assert_allclose(f, sc.material.density * area * np.array(sc.material.g), rtol=1e-12)


def test_start_and_fixed_nodes_follow_the_rest_shape():
    sc = sj.Scene.rectangle(1.0, 1.0, 4, 4)
    X = cylinder(sc.sheet.vertices, 0.6)
    curved = sc.with_rest_shape(X).fix([0, 3])
    np.testing.assert_array_equal(curved.initial_state(), X)
    np.testing.assert_array_equal(np.array([p for _, p in curved.fixed]), X[[0, 3]])
    res = curved.compile().solve()
    assert res.status.converged and np.abs(res.x - X).max() < 1e-9
    assert sc.with_rest_shape(X).with_rest_shape(None).rest_shape is None


def test_bad_rest_shapes_are_refused():
    sc = sj.Scene.rectangle(1.0, 1.0, 2, 2)
    X = sc.rest_positions
    with pytest.raises(SceneError, match=r"shape \(9, 3\), got \(9, 2\)"):
        sc.with_rest_shape(X[:, :2])
    bad = np.array(X)
    bad[4] = np.nan
    with pytest.raises(SceneError, match=r"NaN or Inf at nodes \[4\]"):
        sc.with_rest_shape(bad)
    flat = np.array(X)
    flat[:, 1] = 0.0  # every triangle collapses onto the x-axis
    with pytest.raises(SceneError, match="degenerate rest triangles"):
        sc.with_rest_shape(flat)


def test_cuts_carry_the_rest_shape_and_remeshing_is_refused():
    sc = sj.Scene.rectangle(1.0, 1.0, 4, 4)
    X = sphere(sc.sheet.vertices, 1.2)
    curved = sc.with_rest_shape(X)
    cut = curved.cut([5, 6, 7])
    assert cut.sheet.n_nodes > sc.sheet.n_nodes
    origin = np.full(cut.sheet.n_nodes, -1)
    origin[cut.sheet.triangles.ravel()] = sc.sheet.triangles.ravel()
    np.testing.assert_array_equal(cut.rest_positions, X[origin])
    m = cut.compile()
    assert abs(m.energy(cut.rest_positions)) < 1e-20
    with pytest.raises(SceneError, match="remeshes the sheet"):
        curved.cut_polyline([[0.1, 0.55], [0.9, 0.55]], snap=False)


def test_print_template_refuses_rest_shapes_without_a_flat_development(tmp_path):
    sc = sj.Scene.rectangle(1.0, 1.0, 10, 10)
    v = sc.sheet.vertices
    with pytest.raises(SceneError, match="not developable .* angle defect"):
        sj.export_template(sc.with_rest_shape(sphere(v, 1.5)), tmp_path / "t.svg")
    with pytest.raises(SceneError, match="crease pattern: the rest shape is not developable"):
        sj.to_fold(sc.with_rest_shape(sphere(v, 1.5)))
    # developable, but the template is not its flattening (stretched by 10 %)
    with pytest.raises(SceneError, match=r"not its development \(edge"):
        sj.export_template(sc.with_rest_shape(cylinder(1.1 * v, 1.0)), tmp_path / "t.svg")
    # a cylinder wrapped from its template (chords 0.17 % shorter than arcs) prints
    restshape.check_printable(sc.with_rest_shape(cylinder(v, 0.5)))
    files = sj.export_template(sc.with_rest_shape(cylinder(v, 0.5)), tmp_path / "ok.svg")
    assert files[0].exists()
    assert np.abs(restshape.angle_defects(cylinder(v, 0.5), sc.sheet)).max() < 1e-12


def _pinched_hemisphere(h):
    """Radial displacement under an inward load of the pinched hemisphere (R = 1, hole edge
    held, four alternating rim loads; ``benchmarks/bench_curved.py``)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from bench_curved import pinched_hemisphere

    sc, i = pinched_hemisphere(h)
    X = sc.rest_positions
    res = sc.compile().solve(X, check=False, gtol=1e-6)
    assert res.status.converged
    return -(res.x[i] - X[i])[0]


def test_pinched_hemisphere_converges_with_refinement():
    u = [_pinched_hemisphere(h) for h in (0.4, 0.2, 0.1, 0.07)]
    err = [abs(a - u[-1]) for a in u[:-1]]
    assert u[-1] > 0  # the load pushes in
    assert err[0] > 2 * err[1] > 4 * err[2]  # at least first order, from far off
    assert err[2] < 0.03 * u[-1]


def test_self_contact_ignores_what_is_already_close_at_rest():
    """A cylinder wrapped almost shut: its two edges are within d̂ at rest, which is no
    contact (as the two lips of a cut), so the shell rests at its rest shape."""
    sc = sj.Scene.rectangle(2 * np.pi * 0.5 - 0.004, 0.4, 24, 3).with_self_contact(dhat=0.01)
    X = cylinder(sc.sheet.vertices, 0.5)
    curved = sc.with_rest_shape(X).fix([0])
    res = curved.compile().solve(X, check=False)
    assert res.status.converged and np.abs(res.x - X).max() < 1e-9
    # the barrier's stiffness per node is scaled by the rest area (default κ = 100)
    assert curved.compile().contact.k.sum() == pytest.approx(100.0 * curved.rest_nodal_areas.sum())
