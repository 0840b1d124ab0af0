"""Physical units (shelljax.materials): plate formulas, units, calibration table."""

import numpy as np
import pytest

import shelljax as sj
from shelljax.materials import BENDING_RATIO, bending_ratio, from_physical, plate_constants


def test_plane_stress_constants_and_units():
    Y, nu, t, rho = 4e9, 0.3, 1e-4, 800.0
    m = sj.Material.from_physical(Y, nu, t, rho, length_unit=1.0)
    # 3D Lamé constants -> plane stress: λ_ps = 2λμ/(λ+2μ)
    lam3, mu3 = Y * nu / ((1 + nu) * (1 - 2 * nu)), Y / (2 * (1 + nu))
    assert m.lam == pytest.approx(t * 2 * lam3 * mu3 / (lam3 + 2 * mu3), rel=1e-12)
    assert m.mu == pytest.approx(t * mu3, rel=1e-12)
    D = Y * t**3 / (12 * (1 - nu**2))
    assert m.kb == pytest.approx(D / 6.0, rel=1e-12)
    assert m.density == pytest.approx(rho * t) and m.g == (0.0, 0.0, -9.81)
    dm = sj.Material.from_physical(Y, nu, t, rho)  # decimetre template units
    assert dm.mu == pytest.approx(m.mu * 0.01) and dm.kb == pytest.approx(m.kb)
    assert dm.density == pytest.approx(m.density * 0.01) and dm.g[2] == pytest.approx(-0.981)
    paper = sj.Material.paper_80gsm()
    assert paper.density == pytest.approx(0.080 * 0.01)  # 80 g/m² in kg per dm²
    assert plate_constants(4e9, 0.3, 1e-4)["D"] == pytest.approx(3.663e-4, rel=1e-3)
    assert sj.Material.cardstock_250gsm().kb > 20 * paper.kb
    assert from_physical(Y, nu, t, rho, kp=5.0).kp == 5.0


@pytest.mark.parametrize("bad", [(-1, 0.3, 1e-4, 800), (4e9, 0.5, 1e-4, 800), (4e9, 0.3, 0, 800)])
def test_bad_physical_constants_raise(bad):
    with pytest.raises(ValueError):
        from_physical(*bad)
    with pytest.raises(ValueError, match="pattern"):
        from_physical(4e9, 0.3, 1e-4, 800, pattern="hex")


@pytest.mark.parametrize("pattern", ["regular", "alternating", "equilateral"])
def test_bending_calibration_table(pattern):
    """The table used by from_physical is what the cylinder measurement gives."""
    for angle in (0.0, np.pi / 2):
        assert bending_ratio(pattern, angle) == pytest.approx(BENDING_RATIO[pattern], rel=1e-6)
    # independent of the curvature (small κh) and of the resolution
    assert bending_ratio(pattern, 0.0, n=16, kappa=0.02) == pytest.approx(
        BENDING_RATIO[pattern], rel=1e-3
    )
    diag = bending_ratio(pattern, np.pi / 4)
    expect = {"regular": 9.0, "alternating": 4.5, "equilateral": 3.0}[pattern]
    assert diag == pytest.approx(expect, rel=1e-3)


def test_cylinder_energy_equals_plate_energy():
    """A from_physical material on the cylinder stores (D/2) κ² per area (interior)."""
    m = sj.Material.from_physical(4e9, 0.3, 1e-4, 800.0, pattern="equilateral")
    D = plate_constants(4e9, 0.3, 1e-4)["D"]
    c = bending_ratio("equilateral", 0.3)
    assert m.kb * c == pytest.approx(D / 2, rel=1e-6)
