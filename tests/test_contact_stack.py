"""Contact stress test: a strip folded zig-zag into a stack of ten creased layers, the
bottom layer held and the top one pressed down onto the others. With self-contact every
accepted iterate is intersection-free and the layers keep their order with positive
gaps; without it the top layer passes through the stack."""

import jax
import numpy as np

import shelljax as sj
from shelljax import contact_geometry as geo
from shelljax.elements import hinge


def accordion(
    layers: int = 10,
    nx: int = 4,
    ny: int = 2,
    length: float = 0.5,
    width: float = 0.25,
    gap: float = 0.03,
    turn_cells: int = 2,
):
    """A strip folded zig-zag into ``layers`` flat layers (``length`` x ``width``, nx x ny
    cells each) ``gap`` apart, joined by U-turns: ``turn_cells`` cells on a half regular
    polygon of diameter gap whose sides have the template's cell length, so the folded
    state is isometric to the flat strip (membrane energy 0); every U-turn hinge is
    creased at its folded angle (a pre-creased accordion at rest, bending energy 0).

    Returns (scene, x0 (n, 3), node_layer (n,): the layer of each node, -1 inside a
    U-turn; layer k lies at z = k·gap, the same (x, y) grid in every layer).
    """
    R = gap / 2
    arc = turn_cells * gap * np.sin(np.pi / (2 * turn_cells))  # the polygon's sides
    period = length + arc
    us = [0.0]
    for k in range(layers):
        us += list(k * period + np.linspace(0, length, nx + 1)[1:])
        if k < layers - 1:
            us += list(k * period + length + np.linspace(0, arc, turn_cells + 1)[1:])
    us, ys = np.array(us), np.linspace(0, width, ny + 1)
    nu = len(us)
    U, Y = np.meshgrid(us, ys)
    i, j = np.meshgrid(np.arange(nu - 1), np.arange(ny))
    a = (j * nu + i).ravel()
    tris = np.concatenate(
        [np.stack([a, a + 1, a + nu + 1], 1), np.stack([a, a + nu + 1, a + nu], 1)]
    )
    sheet = sj.Sheet(np.column_stack([U.ravel(), Y.ravel()]), tris)
    u = U.ravel()
    k = np.minimum(np.floor((u + 1e-12) / period).astype(int), layers - 1)
    w = u - k * period  # along layer k, then its U-turn
    right = k % 2 == 0  # even layers run +x and turn at x = length
    flat = w <= length + 1e-12
    s = np.minimum(w, length)
    phi = np.clip((w - length) / arc, 0, 1) * np.pi
    x_turn = np.where(right, length + R * np.sin(phi), -R * np.sin(phi))
    x0 = np.column_stack(
        [
            np.where(flat, np.where(right, s, length - s), x_turn),
            Y.ravel(),
            np.where(flat, k * gap, k * gap + R * (1 - np.cos(phi))),
        ]
    )
    scene = sj.Scene(sheet).without_self_contact()  # the callers switch it on with their d̂
    th = np.asarray(jax.vmap(hinge.dihedral_angle)(x0[sheet.hinges]))
    for e, t in zip(sheet.hinge_edges, th, strict=True):
        if abs(t) > 1e-9:  # the U-turns' hinges: creased at their folded angle
            scene = scene.crease(sheet.edges[e], rest_angle=float(t))
    return scene, x0, np.where(flat, k, -1)


def pressed_stack(layers: int = 10, nx: int = 4, ny: int = 2, load: float = 1.0, **kw):
    """:func:`accordion` with its bottom layer held and a total downward force ``load``
    spread over the top layer's nodes: (scene, x0, node_layer)."""
    scene, x0, layer = accordion(layers, nx, ny, **kw)
    bottom, top = np.flatnonzero(layer == 0), np.flatnonzero(layer == layers - 1)
    scene = scene.fix(bottom, x0[bottom]).force(top, (0.0, 0.0, -load / len(top)))
    return scene, x0, layer


def _layer_heights(x, layer, layers):
    """(layers,) mean height of each layer's nodes."""
    return np.array([x[layer == k, 2].mean() for k in range(layers)])


def test_pressed_stack_of_ten_folded_layers_stays_apart():
    layers = 10
    s, x0, layer = pressed_stack(layers)
    tri = s.sheet.triangles
    assert geo.is_intersection_free(x0, tri, backend="numpy")
    assert abs(sj.Scene(s.sheet, creases=s.creases).assembler.energy(x0)) < 1e-12  # at rest
    free = sj.solve(s, x0, max_step=0.1, max_iter=60)
    # without contact the pressed top layer goes through the stack and the held bottom
    assert free.x[layer == layers - 1, 2].min() < 0
    assert not geo.is_intersection_free(free.x, tri, backend="numpy")
    sc = s.with_self_contact(dhat=0.02)
    seen = []  # per accepted iterate: (intersecting pairs, layer heights, lowest free node)
    free_nodes = ~s.fixed_mask

    def watch(i, x, rec):
        seen.append(
            (
                len(geo.intersecting_triangle_pairs(x, tri)),
                _layer_heights(x, layer, layers),
                x[free_nodes, 2].min(),
            )
        )

    r = sj.solve(sc, x0, max_step=0.1, max_iter=10, callback=watch)
    # a clear outcome: converged or a stated non-convergence, never NaN
    assert r.status in ("converged", "converged_roundoff", "max_iterations", "stalled"), r.summary()
    assert np.isfinite(r.energy) and np.all(np.isfinite(r.x))
    assert len(seen) == r.iterations > 0
    for bad, heights, lowest in seen:
        assert bad == 0  # every accepted iterate intersection-free (exact test)
        assert np.all(np.diff(heights) > 0)  # the layers keep their order
        assert lowest > 0  # nothing reaches the held bottom layer (z = 0)
    h = _layer_heights(r.x, layer, layers)
    assert h[-1] < _layer_heights(x0, layer, layers)[-1]  # the top was pressed down
    assert max(rec["contact_pairs"] for rec in r.history) > 0
