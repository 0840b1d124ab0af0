"""The compiled model: one place builds a scene's physics; cached by content, not identity."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import toy_plane_spring

import shelljax as sj
from shelljax import elements
from shelljax.model import MODELS, Model


@pytest.fixture
def with_toy(monkeypatch):
    monkeypatch.setattr(elements, "TERMS", [*elements.TERMS, toy_plane_spring.TERM])
    MODELS.clear()
    yield
    MODELS.clear()


def test_a_new_element_type_is_one_file_plus_one_list_entry(with_toy):
    scene = sj.Scene.rectangle(1.0, 1.0, 4, 4).with_material(kb=0.5).fix(range(10))  # clamped
    far = [20, 21, 22, 23, 24]  # the opposite edge, pulled to the plane z = 0.3
    toy = scene.with_extra(
        "plane_spring", {"nodes": far, "normal": (0, 0, 1), "offset": 0.3, "k": 5.0}
    )
    assert [s.name for s in toy.element_sets()][-1] == "plane_spring"
    assert "plane_spring" not in [s.name for s in scene.element_sets()]  # only where used
    res = sj.solve(toy)
    assert res.converged, res.summary()
    z = res.x[far, 2]
    assert np.all(z > 0.05) and np.all(z < 0.295)  # pulled up, held back by bending
    # balance: the spring force equals the elastic resistance, both from the model
    g = sj.gradient(toy, res.x)
    assert np.abs(g[~toy.fixed_mask]).max() < 1e-7

    # and it is a design parameter like any other: differentiable through equilibrium
    def lift(c):
        return sj.equilibrium(toy, {"plane_offset": c}, x0=res.x)[far, 2].mean()

    c0 = jnp.float64(0.3)
    d = jax.grad(lift)(c0)
    fd = (lift(c0 + 1e-4) - lift(c0 - 1e-4)) / 2e-4
    assert np.isclose(float(d), float(fd), rtol=1e-4)


def test_models_are_cached_by_content_and_rebound_for_new_values():
    MODELS.clear()
    builds, rebinds = MODELS.builds, MODELS.rebinds
    a = sj.Scene.rectangle(nx=4, ny=5).drag(3, (0.5, 0.0, 0.3))
    b = sj.Scene.rectangle(nx=4, ny=5).drag(3, (0.5, 0.0, 0.3))  # equal content, new object
    ma = a.compile()
    assert b.compile() is ma and MODELS.builds == builds + 1
    c = a.drag(3, (0.5, 0.0, 0.4))  # a moved drag target: same structure
    mc = c.compile()
    assert mc is not ma and MODELS.builds == builds + 1 and MODELS.rebinds == rebinds + 1
    assert mc.assembler.indices is ma.assembler.indices  # the pattern is shared
    assert mc.scene is c
    # the rebound model is exactly the model a fresh build would give
    x = a.initial_state() + 0.01
    fresh = Model(c)
    assert np.isclose(mc.energy(x), fresh.energy(x), rtol=1e-13)
    assert np.allclose(mc.gradient(x), fresh.gradient(x), rtol=1e-12, atol=1e-14)


def test_model_with_params_reuses_the_pattern_and_only_rebuilds_what_reads_them():
    scene = sj.Scene.rectangle(nx=4, ny=5).drag(3, (0.5, 0.0, 0.3))
    m = scene.compile()
    m2 = m.with_params({"kb": 0.01})
    assert m2.assembler.indices is m.assembler.indices
    names = {s.name: s for s in m.sets}
    names2 = {s.name: s for s in m2.sets}
    assert names2["membrane"] is names["membrane"]  # does not read kb
    assert names2["hinge"] is not names["hinge"]
    x = scene.initial_state() + np.random.default_rng(0).normal(scale=0.01, size=(30, 3))
    ref = sj.Scene.rectangle(nx=4, ny=5).with_material(kb=0.01).drag(3, (0.5, 0.0, 0.3))
    assert np.isclose(m2.energy(x), Model(ref).energy(x), rtol=1e-13)
    with pytest.raises(KeyError, match="unknown design parameters"):
        m.with_params({"stiffness": 1.0})
    with pytest.raises(ValueError, match="NaN"):
        m.with_params({"kb": np.nan})


def test_the_cache_is_bounded_and_holds_no_scene_by_identity():
    MODELS.clear()
    for k in range(MODELS.maxsize + 4):
        sj.Scene.rectangle(nx=3 + k, ny=3).compile()
    assert len(MODELS) == MODELS.maxsize


def test_a_flipped_handle_is_a_new_model_even_when_its_triangles_are_the_same():
    s = sj.Scene.rectangle(1.0, 1.0, 2, 2).add_pin(
        sj.Handle((0.3, 0.3), size=0.02), sj.Handle((0.7, 0.7), size=0.02)
    )
    x = s.initial_state() + 0.05 * np.random.default_rng(1).normal(size=(9, 3))
    f = s.flip_pin(0, "a")
    assert not np.isclose(sj.energy(s, x), sj.energy(f, x), rtol=1e-9)
    assert np.isclose(sj.energy(f, x), Model(f).energy(x), rtol=1e-13)


def test_scene_values_are_not_written_into():
    scene = sj.Scene.rectangle(nx=4, ny=5).drag(3, (0.5, 0.0, 0.3))
    before = dict(vars(scene))
    sj.solve(scene)
    sj.step(scene, scene.initial_state(), np.zeros((30, 3)), 0.01)
    sj.equilibrium(scene)
    after = {k: v for k, v in vars(scene).items() if k in before}
    assert after.keys() == before.keys()
    # only pure derived data (cached properties of the value) may appear
    assert set(vars(scene)) - set(before) <= {
        "located_pins",
        "rest_positions",
        "rest_nodal_areas",
        "rest_edge_length",
    }


def test_every_entry_point_solves_the_same_model():
    scene = sj.Scene.rectangle(nx=5, ny=6).drag(0, (0.2, 0.1, 0.4)).with_gravity()
    scene = scene.with_material(density=0.01).fix([34, 35])
    res = sj.solve(scene, gtol=1e-10, rtol=0, max_step=0.1)
    assert res.converged, res.summary()
    x_eq = np.asarray(sj.equilibrium(scene, x0=res.x))
    assert np.abs(x_eq - res.x).max() < 1e-8
    # a long implicit-Euler step from the equilibrium stays there
    x1, _, r = sj.step(scene, res.x, np.zeros_like(res.x), 10.0, gtol=1e-10, rtol=0)
    assert r.converged and np.abs(x1 - res.x).max() < 1e-6


def test_a_scene_file_refuses_extras_it_cannot_store(with_toy, tmp_path):
    toy = sj.Scene.rectangle(1.0, 1.0, 2, 2).with_extra(
        "plane_spring", {"nodes": [0], "normal": (0, 0, 1), "offset": 0.0, "k": 1.0}
    )
    with pytest.raises(sj.SceneFileError, match="extras"):
        sj.save(toy, tmp_path / "toy.json")
    assert not (tmp_path / "toy.json").exists()
    assert toy.with_extra("plane_spring", None).extras == ()
