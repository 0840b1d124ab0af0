"""Convergent bending: a discrete shape operator per triangle from its three edge angles.

The hinge model (:mod:`.hinge`) sums ``θ²`` per edge with a weight that depends on the
mesh; its energy converges to a plate energy whose rigidity and Poisson ratio depend on
the mesh pattern and orientation (see ``docs/accuracy.md``). This element instead builds,
per triangle, a second fundamental form ``II`` (2, 2) in the rest triangle's orthonormal
frame from the signed dihedral angles ``θᵢ`` of its three edges (the discrete
shape-operator / mid-edge family of Grinspun et al. 2006 and libshell), and applies the
isotropic Kirchhoff plate energy

    ``E = A · D/2 · ((1 - ν) |II - II̅|² + ν tr(II - II̅)²)``.

Calibration (why it converges on any mesh): a plain shape operator ``Σ θᵢ|eᵢ| tᵢtᵢᵀ/A``
is exact only where the two triangles at each edge form a parallelogram. Here the map
from angles to ``II`` is fitted on the rest 6-node patch instead: to first order the
opposite vertex ``qᵢ`` sits at height ``wᵢ = dᵢ θᵢ`` above the triangle's plane (``dᵢ``
its rest distance to edge ``i``), and the quadratic ``w(ξ) = ½ ξᵀ II ξ + affine`` through
the six rest points is unique (they lie on no conic), so ``II = G (d ⊙ θ)`` with a
(3, 3) matrix ``G`` from rest geometry alone. Constant-curvature fields are reproduced
exactly in the small-deflection limit for every pattern; ``θ`` from ``atan2`` keeps large
rotations (θ → ±π) finite and rotation invariant. This is the rotation-free "basic shell
triangle" construction (Phaal & Calladine 1992, Oñate & Zárate 2000) with dihedral angles.

Known defect: exact energies do not make exact forces. On translation-invariant meshes
(the regular and equilateral patterns) a constant-curvature state is in discrete
equilibrium and solutions converge (cantilever elastica at O(h²)); on the alternating
pattern it is not (interior forces of order Dκ) and strips come out too soft
(``docs/accuracy.md``).

Free boundaries: an edge with no neighbour has no angle; its fit equation is replaced by
the plate's free-edge condition ``M_nn ∝ κ_nn + ν κ_tt = 0`` (n, t: the edge's rest
normal and tangent), so a strip rolled along its free edges is still exact. (Minimising
the triangle's energy over the missing angle instead under-counts strips by ~15 %.)

Stencil: ``(v0, v1, v2, q0, q1, q2)``: the triangle ``(v0, v1, v2)`` counter-clockwise
in the rest plane and, for each edge ``i = (v_{i+1}, v_{i+2})`` opposite ``vᵢ``, the
vertex ``qᵢ`` of the neighbouring triangle across it (``qᵢ = vᵢ`` on a boundary edge; its
``has`` flag is 0 and the entry is ignored).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..assembly import Chain
from ..restshape import develop_patch
from .base import Term, lift
from .hinge import bending_defaults, dihedral_angle

__all__ = [
    "energy",
    "residual",
    "prepare",
    "prepare_curved",
    "stencil",
    "face_edges",
    "edge_angles",
    "shape_operator",
    "curvature_map",
    "rigidity",
    "TERM",
]

# The hinge model bends a cylinder across a grid axis (regular and equilateral patterns)
# with rigidity D = 6·kb (docs/accuracy.md); the same D makes both models agree there.
HINGE_RIGIDITY_FACTOR = 6.0

_NEXT = ((1, 2), (2, 0), (0, 1))  # edge i = (v_{i+1}, v_{i+2})
# the stencil rows of edge i's hinge (x0, x1, x2, x3): edge x0-x1, triangle (x0, x1, x2)
# and (x1, x0, x3)
_HINGE_ROWS = tuple((j, k, i, 3 + i) for i, (j, k) in enumerate(_NEXT))


def rigidity(kb, lam, mu):
    """Plate constants ``(D, ν)`` of the mid-edge model from a scene's material.

    ``D = 6 kb`` (the hinge model's rigidity for a cylinder across a grid axis) and the membrane's
    own 2D Poisson ratio ``ν = λ / (λ + 2μ)``, as in a plate made of one material.
    """
    return HINGE_RIGIDITY_FACTOR * kb, lam / (lam + 2.0 * mu)


def edge_angles(x):
    """(3,) signed dihedral angles θᵢ of the three edges of a stencil x (6, 3).

    ``θᵢ > 0`` when ``qᵢ`` lies on the ``+n`` side of the triangle (CCW normal).
    Boundary entries (``qᵢ = vᵢ``) come out 0 with a zero gradient.
    """
    return jnp.stack([dihedral_angle(x[np.asarray(rows)]) for rows in _HINGE_ROWS])


def curvature_map(rest, has, nu):
    """Rest geometry of one stencil: ``II = G (has ⊙ d ⊙ θ)``.

    Args:
        rest: (6, 2) rest stencil; has: (3,) neighbour flags; nu: Poisson ratio.
    Returns:
        d (3,): rest distance of qᵢ to edge i; G (3, 3) mapping to ``(IIxx, IIxy, IIyy)``.
    """
    v = rest[:3]
    q = []
    for i, (j, k) in enumerate(_NEXT):
        # ghost vertex on a boundary edge: vᵢ mirrored across it (keeps the algebra
        # finite; its row is replaced by the free-edge condition below)
        a, b = v[j], v[k]
        t = b - a
        p = a + jnp.dot(v[i] - a, t) / jnp.dot(t, t) * t
        q.append(jnp.where(has[i] > 0, rest[3 + i], 2.0 * p - v[i]))
    q = jnp.stack(q)
    d, free = [], []
    area = 0.5 * (
        (v[1, 0] - v[0, 0]) * (v[2, 1] - v[0, 1]) - (v[1, 1] - v[0, 1]) * (v[2, 0] - v[0, 0])
    )
    for i, (j, k) in enumerate(_NEXT):
        t = v[k] - v[j]
        r = q[i] - v[j]
        tl = jnp.sqrt(jnp.dot(t, t))
        d.append(jnp.abs(t[0] * r[1] - t[1] * r[0]) / tl)
        tx, ty = t[0] / tl, t[1] / tl
        nx, ny = -ty, tx
        # κ_nn + ν κ_tt on (IIxx, IIxy, IIyy), scaled by the area to match the fit rows
        free.append(
            area
            * jnp.stack(
                [nx * nx + nu * tx * tx, 2 * (nx * ny + nu * tx * ty), ny * ny + nu * ty * ty]
            )
        )
    d, free = jnp.stack(d), jnp.stack(free)
    # w(ξ) = ½ξᵀIIξ minus its affine interpolant on the triangle, evaluated at qᵢ:
    # wᵢ = ½ (φ(qᵢ) - Σⱼ λⱼ(qᵢ) φ(vⱼ)) · (IIxx, IIxy, IIyy), φ(ξ) = (x², 2xy, y²)
    T = jnp.stack([v[1] - v[0], v[2] - v[0]], axis=1)
    lam12 = jnp.linalg.solve(T, (q - v[0]).T).T  # (3, 2)
    lam = jnp.concatenate([1.0 - lam12.sum(1, keepdims=True), lam12], axis=1)  # (3 q, 3 v)

    def phi(p):
        return jnp.stack([p[..., 0] ** 2, 2.0 * p[..., 0] * p[..., 1], p[..., 1] ** 2], -1)

    fit = 0.5 * (phi(q) - lam @ phi(v))  # (3, 3): w = fit @ II
    A = jnp.where(has[:, None] > 0, fit, free)
    return d, jnp.linalg.inv(A) * has[None, :]


def prepare(rest, has, D, nu, rest_angles=None, stiffness=None):
    """Per-triangle parameters from the rest stencil.

    Args:
        rest: (6, 2) rest positions in stencil order (boundary ``qᵢ`` entries ignored).
        has: (3,) 1.0 where edge i has a neighbour, 0.0 on a free boundary.
        D, nu: plate rigidity and Poisson ratio.
        rest_angles: (3,) rest dihedral angles θ̄ᵢ (creases), default 0.
        stiffness: (3,) per-edge factors sᵢ ≥ 0 (fold lines); the edge's angle deviation
            is scaled by ``√sᵢ`` (an approximation: ``sᵢ = 1`` is the plate).
    Returns:
        dict: ``R`` (3, 3) with ``E = |R δ|²``, ``δᵢ = √sᵢ dᵢ (θᵢ - θ̄ᵢ)``;
        ``rest_angle`` (3,); ``scale`` (3,) ``= √sᵢ dᵢ`` (0 on boundary edges).
    """
    has = jnp.asarray(has, dtype=rest.dtype)
    if rest_angles is None:
        rest_angles = jnp.zeros(3, dtype=rest.dtype)
    if stiffness is None:
        stiffness = jnp.ones(3, dtype=rest.dtype)
    v = rest[:3]
    area = 0.5 * (
        (v[1, 0] - v[0, 0]) * (v[2, 1] - v[0, 1]) - (v[1, 1] - v[0, 1]) * (v[2, 0] - v[0, 0])
    )
    d, G = curvature_map(rest, has, nu)
    # energy density in II = (Kxx, Kxy, Kyy): (D/2)((1-ν)(Kxx² + 2Kxy² + Kyy²) + ν(Kxx+Kyy)²)
    # = (D/2)|Lᵀk|² with C = L Lᵀ (SPD for -1 < ν < 1)
    C = jnp.array([[1.0, 0.0, nu], [0.0, 2.0 * (1.0 - nu), 0.0], [nu, 0.0, 1.0]], dtype=rest.dtype)
    R = jnp.sqrt(0.5 * area * D) * jnp.linalg.cholesky(C).T @ G
    return {
        "R": R,
        "rest_angle": rest_angles * has,
        "scale": jnp.sqrt(stiffness) * d * has,
    }


def prepare_curved(rest, has, D, nu, rest_angles=None, stiffness=None):
    """:func:`prepare` for a 3D rest stencil (6, 3): the curvature map from the stencil
    developed flat (:func:`shelljax.restshape.develop_patch`, intrinsic to the rest shape)
    and rest angles ``θ̄ᵢ = θᵢ(rest) + rest_anglesᵢ``, so the energy measures
    ``II - II̅`` against the rest shape's own second fundamental form."""
    has = jnp.asarray(has, dtype=rest.dtype)
    extra = jnp.zeros(3, dtype=rest.dtype) if rest_angles is None else rest_angles
    theta = edge_angles(rest) * has + extra
    return prepare(develop_patch(rest, has), has, D, nu, theta, stiffness)


def shape_operator(x, rest, has, nu=0.0):
    """(2, 2) second fundamental form of one stencil x (6, 3) in the rest frame (diagnostics)."""
    d, G = curvature_map(rest, jnp.asarray(has, dtype=rest.dtype), nu)
    k = G @ (d * edge_angles(x) * has)
    return jnp.array([[k[0], k[1]], [k[1], k[2]]])


def residual(x, p):
    """(3,) residual ``R δ`` with ``energy = |residual|²`` (Gauss–Newton Hessians)."""
    return CHAIN.residual(x, p)  # the angles its chained derivatives differentiate


def angle_residual(th, p):
    """(3,) the residual of the edges' dihedral angles th (3,)."""
    return p["R"] @ (p["scale"] * (th - p["rest_angle"]))


def _hinge_angle(z, _):
    return dihedral_angle(jnp.reshape(z, (4, 3)))


#: the residual through its three dihedral angles (each on 12 of the stencil's 18
#: unknowns): element derivatives from the angles' own (:class:`shelljax.assembly.Chain`)
CHAIN = Chain(
    _hinge_angle,
    lambda p: jnp.zeros(3, p["scale"].dtype),
    angle_residual,
    tuple(tuple(3 * r + c for r in rows for c in range(3)) for rows in _HINGE_ROWS),
    nodes=4,
)


def energy(x, p):
    """Plate bending energy of one triangle; x: (6, 3) in stencil order."""
    r = residual(x, p)
    return r @ r


def face_edges(sheet) -> np.ndarray:
    """(m, 3) edge id (``sheet.edges`` row) of each triangle's edge i = (v_{i+1}, v_{i+2})."""
    f = np.arange(sheet.n_triangles)
    # edge i is half-edge k = i+1 (mod 3) of the triangle (t[f, k] -> t[f, k+1])
    heid = sheet._half_edge_to_edge
    return np.stack([heid[3 * f + (i + 1) % 3] for i in range(3)], axis=1)


def stencil(sheet) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stencils of a sheet's triangles.

    Returns:
        idx: (m, 6) node ids ``(v0, v1, v2, q0, q1, q2)``;
        has: (m, 3) 1.0 where edge i has a neighbour;
        hinge: (m, 3) hinge id of edge i (``sheet.hinges`` row), -1 on the boundary.
    """
    t = np.asarray(sheet.triangles)
    m = len(t)
    he = sheet._half_edges  # (3m, 2): half-edge 3f + k runs t[f, k] -> t[f, k+1]
    fe = face_edges(sheet)
    et = sheet.edge_triangles
    hinge_of_edge = -np.ones(len(sheet.edges), dtype=np.int64)
    hinge_of_edge[sheet.hinge_edges] = np.arange(len(sheet.hinge_edges))
    idx = np.concatenate([t, t], axis=1)
    has = np.zeros((m, 3))
    hid = -np.ones((m, 3), dtype=np.int64)
    f = np.arange(m)
    for i in range(3):
        e = fe[:, i]
        other = np.where(et[e, 0] == f, et[e, 1], et[e, 0])
        inner = other >= 0
        a, b = he[3 * f + (i + 1) % 3].T
        tri_o = t[np.maximum(other, 0)]
        q = tri_o.sum(1) - a - b  # the neighbour's vertex off the edge
        idx[inner, 3 + i] = q[inner]
        has[inner, i] = 1.0
        hid[inner, i] = hinge_of_edge[e[inner]]
    return idx, has, hid


def _params(scene, idx, P, xp):
    _, has, hid = stencil(scene.sheet)
    curved = "rest_shape" in P
    rest = xp.asarray(P["rest_shape"] if curved else P["rest"])
    D, nu = rigidity(P["kb"], P["lam"], P["mu"])
    h = np.maximum(hid, 0)
    inner = hid >= 0
    ra = xp.where(inner, xp.asarray(P["rest_angle"])[h], 0.0)
    st = xp.where(inner, xp.asarray(P["hinge_stiffness"])[h], 1.0)
    f = prepare_curved if curved else prepare
    return lift(f, (0, 0, None, None, 0, 0), rest[idx], xp.asarray(has), D, nu, ra, st)


TERM = Term(
    "midedge",
    energy,
    stencil=lambda scene: stencil(scene.sheet)[0] if scene.bending == "midedge" else None,
    params=_params,
    defaults=bending_defaults,
    reads=("rest", "rest_shape", "kb", "lam", "mu", "hinge_stiffness", "rest_angle"),
    fields=("rest_shape",),
    residual=residual,
    chain=CHAIN,
)
