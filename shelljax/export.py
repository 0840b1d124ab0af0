"""Pictures and files of a scene: the thesis' side-by-side figure, turntable views,
meshes with data (OBJ, PLY, STL, VTU via meshio) and ParaView time series.

Plotting needs matplotlib (the ``plot`` extra); it is imported only when used, and a
missing matplotlib raises an ImportError that says how to install it.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np

from .contact_geometry import triangle_normals
from .pins import handle_corners
from .values import as_state

__all__ = [
    "StateRecorder",
    "check_state",
    "element_fields",
    "multiview",
    "principal_stretches",
    "side_by_side",
    "write_series",
    "write_state",
]


def require_matplotlib():
    """The matplotlib module, or an ImportError naming the ``plot`` extra."""
    try:
        import matplotlib
    except ImportError as e:  # pragma: no cover - depends on the installation
        raise ImportError(
            "pictures and templates need matplotlib: pip install 'shelljax[plot]'"
        ) from e
    return matplotlib


@cache
def _batched(f):
    """``jax.jit(jax.vmap(f))``, one per function: eagerly, a vmap compiles each of its
    ~40 operations separately (a third of a second for the tube's files)."""
    import jax

    return jax.jit(jax.vmap(f))


def element_fields(scene, x: np.ndarray) -> tuple[dict, dict]:
    """Per-triangle strain measures and per-node max |hinge angle| at x (n, 3).

    Returns:
        (cell_data, point_data): ``{"strain_energy_density": (m,), "stretch_max": (m,),
        "stretch_min": (m,)}`` (membrane energy per rest area; largest and smallest
        principal stretch, 1 = unstretched paper), ``{"hinge_angle": (n,)}`` (radians,
        max over the node's hinges).
    """
    from .elements import hinge, membrane

    x = np.asarray(x, dtype=float)
    sets = {s.name: s for s in scene.element_sets()}
    mem = sets["membrane"]
    e = np.asarray(_batched(membrane.energy)(x[mem.idx], mem.params))
    lo, hi = principal_stretches(scene, x)
    cell = {"strain_energy_density": e / scene.sheet.areas, "stretch_max": hi, "stretch_min": lo}
    ang = np.zeros(scene.sheet.n_nodes)
    if "hinge" in sets:
        th = np.abs(np.asarray(_batched(hinge.dihedral_angle)(x[scene.sheet.hinges])))
        for k in range(2):
            np.maximum.at(ang, scene.sheet.hinges[:, k], th)
    return cell, {"hinge_angle": ang}


def principal_stretches(scene, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(m,), (m,): smallest and largest principal stretch of each triangle at x (n, 3).

    The singular values of the deformation gradient ``F`` (3, 2) of the rest triangle;
    paper barely stretches, so values away from 1 show where a design is unrealistic.
    """
    sheet = scene.sheet
    p = np.asarray(x, dtype=float)[sheet.triangles]
    r = sheet.vertices[sheet.triangles]
    Ds = np.stack([p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]], axis=2)  # (m, 3, 2)
    Dm = np.stack([r[:, 1] - r[:, 0], r[:, 2] - r[:, 0]], axis=2)  # (m, 2, 2)
    F = Ds @ np.linalg.inv(Dm)
    C = np.swapaxes(F, 1, 2) @ F  # (m, 2, 2) right Cauchy-Green tensor
    tr = C[:, 0, 0] + C[:, 1, 1]
    det = C[:, 0, 0] * C[:, 1, 1] - C[:, 0, 1] * C[:, 1, 0]
    disc = np.sqrt(np.maximum(0.25 * tr**2 - det, 0.0))
    return np.sqrt(np.maximum(0.5 * tr - disc, 0.0)), np.sqrt(0.5 * tr + disc)


def check_state(scene, x) -> np.ndarray:
    """x as a float (n, 3) array; ValueError naming the problem if it is not a finite
    state of ``scene`` (:func:`shelljax.values.as_state`)."""
    return as_state(x, scene.sheet.n_nodes)


def write_state(scene, x: np.ndarray, path) -> Path:
    """Write the 3D state x (n, 3) with meshio; the format follows the suffix.

    VTU/VTK/XDMF keep all of :func:`element_fields` (cell and point data); PLY keeps the
    point data; OBJ and STL hold the geometry only.
    """
    x = check_state(scene, x)
    cell, point = element_fields(scene, x)
    return scene.sheet.write(path, x, cell_data=cell, point_data=point)


def write_series(scene, states, times, path_stem) -> Path:
    """A ParaView time series: one VTU per state plus a ``.pvd`` collection.

    Args:
        states: sequence of (n, 3) states (e.g. :class:`StateRecorder` ``.states`` or
            implicit-Euler steps from :func:`shelljax.step`).
        times: one time (or iteration number) per state, increasing.
        path_stem: ``dir/name`` writes ``dir/name_0000.vtu``, ... and ``dir/name.pvd``.
    Returns:
        the ``.pvd`` path (open it in ParaView).
    """
    states = [check_state(scene, x) for x in states]
    times = np.asarray(times, dtype=float).ravel()
    if len(states) == 0 or len(times) != len(states):
        raise ValueError(f"need one time per state, got {len(times)} times, {len(states)} states")
    if not (np.all(np.isfinite(times)) and np.all(np.diff(times) > 0)):
        raise ValueError("times must be finite and increasing")
    stem = Path(path_stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    rows = []
    for i, (x, t) in enumerate(zip(states, times, strict=True)):
        f = write_state(scene, x, stem.parent / f"{stem.name}_{i:04d}.vtu")
        rows.append(f'    <DataSet timestep="{float(t)!r}" group="" part="0" file="{f.name}"/>')
    pvd = stem.parent / f"{stem.name}.pvd"
    pvd.write_text(
        '<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n  <Collection>\n'
        + "\n".join(rows)
        + "\n  </Collection>\n</VTKFile>\n"
    )
    return pvd


class StateRecorder:
    """A Newton ``callback`` that records every iterate, for :func:`write_series`.

    ``rec = StateRecorder(); solve(scene, callback=rec); write_series(scene, rec.states,
    rec.iterations, "out/newton")``. ``every`` keeps one iterate in ``every``.
    """

    def __init__(self, every: int = 1):
        if every < 1:
            raise ValueError(f"every must be >= 1, got {every}")
        self.every = int(every)
        self.states: list[np.ndarray] = []
        self.iterations: list[int] = []

    def __call__(self, iteration: int, x, record=None) -> bool:
        if iteration % self.every == 0 or not self.states:
            self.states.append(np.array(x, dtype=float))
            self.iterations.append(int(iteration))
        return False  # never stop the solve


_FRONT = np.array([0.97, 0.95, 0.89])  # printed side: warm white paper
_BACK = np.array([0.80, 0.84, 0.90])  # reverse side: slightly blue-grey, to tell them apart


def _view_dir(elev: float, azim: float) -> np.ndarray:
    e, a = np.deg2rad(elev), np.deg2rad(azim)
    return np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])


def _light(tri_xyz: np.ndarray, view: np.ndarray | None = None) -> np.ndarray:
    """(m,) Lambert shade in [0.35, 1] of two-sided paper, lit from over the viewer."""
    n = triangle_normals(tri_xyz)
    light = np.array([0.3, -0.5, 0.8]) if view is None else view + np.array([0.0, 0.0, 0.6])
    light = light / np.linalg.norm(light)
    return 0.35 + 0.65 * np.abs(n @ light)


def _field(scene, x, color_by):
    """(values (m,), label, colormap name) for a colouring, or None."""
    if color_by is None:
        return None
    cell = element_fields(scene, x)[0]
    if color_by == "strain":
        v = np.log10(np.maximum(cell["strain_energy_density"], 1e-12))
        return v, "log10 strain-energy density", "viridis"
    if color_by == "stretch":
        v = 100.0 * (cell["stretch_max"] - 1.0)
        return v, "largest principal stretch - 1 (%)", "magma_r"
    raise ValueError(f"color_by must be None, 'strain' or 'stretch', got {color_by!r}")


def _face_colors(scene, x, view, field, norm=None):
    import matplotlib

    tri = x[scene.sheet.triangles]
    shade = _light(tri, view)[:, None]
    if field is None:
        front = (triangle_normals(tri) @ view) >= 0
        base = np.where(front[:, None], _FRONT, _BACK)
    else:
        base = matplotlib.colormaps[field[2]](norm(field[0]))[:, :3]
        shade = 0.55 + 0.45 * shade  # keep the colour legible, still show the shape
    return np.column_stack([np.clip(base * shade, 0, 1), np.ones(len(tri))])


def _norm(field):
    from matplotlib.colors import Normalize

    v = field[0]
    lo, hi = float(v.min()), float(v.max())
    if field[2] == "magma_r":
        lo = min(lo, 0.0)
    else:  # log10 energy density: six decades are enough to see where it concentrates
        lo = max(lo, hi - 6.0)
    return Normalize(lo, hi if hi > lo else lo + 1e-9, clip=True)


def _draw_3d(ax3, scene, x, elev, azim, field, norm, limits, zoom=0.85):
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    view = _view_dir(elev, azim)
    tri = x[scene.sheet.triangles]
    fc = _face_colors(scene, x, view, field, norm)
    ax3.add_collection3d(Poly3DCollection(tri, facecolors=fc, edgecolors=fc, linewidths=0.15))
    lo, hi = limits
    ax3.set_xlim(lo[0], hi[0])
    ax3.set_ylim(lo[1], hi[1])
    ax3.set_zlim(lo[2], hi[2])
    # equal scale on all axes, box fitted to the shape; zoom < 1 keeps a long shape's
    # projected box inside the axes (at 1.1 the demo tube's ends were cut off)
    ax3.set_box_aspect(hi - lo, zoom=zoom)
    ax3.view_init(elev=elev, azim=azim)
    ax3.set_axis_off()


def _limits(x):
    """Axis ranges (lo (3,), hi (3,)) around x with a floor so a flat sheet keeps a box."""
    lo, hi = x.min(0), x.max(0)
    pad = np.maximum(hi - lo, 0.04 * float(np.max(hi - lo)) + 1e-12) - (hi - lo)
    return lo - 0.5 * pad, hi + 0.5 * pad


def _save(fig, path, dpi) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path


def side_by_side(
    scene,
    x: np.ndarray,
    path,
    title: str | None = None,
    color_by: str | None = None,
    show_mesh: bool = True,
    dpi: int = 110,
    elev: float = 25.0,
    azim: float = -60.0,
) -> Path:
    """PNG with the 2D template (left) and the shaded 3D state x (n, 3) (right).

    Args:
        color_by: None (paper shading: printed side warm white, reverse side blue-grey),
            ``"strain"`` (strain-energy density, log scale) or ``"stretch"`` (largest
            principal stretch - 1, %); a colouring paints both panels and adds a colour bar.
        show_mesh: draw the template's mesh edges.
        elev, azim: camera of the 3D panel (degrees).
    """
    matplotlib = require_matplotlib()
    from matplotlib.cm import ScalarMappable
    from matplotlib.collections import PolyCollection
    from matplotlib.figure import Figure

    x = check_state(scene, x)
    field = _field(scene, x, color_by)
    norm = _norm(field) if field is not None else None
    sheet = scene.sheet
    fig = Figure(figsize=(11.5 if field is not None else 11, 5.5), layout="constrained")
    ax = fig.add_subplot(1, 2, 1)
    poly = sheet.vertices[sheet.triangles]
    if field is None:
        fc = "#f4f1e8"
    else:
        fc = matplotlib.colormaps[field[2]](norm(field[0]))
    ax.add_collection(
        PolyCollection(
            poly,
            facecolors=fc,
            edgecolors="#c8c2b0" if show_mesh else "none",
            linewidths=0.3,
        )
    )
    for loop in sheet.boundary_loops:
        p = sheet.vertices[np.r_[loop, loop[:1]]]
        ax.plot(p[:, 0], p[:, 1], color="k", lw=1.0)
    colors = matplotlib.colormaps["tab10"].colors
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
    _draw_3d(ax3, scene, x, elev, azim, field, norm, _limits(x))
    ax3.set_title("simulated 3D shape")
    if title:
        fig.suptitle(title)
    if field is not None:
        sm = ScalarMappable(norm=norm, cmap=field[2])
        fig.colorbar(sm, ax=ax3, shrink=0.7, label=field[1])
    return _save(fig, path, dpi)


def multiview(
    scene,
    x: np.ndarray,
    path,
    views: int = 4,
    elev: float = 25.0,
    color_by: str | None = None,
    dpi: int = 110,
    title: str | None = None,
) -> Path:
    """PNG of the 3D state x (n, 3) seen from ``views`` azimuths around it (a turntable).

    Azimuths are evenly spaced from -60°, all at elevation ``elev``; views share one
    scale (equal aspect) and wrap onto rows of four. ``color_by`` as in :func:`side_by_side`.
    """
    require_matplotlib()
    from matplotlib.cm import ScalarMappable
    from matplotlib.figure import Figure

    if not (isinstance(views, (int, np.integer)) and 1 <= views <= 36):
        raise ValueError(f"views must be an integer in 1..36, got {views!r}")
    x = check_state(scene, x)
    field = _field(scene, x, color_by)
    norm = _norm(field) if field is not None else None
    cols = min(int(views), 4)
    rows = -(-int(views) // cols)
    fig = Figure(figsize=(3.4 * cols + (0.9 if field is not None else 0), 3.4 * rows))
    lim = _limits(x)
    axs = []
    for k in range(views):
        ax3 = fig.add_subplot(rows, cols, k + 1, projection="3d")
        azim = -60.0 + 360.0 * k / views
        _draw_3d(ax3, scene, x, elev, azim, field, norm, lim, zoom=0.9)
        ax3.set_title(f"azimuth {azim % 360:.0f}°", fontsize=8)
        axs.append(ax3)
    if title:
        fig.suptitle(title)
    fig.subplots_adjust(
        left=0.0, right=0.9 if field is not None else 1.0, bottom=0, top=0.92, wspace=0, hspace=0.05
    )
    if field is not None:
        fig.colorbar(ScalarMappable(norm=norm, cmap=field[2]), ax=axs, shrink=0.7, label=field[1])
    return _save(fig, path, dpi)
