"""Editing must not recompile: pin moves and cuts reuse the padded, jitted kernels.

Arrays are padded to capacity buckets (:func:`shelljax.assembly.capacity`, <= 12.5 %
slack), so an edit recompiles only when a count crosses a bucket boundary; then the
kernels of the element sets whose arrays (or the nodes) changed bucket are traced once
more (counted per set). A new term (a first drag or pin) traces its own kernels only.
"""

import numpy as np

import shelljax as sj


def test_pin_moves_and_cuts_reuse_compiled_kernels():
    s = sj.Scene.rectangle(nx=20, ny=30)  # the A4 sheet, 1,200 triangles
    s = s.add_pin(sj.Handle((0.3, 0.5)), sj.Handle((1.8, 0.5)))
    s = s.add_pin(sj.Handle((0.3, 2.5)), sj.Handle((1.8, 2.5)))
    s.assembler.evaluate(s.initial_state())
    n_sets = len(s.assembler.sets)
    energies, recompiled = [], []
    for k in range(20):
        before = sj.compile_count()
        s = s.move_pin(k % 2, "b", (1.8 - 0.02 * k, 0.5 + 2.0 * (k % 2) + 0.01 * k))
        e, g, H = s.assembler.evaluate(s.initial_state())
        energies.append(e)
        assert H.shape == (3 * s.sheet.n_nodes,) * 2
        if sj.compile_count() > before:
            recompiled.append(f"pin move {k}")
    assert len(set(energies)) == 20  # every move really changed the scene
    assert recompiled == []  # pin moves never change an array shape
    n0 = s.sheet.n_nodes
    for k in range(5):  # slits from the left edge: each copies nodes and removes hinges
        before = sj.compile_count()
        y = 0.9 + 0.3 * k
        s = s.cut_polyline([(0.0, y), (0.6, y)])
        e, g, H = s.assembler.evaluate(s.initial_state())
        assert np.isfinite(e) and H.shape == (3 * s.sheet.n_nodes,) * 2
        extra = sj.compile_count() - before
        assert extra <= n_sets  # at most one trace per element kernel
        if extra:
            recompiled.append(f"cut {k}")
    assert s.sheet.n_nodes > n0 and len(s.cuts) == 5
    # 25 edits: at most one bucket crossing (measured while one kernel held every set:
    # the 5th cut grew the Hessian's non-zeros past a bucket boundary and retraced the 3
    # kernels; the element sets' kernels no longer depend on that count)
    assert len(recompiled) <= 1, recompiled


def test_a_new_term_traces_its_own_kernels_only():
    """A first drag, then a first pin, on a sheet whose kernels are compiled: the
    membrane's and the hinge's are not traced again (one kernel over all of a scene's
    sets retraced all of them for every new combination: 11 s for a first drag on the
    demo tube with a cold compilation cache, 1.6 s now)."""
    s = sj.Scene.rectangle(nx=13, ny=17)  # a size no other test compiles
    x = s.initial_state()
    for mode in ("exact", "gauss-newton"):
        s.assembler.evaluate(x, mode)
    s.assembler.energy_gradient(x)
    base = {name: sj.compile_count(name) for name in ("membrane", "hinge")}
    edits = [
        ("drag", lambda t: t.drag(5, (0.1, 0.2, 0.3))),
        ("pin", lambda t: t.add_pin(sj.Handle((0.2, 0.3)), sj.Handle((0.9, 1.2)))),
    ]
    for name, edit in edits:
        s = edit(s)
        before = sj.compile_count(name)
        for mode in ("exact", "gauss-newton"):
            e, g, H = s.assembler.evaluate(x, mode)
            assert np.isfinite(e) and np.isfinite(H.data).all()
        s.assembler.energy_gradient(x)
        assert sj.compile_count(name) > before  # the new term's kernels were traced ...
        assert {n: sj.compile_count(n) for n in base} == base  # ... and only they
