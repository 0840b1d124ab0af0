"""Mid-edge bending with one director unknown per edge: consistent on every mesh.

The rotation-free mid-edge model (:mod:`.midedge`) fits a shape operator per triangle
from its three dihedral angles; its energies are exact but its forces are not on
non-translation-invariant meshes (the alternating pattern, Delaunay meshes), where
solutions do not converge. This element follows the mid-edge formulation with edge
degrees of freedom (Weischedel, Grinspun & Schröder 2012; Chen et al. 2018, the "sin"
variant of libshell): every edge e carries a unit director ``nₑ`` orthogonal to it, the
faces' average normal rotated about the edge by an unknown angle ``φₑ``. Minimising over
``φ`` lets each triangle see the normal field the surface really has at its edge
midpoints, which is what makes constant-curvature states discrete equilibria
(``tests/elements/test_midedge_dof.py``).

Per triangle ``(p0, p1, p2)`` (edge i opposite pᵢ, traversed ``p_{i+1} → p_{i+2}``): the
director of edge i makes the angle ``ψᵢ = θᵢ/2 + σᵢφₑ`` with the face normal, towards
the face's interior (θᵢ: the signed dihedral angle of :func:`.midedge.edge_angles`, 0 on
a free edge; σᵢ = ±1: whether the face runs along the edge's global orientation, so the
two faces see one director). With the Crouzeix–Raviart interpolation of the directors
(``n(ξ) = Σ nᵢ (1 - 2λᵢ(ξ))``) the second fundamental form ``II = -∂x·∂n`` in the
triangle's edge basis ``(p1 - p0, p2 - p0)`` is

    ``II = 2 [[h0 + h1, h0], [h0, h0 + h2]]``, ``hᵢ = nᵢ · (pᵢ - p_{i+1}) = dᵢ sin ψᵢ``

(``dᵢ``: the current height of pᵢ over edge i); exact for every quadratic surface when
the directors are its normals. The energy is the isotropic Kirchhoff plate energy of
:mod:`.midedge` with the rest metric, ``E = Ā·D/2·((1-ν)|M|² + ν tr(M)²)``,
``M = ā⁻¹(II - II̅)`` (D, ν from :func:`.midedge.rigidity`), and ``II̅`` is II of the rest
shape with ``φ = 0`` (so a shell at rest, with its directors at the average normals,
has zero energy and gradient).

Free edges: a boundary edge's angle φ belongs to its one face and is free (the natural
free-edge condition). Creases and fold lines: a rest angle ``θ̄ₑ`` enters as
``ψ̄ = θ̄ₑ/2`` (on top of the rest shape's), a stiffness factor ``sₑ`` scales the edge's
``hᵢ - h̄ᵢ`` by ``√sₑ`` (an approximation, as in :mod:`.midedge`; ``sₑ = 1`` is the plate).
``sin`` keeps every rotation finite (a crease folded flat, ψ = π/2, included); the
energy is stationary in φ also where ``cos ψ = 0``, which minimisation from φ = 0 does
not reach in practice.

Unknowns: the edge angles are stored in *auxiliary nodes* of the state (see
:func:`shelljax.elements.aux_nodes`): edge e is component ``e % 3`` of node
``n + e // 3`` (flat state id ``3n + e``), so the global state is ``(n + ⌈E/3⌉, 3)``;
:class:`shelljax.model.Model` carries them and users only see x (n, 3). Each angle is a
*scalar unknown* of the assembler (:class:`shelljax.assembly.ElementSet`): it couples
to its two faces' stencils only, not to the angles it shares a node with.

Stencil (7, 3): rows ``(v0, v1, v2, q0, q1, q2)``, the triangle and its neighbours'
opposite vertices as in :mod:`.midedge`, then one row ``(φ0, φ1, φ2)``, the angles of
its edges 0, 1, 2.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..assembly import Chain
from ..restshape import triangle_frame
from . import midedge
from .base import Term, lift
from .hinge import bending_defaults, dihedral_angle
from .midedge import _NEXT, edge_angles, face_edges, rigidity
from .midedge import stencil as midedge_stencil

__all__ = [
    "energy",
    "residual",
    "prepare",
    "stencil",
    "n_aux",
    "heights",
    "scalars",
    "second_form",
    "edge_height",
    "curvature_residual",
    "CHAIN",
    "TERM",
]

NAME = "midedge_dof"


def n_aux(sheet) -> int:
    """Auxiliary nodes of a sheet: its E edge angles, three to a node."""
    return -(-len(sheet.edges) // 3)


def _height(x, i):
    """Height of x[i] over the line through edge i of the triangle x[:3]; pure JAX."""
    j, k = _NEXT[i]
    t = x[k] - x[j]
    r = x[i] - x[j]
    c = jnp.cross(t, r)
    return jnp.sqrt(jnp.dot(c, c) / jnp.dot(t, t))


def edge_height(z, pp):
    """``h = d sin ψ`` of one edge of a triangle (see the module docstring).

    z: (13,) the hinge ``(vⱼ, vₖ, vᵢ, qᵢ)`` of edge i = vⱼvₖ flattened, then φ;
    pp: (2,) ``(has, sign)`` of the edge.
    """
    y = jnp.reshape(z[:12], (4, 3))
    th = dihedral_angle(y) * pp[0]  # a boundary edge's (q = v: folded, ±π) ignored
    return _height(y, 2) * jnp.sin(0.5 * th + pp[1] * z[12])


# the local unknowns of edge i's height in a stencil (7, 3) flattened: those of its
# dihedral angle in "midedge" (the hinge's rows v_{i+1}, v_{i+2}, vᵢ, qᵢ), then φᵢ (row 6,
# component i)
_EDGE_DOFS = tuple(d + (18 + i,) for i, d in enumerate(midedge.CHAIN.dofs))


def _edge_params(p):
    return jnp.stack([p["has"], p["sign"]], axis=-1)  # (3, 2)


def heights(x, p):
    """(3,) ``hᵢ = dᵢ sin ψᵢ`` of a stencil x (7, 3) (see the module docstring)."""
    return CHAIN.parts(x, p)


def second_form(h):
    """(3,) ``(IIuu, IIuv, IIvv)`` in the edge basis from the heights h (3,)."""
    return 2.0 * jnp.stack([h[0] + h[1], h[0], h[0] + h[2]])


def curvature_residual(h, p):
    """(3,) the residual of the heights h (3,): ``energy = |r|²``."""
    k = second_form(p["w"] * (h - p["rest_h"]))
    K = jnp.array([[k[0], k[1]], [k[1], k[2]]])
    Ko = p["Binv"].T @ K @ p["Binv"]  # in an orthonormal frame of the rest triangle
    return p["R"] @ jnp.stack([Ko[0, 0], Ko[0, 1], Ko[1, 1]])


#: the residual through its three edge heights: element derivatives from the heights'
#: own (13 unknowns each, of the stencil's 21), see :class:`shelljax.assembly.Chain`
CHAIN = Chain(edge_height, _edge_params, curvature_residual, _EDGE_DOFS, nodes=4)


def residual(x, p):
    """(3,) residual r with ``energy = |r|²`` (Gauss–Newton Hessians)."""
    return CHAIN.residual(x, p)


def energy(x, p):
    """Plate bending energy of one triangle; x: (7, 3) in stencil order."""
    r = residual(x, p)
    return r @ r


def prepare(rest, has, sign, D, nu, rest_angles, stiffness):
    """Per-triangle parameters from the rest stencil.

    Args:
        rest: (6, 3) rest positions of the stencil's nodes (flat rest: z = 0);
            boundary ``qᵢ`` entries are ignored.
        has: (3,) 1.0 where edge i has a neighbour; sign: (3,) σᵢ.
        D, nu: plate rigidity and Poisson ratio.
        rest_angles: (3,) crease rest angles θ̄ᵢ added to the rest shape's (0: none).
        stiffness: (3,) per-edge factors sᵢ ≥ 0.
    Returns:
        dict: ``R`` (3, 3) with ``E = |R k|²`` on the orthonormal-frame II;
        ``Binv`` (2, 2) the inverse rest edge basis; ``rest_h`` (3,); ``w`` (3,) ``√sᵢ``;
        ``has``, ``sign``.
    """
    v = triangle_frame(rest[:3])  # (3, 2), CCW
    B = jnp.stack([v[1] - v[0], v[2] - v[0]], axis=1)
    area = 0.5 * (B[0, 0] * B[1, 1] - B[0, 1] * B[1, 0])
    C = jnp.array([[1.0, 0.0, nu], [0.0, 2.0 * (1.0 - nu), 0.0], [nu, 0.0, 1.0]], dtype=rest.dtype)
    R = jnp.sqrt(0.5 * area * D) * jnp.linalg.cholesky(C).T
    th = edge_angles(rest) * has + rest_angles * has
    d = jnp.stack([_height(rest, i) for i in range(3)])
    return {
        "R": R,
        "Binv": jnp.linalg.inv(B),
        "rest_h": d * jnp.sin(0.5 * th),
        "w": jnp.sqrt(stiffness),
        "has": has,
        "sign": sign,
    }


def scalars(sheet) -> np.ndarray:
    """(m, 3) flat state ids ``3n + e`` of the angles of each triangle's edges 0, 1, 2."""
    return 3 * sheet.n_nodes + face_edges(sheet)


def stencil(sheet) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Stencils of a sheet's triangles.

    Returns:
        idx: (m, 6) node ids ``(v0, v1, v2, q0, q1, q2)`` (as :func:`.midedge.stencil`);
        scalars: (m, 3) flat state ids ``3n + e`` of the angles of edges 0, 1, 2;
        has: (m, 3); hinge: (m, 3) hinge id of edge i or -1 (as :func:`.midedge.stencil`);
        sign: (m, 3) +1 where the face runs along the edge's orientation, else -1.
    """
    idx6, has, hid = midedge_stencil(sheet)
    e = face_edges(sheet)  # (m, 3)
    t = np.asarray(sheet.triangles)
    nxt = np.array(_NEXT)
    along = t[:, nxt[:, 0]] == np.asarray(sheet.edges)[e, 0]
    sign = np.where(along, 1.0, -1.0)
    return idx6, 3 * sheet.n_nodes + e, has, hid, sign


def _params(scene, idx, P, xp):
    _, _, has, hid, sign = stencil(scene.sheet)
    if "rest_shape" in P:
        rest = xp.asarray(P["rest_shape"])[idx]
    else:
        r2 = xp.asarray(P["rest"])[idx]
        rest = xp.concatenate([r2, xp.zeros(r2.shape[:2] + (1,))], axis=2)
    D, nu = rigidity(P["kb"], P["lam"], P["mu"])
    h = np.maximum(hid, 0)
    inner = hid >= 0
    ra = xp.where(inner, xp.asarray(P["rest_angle"])[h], 0.0)
    st = xp.where(inner, xp.asarray(P["hinge_stiffness"])[h], 1.0)
    return lift(
        prepare,
        (0, 0, 0, None, None, 0, 0),
        rest,
        xp.asarray(has),
        xp.asarray(sign),
        D,
        nu,
        ra,
        st,
    )


def _uses(scene) -> bool:
    return scene.bending == NAME


TERM = Term(
    NAME,
    energy,
    stencil=lambda scene: stencil(scene.sheet)[0] if _uses(scene) else None,
    scalars=lambda scene: scalars(scene.sheet),
    params=_params,
    defaults=bending_defaults,
    reads=("rest", "rest_shape", "kb", "lam", "mu", "hinge_stiffness", "rest_angle"),
    fields=("rest_shape",),
    residual=residual,
    translation_invariant=True,
    chain=CHAIN,
    aux=lambda scene: n_aux(scene.sheet) if _uses(scene) else 0,
)
