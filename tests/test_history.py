"""Undo/redo over sequences of scenes."""

import pytest

import shelljax as sj


def test_undo_redo_over_scene_edits():
    s0 = sj.Scene.rectangle(nx=4, ny=6)
    h = sj.History(s0)
    assert h.current is s0 and not h.can_undo and not h.can_redo
    s1 = h.push(s0.add_pin(sj.Handle((0.3, 0.4)), sj.Handle((1.8, 0.4))))
    s2 = h.push(s1.move_pin(0, "a", (0.4, 0.5)))
    s3 = h.push(s2.drag(3, (0.0, 0.0, 1.0)))
    assert h.current is s3 and len(h) == 4
    assert h.undo() is s2 and h.undo() is s1
    assert h.current.pins[0].a.center == (0.3, 0.4)
    assert h.redo() is s2 and h.can_redo
    # a new edit after undo discards the redo branch
    s4 = h.push(s2.delete_pin(0))
    assert not h.can_redo and len(h) == 4 and h.current is s4
    assert h.undo() is s2 and h.undo() is s1 and h.undo() is s0
    with pytest.raises(IndexError, match="nothing to undo"):
        h.undo()
    assert h.current is s0  # a refused undo changes nothing
    for expected in (s1, s2, s4):
        assert h.redo() is expected
    with pytest.raises(IndexError, match="nothing to redo"):
        h.redo()


def test_limit_drops_oldest():
    h = sj.History(0, limit=2)
    for i in range(1, 6):
        h.push(i)
    assert len(h) == 3 and h.current == 5
    assert h.undo() == 4 and h.undo() == 3 and not h.can_undo
    with pytest.raises(ValueError):
        sj.History(0, limit=-1)


def test_any_values():
    h = sj.History("a")
    h.push("b")
    assert h.undo() == "a" and h.position == 0 and h.redo() == "b" and h.position == 1
