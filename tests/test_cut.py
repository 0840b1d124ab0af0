"""Cutting (thesis 3.3): every case of figures 4-5, random cuts, polylines, scenes, pins.

The oracle for the node count is the thesis' own case rule, written independently of
the fan-region rule the implementation uses; components are predicted from the dual
graph without the cut edges, boundary loops from the Euler characteristic.
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

import shelljax as sj
from shelljax.cut import cut_sheet, remap_edge, replay_cuts, snap_polyline, transfer_state
from shelljax.elements.hinge import hinge_of_edges
from shelljax.elements.spring import drag_stencil
from shelljax.mesh import MeshError, Sheet
from shelljax.newton import STATUS


def grid(nx=4, ny=4, pattern="regular"):
    """A (nx x ny)-cell sheet with unit cells; node (i, j) sits at (i, j)."""
    return Sheet.rectangle(float(nx), float(ny), nx, ny, pattern)


def N(i, j, nx=4):
    return j * (nx + 1) + i


# ---------------------------------------------------------------------------- oracles
def edge_set(sheet):
    return {(int(a), int(b)) for a, b in sheet.edges}


def boundary_edge_set(sheet):
    return {tuple(sorted(map(int, e))) for e in sheet.boundary_half_edges}


def thesis_copies(sheet, path):
    """Copies per path node by the thesis' rule (section 3.3), as a dict node -> count."""
    closed = path[0] == path[-1]
    body = path[:-1] if closed else path
    bnd = sheet.boundary_nodes
    bedges = boundary_edge_set(sheet)
    edges = edge_set(sheet)
    out = {}
    for k, v in enumerate(body):
        prev = body[k - 1] if (k > 0 or closed) else None
        nxt = body[(k + 1) % len(body)] if (k + 1 < len(body) or closed) else None
        nbrs = [u for u in (prev, nxt) if u is not None and tuple(sorted((u, v))) in edges]
        if not bnd[v]:
            endpoint = not closed and k in (0, len(body) - 1)
            out[v] = 0 if endpoint else 1
        else:  # a copy per path neighbour not one step away along the boundary
            out[v] = sum(tuple(sorted((u, v))) not in bedges for u in nbrs)
    return out


def cut_edge_ids(sheet, path):
    et = sheet.edge_triangles
    lookup = {(int(a), int(b)): i for i, (a, b) in enumerate(sheet.edges)}
    ids = set()
    for a, b in zip(path[:-1], path[1:], strict=True):
        e = lookup.get(tuple(sorted((int(a), int(b)))))
        if e is not None and et[e, 1] >= 0:
            ids.add(e)
    return sorted(ids)


def predicted_components(sheet, cut_ids):
    et = sheet.edge_triangles
    keep = np.ones(len(et), bool)
    keep[cut_ids] = False
    inner = et[(et[:, 1] >= 0) & keep]
    m = sheet.n_triangles
    g = coo_matrix((np.ones(len(inner)), (inner[:, 0], inner[:, 1])), shape=(m, m))
    return connected_components(g, directed=False)[0]


def pieces(sheet):
    """Each connected piece as its own Sheet (re-validated: manifold on its own)."""
    lab = sheet.components()
    out = []
    for c in range(lab.max() + 1):
        t = sheet.triangles[lab == c]
        used, inv = np.unique(t, return_inverse=True)
        out.append(Sheet(sheet.vertices[used], inv.reshape(t.shape)))
    return out


def check_cut(sheet, path):
    """Cut and assert every invariant; returns (new sheet, info)."""
    path = [int(v) for v in path]
    new, info = cut_sheet(sheet, path)
    expected = thesis_copies(sheet, path)
    cut_ids = cut_edge_ids(sheet, path)
    assert info.n_copies == sum(expected.values())
    assert sorted(info.copies.tolist()) == sorted(v for v, k in expected.items() for _ in range(k))
    assert new.n_nodes == sheet.n_nodes + info.n_copies
    assert len(new.edges) == len(sheet.edges) + len(cut_ids)
    # originals keep their ids, copies sit at their original's rest position, and every
    # triangle keeps its corners up to renaming a node to one of its copies
    np.testing.assert_array_equal(new.vertices, sheet.vertices[info.origin])
    np.testing.assert_array_equal(info.origin[new.triangles], sheet.triangles)
    assert new.area == pytest.approx(sheet.area, rel=1e-14)
    assert np.bincount(new._half_edge_to_edge).max() <= 2
    # no hinge (shared edge) joins the two triangles of a cut edge
    opened = {tuple(sorted(map(int, sheet.edge_triangles[e]))) for e in cut_ids}
    joined = {tuple(sorted(map(int, p))) for p in new.edge_triangles if p[1] >= 0}
    assert not (opened & joined)
    c = predicted_components(sheet, cut_ids)
    assert new.n_components == c
    chi = new.n_nodes - len(new.edges) + new.n_triangles
    assert len(new.boundary_loops) == 2 * c - chi
    assert sum(p.area for p in pieces(new)) == pytest.approx(sheet.area, rel=1e-14)
    return new, info


# ---------------------------------------------------------------------------- figures 4-5
def test_interior_path_copies_middle_node_only():
    s = grid()
    new, info = check_cut(s, [N(1, 2), N(2, 2), N(3, 2)])
    assert info.copies.tolist() == [N(2, 2)]  # interior endpoints: no copy
    assert new.n_components == 1 and len(new.boundary_loops) == 2  # a slit: a new hole
    # the endpoint's adjacency list now opens at the slit: it starts and ends with the
    # middle node and its copy (reconnected "copies to copies")
    adj = new.adjacency(N(1, 2))
    assert {adj[0], adj[-1]} == {N(2, 2), s.n_nodes}
    assert new.boundary_nodes[[N(1, 2), N(3, 2), N(2, 2), s.n_nodes]].all()


def test_interior_endpoint_keeps_a_single_closed_region():
    s = grid()
    new, info = check_cut(s, [N(2, 2), N(2, 3), N(3, 3)])
    assert N(2, 2) not in info.copies and N(3, 3) not in info.copies
    assert info.copies.tolist() == [N(2, 3)]
    assert len(new.adjacency(N(2, 2))) == len(s.adjacency(N(2, 2))) + 1  # opened, one node more


def test_endpoint_on_the_boundary_gets_one_copy():
    s = grid()
    new, info = check_cut(s, [N(0, 2), N(1, 2), N(2, 2)])
    assert info.copies.tolist() == [N(0, 2), N(1, 2)]
    assert new.n_components == 1 and len(new.boundary_loops) == 1  # a notch in the border


def test_path_touching_the_boundary_in_its_middle_gets_two_copies():
    s = grid()
    path = [N(2, 2), N(1, 2), N(0, 2), N(1, 3), N(2, 3)]
    new, info = check_cut(s, path)
    assert info.copies.tolist().count(N(0, 2)) == 2
    assert sorted(info.copies.tolist()) == sorted([N(1, 2), N(0, 2), N(0, 2), N(1, 3)])
    assert new.n_components == 1


def test_consecutive_boundary_nodes_not_adjacent_along_it():
    # figure 5: the diagonal (3,0)-(4,1) joins two boundary nodes through the interior
    s = grid()
    new, info = check_cut(s, [N(3, 0), N(4, 1)])
    assert sorted(info.copies.tolist()) == [N(3, 0), N(4, 1)]
    assert new.n_components == 2
    assert sorted(p.n_triangles for p in pieces(new)) == [1, 31]  # the corner fell off
    # a boundary step along the way is not cut again and gives no copy
    again, info2 = check_cut(s, [N(2, 0), N(3, 0), N(4, 1)])
    np.testing.assert_array_equal(again.triangles, new.triangles)
    assert sorted(info2.copies.tolist()) == [N(3, 0), N(4, 1)]
    # a one-cell strip: every node is on the boundary, a rung cuts it in two
    strip = Sheet.rectangle(1.0, 3.0, 1, 3)
    two, _ = check_cut(strip, [2, 3])
    assert two.n_components == 2


def test_boundary_to_boundary_splits_the_sheet():
    s = grid()
    new, info = check_cut(s, [N(i, 2) for i in range(5)])
    assert info.n_copies == 5
    assert new.n_components == 2 and len(new.boundary_loops) == 2
    areas = sorted(p.area for p in pieces(new))
    assert areas == pytest.approx([8.0, 8.0])


def test_closed_loop_cuts_a_piece_out():
    s = grid()
    ring = [N(1, 1), N(2, 1), N(3, 1), N(3, 2), N(3, 3), N(2, 3), N(1, 3), N(1, 2), N(1, 1)]
    new, info = check_cut(s, ring)
    assert info.n_copies == 8
    assert new.n_components == 2 and len(new.boundary_loops) == 3
    assert sorted(p.area for p in pieces(new)) == pytest.approx([4.0, 12.0])


def test_cut_through_and_along_an_existing_cut():
    s = grid()
    halves, info = check_cut(s, [N(2, j) for j in range(5)])
    # crossing the first cut at (2, 2): step from the node to its copy there
    here = N(2, 2)
    there = s.n_nodes + int(np.where(info.copies == here)[0][0])
    left = [N(0, 2), N(1, 2)]
    right = [N(3, 2), N(4, 2)]
    # which of the two coincident nodes lies on which side
    x_of = lambda v: halves.vertices[list(halves.adjacency(v))][:, 0].mean()  # noqa: E731
    a, b = (here, there) if x_of(here) < x_of(there) else (there, here)
    quarters, info2 = check_cut(halves, left + [a, b] + right)
    assert quarters.n_components == 4
    assert sorted(p.area for p in pieces(quarters)) == pytest.approx([4.0] * 4)
    # along the existing cut: boundary edges only, nothing happens
    same, info3 = cut_sheet(quarters, [N(2, 0), N(2, 1)])
    assert same is quarters and info3.n_copies == 0


def test_slit_from_the_middle_of_an_existing_slit():
    s = grid()
    slit, _ = check_cut(s, [N(1, 2), N(2, 2), N(3, 2)])
    # (2, 2) is now a boundary node; a cut from it to the border: T-junction
    for start in (N(2, 2), s.n_nodes):
        if N(2, 3) in slit.adjacency(start):
            t, info = check_cut(slit, [start, N(2, 3), N(2, 4)])
            # the slit's hole opens into the border; the sheet stays in one piece
            assert t.n_components == 1 and len(t.boundary_loops) == 1
            assert info.copies.tolist() == [start, N(2, 3), N(2, 4)]  # start: boundary now
            break
    else:
        pytest.fail("neither copy of (2, 2) borders the upper side")


# ---------------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    "path, message",
    [
        ([N(1, 1)], "at least two"),
        ([], "at least two"),
        ([N(1, 1), 999], "unknown node"),
        ([N(1, 1), N(3, 1)], "share no edge"),
        ([N(1, 1), N(2, 1), N(2, 2), N(2, 1)], "repeats nodes"),
        ([N(1, 1), N(2, 1), N(1, 1)], "at least three distinct"),
        ([1.0, 2.0], "integers"),
        ([True, False], "integers"),
        ([N(1, 1), N(2, 1)], "opens nothing"),
    ],
)
def test_invalid_paths_are_refused_with_a_clear_message(path, message):
    with pytest.raises(MeshError, match=message):
        cut_sheet(grid(), path)


def test_scene_unchanged_after_a_refused_cut():
    scene = sj.Scene.rectangle(4.0, 4.0, 4, 4).fix([0])
    before = scene.sheet
    with pytest.raises(sj.SceneError, match="share no edge"):
        scene.cut([N(1, 1), N(3, 3)])
    assert scene.sheet is before and scene.cuts == () and scene.fixed[0][0] == 0


# ---------------------------------------------------------------------------- random cuts
@st.composite
def walks(draw, sheet):
    """A random edge path without repeats; sometimes closed into a loop.

    Steps may also jump between coincident copies, i.e. cross an earlier cut.
    """
    nb = {v: [] for v in range(sheet.n_nodes)}
    pairs = cKDTree(sheet.vertices).query_pairs(1e-9, output_type="ndarray")
    for a, b in np.concatenate([sheet.edges, pairs.reshape(-1, 2)]).tolist():
        nb[a].append(b)
        nb[b].append(a)
    path = [draw(st.integers(0, sheet.n_nodes - 1))]
    for _ in range(draw(st.integers(1, 9))):
        free = [u for u in nb[path[-1]] if u not in path]
        if not free:
            break
        path.append(free[draw(st.integers(0, len(free) - 1))])
    if len(path) >= 3 and path[0] in nb[path[-1]] and draw(st.booleans()):  # close the loop
        path.append(path[0])
    return path


def single_closed_edge(sheet, path):
    """The one case the thesis' rule cannot open: one interior edge, both ends interior."""
    return len(path) == 2 and not sheet.boundary_nodes[path].any()


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    pattern=st.sampled_from(["regular", "alternating", "equilateral"]),
    nx=st.integers(1, 4),
    ny=st.integers(1, 4),
    n_cuts=st.integers(1, 3),
    data=st.data(),
)
def test_random_cuts_keep_every_invariant(pattern, nx, ny, n_cuts, data):
    sheet = Sheet.rectangle(1.0, 1.3, nx, ny, pattern)
    history = []
    for _ in range(n_cuts):
        path = data.draw(walks(sheet))
        if single_closed_edge(sheet, path):
            with pytest.raises(MeshError, match="opens nothing"):
                cut_sheet(sheet, path)
            continue
        sheet, _ = check_cut(sheet, path)
        history.append(path)
    # the history replays to the same sheet (what scene files rely on)
    again = replay_cuts(Sheet.rectangle(1.0, 1.3, nx, ny, pattern), history)
    np.testing.assert_array_equal(again.triangles, sheet.triangles)


@settings(max_examples=3, deadline=None)
@given(pattern=st.sampled_from(["regular", "alternating"]), data=st.data())
def test_random_cut_scenes_assemble_and_solve(pattern, data):
    scene = sj.Scene.rectangle(1.0, 1.0, 3, 3, pattern)
    for _ in range(2):
        path = data.draw(walks(scene.sheet))
        if single_closed_edge(scene.sheet, path):
            continue
        scene = scene.cut(path)
    x = scene.initial_state(0.2)
    e = sj.energy(scene, x)
    g = sj.gradient(scene, x)
    H = sj.hessian(scene, x)
    assert np.isfinite(e) and np.all(np.isfinite(g)) and g.shape == (scene.sheet.n_nodes, 3)
    assert H.shape == (3 * scene.sheet.n_nodes,) * 2 and np.all(np.isfinite(H.data))
    # the thesis' model: Newton's steps lower its energy
    free = scene.without_self_contact()
    e = sj.energy(free, x)
    res = sj.solve(free, x, max_iter=4)
    assert np.all(np.isfinite(res.x))
    assert sj.energy(free, res.x) <= e + 1e-12
    # with self-contact (the default): finite, a documented status. (Its energy may rise:
    # the random start can pass through itself at the cut, and a cut's lip released
    # over the other adds its barrier, at most κA·d̂²·6.9: docs/contact.md)
    rc = sj.solve(scene, x, max_iter=4)
    assert np.all(np.isfinite(rc.x)) and np.isfinite(rc.energy) and rc.status in STATUS


def test_transfer_state_starts_copies_at_their_originals(rng):
    s = grid()
    new, info = cut_sheet(s, [N(i, 2) for i in range(5)])
    x = rng.normal(size=(s.n_nodes, 3))
    y = transfer_state(s, new, x)
    np.testing.assert_array_equal(y, x[info.origin])
    twice = cut_sheet(new, [N(2, 0), N(2, 1), N(2, 2)])[0]
    np.testing.assert_array_equal(transfer_state(s, twice, x)[: new.n_nodes], y)
    with pytest.raises(MeshError, match="shape"):
        transfer_state(s, new, x[:-1])
    with pytest.raises(MeshError, match="does not come from"):
        transfer_state(s, grid(pattern="alternating"), x)


# ---------------------------------------------------------------------------- polylines
def test_polyline_snaps_to_the_straight_edge_path():
    s = grid()
    assert snap_polyline(s, [(0.1, 2.1), (3.9, 1.9)]) == tuple(N(i, 2) for i in range(5))
    # just outside the border is fine (half an edge), farther is refused
    assert snap_polyline(s, [(-0.3, 2.0), (4.3, 2.0)]) == tuple(N(i, 2) for i in range(5))
    with pytest.raises(MeshError, match="off the sheet"):
        snap_polyline(s, [(-2.0, 2.0), (2.0, 2.0)])
    with pytest.raises(MeshError, match="single node"):
        snap_polyline(s, [(2.0, 2.0), (2.1, 2.05)])
    with pytest.raises(MeshError, match=r"\(p, 2\)"):
        snap_polyline(s, [(2.0, 2.0, 0.0)])


def test_polyline_turning_back_avoids_the_nodes_it_already_cut():
    s = grid()
    path = snap_polyline(s, [(0.0, 2.0), (3.0, 2.0), (0.2, 2.9)])
    assert path[:4] == (N(0, 2), N(1, 2), N(2, 2), N(3, 2)) and path[-1] == N(0, 3)
    assert len(set(path)) == len(path)
    new, _ = check_cut(s, path)  # border to border: the strip between comes off
    assert new.n_components == 2


def test_polyline_returning_to_its_start_before_the_end_is_refused_not_repeated():
    # the loop-closing exception is for the last segment only: (0,1) -> (0,0) -> (0,1)
    # would repeat node 3, which a cut path never does
    s = Sheet.rectangle(2, 2, 2, 2)
    with pytest.raises(MeshError, match="turns back"):
        snap_polyline(s, [(0, 1), (0, 0), (0, 1), (0, 2)])


def test_polyline_path_hugs_a_diagonal_segment():
    s = grid(pattern="alternating")
    path = snap_polyline(s, [(0.0, 0.0), (4.0, 3.0)])
    seg = np.array([4.0, 3.0]) / 5.0
    p = s.vertices[list(path)]
    dist = np.abs(p[:, 0] * seg[1] - p[:, 1] * seg[0])  # distance from the line
    assert dist.max() <= 1.0 and path[0] == N(0, 0) and path[-1] == N(4, 3)
    # with no penalty it may wander, but never gets shorter than the straight line
    assert np.linalg.norm(np.diff(p, axis=0), axis=1).sum() >= 5.0


def test_closed_polyline_cuts_out_a_square_and_crosses_cuts():
    scene = sj.Scene.rectangle(4.0, 4.0, 4, 4)
    sq = [(1, 1), (3, 1), (3, 3), (1, 3), (1, 1)]
    holed = scene.cut_polyline(sq)
    assert holed.cuts[0][0] == holed.cuts[0][-1]  # a closed loop was recorded
    assert holed.sheet.n_components == 2
    # a straight line across the hole and its piece crosses the first cut twice
    four = holed.cut_polyline([(0.0, 2.0), (4.0, 2.0)])
    assert four.sheet.n_components == 4
    again = replay_cuts(scene.sheet, four.cuts)
    np.testing.assert_array_equal(again.triangles, four.sheet.triangles)


# ---------------------------------------------------------------------------- scenes
def test_scene_cut_keeps_state_on_originals_and_remaps_creases():
    scene = sj.Scene.rectangle(4.0, 4.0, 4, 4)
    scene = scene.fix([N(0, 0), N(2, 2)]).force([N(2, 2)], (0, 0, -1.0))
    scene = scene.drag(N(4, 4), (4.0, 4.0, 1.0)).drag((2.5, 2.6), (2.5, 2.6, 0.5))
    scene = scene.crease((N(2, 2), N(2, 3)), rest_angle=0.5)  # off the cut, at a split node
    scene = scene.crease((N(1, 2), N(2, 2)), rest_angle=0.3)  # on the cut: dropped
    path = [N(i, 2) for i in range(5)]
    cut = scene.cut(path)
    assert cut.cuts == (tuple(path),)
    assert [n for n, _ in cut.fixed] == [N(0, 0), N(2, 2)]
    assert cut.loads == scene.loads and cut.drags == scene.drags
    assert len(cut.creases) == 1
    (c,) = cut.creases
    assert c.rest_angle == 0.5
    assert c.edge == remap_edge(scene.sheet, cut.sheet, (N(2, 2), N(2, 3)))
    assert hinge_of_edges(cut.sheet, [c.edge])[0] >= 0
    # the crease sits on the upper piece, whichever of the two copies of (2, 2) it uses
    lab = cut.sheet.components()
    upper = lab[np.argmax(cut.sheet.vertices[cut.sheet.triangles].mean(1)[:, 1])]
    nodes_up = set(cut.sheet.triangles[lab == upper].ravel().tolist())
    assert set(c.edge) <= nodes_up
    # the surface-point drag follows its triangle onto the upper piece
    tri = drag_stencil(cut)[0][1]
    assert set(tri.tolist()) <= nodes_up
    x = cut.initial_state()
    assert np.isfinite(sj.energy(cut, x))
    assert scene.sheet.n_nodes == 25 and scene.cuts == ()  # the original is untouched


def _pin_nodes(scene):
    """(P, 2, 9) node ids the pin springs of each handle use."""
    (ps,) = [s for s in scene.element_sets() if s.name == "pin"]
    idx = np.asarray(ps.idx).reshape(len(scene.pins), 3, 6)
    return np.stack([idx[:, :, :3].reshape(-1, 9), idx[:, :, 3:].reshape(-1, 9)], axis=1)


def test_pins_are_relocated_on_the_side_of_their_centre():
    scene = sj.Scene.rectangle(4.0, 4.0, 4, 4)
    up = sj.Handle((1.5, 2.3), angle=0.3, size=0.25)  # corners just above y = 2
    down = sj.Handle((2.6, 1.7), angle=1.0, size=0.25)  # corners just below
    scene = scene.add_pin(up, down)
    before = _pin_nodes(scene)[0]
    cut = scene.cut([N(i, 2) for i in range(5)])
    lab = cut.sheet.components()
    side = {}
    for c in range(lab.max() + 1):
        ys = cut.sheet.vertices[cut.sheet.triangles[lab == c]][..., 1].mean()
        side["up" if ys > 2 else "down"] = set(cut.sheet.triangles[lab == c].ravel().tolist())
    after = _pin_nodes(cut)[0]
    assert set(after[0].tolist()) <= side["up"]
    assert set(after[1].tolist()) <= side["down"]
    # the stencil did change: keeping the old node ids would glue the wrong piece
    assert not (set(before[0].tolist()) <= side["up"] and set(before[1].tolist()) <= side["down"])


def test_a_pin_straddling_the_cut_refuses_it_or_is_dropped():
    scene = sj.Scene.rectangle(4.0, 4.0, 4, 4)
    scene = scene.add_pin(sj.Handle((1.5, 2.05), size=0.2), sj.Handle((3.0, 3.5), size=0.2))
    path = [N(i, 2) for i in range(5)]
    with pytest.raises(sj.SceneError, match="pin 0"):
        scene.cut(path)
    assert len(scene.pins) == 1 and scene.cuts == ()
    with pytest.warns(UserWarning, match="dropped pins"):
        cut = scene.cut(path, pins="drop")
    assert cut.pins == () and cut.sheet.n_components == 2
    with pytest.raises(sj.SceneError, match="pins must be"):
        scene.cut(path, pins="ignore")


def test_pins_join_two_pieces_of_a_split_sheet():
    # contact-free: the upper piece glued exactly onto the lower one in their plane is a
    # saddle of the contact model (coincident coplanar layers: the barrier pushes only
    # in the plane; docs/contact.md)
    scene = sj.Scene.rectangle(4.0, 4.0, 4, 4).without_self_contact()
    scene = scene.cut([N(i, 2) for i in range(5)])
    # glue the upper piece onto the lower one, shifted down by 2: a zero-energy fit
    lower = [(0.6, 0.5), (3.4, 0.6), (2.0, 1.5)]
    for x, y in lower:
        scene = scene.add_pin(sj.Handle((x, y), size=0.2), sj.Handle((x, y + 2.0), size=0.2))
    scene = scene.fix([N(0, 0), N(4, 0), N(2, 1)])
    res = sj.solve(scene)
    assert res.converged, res.summary()
    nodes = _pin_nodes(scene)
    assert not (set(nodes[0, 0]) & set(nodes[0, 1]))  # different pieces
    # every glued corner pair ends up together
    from shelljax.pins import locate_handle

    gaps = []
    for p in scene.pins:
        pa = [scene.sheet.point_position(s, res.x) for s in locate_handle(scene.sheet, p.a)[1]]
        pb = [scene.sheet.point_position(s, res.x) for s in locate_handle(scene.sheet, p.b)[1]]
        gaps.append(np.linalg.norm(np.array(pa) - np.array(pb), axis=1).max())
    assert max(gaps) < 1e-3


def test_a_cut_scene_round_trips_through_a_scene_file(tmp_path):
    scene = sj.Scene.rectangle(4.0, 4.0, 4, 4)
    scene = scene.cut_polyline([(0.0, 2.0), (2.0, 2.0), (2.0, 4.0)])
    scene = scene.crease((N(2, 1), N(2, 2)), rest_angle=0.4)
    scene = scene.add_pin(sj.Handle((1.5, 2.3), size=0.2), sj.Handle((2.5, 2.3), size=0.2))
    path = tmp_path / "cut.json"
    sj.save(scene, path)
    back = sj.load(path)
    assert back.cuts == scene.cuts and back.creases == scene.creases
    np.testing.assert_array_equal(back.sheet.triangles, scene.sheet.triangles)
    x = scene.initial_state(0.2)
    assert sj.energy(back, x) == sj.energy(scene, x)
