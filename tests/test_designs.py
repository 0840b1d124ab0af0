"""The thesis' designs: packaged files in sync with their builders, valid, and solvable."""

import json
from importlib import resources

import numpy as np
import pytest
from conftest import counted_crossings

import shelljax as sj
from shelljax import designs
from shelljax.cli import main
from shelljax.demos import DEMOS
from shelljax.io import to_dict

# pieces of paper each design is cut into (the design plus its offcuts)
PIECES = {"crown": 2, "animal_head": 1, "boat": 4}


@pytest.mark.parametrize("name", sorted(designs.BUILDERS))
def test_packaged_file_matches_builder(name):
    scene, opts = designs.BUILDERS[name]()
    text = resources.files("shelljax.designs").joinpath(f"{name}.json").read_text()
    # numbers to 1e-12 and surface points by where they are: round-off differs between
    # machines, and a point on an edge may be located in either triangle beside it
    sheet = scene.sheet
    assert _same(json.loads(text), to_dict(scene, solve=opts), sheet), (
        f"{name}.json is stale: run `python -m shelljax.designs`"
    )


def _same(a, b, sheet) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        if a.keys() == b.keys() == {"triangle", "weights"}:
            a, b = ([_where(p, sheet)] for p in (a, b))
        else:
            return a.keys() == b.keys() and all(_same(a[k], b[k], sheet) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(p, q, sheet) for p, q in zip(a, b, strict=True))
    if isinstance(a, float) or isinstance(b, float):
        return isinstance(a, int | float) and isinstance(b, int | float) and abs(a - b) <= 1e-12
    return a == b


def _where(point: dict, sheet) -> list[float]:
    corners = sheet.vertices[sheet.triangles[point["triangle"]]]
    return [float(v) for v in np.asarray(point["weights"]) @ corners]


@pytest.mark.parametrize("name", sorted(designs.BUILDERS))
def test_design_is_one_a4_sheet_with_cuts_pins_and_drags(name):
    scene, opts = designs.design(name)
    assert scene.template["kind"] == "rectangle"
    assert (scene.template["width"], scene.template["height"]) == (2.1, 3.0)
    assert scene.sheet.area == pytest.approx(2.1 * 3.0)  # cuts never remove paper
    assert scene.sheet.n_components == PIECES[name]
    assert len(scene.cuts) >= 1 and len(scene.pins) >= 2
    assert not scene.loads and not scene.creases and not scene.gravity
    assert opts["max_step"] > 0
    x = scene.initial_state()
    assert np.isfinite(sj.energy(scene, x))


@pytest.mark.parametrize("name", sorted(designs.BUILDERS))
def test_packaged_design_solves_from_flat_to_an_intersection_free_stable_shape(name):
    scene, opts = designs.design(name)
    res = sj.solve(scene, **opts)
    assert res.converged, res.summary()
    assert counted_crossings(scene, res.x) == 0 and res.stable, res.summary()
    if scene.ground is not None:  # nothing passes through the table it stands on
        assert res.x[~scene.fixed_mask, 2].min() > scene.ground.height
    # every seam's layers in one order (the crown since 2026-12-25, the boat and the
    # head since 2026-12-25 (fourth)): nothing crosses, glued seams included
    assert res.intersection_free and not res.seams_cross, res.summary()


def test_designs_weigh_what_paper_weighs():
    """Gravity, once turned on (the editor's toggle), weighs the sheet as 80 g/m² paper."""
    for name in designs.BUILDERS:
        assert designs.design(name)[0].material.density == designs.PAPER_DENSITY
    assert designs.design("boat")[0].ground is not None  # the boat stands on a table


def test_demos_are_registered():
    assert {"crown", "animal", "boat", "boat_gravity", "tube"} <= set(DEMOS)


def test_a_few_newton_steps_of_the_crown_and_head_decrease_the_energy():
    for name in ("crown", "animal_head"):  # the boat has its full solve below
        scene, opts = designs.design(name)
        x0 = scene.initial_state()
        res = sj.solve(scene, close=False, **{**opts, "max_iter": 3})
        assert np.all(np.isfinite(res.x)) and res.iterations == 3
        assert res.energy < sj.energy(scene, x0), name


def test_boat_mast_stands_without_gravity_and_falls_with_it():
    """The thesis' real boat: its paper mast fell over under the sail's weight.

    The full fall takes ~400 Newton steps (``shelljax demo boat_gravity``); here 40
    steps from the weightless equilibrium must already bring the mast tip down.
    """
    scene, opts = designs.design("boat")
    up = sj.solve(scene, **opts)
    assert up.converged, up.summary()
    heavy = scene.with_gravity()
    g = sj.gradient(heavy, up.x)
    g[heavy.fixed_mask] = 0.0
    assert np.abs(g).max() > 1e3 * up.grad_norm  # upright is no equilibrium with weight
    down = sj.solve(heavy, up.x, **{**opts, "max_iter": 40})
    assert np.all(np.isfinite(down.x)) and down.energy < sj.energy(heavy, up.x)

    def tip_tilt(s, x):
        foot, tip = (s.sheet.locate(np.array([p]))[0] for p in designs.BOAT_MAST)
        d = s.sheet.point_position(tip, x) - s.sheet.point_position(foot, x)
        return s.sheet.point_position(tip, x)[2], np.degrees(np.arctan2(np.hypot(*d[:2]), d[2]))

    h_up, tilt_up = tip_tilt(scene, up.x)
    h_down, tilt_down = tip_tilt(heavy, down.x)
    assert h_up > 1.3 and tilt_up < 35  # stands (the hull walls lean a little)
    assert h_down < h_up - 0.05 and tilt_down > tilt_up + 2
    assert down.x[~heavy.fixed_mask, 2].min() > 0.0  # falling onto the table, not through it
    assert "mast tip height" in designs.mast_report(scene, up.x)


def test_run_simulates_a_scene_file_and_demo_writes_its_scene(tmp_path, monkeypatch):
    s = sj.Scene.rectangle(nx=3, ny=4).drag(0, (0.0, 0.0, 0.3)).drag(19, (2.0, 2.9, 0.3))
    f = sj.save(s, tmp_path / "tiny.json", solve={"max_step": 0.5})
    out = tmp_path / "run"
    assert main(["run", str(f), "--out", str(out)]) == 0
    for ext in ("obj", "vtu", "png"):
        assert (out / f"tiny.{ext}").stat().st_size > 0
    assert (out / "tiny_template.obj").exists()
    # demo NAME also writes NAME.json, which `run` accepts
    monkeypatch.setitem(DEMOS, "tiny", lambda: (s, {"max_step": 0.5, "x0": s.initial_state()}))
    monkeypatch.setattr("sys.argv", ["shelljax"])
    assert main(["demo", "tiny", "--out", str(tmp_path / "demo")]) == 0
    back, opts = sj.io.load_with_options(tmp_path / "demo" / "tiny.json")
    assert opts == {"max_step": 0.5}  # x0 is not a file option
    assert sj.energy(back, s.initial_state()) == sj.energy(s, s.initial_state())
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "shelljax-scene", "version": 7}')
    assert main(["run", str(bad), "--out", str(out)]) == 2


def test_gravity_option_refuses_a_design_nothing_holds(capsys):
    from shelljax.demos import with_gravity

    with pytest.raises(ValueError, match="nothing holding it"):
        with_gravity("tube")
    assert main(["demo", "tube", "--gravity", "--out", "unused"]) == 2
    assert "fall forever" in capsys.readouterr().err


def test_gravity_option_starts_from_the_weightless_equilibrium(monkeypatch):
    from shelljax import demos

    calls = []
    real = sj.solve

    def few(scene, x0=None, **opts):  # the crown's weightless solve, shortened
        calls.append(scene.gravity)
        return real(scene, x0, **{**opts, "max_iter": 5})

    monkeypatch.setattr(sj.newton, "solve", few)
    scene, opts, line = demos.with_gravity("crown", density=0.5)
    assert calls == [False] and scene.gravity and scene.material.density == 0.5
    assert opts["x0"].shape == (scene.sheet.n_nodes, 3) and opts["max_iter"] >= 800
    assert line.startswith("without gravity:")


def test_demos_simulate_with_self_contact_unless_told_not_to(tmp_path, monkeypatch, capsys):
    s = sj.Scene.rectangle(nx=3, ny=4).drag(0, (0.0, 0.0, 0.3)).drag(19, (2.0, 2.9, 0.3))
    monkeypatch.setitem(DEMOS, "tiny", lambda: (s, {"max_step": 0.5}))
    assert main(["demo", "tiny", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "tiny.obj").stat().st_size > 0
    out = capsys.readouterr().out
    assert "(contact-free)" in out and "intersection-free" in out  # phase 0 of 2
    assert sj.load(tmp_path / "tiny.json").self_contact == s.self_contact
    assert main(["demo", "tiny", "--no-contact", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "(contact-free)" not in out and "intersection-free" in out  # one phase
    assert sj.load(tmp_path / "tiny_contact_free.json").self_contact is None
    # the old flag still runs (the default)
    assert main(["demo", "tiny", "--contact", "--out", str(tmp_path)]) == 0
