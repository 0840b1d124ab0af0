"""Hand-derived derivatives of the element energies, in NumPy only (test oracles).

These implement the formulas of the thesis (sections 2.1-2.3; Tamstorf 2013 for the
hinge) independently of JAX, so the autodiff derivatives of ``shelljax.elements`` can
be checked against them. Nothing here imports JAX or shelljax.

Hinge notation (Tamstorf 2013, as repeated in thesis 2.2), mapped onto our stencil
``(x0, x1, x2, x3)`` with triangles T1 = (x0, x1, x2) and T2 = (x1, x0, x3), both
counter-clockwise at rest:

* edges ``e0 = x1 - x0, e1 = x2 - x0, e2 = x3 - x0, e3 = x2 - x1, e4 = x3 - x1``;
* normals ``n1 = e0 x e1`` (T1), ``n2 = e2 x e0`` (T2); both +z at rest;
* angles ``α1 = ∠(e0, e1)``, ``α2 = ∠(e0, e2)`` (at x0), ``α3 = ∠(-e0, e3)``,
  ``α4 = ∠(-e0, e4)`` (at x1);
* heights ``h_i = 2 A_T / |e_i|`` of the vertex opposite edge ``e_i`` in its triangle
  (``h1, h3`` in T1, ``h2, h4`` in T2), ``h01 = |n1|/|e0|``, ``h02 = |n2|/|e0|``;
* ``m̂_j``: unit in-plane normal of edge ``e_j`` pointing *out of* its triangle
  (``m̂1, m̂3, m̂01`` in T1; ``m̂2, m̂4, m̂02`` in T2).

The thesis does not reproduce Tamstorf's figure 2, so the directions of ``m̂`` and the
block layout (``H_ij`` placed at block row i, column j) were fixed once by comparing
with central differences of θ; every other choice of signs differs from them by O(1).
θ is ``atan2((n̂1 x n̂2)·ê0, n̂1·n̂2)``: negative when x2 and x3 move towards +n (both
wings up), which is the sign of Tamstorf's ``∇x2 θ = -n̂1/h01``.

The thesis' pin gradient (2.3) is written as a force (``w0i kp (p1 - p0)``); the
gradient of ``E_p = kp/2 |p1 - p0|²`` is its negative, which is what we return.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "theta",
    "theta_gradient",
    "theta_hessian",
    "hinge_weight",
    "hinge_energy",
    "hinge_gradient",
    "hinge_hessian",
    "membrane_energy",
    "membrane_gradient",
    "membrane_hessian",
    "spring_energy",
    "spring_gradient",
    "spring_hessian",
    "load_gradient",
    "gravity_gradient",
    "central_difference_gradient",
    "central_difference_hessian",
    "central_difference_points",
    "central_differences_from_values",
    "best_relative_error",
    "random_rotation",
    "hinge_config",
]


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.arctan2(np.linalg.norm(np.cross(a, b)), np.dot(a, b)))


# ---------------------------------------------------------------------------- hinge
def theta(x: np.ndarray) -> float:
    """Signed dihedral angle of a hinge x (4, 3) from normalised normals."""
    x = np.asarray(x, float)
    e0 = x[1] - x[0]
    n1 = _unit(np.cross(e0, x[2] - x[0]))
    n2 = _unit(np.cross(x[3] - x[0], e0))
    return float(np.arctan2(np.dot(np.cross(n1, n2), _unit(e0)), np.dot(n1, n2)))


def _hinge_geometry(x: np.ndarray) -> dict:
    x0, x1, x2, x3 = np.asarray(x, float)
    e = {0: x1 - x0, 1: x2 - x0, 2: x3 - x0, 3: x2 - x1, 4: x3 - x1}
    n1, n2 = np.cross(e[0], e[1]), np.cross(e[2], e[0])
    a1, a2 = np.linalg.norm(n1), np.linalg.norm(n2)  # twice the triangle areas
    L = np.linalg.norm(e[0])
    nh = {1: n1 / a1, 2: n2 / a2}
    alpha = {
        1: _angle(e[0], e[1]),
        2: _angle(e[0], e[2]),
        3: _angle(-e[0], e[3]),
        4: _angle(-e[0], e[4]),
    }
    h = {
        1: a1 / np.linalg.norm(e[1]),
        2: a2 / np.linalg.norm(e[2]),
        3: a1 / np.linalg.norm(e[3]),
        4: a2 / np.linalg.norm(e[4]),
        "01": a1 / L,
        "02": a2 / L,
    }
    # outward normal of a directed edge a -> b of a CCW triangle with normal n: (b - a) x n
    m = {
        "01": _unit(np.cross(x1 - x0, nh[1])),
        1: _unit(np.cross(x0 - x2, nh[1])),
        3: _unit(np.cross(x2 - x1, nh[1])),
        "02": _unit(np.cross(x0 - x1, nh[2])),
        2: _unit(np.cross(x3 - x0, nh[2])),
        4: _unit(np.cross(x1 - x3, nh[2])),
    }
    return {"n": nh, "alpha": alpha, "h": h, "m": m, "L": L}


def theta_gradient(x: np.ndarray) -> np.ndarray:
    """(12,) Tamstorf's gradient of θ (thesis 2.2), ordered (x0, x1, x2, x3)."""
    g = _hinge_geometry(x)
    n, a, h = g["n"], g["alpha"], g["h"]
    g0 = np.cos(a[3]) / h[3] * n[1] + np.cos(a[4]) / h[4] * n[2]
    g1 = np.cos(a[1]) / h[1] * n[1] + np.cos(a[2]) / h[2] * n[2]
    g2 = -n[1] / h["01"]
    g3 = -n[2] / h["02"]
    return np.concatenate([g0, g1, g2, g3])


def theta_hessian(x: np.ndarray) -> np.ndarray:
    """(12, 12) Tamstorf's Hessian of θ (thesis 2.2), ordered (x0, x1, x2, x3)."""
    g = _hinge_geometry(x)
    n, a, h, m, L = g["n"], g["alpha"], g["h"], g["m"], g["L"]

    def M(i, j, k):  # cos α_i / (h_i h_j) m̂_j n̂_kᵀ
        return np.cos(a[i]) / (h[i] * h[j]) * np.outer(m[j], n[k])

    def N(i, j):  # 1 / (h_0i h_j) n̂_i m̂_jᵀ
        return np.outer(n[i], m[j]) / (h[f"0{i}"] * h[j])

    def S(A):
        return A + A.T

    def B(i):
        return np.outer(n[i], m[f"0{i}"]) / L**2

    H = {
        (0, 0): S(M(3, 3, 1)) - B(1) + S(M(4, 4, 2)) - B(2),
        (0, 1): M(3, 1, 1) + M(1, 3, 1).T + B(1) + M(4, 2, 2) + M(2, 4, 2).T + B(2),
        (0, 2): M(3, "01", 1) - N(1, 3),
        (0, 3): M(4, "02", 2) - N(2, 4),
        (1, 1): S(M(1, 1, 1)) - B(1) + S(M(2, 2, 2)) - B(2),
        (1, 2): M(1, "01", 1) - N(1, 1),
        (1, 3): M(2, "02", 2) - N(2, 2),
        (2, 2): -S(N(1, "01")),
        (2, 3): np.zeros((3, 3)),
        (3, 3): -S(N(2, "02")),
    }
    out = np.zeros((12, 12))
    for i in range(4):
        for j in range(4):
            blk = H[(i, j)] if i <= j else H[(j, i)].T
            out[3 * i : 3 * i + 3, 3 * j : 3 * j + 3] = blk
    return out


def hinge_weight(rest: np.ndarray, kb: float, stiffness: float = 1.0) -> float:
    """``kb·stiffness·3|ē0|²/Ā`` of a rest hinge (4, 2), Ā the two rest triangle areas."""
    r = np.asarray(rest, float)

    def area(p, q, s):
        return 0.5 * abs((q - p)[0] * (s - p)[1] - (q - p)[1] * (s - p)[0])

    A = area(r[0], r[1], r[2]) + area(r[1], r[0], r[3])
    return kb * stiffness * 3.0 * float(np.sum((r[1] - r[0]) ** 2)) / A


def hinge_energy(x, weight, rest_angle=0.0) -> float:
    return weight * (theta(x) - rest_angle) ** 2


def hinge_gradient(x, weight, rest_angle=0.0) -> np.ndarray:
    """(12,) ``∇E_b = -k(θ - θ̄)∇θ`` with the thesis' ``k = -2·weight``."""
    k = -2.0 * weight
    return -k * (theta(x) - rest_angle) * theta_gradient(x)


def hinge_hessian(x, weight, rest_angle=0.0) -> np.ndarray:
    """(12, 12) ``H(E_b) = -k(θ - θ̄)H(θ) - k ∇θ∇θᵀ``."""
    k = -2.0 * weight
    gt = theta_gradient(x)
    return -k * (theta(x) - rest_angle) * theta_hessian(x) - k * np.outer(gt, gt)


# ---------------------------------------------------------------------------- membrane
def _membrane_parts(x, rest, lam, mu):
    x = np.asarray(x, float)
    r = np.asarray(rest, float)
    Dm = np.column_stack([r[1] - r[0], r[2] - r[0]])
    Dm_inv = np.linalg.inv(Dm)
    area = 0.5 * np.linalg.det(Dm)
    Ds = np.column_stack([x[1] - x[0], x[2] - x[0]])
    F = Ds @ Dm_inv  # (3, 2)
    E = 0.5 * (F.T @ F - np.eye(2))
    return F, E, Dm_inv, area


def membrane_energy(x, rest, lam, mu) -> float:
    """StVK ``Ā (λ/2 tr(E)² + μ tr(EᵀE))`` of a triangle x (3, 3), rest (3, 2)."""
    _, E, _, A = _membrane_parts(x, rest, lam, mu)
    return A * (0.5 * lam * np.trace(E) ** 2 + mu * np.sum(E * E))


def _ds_to_nodes(G: np.ndarray) -> np.ndarray:
    """Map a (3, 2) derivative w.r.t. ``Ds = [x1 - x0, x2 - x0]`` to (9,) nodal values."""
    return np.concatenate([-G[:, 0] - G[:, 1], G[:, 0], G[:, 1]])


def membrane_gradient(x, rest, lam, mu) -> np.ndarray:
    """(9,) gradient ``Ā P Dm⁻ᵀ`` mapped to nodes, with ``P = F(2μE + λ tr(E) I)``."""
    F, E, Dm_inv, A = _membrane_parts(x, rest, lam, mu)
    P = F @ (2.0 * mu * E + lam * np.trace(E) * np.eye(2))
    return _ds_to_nodes(A * P @ Dm_inv.T)


def membrane_hessian(x, rest, lam, mu) -> np.ndarray:
    """(9, 9) Hessian from the differential of P, column by column.

    ``dF = dDs Dm⁻¹``, ``dE = sym(Fᵀ dF)``, ``dS = 2μ dE + λ tr(dE) I``,
    ``dP = dF S + F dS``; column j is ``Ā dP Dm⁻ᵀ`` for the unit displacement j.
    """
    F, E, Dm_inv, A = _membrane_parts(x, rest, lam, mu)
    S = 2.0 * mu * E + lam * np.trace(E) * np.eye(2)
    H = np.zeros((9, 9))
    for j in range(9):
        dx = np.zeros((3, 3))
        dx.flat[j] = 1.0
        dDs = np.column_stack([dx[1] - dx[0], dx[2] - dx[0]])
        dF = dDs @ Dm_inv
        dE = 0.5 * (F.T @ dF + dF.T @ F)
        dS = 2.0 * mu * dE + lam * np.trace(dE) * np.eye(2)
        dP = dF @ S + F @ dS
        H[:, j] = _ds_to_nodes(A * dP @ Dm_inv.T)
    return H


# ---------------------------------------------------------------------------- springs
def spring_energy(x, w, target, k) -> float:
    """``k/2 |Σ wᵢ xᵢ - target|²``; a pin is ``w = (w0, -w1)``, target 0 (thesis 2.3)."""
    d = np.asarray(w) @ np.asarray(x, float) - np.asarray(target)
    return 0.5 * k * float(d @ d)


def spring_gradient(x, w, target, k) -> np.ndarray:
    """(3k,) ``∇_i = k wᵢ (p - target)``; for a pin ``∇_0i = -w0i kp (p1 - p0)``."""
    w = np.asarray(w, float)
    d = w @ np.asarray(x, float) - np.asarray(target)
    return (k * w[:, None] * d[None, :]).ravel()


def spring_hessian(x, w, target, k) -> np.ndarray:
    """(3k, 3k) ``H_ij = k wᵢ wⱼ I`` (signs from the signed weights, as in thesis 2.3)."""
    w = np.asarray(w, float)
    return np.kron(k * np.outer(w, w), np.eye(3))


def load_gradient(w, f) -> np.ndarray:
    """(3k,) gradient of ``-f·Σ wᵢ xᵢ``: ``-wᵢ f``."""
    return (-np.asarray(w, float)[:, None] * np.asarray(f, float)[None, :]).ravel()


def gravity_gradient(rest, density, g) -> np.ndarray:
    """(9,) gradient of the lumped gravity potential: ``-ρĀ g / 3`` per corner."""
    r = np.asarray(rest, float)
    d1, d2 = r[1] - r[0], r[2] - r[0]
    A = 0.5 * (d1[0] * d2[1] - d1[1] * d2[0])
    return np.tile(-density * A * np.asarray(g, float) / 3.0, 3)


# ---------------------------------------------------------------------------- helpers
def central_difference_gradient(f, x: np.ndarray, h: float) -> np.ndarray:
    """Central differences of a scalar f at x (any shape), step h; same shape as x."""
    x = np.asarray(x, float)
    g = np.zeros(x.size)
    for i in range(x.size):
        a, b = x.copy().ravel(), x.copy().ravel()
        a[i] += h
        b[i] -= h
        g[i] = (f(a.reshape(x.shape)) - f(b.reshape(x.shape))) / (2 * h)
    return g.reshape(x.shape)


def central_difference_hessian(grad, x: np.ndarray, h: float) -> np.ndarray:
    """(N, N) central differences of a gradient function grad(x) -> (N,) at x."""
    x = np.asarray(x, float)
    cols = []
    for i in range(x.size):
        a, b = x.copy().ravel(), x.copy().ravel()
        a[i] += h
        b[i] -= h
        cols.append(
            (np.ravel(grad(a.reshape(x.shape))) - np.ravel(grad(b.reshape(x.shape)))) / (2 * h)
        )
    return np.array(cols).T


def central_difference_points(x: np.ndarray, steps) -> np.ndarray:
    """(S, N, 2, *x.shape) the points ``x ± h eᵢ`` for each step h and each of N = x.size
    coordinates, to evaluate in one batch (see :func:`central_differences_from_values`)."""
    x = np.asarray(x, float)
    eye = np.eye(x.size).reshape(x.size, *x.shape)
    sign = np.array([1.0, -1.0]).reshape(1, 2, *([1] * x.ndim))
    return np.stack([x + h * sign * eye[:, None] for h in steps])


def central_differences_from_values(values: np.ndarray, steps) -> list[np.ndarray]:
    """Central differences from values (S, N, 2, *v) at :func:`central_difference_points`.

    Returns, per step, an array (*v, N): the gradient (N,) of a scalar, or the Jacobian
    (K, N) of a vector function (K,) such as a gradient, i.e. its Hessian.
    """
    values = np.asarray(values, float)
    return [
        np.moveaxis((values[s, :, 0] - values[s, :, 1]) / (2 * h), 0, -1)
        for s, h in enumerate(steps)
    ]


def best_relative_error(exact: np.ndarray, approx_by_step: list[np.ndarray]) -> float:
    """Smallest ``|approx - exact| / max(|exact|, tiny)`` over step sizes (max-norms)."""
    scale = max(float(np.abs(exact).max()), 1e-300)
    return min(float(np.abs(np.asarray(a) - exact).max()) / scale for a in approx_by_step)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """(3, 3) a uniformly random proper rotation (QR of a Gaussian matrix)."""
    Q, R = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = Q * np.sign(np.diag(R))
    if np.linalg.det(Q) < 0:
        Q[:, 0] = -Q[:, 0]
    return Q


def hinge_config(angle: float, rest: np.ndarray | None = None) -> np.ndarray:
    """(4, 3) the rest hinge (4, 2) with the wing of x3 rotated about the edge so θ = angle.

    The edge is x0 -> x1; x2's wing stays in the plane z = 0. A positive ``angle``
    turns x3 towards -z, which makes θ positive (see the module docstring).
    """
    r = (
        np.array([[0.0, 0.0], [1.0, 0.0], [0.4, 0.8], [0.7, -0.9]])
        if rest is None
        else np.asarray(rest, float)
    )
    x = np.column_stack([r, np.zeros(4)])
    e = _unit(x[1] - x[0])
    v = x[3] - x[0]
    # Rodrigues' rotation of x3 about the edge axis ê0 by +angle (x3 has y < 0)
    c, s = np.cos(angle), np.sin(angle)
    v = v * c + np.cross(e, v) * s + e * np.dot(e, v) * (1 - c)
    x[3] = x[0] + v
    return x
