"""Physical units: map Young's modulus, Poisson ratio, thickness and density to the
model's λ, μ, kb, area density and gravity (:func:`from_physical`), and paper presets.

Membrane (plane stress). A plate of thickness t of an isotropic StVK material with
3D Lamé constants (λ₃, μ₃) in plane stress (σ₃₃ = 0 eliminates the normal strain:
E₃₃ = -λ₃ tr(E)/(λ₃ + 2μ₃)) stores, per unit mid-surface area,

    W = t (λ_ps/2 tr(E)² + μ₃ tr(EᵀE)),   λ_ps = 2λ₃μ₃/(λ₃ + 2μ₃) = Y ν/(1 - ν²),

with μ₃ = Y/(2(1 + ν)). The model's membrane energy is ``A (λ/2 tr(E)² + μ tr(EᵀE))``
per triangle, so ``λ = t Y ν/(1 - ν²)`` and ``μ = t Y/(2(1 + ν))`` (N/m).

Bending. A Kirchhoff plate bent into a cylinder of curvature κ stores ``(D/2) κ²``
per unit area, ``D = Y t³/(12(1 - ν²))``. The thesis' hinge energy
``kb 3|ē|²/Ā θ²`` is not calibrated to a continuum plate; its energy density on a
cylinder is ``c kb κ²`` with a ratio c that depends on the mesh pattern and on the
bending direction φ (angle between the curvature direction and the template's x
axis). :func:`bending_ratio` measures c numerically (the exact cylinder embedding of a
large flat mesh, hinge energy of an interior window of whole periodic cells, κh → 0);
the results are exact to the digits shown:

============  =====  =====  =====  =====  ======  ======  =====
pattern       0°     15°    30°    45°    120°    135°    90°
============  =====  =====  =====  =====  ======  ======  =====
regular       3      5.25   7.85   9      2.65    3       3
alternating   3      3.375  4.125  4.5    4.125   4.5     3
equilateral   3      3      3      3      3       3       3
============  =====  =====  =====  =====  ======  ======  =====

So along the template's axes every pattern gives c = 3 and the equilateral pattern
is isotropic; regular meshes are up to 3x and alternating ones 1.5x too stiff across
their diagonals. :func:`from_physical` uses ``kb = D/(2c)`` with c = 3
(:data:`BENDING_RATIO`), exact for axis-aligned bending on every pattern and for any
direction on equilateral meshes. The hinge model has no Poisson coupling: for doubly
curved bending it is not a Kirchhoff plate, whatever kb.

Units. Template coordinates are in units of ``length_unit`` metres (the default
sheet, ``Scene.rectangle()`` = A4 as 2.1 x 3.0, is in decimetres: 0.1); energies in
joules. Hence λ, μ scale by ``length_unit²``, kb is scale-free, the area density
is ``ρ t length_unit²`` (kg per model area) and gravity is ``g length_unit`` (so that
``m g z`` is in joules with z in model units).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .errors import SceneError

__all__ = [
    "Material",
    "BENDING_RATIO",
    "bending_ratio",
    "plate_constants",
    "from_physical",
    "paper_80gsm",
    "cardstock_250gsm",
]


@dataclass(frozen=True)
class Material:
    """Material constants (the thesis' values by default; units are the sheet's).

    lam, mu: Lamé parameters of the StVK membrane; kb: hinge bending stiffness;
    kp: pin spring stiffness; kd: drag spring stiffness; density: area density;
    g: gravity vector, used only when the scene turns gravity on.
    """

    lam: float = 0.5
    mu: float = 750.0
    kb: float = 0.0008
    kp: float = 100.0
    kd: float = 100.0
    density: float = 1.0
    g: tuple[float, float, float] = (0.0, 0.0, -9.81)

    def __post_init__(self):
        for name in ("lam", "mu", "kb", "kp", "kd", "density"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise SceneError(f"material.{name} must be a number, got {v!r}")
            if not np.isfinite(v) or v < 0:
                raise SceneError(f"material.{name} must be finite and >= 0, got {v}")
            object.__setattr__(self, name, float(v))
        g = tuple(float(v) for v in np.asarray(self.g, dtype=float).ravel())
        if len(g) != 3 or not all(np.isfinite(g)):
            raise SceneError(f"material.g must be 3 finite numbers, got {self.g}")
        object.__setattr__(self, "g", g)

    @classmethod
    def from_physical(cls, young, poisson, thickness, density, g=9.81, **kw) -> Material:
        """Material from SI constants; see :func:`from_physical`."""
        return from_physical(young, poisson, thickness, density, g, **kw)

    @classmethod
    def paper_80gsm(cls, **kw) -> Material:
        """80 g/m² office paper; see :func:`paper_80gsm`."""
        return paper_80gsm(**kw)

    @classmethod
    def cardstock_250gsm(cls, **kw) -> Material:
        """250 g/m² card; see :func:`cardstock_250gsm`."""
        return cardstock_250gsm(**kw)


#: hinge energy density on a cylinder / (kb κ²), bending along the template axes
BENDING_RATIO = {"regular": 3.0, "alternating": 3.0, "equilateral": 3.0}


@lru_cache(maxsize=64)
def bending_ratio(
    pattern: str = "regular", angle: float = 0.0, n: int = 24, kappa: float = 0.01
) -> float:
    """Measured c with hinge energy density = c kb κ² on a cylinder of curvature ``kappa``.

    Args:
        pattern: mesh pattern of :meth:`Sheet.rectangle`.
        angle: bending direction φ in radians (the curvature direction's angle to x).
        n: cells across the unit-width test sheet (the window is n/2 cells wide).
    """
    import jax

    from .elements import hinge
    from .mesh import Sheet

    eq = pattern == "equilateral"
    dx = 1.0 / n
    dy = dx * np.sqrt(3.0) / 2.0 if eq else dx
    ny = 2 * n if eq else n
    sh = Sheet.rectangle(1.0, ny * dy, n, ny, pattern)
    v = sh.vertices
    d = np.array([np.cos(angle), np.sin(angle)])
    t = np.array([-d[1], d[0]])
    u, w = v @ d, v @ t
    R = 1.0 / kappa
    # isometric embedding: arc length u along the curvature direction is preserved
    x = (
        (R * np.sin(u / R))[:, None] * np.r_[d, 0.0]
        + w[:, None] * np.r_[t, 0.0]
        + (R * (1.0 - np.cos(u / R)))[:, None] * np.array([0.0, 0.0, 1.0])
    )
    hs = sh.hinges
    p = jax.vmap(hinge.prepare, (0, None))(v[hs], 1.0)
    th = np.asarray(jax.vmap(hinge.dihedral_angle)(x[hs]))
    e = np.asarray(p["weight"]) * th**2
    mid = 0.5 * (v[hs[:, 0]] + v[hs[:, 1]])
    # window of whole periodic cells, offset so that no edge midpoint is on its border
    m = n // 2
    mx, my = m, (2 * m if eq else m)
    ax = (n // 4) * dx + dx / 8
    ay = 2 * (ny // 8) * dy + dy / 8
    win = (mid[:, 0] > ax) & (mid[:, 0] < ax + mx * dx)
    win &= (mid[:, 1] > ay) & (mid[:, 1] < ay + my * dy)
    return float(e[win].sum() / (mx * dx * my * dy) / kappa**2)


def plate_constants(young: float, poisson: float, thickness: float) -> dict[str, float]:
    """SI sheet constants: ``lam``, ``mu`` (N/m, plane stress × t) and ``D`` (J)."""
    Y, nu, t = float(young), float(poisson), float(thickness)
    if not (Y > 0 and t > 0 and -1.0 < nu < 0.5):
        raise ValueError(
            f"need young > 0, thickness > 0 and -1 < poisson < 0.5, got {Y}, {t}, {nu}"
        )
    return {
        "lam": t * Y * nu / (1.0 - nu**2),
        "mu": t * Y / (2.0 * (1.0 + nu)),
        "D": Y * t**3 / (12.0 * (1.0 - nu**2)),
    }


def from_physical(
    young: float,
    poisson: float,
    thickness: float,
    density: float,
    g: float = 9.81,
    *,
    length_unit: float = 0.1,
    pattern: str = "regular",
    **overrides,
):
    """A :class:`Material` from physical constants (SI units).

    Args:
        young: Young's modulus Y (Pa); poisson: ν; thickness: t (m);
        density: volumetric density ρ (kg/m³; area density is ρ t);
        g: gravitational acceleration (m/s²), acting along -z;
        length_unit: metres per template length unit (0.1: the A4 default sheet);
        pattern: mesh pattern, selects the bending ratio in :data:`BENDING_RATIO`;
        **overrides: other :class:`Material` fields (``kp``, ``kd``) as given.

    Returns:
        Material with ``lam = t Y ν/(1-ν²) L²``, ``mu = t Y/(2(1+ν)) L²``,
        ``kb = D/(2c)``, ``density = ρ t L²``, ``g = (0, 0, -g L)`` (L = length_unit).
    """
    if pattern not in BENDING_RATIO:
        raise ValueError(f"unknown pattern {pattern!r}; use one of {sorted(BENDING_RATIO)}")
    if not (density > 0 and length_unit > 0 and np.isfinite(g)):
        raise ValueError(
            f"need density > 0, length_unit > 0, finite g; got {density}, {length_unit}, {g}"
        )
    c = plate_constants(young, poisson, thickness)
    L2 = length_unit**2
    return Material(
        lam=c["lam"] * L2,
        mu=c["mu"] * L2,
        kb=c["D"] / (2.0 * BENDING_RATIO[pattern]),
        density=density * thickness * L2,
        g=(0.0, 0.0, -g * length_unit),
        **overrides,
    )


def paper_80gsm(**kw):
    """Office copy paper, 80 g/m²: t = 0.1 mm, Y = 4 GPa, ν = 0.3, ρ = 800 kg/m³.

    (Y is a typical machine/cross-direction mean; D ≈ 0.37 mN·m.) Keyword arguments
    go to :func:`from_physical` (``length_unit``, ``pattern``, ``kp``, ...).
    """
    return from_physical(4.0e9, 0.3, 1.0e-4, 800.0, **kw)


def cardstock_250gsm(**kw):
    """Card stock, 250 g/m²: t = 0.3 mm, Y = 3.5 GPa, ν = 0.3, ρ ≈ 833 kg/m³."""
    return from_physical(3.5e9, 0.3, 3.0e-4, 250e-3 / 3.0e-4, **kw)
