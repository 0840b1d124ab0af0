"""Fold lines along any polyline (shelljax.freecut.fold_line): the sheet is remeshed so
the crease follows the line, and the folded sheet reaches the crease's angle."""

import numpy as np
import pytest

import shelljax as sj
from shelljax.elements.hinge import hinge_of_edges
from shelljax.fold import edge_fold_angles

SQUARE = [(0, 0), (1, 0), (1, 1), (0, 1)]


def test_a_fold_line_creases_the_edges_along_it_and_folds_to_its_angle():
    s = sj.Scene(sj.Sheet.from_outline(SQUARE, edge_length=0.2))
    a, b = np.array([0.0, 0.3]), np.array([1.0, 0.7])
    f = s.fold_line([tuple(a), tuple(b)], rest_angle=-1.0)
    assert f.creases and s.creases == ()  # the old scene is unchanged
    v = f.sheet.vertices
    for c in f.creases:  # every creased edge lies on the drawn line
        p, q = v[list(c.edge)]
        for r in (p, q):
            d, w = b - a, r - a
            assert abs(d[0] * w[1] - d[1] * w[0]) / np.linalg.norm(d) < 1e-9
    assert np.all(hinge_of_edges(f.sheet, [c.edge for c in f.creases]) >= 0)
    flat = np.column_stack([v, np.zeros(len(v))])
    assert sj.energy(f, flat) > 0  # flat is no longer its rest state
    r = sj.solve(f.fix([int(np.argmin(np.linalg.norm(v - [0.5, 0.0], axis=1)))]), max_step=0.1)
    assert r.converged, r.summary()
    ang = edge_fold_angles(f, r.x)
    e = f.sheet.edges
    key = {tuple(map(int, q)): i for i, q in enumerate(e)}
    reached = np.array([ang[key[c.edge]] for c in f.creases])
    np.testing.assert_allclose(np.abs(reached), 1.0, atol=1e-3)


def test_fold_line_refusals_leave_the_scene_unchanged():
    s = sj.Scene(sj.Sheet.from_outline(SQUARE, edge_length=0.2))
    with pytest.raises(sj.SceneError, match="fold line refused"):
        s.fold_line([(3.0, 3.0), (4.0, 4.0)])  # misses the sheet
    with pytest.raises(sj.SceneError, match="crease rest angle"):
        s.fold_line([(0.0, 0.5), (1.0, 0.5)], rest_angle=float("nan"))
    assert s.creases == ()
