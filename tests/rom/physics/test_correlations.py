"""Closed-form physics against hand-checked values and limiting cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

import rom.physics.correlations as cr
from rom.physics.gas import air_density, air_viscosity


def test_air_properties_hand_values():
    # 101325 Pa * 0.0289644 kg/mol / (8.314462618 J/mol/K * 293.15 K) = 1.20410 kg/m3
    assert air_density(293.15, 101325.0) == pytest.approx(1.20410, rel=1e-4)
    # Sutherland at 293.15 K: 1.716e-5 (293.15/273.15)^1.5 (383.55/403.55) = 1.8133e-5 Pa s;
    # tabulated air viscosity at 20 C is 1.81e-5 Pa s (VDI Heat Atlas)
    assert air_viscosity(293.15) == pytest.approx(1.8133e-5, rel=1e-3)
    assert air_viscosity(273.15) == pytest.approx(1.716e-5, rel=1e-12)
    with pytest.raises(ValueError, match="T > 0"):
        air_density(-1.0, 1e5)


def test_ergun_hand_value():
    # u0 = 1 m/s, d = 0.01 m, eps = 0.4, rho = 1.2, mu = 1.8e-5:
    # viscous 150*1.8e-5*1*0.36/(1e-4*0.064) = 151.875; inertial 1.75*1.2*0.6/(0.01*0.064) = 1968.75
    got = cr.ergun_pressure_gradient(1.0, 0.01, 0.4, 1.2, 1.8e-5)
    assert float(got) == pytest.approx(151.875 + 1968.75, rel=1e-12)
    # odd in u0, and the inverse recovers the velocity
    assert float(cr.ergun_pressure_gradient(-1.0, 0.01, 0.4, 1.2, 1.8e-5)) == pytest.approx(
        -float(got)
    )
    assert float(cr.ergun_superficial_velocity(got, 0.01, 0.4, 1.2, 1.8e-5)) == pytest.approx(1.0)


def test_pressure_drop_dr_pellet_hand_values():
    # DR pellets, eps = 0.42, d_eff = 13.4 mm, air: Ergun 343 / 1301 Pa/m and
    # Eisfeld-Schnitzlein (D_h = 0.48 m) 277 / 1034 Pa/m at u0 = 0.5 / 1.0 m/s.
    rho, mu = 1.204, 1.81e-5
    ergun = cr.ergun_pressure_gradient(np.array([0.5, 1.0]), 0.0134, 0.42, rho, mu)
    es = cr.eisfeld_schnitzlein_pressure_gradient(np.array([0.5, 1.0]), 0.0134, 0.42, rho, mu, 0.48)
    np.testing.assert_allclose(ergun, [343.0, 1301.0], rtol=0.01)
    np.testing.assert_allclose(es, [277.0, 1034.0], rtol=0.01)


def test_eisfeld_schnitzlein_unconfined_limit():
    # D -> infinity: A_w -> 1, B_w -> k2^2, i.e. Ergun's form with 154 and 1/0.87^2
    u, d, eps, rho, mu = 0.8, 0.012, 0.4, 1.2, 1.8e-5
    es = float(cr.eisfeld_schnitzlein_pressure_gradient(u, d, eps, rho, mu, 1e9))
    expected = (
        154.0 * mu * u * (1 - eps) ** 2 / (d**2 * eps**3)
        + rho * u**2 * (1 - eps) / (d * eps**3) / 0.87**2
    )
    assert es == pytest.approx(expected, rel=1e-9)


def test_di_felice_limits_and_agreement_with_ergun():
    d, rho, mu = 0.0134, 1.2, 1.81e-5
    # at Re = 10^1.5 the exponent is 3.7 - 0.65 = 3.05
    u = 10**1.5 * mu / (rho * d)
    f1 = float(cr.di_felice_drag(u, d, 1.0 - 1e-12, rho, mu))
    f2 = float(cr.di_felice_drag(u, d, 0.5, rho, mu))
    assert f2 / f1 == pytest.approx(0.5**-3.05, rel=1e-6)
    # single sphere (eps -> 1): 0.5 Cd rho A U^2 with Cd = (0.63 + 4.8/sqrt(Re))^2
    re = 100.0
    u = re * mu / (rho * d)
    cd = (0.63 + 4.8 / 10.0) ** 2
    assert float(cr.di_felice_drag(u, d, 1.0 - 1e-12, rho, mu)) == pytest.approx(
        0.5 * cd * rho * math.pi * d * d / 4 * u * u, rel=1e-9
    )
    # packed bed: RUB found Ergun and Di Felice nearly equal; within 15 % here
    for u0 in (0.5, 0.8, 1.5):
        r = cr.di_felice_pressure_gradient(u0, d, 0.42, rho, mu) / cr.ergun_pressure_gradient(
            u0, d, 0.42, rho, mu
        )
        assert 0.85 < float(r) < 1.15


def test_bed_reynolds_and_dixon():
    # (2/3) * 1.2 * 1.0 * 0.012 / (0.6 * 1.8e-5) = 888.9
    assert float(cr.bed_reynolds_bfi(1.0, 0.012, 0.4, 1.2, 1.8e-5)) == pytest.approx(
        888.888, rel=1e-5
    )
    # Dixon at d/D = 0.1: 0.4 + 0.005 + 0.00412
    assert cr.dixon_mean_porosity(0.03, 0.3) == pytest.approx(0.40912)
    with pytest.raises(ValueError, match="Dixon"):
        cr.dixon_mean_porosity(0.3, 0.3)


def test_beverloo_hand_values():
    # circle: 0.58 * 424 * sqrt(9.80665) * (0.08 - 0.018)^2.5 = 0.7367 kg/s
    w = float(cr.beverloo_circular(0.08, 0.012, 424.0))
    assert w == pytest.approx(0.58 * 424.0 * math.sqrt(9.80665) * 0.062**2.5, rel=1e-12)
    assert w == pytest.approx(0.7367, rel=1e-3)
    # slot: 1.03 * 1 * sqrt(g) * (0.3 - 0.018) * (0.06 - 0.018)^1.5 m3/s
    q = float(cr.beverloo_slot(0.06, 0.3, 0.012, 1.0))
    assert q == pytest.approx(1.03 * math.sqrt(9.80665) * 0.282 * 0.042**1.5, rel=1e-12)
    # the 5/2 power law: doubling the free diameter multiplies the flow by 2^2.5
    a, b = cr.beverloo_circular(np.array([0.018 + 0.05, 0.018 + 0.10]), 0.012, 1.0)
    assert b / a == pytest.approx(2**2.5)
    with pytest.raises(ValueError, match="must exceed"):
        cr.beverloo_circular(0.015, 0.012, 424.0)


def test_ergun_coefficients_are_named_by_their_term_and_work_elementwise():
    # viscous term linear in u0 with 150, inertial term quadratic with 1.75
    a, b = cr.ergun_coefficients(0.01, 0.4, 1.2, 1.8e-5)
    assert float(a) == pytest.approx(cr.ERGUN_VISCOUS * 1.8e-5 * 0.36 / (1e-4 * 0.064), rel=1e-14)
    assert float(b) == pytest.approx(cr.ERGUN_INERTIAL * 1.2 * 0.6 / (0.01 * 0.064), rel=1e-14)
    # other constants (the generator's shape-dependent ones) scale each term alone
    u = np.array([0.2, 1.0])
    twice_viscous = cr.ergun_pressure_gradient(u, 0.01, 0.4, 1.2, 1.8e-5, viscous=300.0)
    np.testing.assert_allclose(
        twice_viscous - cr.ergun_pressure_gradient(u, 0.01, 0.4, 1.2, 1.8e-5), float(a) * u
    )
    # every argument may be an array: one value per point
    d = np.array([0.005, 0.01, 0.02])
    eps = np.array([0.36, 0.4, 0.45])
    rho = np.array([1.0, 1.2, 1.4])
    got = cr.ergun_pressure_gradient(0.7, d, eps, rho, 1.8e-5, inertial=np.array([1.75, 2.0, 3.0]))
    each = [
        float(cr.ergun_pressure_gradient(0.7, d[i], eps[i], rho[i], 1.8e-5, inertial=x))
        for i, x in enumerate((1.75, 2.0, 3.0))
    ]
    np.testing.assert_array_equal(got, each)
    back = cr.ergun_superficial_velocity(got, d, eps, rho, 1.8e-5, inertial=np.array([1.75, 2, 3]))
    np.testing.assert_allclose(back, 0.7, rtol=1e-13)
    with pytest.raises(ValueError, match="porosity"):
        cr.ergun_coefficients(0.01, np.array([0.4, 1.0]), 1.2, 1.8e-5)


def test_ergun_inverse_holds_in_the_viscous_limit():
    # b G / a^2 ~ 1e-10: (-a + sqrt(a^2 + 4 b G)) / (2 b) would keep 6 digits, this form all
    g = 1e-9
    a, b = (float(x) for x in cr.ergun_coefficients(0.01, 0.4, 1.2, 1.8e-5))
    u = float(cr.ergun_superficial_velocity(g, 0.01, 0.4, 1.2, 1.8e-5))
    small = b * g / a**2
    assert u == pytest.approx(g / a * (1.0 - small + 2.0 * small**2), rel=1e-13)
    assert float(cr.ergun_superficial_velocity(0.0, 0.01, 0.4, 1.2, 1.8e-5)) == 0.0


def test_wall_porosity_laws():
    d, eps_b = 0.0134, 0.42
    # Giese: eps_b (1 + 1.36) at the wall, capped at 0.99; 1/e of the excess at y = d / 5
    assert float(cr.giese_wall_porosity(0.0, d, eps_b)) == pytest.approx(0.99)
    assert float(cr.giese_wall_porosity(0.0, d, 0.40)) == pytest.approx(0.40 * 2.36)
    y = d / cr.GIESE_DECAY
    excess = float(cr.giese_wall_porosity(y, d, eps_b)) - eps_b
    assert excess == pytest.approx(eps_b * cr.GIESE_AMPLITUDE * math.exp(-1.0), rel=1e-12)
    assert float(cr.giese_wall_porosity(20 * d, d, eps_b)) == pytest.approx(eps_b, rel=1e-12)
    # de Klerk: 1 at the wall, minimum near half a diameter, relaxes to eps_b
    z = np.array([0.0, 0.5, 10.0])
    prof = cr.de_klerk_wall_porosity(z, eps_b)
    assert prof[0] == 1.0
    assert prof[1] == pytest.approx(2.14 * 0.25 - 2.53 * 0.5 + 1.0)
    assert prof[2] == pytest.approx(eps_b, abs=1e-3)


def test_beverloo_keeps_a_free_fraction_when_asked():
    # k d above the orifice: raises, or keeps 1e-3 of the orifice free
    with pytest.raises(ValueError, match="must exceed"):
        cr.beverloo_circular(0.01, 0.012, 424.0)
    w = float(cr.beverloo_circular(0.01, 0.012, 424.0, min_free_fraction=1e-3))
    assert w == pytest.approx(0.58 * 424.0 * math.sqrt(9.80665) * 1e-5**2.5, rel=1e-12)
    # elementwise constants, one per point
    c = np.array([0.55, 0.65])
    got = cr.beverloo_circular(0.08, 0.012, 424.0, c=c, k=np.array([1.3, 1.6]))
    assert got[0] == pytest.approx(float(cr.beverloo_circular(0.08, 0.012, 424.0, c=0.55, k=1.3)))
    assert got[1] == pytest.approx(float(cr.beverloo_circular(0.08, 0.012, 424.0, c=0.65, k=1.6)))
