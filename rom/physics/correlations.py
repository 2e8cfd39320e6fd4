"""Closed-form physics: packed-bed pressure drop, drag, Reynolds numbers, orifice discharge.

These are the baselines for validating the solvers and the starting models of the measured-data
loop. All functions take and return SI values and accept NumPy arrays where noted.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from rom.physics.constants import G

#: Ergun's viscous and inertial constants (Ergun, Chem. Eng. Prog. 48 (1952) 89).
ERGUN_A = 150.0
ERGUN_B = 1.75

#: Beverloo constants: C about 0.55-0.65, k about 1.3-1.6 (Beverloo, Leniger, van de Velde,
#: Chem. Eng. Sci. 15 (1961) 260, doi:10.1016/0009-2509(61)85030-6); C = 0.58, k = 1.5 are
#: the values recommended by Nedderman, Statics and Kinematics of Granular Materials (CUP 1992).
BEVERLOO_C = 0.58
BEVERLOO_K = 1.5
#: Slot (rectangular orifice) constant of the Beverloo form, about 1.03 for the full
#: (L - k d)(b - k d)^1.5 expression (Myers & Sellers 1971, quoted by Nedderman 1992, ch. 10).
BEVERLOO_SLOT_C = 1.03

#: Eisfeld-Schnitzlein constants for spheres (Eisfeld & Schnitzlein, Chem. Eng. Sci. 56 (2001)
#: 4321, doi:10.1016/S0009-2509(00)00533-9), valid for D/d from 1.6 to 250.
EISFELD_K1 = 154.0
EISFELD_k1 = 1.15
EISFELD_k2 = 0.87


def _check_porosity(eps: np.ndarray) -> None:
    if np.any((eps <= 0.0) | (eps >= 1.0)):
        raise ValueError(f"porosity must lie in (0, 1), got {eps}")


def ergun_pressure_gradient(
    u0: ArrayLike, d: float, eps: float, rho: float, mu: float
) -> np.ndarray:
    """Ergun pressure drop per unit bed height.

    ``dp/H = A mu u0 (1-eps)^2 / (d^2 eps^3) + B rho u0^2 (1-eps) / (d eps^3)``,
    A = 150, B = 1.75 (Ergun, Chem. Eng. Prog. 48 (1952) 89).

    Parameters
    ----------
    u0 : array_like
        Superficial gas velocity [m/s].
    d : float
        Equivalent particle diameter [m]: the Sauter diameter, times the sphericity for
        non-spherical particles.
    eps : float
        Bed porosity [-].
    rho : float
        Gas density [kg/m^3].
    mu : float
        Gas dynamic viscosity [Pa s].

    Returns
    -------
    numpy.ndarray
        Pressure gradient [Pa/m], same shape as ``u0``; the sign follows ``u0``.
    """
    u = np.asarray(u0, dtype=float)
    e = np.asarray(eps, dtype=float)
    _check_porosity(e)
    viscous = ERGUN_A * mu * (1.0 - e) ** 2 / (d**2 * e**3)
    inertial = ERGUN_B * rho * (1.0 - e) / (d * e**3)
    return viscous * u + inertial * u * np.abs(u)


def ergun_superficial_velocity(
    dp_per_m: ArrayLike, d: float, eps: float, rho: float, mu: float
) -> np.ndarray:
    """Invert Ergun: the superficial velocity [m/s] that gives ``dp_per_m`` [Pa/m] (>= 0)."""
    g = np.asarray(dp_per_m, dtype=float)
    e = float(eps)
    a = ERGUN_B * rho * (1.0 - e) / (d * e**3)
    b = ERGUN_A * mu * (1.0 - e) ** 2 / (d**2 * e**3)
    return (-b + np.sqrt(b * b + 4.0 * a * g)) / (2.0 * a)


def eisfeld_schnitzlein_pressure_gradient(
    u0: ArrayLike, d: float, eps: float, rho: float, mu: float, container_diameter: float
) -> np.ndarray:
    """Packed-bed pressure drop with the wall effect of a confining tube.

    ``dp/H = rho u0^2 (1-eps) / (eps^3 d) [K1 A_w^2 / Re_m + A_w / B_w]``,
    ``Re_m = rho u0 d / (mu (1-eps))``, ``A_w = 1 + 2 d / (3 D (1-eps))``,
    ``B_w = (k1 (d/D)^2 + k2)^2``; K1 = 154, k1 = 1.15, k2 = 0.87 for spheres
    (Eisfeld & Schnitzlein, Chem. Eng. Sci. 56 (2001) 4321, doi:10.1016/S0009-2509(00)00533-9).

    Parameters
    ----------
    u0 : array_like
        Superficial velocity [m/s], > 0.
    d, eps, rho, mu : float
        As in :func:`ergun_pressure_gradient`.
    container_diameter : float
        Tube diameter (or hydraulic diameter) D [m].

    Returns
    -------
    numpy.ndarray
        Pressure gradient [Pa/m].
    """
    u = np.asarray(u0, dtype=float)
    e = float(eps)
    _check_porosity(np.asarray(e))
    if container_diameter <= 0.0:
        raise ValueError(f"container_diameter must be > 0 m, got {container_diameter}")
    re_m = rho * np.abs(u) * d / (mu * (1.0 - e))
    a_w = 1.0 + 2.0 * d / (3.0 * container_diameter * (1.0 - e))
    b_w = (EISFELD_k1 * (d / container_diameter) ** 2 + EISFELD_k2) ** 2
    return rho * u * np.abs(u) * (1.0 - e) / (e**3 * d) * (EISFELD_K1 * a_w**2 / re_m + a_w / b_w)


def bed_reynolds_bfi(u0: ArrayLike, d32: float, eps: float, rho: float, mu: float) -> np.ndarray:
    """Bed Reynolds number as used by BFI (D2.2): ``Re = (2/3) rho u0 d32 / ((1-eps) mu)``.

    The (2/3) d/(1-eps) factor is the hydraulic diameter of the pore space (Carman, Trans. Inst.
    Chem. Eng. 15 (1937) 150). Inputs as in :func:`ergun_pressure_gradient`; returns [-].
    """
    return (2.0 / 3.0) * rho * np.abs(np.asarray(u0, dtype=float)) * d32 / ((1.0 - eps) * mu)


def particle_reynolds(u_slip_superficial: ArrayLike, d: float, rho: float, mu: float) -> np.ndarray:
    """Particle Reynolds number on the superficial slip velocity, ``rho |U| d / mu`` [-]."""
    return rho * np.abs(np.asarray(u_slip_superficial, dtype=float)) * d / mu


def di_felice_drag(
    u_slip_superficial: ArrayLike, d: float, eps: ArrayLike, rho: float, mu: float
) -> np.ndarray:
    """Di Felice drag force on one particle in a bed or suspension.

    ``f = 0.5 C_d rho (pi d^2 / 4) U^2 eps^(-chi)`` with the superficial slip velocity
    ``U = eps (u - v)`` (the README's ``eps^(2-chi)`` on the interstitial velocity),
    ``C_d = (0.63 + 4.8 / sqrt(Re))^2``, ``Re = rho d U / mu``,
    ``chi = 3.7 - 0.65 exp(-(1.5 - log10 Re)^2 / 2)``
    (Di Felice, Int. J. Multiphase Flow 20 (1994) 153, doi:10.1016/0301-9322(94)90011-6).

    The force excludes the pressure-gradient (buoyancy) part, so a fixed bed carries
    ``-eps dp/dz = n f`` with ``n = (1 - eps) / (pi d^3 / 6)``: see
    :func:`di_felice_pressure_gradient`.

    Parameters
    ----------
    u_slip_superficial : array_like
        Superficial slip velocity U [m/s] (signed).
    d : float
        Particle diameter [m].
    eps : array_like
        Local porosity [-].
    rho, mu : float
        Gas density [kg/m^3] and viscosity [Pa s].

    Returns
    -------
    numpy.ndarray
        Drag force along U [N], same sign as U.
    """
    u = np.asarray(u_slip_superficial, dtype=float)
    e = np.asarray(eps, dtype=float)
    _check_porosity(e)
    re = np.maximum(particle_reynolds(u, d, rho, mu), 1e-12)
    cd = (0.63 + 4.8 / np.sqrt(re)) ** 2
    chi = 3.7 - 0.65 * np.exp(-((1.5 - np.log10(re)) ** 2) / 2.0)
    area = 0.25 * math.pi * d * d
    return 0.5 * cd * rho * area * u * np.abs(u) * e ** (-chi)


def di_felice_pressure_gradient(
    u0: ArrayLike, d: float, eps: float, rho: float, mu: float
) -> np.ndarray:
    """Fixed-bed pressure gradient from the Di Felice drag: ``n f / eps`` [Pa/m].

    ``n = (1 - eps) / (pi d^3 / 6)`` particles per unit volume; see :func:`di_felice_drag`.
    """
    n = (1.0 - eps) / (math.pi * d**3 / 6.0)
    return n * di_felice_drag(u0, d, eps, rho, mu) / eps


def beverloo_circular(
    orifice_diameter: ArrayLike,
    d: float,
    bulk_density: float,
    *,
    c: float = BEVERLOO_C,
    k: float = BEVERLOO_K,
    g: float = G,
) -> np.ndarray:
    """Mass discharge through a circular orifice (Beverloo's law).

    ``W = C rho_b sqrt(g) (D0 - k d)^(5/2)`` (Beverloo, Leniger & van de Velde, Chem. Eng. Sci.
    15 (1961) 260, doi:10.1016/0009-2509(61)85030-6).

    Parameters
    ----------
    orifice_diameter : array_like
        Orifice diameter D0 [m]; must exceed ``k d``.
    d : float
        Particle diameter [m].
    bulk_density : float
        Flowing bulk density [kg/m^3] (pass 1.0 for the volume flow in m^3/s).
    c, k : float
        Discharge and empty-annulus constants [-].
    g : float
        Gravitational acceleration [m/s^2].

    Returns
    -------
    numpy.ndarray
        Mass flow [kg/s].
    """
    d0 = np.asarray(orifice_diameter, dtype=float)
    free = d0 - k * d
    if np.any(free <= 0.0):
        raise ValueError(
            f"orifice diameter {d0} m must exceed k d = {k * d:g} m for Beverloo's law"
        )
    return c * bulk_density * math.sqrt(g) * free**2.5


def beverloo_slot(
    width: ArrayLike,
    length: float,
    d: float,
    bulk_density: float,
    *,
    c: float = BEVERLOO_SLOT_C,
    k: float = BEVERLOO_K,
    g: float = G,
) -> np.ndarray:
    """Mass discharge through a rectangular slot (Beverloo form for plane flow).

    ``W = C' rho_b sqrt(g) (L - k d) (b - k d)^(3/2)`` (Nedderman 1992, ch. 10, after Myers &
    Sellers), with ``b`` the slot width and ``L`` its length.

    Parameters
    ----------
    width : array_like
        Slot width b [m].
    length : float
        Slot length L [m] (the depth of a quasi-2D rig).
    d, bulk_density, c, k, g
        As in :func:`beverloo_circular`.

    Returns
    -------
    numpy.ndarray
        Mass flow [kg/s].
    """
    b = np.asarray(width, dtype=float)
    if np.any(b - k * d <= 0.0) or length - k * d <= 0.0:
        raise ValueError(f"slot {b} m x {length} m must exceed k d = {k * d:g} m on both sides")
    return c * bulk_density * math.sqrt(g) * (length - k * d) * (b - k * d) ** 1.5


def dixon_mean_porosity(d: float, container_diameter: float) -> float:
    """Mean porosity of a random packing of spheres in a cylinder, with the wall effect.

    ``eps = 0.4 + 0.05 (d/D) + 0.412 (d/D)^2`` for d/D <= 0.5 (Dixon, Can. J. Chem. Eng. 66
    (1988) 705, doi:10.1002/cjce.5450660501). Used only to estimate a porosity that was not
    measured, with the estimate named in the provenance.
    """
    ratio = d / container_diameter
    if not 0.0 < ratio <= 0.5:
        raise ValueError(f"d/D = {ratio:g} outside Dixon's range (0, 0.5]")
    return 0.4 + 0.05 * ratio + 0.412 * ratio**2
