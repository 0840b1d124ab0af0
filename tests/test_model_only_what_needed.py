"""A scene builds, compiles and evaluates only the terms it uses (issue 5, "Model only
what a scene requires"); the cost of each optional term is in benchmarks/bench_speed.py."""

import numpy as np

import shelljax as sj
from shelljax.assembly import compile_count

OPTIONAL = ("pin", "drag", "load", "gravity")


def test_plain_scene_compiles_and_evaluates_only_membrane_and_hinge():
    # a size no other test uses, so its kernels are compiled here (fresh buckets)
    s = sj.Scene.rectangle(0.7, 0.9, nx=5, ny=7)
    asm = s.assembler
    assert [es.name for es in asm.sets] == ["membrane", "hinge"]
    before = {name: compile_count(name) for name in ("membrane", "hinge", *OPTIONAL)}
    x = s.initial_state() + 0.01 * np.random.default_rng(0).normal(size=(s.sheet.n_nodes, 3))
    e, g, H = asm.evaluate(x, "gauss-newton")
    asm.energy(x)
    after = {name: compile_count(name) for name in before}
    assert after["membrane"] > before["membrane"] and after["hinge"] > before["hinge"]
    assert all(after[name] == before[name] for name in OPTIONAL), (before, after)
    # what was evaluated is exactly membrane + hinge
    terms = asm.energy_terms(x)
    assert set(terms) == {"membrane", "hinge"}
    assert np.isclose(e, terms["membrane"] + terms["hinge"], rtol=1e-12)
    assert np.isfinite(H.data).all() and H.shape == (3 * s.sheet.n_nodes,) * 2


def test_each_optional_term_appears_only_when_used_and_changes_the_energy():
    base = sj.Scene.rectangle(0.7, 0.9, nx=3, ny=4)
    x = base.initial_state(0.2)
    e0 = base.assembler.energy(x)
    variants = {
        "pin": base.add_pin(sj.Handle((0.15, 0.2), size=0.05), sj.Handle((0.55, 0.7), size=0.05)),
        "drag": base.drag(0, (0.1, 0.2, 0.3)),
        "load": base.force([1], (0.0, 0.0, -1.0)),
        "gravity": base.with_gravity(True),
    }
    for name, scene in variants.items():
        names = [es.name for es in scene.assembler.sets]
        assert names == ["membrane", "hinge", name], (name, names)
        assert scene.assembler.energy(x) != e0, name
    # switching a term off again removes it
    assert [es.name for es in variants["gravity"].with_gravity(False).assembler.sets] == [
        "membrane",
        "hinge",
    ]


def test_linear_terms_add_no_hessian_entries():
    base = sj.Scene.rectangle(0.7, 0.9, nx=3, ny=4)
    loaded = base.force([1, 2], (0.0, 0.0, -1.0)).with_gravity(True)
    assert base.assembler.nnz == loaded.assembler.nnz
    x = base.initial_state(0.2)
    H0 = base.assembler.hessian(x)
    H1 = loaded.assembler.hessian(x)
    assert abs(H1 - H0).max() == 0.0
