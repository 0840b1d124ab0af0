"""Pin edits (move, rotate, flip, delete) and dragging (temporary, permanent, release)."""

import numpy as np
import pytest

import shelljax as sj
from shelljax.mesh import SurfacePoint


@pytest.fixture
def pinned():
    s = sj.Scene.rectangle(nx=4, ny=6)
    s = s.add_pin(sj.Handle((0.3, 0.4)), sj.Handle((1.8, 0.4)))
    return s.add_pin(sj.Handle((0.3, 2.6)), sj.Handle((1.8, 2.6)))


def test_move_rotate_flip_delete_return_new_scenes(pinned):
    s = pinned
    m = s.move_pin(0, "b", (1.7, 0.5))
    assert m.pins[0].b.center == (1.7, 0.5) and m.pins[0].a == s.pins[0].a
    assert m.pins[1] == s.pins[1] and s.pins[0].b.center == (1.8, 0.4)
    r = s.rotate_pin(1, 0, 0.5).rotate_pin(1, "a", 0.25)
    assert r.pins[1].a.angle == pytest.approx(0.75) and s.pins[1].a.angle == 0.0
    f = s.flip_pin(0, 1)
    assert f.pins[0].b.flip and not s.pins[0].b.flip
    assert not f.flip_pin(0, "b").pins[0].b.flip
    d = s.delete_pin(0)
    assert d.pins == (s.pins[1],) and len(s.pins) == 2
    assert s.delete_pin(-1).pins == (s.pins[0],)


def test_edits_change_the_pin_energy(pinned):
    x = pinned.initial_state()
    e0 = sj.energy(pinned, x)
    # moving a handle, rotating it, or flipping it changes which material points are glued
    for edited in (
        pinned.move_pin(0, "a", (0.35, 0.45)),
        pinned.rotate_pin(0, "a", 0.4),
        pinned.flip_pin(0, "a"),
    ):
        assert sj.energy(edited, x) != pytest.approx(e0, rel=1e-9)
    # deleting both pins leaves membrane + bending only
    bare = pinned.delete_pin(1).delete_pin(0)
    assert not bare.pins and "pin" not in {s.name for s in bare.element_sets()}


@pytest.mark.parametrize(
    "op, match",
    [
        (lambda s: s.move_pin(2, "a", (1.0, 1.0)), "no pin 2"),
        (lambda s: s.move_pin(-3, "a", (1.0, 1.0)), "no pin -3"),
        (lambda s: s.move_pin(0, "c", (1.0, 1.0)), "handle must be 'a', 'b'"),
        (lambda s: s.move_pin(0, 2, (1.0, 1.0)), "handle must be 'a', 'b'"),
        (lambda s: s.move_pin(0, True, (1.0, 1.0)), "handle must be 'a', 'b'"),
        (lambda s: s.move_pin("0", "a", (1.0, 1.0)), "pin index must be an integer"),
        (lambda s: s.move_pin(0, "a", (5.0, 1.0)), r"at \(5, 1\) is off the sheet"),
        (
            lambda s: s.move_pin(0, "a", (0.02, 1.0)),
            r"at \(0.02, 1\) \(size 0.05\) runs off .* at corner \(-0.005, 1.0433\)$",
        ),
        (lambda s: s.move_pin(0, "a", (1.0, np.nan)), "finite"),
        (lambda s: s.rotate_pin(0, "a", np.inf), "finite"),
        (lambda s: s.flip_pin(5, "a"), "no pin 5"),
        (lambda s: s.delete_pin(2), "no pin 2"),
    ],
)
def test_invalid_edits_are_refused_and_leave_the_scene(pinned, op, match):
    before = pinned.pins
    with pytest.raises(sj.SceneError, match=match):
        op(pinned)
    assert pinned.pins == before


def test_handle_straddling_a_slit_is_refused():
    # two pieces side by side, touching along x = 1 but not connected (a full cut)
    left = sj.Sheet.rectangle(1.0, 1.0, 4, 4)
    right = sj.Sheet.rectangle(1.0, 1.0, 4, 4, origin=(1.0, 0.0))
    n = left.n_nodes
    sheet = sj.Sheet(
        np.vstack([left.vertices, right.vertices]),
        np.vstack([left.triangles, right.triangles + n]),
    )
    s = sj.Scene(sheet).add_pin(sj.Handle((0.5, 0.5)), sj.Handle((1.5, 0.5)))  # joins the pieces
    with pytest.raises(sj.SceneError, match="straddles a cut"):
        s.move_pin(0, "a", (0.98, 0.5))
    assert s.move_pin(0, "a", (0.9, 0.5)).pins[0].a.center == (0.9, 0.5)


def _pos(scene, x, point):
    if isinstance(point, SurfacePoint):
        return scene.sheet.point_position(point, x)
    return x[point]


def test_temporary_drag_then_release():
    s = sj.Scene.rectangle(nx=3, ny=4)
    corner = s.sheet.n_nodes - 1
    d1 = s.drag(0, (0.0, 0.0, 0.3)).drag(corner, (2.0, 2.9, 0.3))
    res = sj.solve(d1)
    assert res.converged, res.summary()
    # moving the temporary drag replaces it (the thesis' mouse drag), it does not add one
    d2 = d1.drag(corner, (2.0, 2.9, 0.6))
    assert len(d2.drags) == 2 and d2.drags[-1].target == (2.0, 2.9, 0.6)
    res2 = sj.solve(d2, res.x)
    assert res2.converged
    assert res2.x[corner, 2] > res.x[corner, 2] + 0.1
    r = d2.release(corner)
    assert [d.point for d in r.drags] == [0]
    assert r.release().drags == ()
    assert len(d2.drags) == 2  # releasing made new scenes


def test_permanent_drag_survives_release():
    s = sj.Scene.rectangle(nx=3, ny=4)
    p = s.drag(0, (0.0, 0.0, 0.5), permanent=True).drag(5, (1.0, 1.0, 0.0))
    kept = p.release()
    assert [d.point for d in kept.drags] == [0] and kept.drags[0].permanent
    # a temporary drag of the same node does not replace the permanent one
    assert len(kept.drag(0, (0.0, 0.0, 1.0)).drags) == 2
    assert kept.release(0, permanent=True).drags == ()
    assert kept.release(0).drags == kept.drags


@pytest.mark.parametrize("by", ["node", "surface point", "template point"])
def test_drag_reaches_target(by):
    s = sj.Scene.rectangle(nx=3, ny=4)
    if by == "node":
        point = 7
    elif by == "surface point":
        point = SurfacePoint(5, (0.2, 0.5, 0.3))
    else:
        point = (1.1, 1.3)
    x0 = s.initial_state()
    sp = s.drag(point, (0.0, 0.0, 0.0)).drags[0].point
    target = _pos(s, x0, sp) + (0.3, -0.2, 0.4)
    ds = s.drag(point, target)
    if by == "template point":
        assert isinstance(sp, SurfacePoint)
        np.testing.assert_allclose(s.sheet.point_position(sp), (1.1, 1.3), atol=1e-12)
    res = sj.solve(ds, x0)
    assert res.converged, res.summary()
    # a single drag: the free sheet follows it, so the point reaches the target exactly
    np.testing.assert_allclose(_pos(ds, res.x, sp), target, atol=1e-7)


def test_drag_rejects_bad_points():
    s = sj.Scene.rectangle(nx=3, ny=4)
    with pytest.raises(sj.SceneError, match="unknown triangle"):
        s.drag(SurfacePoint(999, (1.0, 0.0, 0.0)), (0, 0, 0))
    with pytest.raises(sj.SceneError, match="sum"):
        s.drag(SurfacePoint(0, (0.5, 0.0, 0.0)), (0, 0, 0))
    with pytest.raises(sj.SceneError, match="off the sheet"):
        s.drag((5.0, 5.0), (0, 0, 0))
    with pytest.raises(sj.SceneError):
        s.drag(10_000, (0, 0, 0))
    with pytest.raises(sj.SceneError, match="3 finite"):
        s.drag(0, (0, 0))
    assert s.drags == ()


def test_moving_a_handle_across_a_cut_is_refused():
    s = sj.Scene.rectangle(nx=4, ny=6).cut_polyline([(0.0, 1.5), (1.05, 1.5)])
    s = s.add_pin(sj.Handle((0.3, 1.3)), sj.Handle((1.8, 1.3)))
    with pytest.raises(sj.SceneError, match="straddles a cut"):
        s.move_pin(0, "a", (0.5, 1.51))
    assert s.move_pin(0, "a", (0.5, 1.7)).pins[0].a.center == (0.5, 1.7)  # the other side


def _corners(h):
    from shelljax.pins import handle_corners

    return handle_corners(np.asarray(h.center), h.angle, h.size, h.flip)


@pytest.mark.parametrize("turned_over", [False, True])
def test_glue_joins_each_corner_to_its_image_along_the_seam(turned_over):
    # a seam between segments at 90° (a cube's tab under its neighbour face): each pin
    # joins corner k of its first handle to the image of corner k under the map of
    # segment a onto b (turned over: mirrored), so the glued sides meet untwisted
    s = sj.Scene.rectangle(2.0, 2.0, 10, 10)
    a = ((0.3, 0.4), (0.3, 1.4))  # upwards
    b = ((0.6, 1.7), (1.6, 1.7))  # to the right: a turned by -90°
    g = s.glue(a, b, pins=4, size=0.05, turned_over=turned_over)
    assert len(s.pins) == 0 and len(g.pins) == 4
    rot = np.array([[0.0, 1.0], [-1.0, 0.0]])  # -90°: (0, 1) -> (1, 0)
    if turned_over:
        rot = rot @ np.diag([-1.0, 1.0])  # mirrored across a's own direction
    for k, pin in enumerate(g.pins):
        t = (k + 0.5) / 4
        pa = np.array(a[0]) + t * (np.array(a[1]) - a[0])
        pb = np.array(b[0]) + t * (np.array(b[1]) - b[0])
        np.testing.assert_allclose(pin.a.center, pa)
        np.testing.assert_allclose(pin.b.center, pb)
        assert pin.b.flip is turned_over and not pin.a.flip
        np.testing.assert_allclose(_corners(pin.b), pb + (_corners(pin.a) - pa) @ rot.T, atol=1e-12)


def test_glue_of_parallel_segments_is_the_tube_seam():
    # onto a translated copy: handles at one angle, unflipped (the demo tube's pins)
    g = sj.Scene.rectangle().glue(((0.08, 0.1), (0.08, 2.9)), ((2.02, 0.1), (2.02, 2.9)), pins=7)
    assert all(abs(p.a.angle - p.b.angle) < 1e-12 and not p.b.flip for p in g.pins)
    np.testing.assert_allclose([p.b.center[0] - p.a.center[0] for p in g.pins], 1.94)


@pytest.mark.parametrize(
    "a, b, pins, match",
    [
        (((0.3, 0.4), (0.3, 0.4)), ((1.0, 1.0), (1.5, 1.0)), 3, "nonzero length"),
        (((0.3, 0.4), (0.3, np.nan)), ((1.0, 1.0), (1.5, 1.0)), 3, "finite"),
        (((0.3, 0.4), (0.3, 1.0)), ((1.0, 1.0, 0.0), (1.5, 1.0, 0.0)), 3, "two finite"),
        (((0.3, 0.4), (0.3, 1.0)), ((1.0, 1.0), (1.5, 1.0)), 0, "integer >= 1"),
        (((0.3, 0.4), (0.3, 1.0)), ((1.0, 1.0), (1.5, 1.0)), 2.5, "integer >= 1"),
        (((0.01, 0.4), (0.01, 1.0)), ((1.0, 1.0), (1.5, 1.0)), 3, "runs off the sheet"),
    ],
)
def test_glue_refuses_bad_seams_and_leaves_the_scene(a, b, pins, match):
    s = sj.Scene.rectangle(2.0, 2.0, 10, 10)
    with pytest.raises(sj.SceneError, match=match):
        s.glue(a, b, pins=pins)
    assert s.pins == ()


def test_glued_seams_group_the_pins_that_glue_the_same_two_layers():
    from shelljax.demos import tube
    from shelljax.designs import cube_net
    from shelljax.pins import Handle, Pin, glued_seams

    s, _ = tube()
    label, rev = glued_seams(s.sheet, s.pins)
    assert set(label) == {0} and not rev.any()  # one tab, 15 pins along it
    # a pin given the other way round (b on the tab's first side) is the same seam, reversed
    p = s.pins[7]
    swapped = s.pins[:7] + (Pin(p.b, p.a),) + s.pins[8:]
    label, rev = glued_seams(s.sheet, swapped)
    assert set(label) == {0} and list(np.flatnonzero(rev)) == [7]
    # the thesis' tube, glued at three points 1.0 apart: one tab, one seam; pins with
    # another glue map (here the tab glued 0.1 further round) are another seam
    three = sj.Scene.rectangle(nx=14, ny=20)
    for y, x in ((0.5, 2.02), (1.5, 2.02), (2.5, 2.02), (0.2, 1.92), (0.4, 1.92)):
        three = three.add_pin(Handle((0.08, y)), Handle((x, y)))
    assert list(glued_seams(three.sheet, three.pins)[0]) == [0, 0, 0, 3, 3]
    # a cube's seven tabs, three pins each: pins of two tabs that meet at a corner have
    # overlapping regions but glue different faces (their glue maps differ): 7 seams
    cube = cube_net()
    label, rev = glued_seams(cube.sheet, cube.pins)
    assert len(set(label)) == 7 and not rev.any()
    assert all(np.sum(label == g) == 3 for g in set(label))


def test_glued_pairs_name_the_pin_and_its_a_layer_beyond_the_handles_regions():
    from shelljax.pins import glued_pairs, glued_regions

    s = sj.Scene.rectangle(width=2.0, height=0.5, nx=16, ny=4)
    s = s.add_pin(sj.Handle((0.6, 0.25), 0.0, 0.05), sj.Handle((1.4, 0.25), 0.0, 0.05))
    tc = s.sheet.vertices[s.sheet.triangles].mean(1)

    def near(p):
        return int(np.argmin(np.linalg.norm(tc - np.asarray(p), axis=1)))

    ((na, nb),) = glued_regions(s.sheet, s.pins)
    at_a, at_b = near((0.6, 0.25)), near((1.4, 0.25))
    beyond_a, beyond_b = near((0.2, 0.25)), near((1.0, 0.25))  # the glue map's images
    assert na[at_a] and nb[at_b] and not na[beyond_a] and not nb[beyond_b]
    pairs = [(at_a, at_b), (at_b, at_a), (beyond_b, beyond_a), (beyond_a, near((1.8, 0.25)))]
    out = glued_pairs(s.sheet, s.pins, pairs)
    assert out.tolist() == [
        [0, at_a, at_b],
        [0, at_a, at_b],  # (given the other way round: still a first)
        [0, beyond_a, beyond_b],  # beyond the regions, counterparts under the glue map
        [-1, beyond_a, near((1.8, 0.25))],  # 0.8 off its counterpart: no pin glues them
    ]
    assert (glued_pairs(s.sheet, (), pairs)[:, 0] == -1).all()
    assert glued_pairs(s.sheet, s.pins, np.zeros((0, 2), int)).shape == (0, 3)
