"""Curved rest shapes: the intrinsic geometry of 3D rest triangles and stencils.

A scene may carry 3D rest positions apart from its flat template
(:meth:`Scene.with_rest_shape`): the membrane is then measured against the rest
triangles' own metric and bending against the rest curvature. The elements keep their
2D formulations; the functions here *develop* a 3D rest stencil into the plane without
changing its intrinsic data (edge lengths of each triangle, and for a triangle with its
neighbours, each neighbour unfolded across the shared edge), so a flat rest shape gives
the same element parameters as its template up to a rigid motion of the plane.

Also the checks of a rest shape against its template (:func:`development_error`),
used by the print template, and the rest areas that lumped masses use.
All geometry is pure ``jax.numpy`` (differentiable in the rest shape).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .errors import SceneError

__all__ = [
    "triangle_frame",
    "develop_patch",
    "triangle_areas",
    "angle_defects",
    "development_error",
    "check_printable",
    "DEFECT_TOL",
    "LENGTH_TOL",
]

#: largest angle defect (radians) at an interior node of a rest shape still called
#: developable (round-off of a developable mesh is ~1e-15; a sphere cap of 20 cells
#: across has ~1e-3)
DEFECT_TOL = 1e-8
#: largest relative edge-length difference between rest shape and template for the
#: template to count as its flat development: a template wrapped onto a cylinder by arc
#: length has chords shorter than its edges by (h/R)²/24 (1 % at h/R = 0.49), which is
#: the mesh's own error, not a wrong template
LENGTH_TOL = 1e-2

_NEXT = ((1, 2), (2, 0), (0, 1))  # edge i = (v_{i+1}, v_{i+2}), as in elements.midedge


def _cross(a, b):
    return jnp.stack(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def triangle_frame(X):
    """(3, 2) a 3D rest triangle X (3, 3) laid flat: same edge lengths, counter-clockwise.

    Corner 0 at the origin, edge 0→1 along +x, corner 2 at y > 0 (the triangle's
    normal ``(X1 - X0) × (X2 - X0)`` becomes +z).
    """
    e1, e2 = X[1] - X[0], X[2] - X[0]
    l1 = jnp.sqrt(jnp.dot(e1, e1))
    n = _cross(e1, e2)
    x2 = jnp.dot(e2, e1) / l1
    y2 = jnp.sqrt(jnp.dot(n, n)) / l1
    z = jnp.zeros((), X.dtype)
    return jnp.stack([jnp.stack([z, z]), jnp.stack([l1, z]), jnp.stack([x2, y2])])


def develop_patch(X, has):
    """(6, 2) a mid-edge stencil X (6, 3) ``(v0, v1, v2, q0, q1, q2)`` developed flat.

    The triangle is laid flat by :func:`triangle_frame`; each neighbour ``qᵢ`` (``has[i]``
    > 0) is unfolded across edge i onto the far side, keeping its distances to the edge's
    ends. Entries with ``has[i] == 0`` are set to ``vᵢ`` (they are ignored).
    """
    V = triangle_frame(X[:3])
    out = [V[0], V[1], V[2]]
    for i, (j, k) in enumerate(_NEXT):
        t = X[k] - X[j]
        r = X[3 + i] - X[j]
        tt = jnp.dot(t, t)
        s = jnp.dot(r, t) / tt
        perp = r - s * t
        pp = jnp.dot(perp, perp)
        ok = (has[i] > 0) & (pp > 0)
        h = jnp.sqrt(jnp.where(ok, pp, 1.0))
        t2 = V[k] - V[j]
        # the edge runs j -> k with the triangle on its left: its right normal points out
        out_n = jnp.stack([t2[1], -t2[0]]) / jnp.sqrt(jnp.dot(t2, t2))
        q = V[j] + s * t2 + h * out_n
        out.append(jnp.where(ok, q, V[i]))
    return jnp.stack(out)


def triangle_areas(X: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(m,) areas of 3D triangles; X (n, 3) positions, triangles (m, 3) ids (NumPy)."""
    p = np.asarray(X)[triangles]
    return 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)


def angle_defects(X: np.ndarray, sheet) -> np.ndarray:
    """(n,) angle defect ``2π - Σ corner angles`` at interior nodes (0 on the boundary).

    The discrete Gaussian curvature times area: a rest shape with a non-zero defect at
    some interior node has no flat development.
    """
    X = np.asarray(X, float)
    t = sheet.triangles
    total = np.zeros(sheet.n_nodes)
    for c in range(3):
        a, b, d = X[t[:, c]], X[t[:, (c + 1) % 3]], X[t[:, (c + 2) % 3]]
        u, v = b - a, d - a
        ang = np.arctan2(np.linalg.norm(np.cross(u, v), axis=1), np.einsum("ij,ij->i", u, v))
        np.add.at(total, t[:, c], ang)
    return np.where(sheet.boundary_nodes, 0.0, 2 * np.pi - total)


def development_error(X: np.ndarray, sheet) -> tuple[float, int]:
    """(largest relative edge-length difference, its edge id) of rest shape X vs the template.

    0 when the template is an exact development (isometric flattening) of X.
    """
    e = sheet.edges
    L3 = np.linalg.norm(np.asarray(X)[e[:, 0]] - np.asarray(X)[e[:, 1]], axis=1)
    L2 = np.linalg.norm(sheet.vertices[e[:, 0]] - sheet.vertices[e[:, 1]], axis=1)
    rel = np.abs(L3 - L2) / L2
    i = int(np.argmax(rel))
    return float(rel[i]), i


def check_printable(scene, what: str = "print template") -> None:
    """Raise :class:`SceneError` unless the template is a flat development of the rest shape.

    A flat scene always passes. A curved rest shape passes when it is developable (no
    angle defect beyond :data:`DEFECT_TOL` at an interior node) and the template's edge
    lengths match it (within :data:`LENGTH_TOL`): then printing the template and
    bending it gives the rest shape.
    """
    if scene.rest_shape is None:
        return
    X = scene.rest_positions
    defect = np.abs(angle_defects(X, scene.sheet))
    k = int(np.argmax(defect))
    if defect[k] > DEFECT_TOL:
        raise SceneError(
            f"no {what}: the rest shape is not developable (it has Gaussian curvature: an "
            f"angle defect of {defect[k]:.3g} rad at node {k}), so no flat sheet bends into "
            "it; print a developable rest shape, or the scene without it (with_rest_shape(None))"
        )
    err, e = development_error(X, scene.sheet)
    if err > LENGTH_TOL:
        a, b = scene.sheet.edges[e]
        raise SceneError(
            f"no {what}: the rest shape is developable but the template is not its "
            f"development (edge ({a}, {b}) differs in length by {100 * err:.3g} %); build the "
            "template as the rest shape's flattening"
        )
