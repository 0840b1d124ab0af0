"""Pictures and files of a scene: the thesis' side-by-side figure, meshes with data.

Plotting needs matplotlib (the ``plot`` extra); it is imported only when used.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .pins import handle_corners

__all__ = ["side_by_side", "write_state", "element_fields"]


def element_fields(scene, x: np.ndarray) -> tuple[dict, dict]:
    """Per-triangle strain-energy density and per-node max |hinge angle| at x (n, 3).

    Returns:
        (cell_data, point_data): ``{"strain_energy_density": (m,)}``,
        ``{"hinge_angle": (n,)}`` (radians, max over the node's hinges).
    """
    import jax

    from .elements import hinge, membrane

    sets = {s.name: s for s in scene.element_sets()}
    mem = sets["membrane"]
    e = np.asarray(jax.vmap(membrane.energy)(x[mem.idx], mem.params))
    cell = {"strain_energy_density": e / scene.sheet.areas}
    ang = np.zeros(scene.sheet.n_nodes)
    if "hinge" in sets:
        th = np.abs(np.asarray(jax.vmap(hinge.dihedral_angle)(x[scene.sheet.hinges])))
        for k in range(2):
            np.maximum.at(ang, scene.sheet.hinges[:, k], th)
    return cell, {"hinge_angle": ang}


def write_state(scene, x: np.ndarray, path) -> Path:
    """Write the 3D state x (n, 3) with meshio (format from the suffix), with data fields."""
    cell, point = element_fields(scene, x)
    return scene.sheet.write(path, x, cell_data=cell, point_data=point)


def _light(tri_xyz: np.ndarray) -> np.ndarray:
    n = np.cross(tri_xyz[:, 1] - tri_xyz[:, 0], tri_xyz[:, 2] - tri_xyz[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    light = np.array([0.3, -0.5, 0.8])
    light /= np.linalg.norm(light)
    return 0.35 + 0.65 * np.abs(n @ light)  # two-sided paper


def side_by_side(
    scene,
    x: np.ndarray,
    path,
    title: str | None = None,
    color_by: str | None = None,
    show_mesh: bool = True,
    dpi: int = 110,
) -> Path:
    """PNG with the 2D template (left) and the shaded 3D state x (n, 3) (right).

    Args:
        color_by: None (paper shading) or ``"strain"`` (strain-energy density, log scale).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    sheet = scene.sheet
    x = np.asarray(x)
    fig = plt.figure(figsize=(11, 5.5))
    ax = fig.add_subplot(1, 2, 1)
    poly = sheet.vertices[sheet.triangles]
    ax.add_collection(
        PolyCollection(
            poly,
            facecolors="#f4f1e8",
            edgecolors="#c8c2b0" if show_mesh else "none",
            linewidths=0.3,
        )
    )
    for loop in sheet.boundary_loops:
        p = sheet.vertices[np.r_[loop, loop[:1]]]
        ax.plot(p[:, 0], p[:, 1], color="k", lw=1.0)
    colors = plt.cm.tab10.colors
    for i, pin in enumerate(scene.pins):
        c = colors[i % 10]
        cs = []
        for h in (pin.a, pin.b):
            cor = handle_corners(np.asarray(h.center), h.angle, h.size, h.flip)
            ax.fill(cor[:, 0], cor[:, 1], color=c, alpha=0.8)
            ax.plot(*cor[0], "o", color="k", ms=2)
            cs.append(h.center)
        ax.plot([cs[0][0], cs[1][0]], [cs[0][1], cs[1][1]], color=c, lw=0.6, ls=":")
        ax.annotate(str(i + 1), cs[0], fontsize=7, ha="center", va="bottom")
    for d in scene.drags:
        p = (
            sheet.vertices[d.point]
            if isinstance(d.point, (int, np.integer))
            else sheet.point_position(d.point)
        )
        ax.plot(*p, "s" if d.permanent else "o", color="crimson", ms=4)
    for n, _ in scene.fixed:
        ax.plot(*sheet.vertices[n], "^", color="navy", ms=3)
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_title("template (2D rest shape)")
    ax.axis("off")

    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    tri = x[sheet.triangles]
    if color_by == "strain":
        dens = element_fields(scene, x)[0]["strain_energy_density"]
        v = np.log10(np.maximum(dens, 1e-12))
        fc = plt.cm.viridis((v - v.min()) / max(np.ptp(v), 1e-12))
    else:
        shade = _light(tri)
        fc = np.column_stack([0.96 * shade, 0.93 * shade, 0.85 * shade, np.ones_like(shade)])
    ax3.add_collection3d(Poly3DCollection(tri, facecolors=fc, edgecolors="none", linewidths=0))
    lo, hi = x.min(0), x.max(0)
    c, r = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo)) + 1e-12
    ax3.set_xlim(c[0] - r, c[0] + r)
    ax3.set_ylim(c[1] - r, c[1] + r)
    ax3.set_zlim(c[2] - r, c[2] + r)
    ax3.set_box_aspect((1, 1, 1))
    ax3.view_init(elev=25, azim=-60)
    ax3.set_title("simulated 3D shape")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
