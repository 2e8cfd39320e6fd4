"""Closed-form physics: packed-bed pressure drop, drag, orifice discharge, wall porosity.

Each law is written once here: the solvers are validated against these forms and the
measured-data loop starts from them. All functions take and return SI values and work
elementwise on NumPy arrays (every argument may be an array of one common shape).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from rom.physics.constants import G

#: Ergun's constant of the linear (viscous) term, ``150 mu (1-eps)^2 / (d^2 eps^3)`` [-]
#: (Ergun, Chem. Eng. Prog. 48 (1952) 89).
ERGUN_VISCOUS = 150.0
#: Ergun's constant of the quadratic (inertial) term, ``1.75 rho (1-eps) / (d eps^3)`` [-].
ERGUN_INERTIAL = 1.75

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


def ergun_coefficients(
    d: ArrayLike,
    eps: ArrayLike,
    rho: ArrayLike,
    mu: ArrayLike,
    *,
    viscous: ArrayLike = ERGUN_VISCOUS,
    inertial: ArrayLike = ERGUN_INERTIAL,
) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients of Ergun's law ``dp/H = a u0 + b u0 |u0|``.

    ``a = viscous mu (1-eps)^2 / (d^2 eps^3)`` [Pa s/m^2] and
    ``b = inertial rho (1-eps) / (d eps^3)`` [Pa s^2/m^3] (Ergun, Chem. Eng. Prog. 48 (1952)
    89; no DOI).

    Parameters
    ----------
    d : array_like
        Equivalent particle diameter [m]: the Sauter diameter, times the sphericity for
        non-spherical particles.
    eps : array_like
        Bed porosity [-], in (0, 1).
    rho : array_like
        Gas density [kg/m^3].
    mu : array_like
        Gas dynamic viscosity [Pa s].
    viscous, inertial : array_like
        Ergun's constants of the linear and the quadratic term [-] (default 150 and 1.75;
        shape-dependent values for non-spherical particles).

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        ``a`` [Pa s/m^2] and ``b`` [Pa s^2/m^3], broadcast over the arguments.
    """
    e = np.asarray(eps, dtype=float)
    _check_porosity(e)
    a = viscous * mu * (1.0 - e) ** 2 / (d**2 * e**3)
    b = inertial * rho * (1.0 - e) / (d * e**3)
    return np.asarray(a, dtype=float), np.asarray(b, dtype=float)


def ergun_pressure_gradient(
    u0: ArrayLike,
    d: ArrayLike,
    eps: ArrayLike,
    rho: ArrayLike,
    mu: ArrayLike,
    *,
    viscous: ArrayLike = ERGUN_VISCOUS,
    inertial: ArrayLike = ERGUN_INERTIAL,
) -> np.ndarray:
    """Ergun pressure drop per unit bed height.

    ``dp/H = viscous mu u0 (1-eps)^2 / (d^2 eps^3) + inertial rho u0 |u0| (1-eps) / (d eps^3)``
    with ``viscous = 150``, ``inertial = 1.75`` (Ergun, Chem. Eng. Prog. 48 (1952) 89; no DOI).

    Parameters
    ----------
    u0 : array_like
        Superficial gas velocity [m/s].
    d, eps, rho, mu, viscous, inertial : array_like
        As in :func:`ergun_coefficients`.

    Returns
    -------
    numpy.ndarray
        Pressure gradient [Pa/m], broadcast over the arguments; the sign follows ``u0``.
    """
    u = np.asarray(u0, dtype=float)
    a, b = ergun_coefficients(d, eps, rho, mu, viscous=viscous, inertial=inertial)
    return a * u + b * u * np.abs(u)


def ergun_superficial_velocity(
    dp_per_m: ArrayLike,
    d: ArrayLike,
    eps: ArrayLike,
    rho: ArrayLike,
    mu: ArrayLike,
    *,
    viscous: ArrayLike = ERGUN_VISCOUS,
    inertial: ArrayLike = ERGUN_INERTIAL,
) -> np.ndarray:
    """Inverse of Ergun's law: the superficial velocity that gives a pressure gradient.

    The positive root of ``a u0 + b u0^2 = G``, written ``u0 = 2 G / (a + sqrt(a^2 + 4 b G))``
    so that it stays exact for small ``b G / a^2`` (the viscous limit).

    Parameters
    ----------
    dp_per_m : array_like
        Pressure gradient G [Pa/m], >= 0.
    d, eps, rho, mu, viscous, inertial : array_like
        As in :func:`ergun_coefficients`.

    Returns
    -------
    numpy.ndarray
        Superficial velocity [m/s], broadcast over the arguments.
    """
    g = np.asarray(dp_per_m, dtype=float)
    a, b = ergun_coefficients(d, eps, rho, mu, viscous=viscous, inertial=inertial)
    return 2.0 * g / (a + np.sqrt(a * a + 4.0 * b * g))


def eisfeld_schnitzlein_pressure_gradient(
    u0: ArrayLike,
    d: ArrayLike,
    eps: ArrayLike,
    rho: ArrayLike,
    mu: ArrayLike,
    container_diameter: ArrayLike,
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
    d, eps, rho, mu : array_like
        As in :func:`ergun_coefficients`.
    container_diameter : array_like
        Tube diameter (or hydraulic diameter) D [m].

    Returns
    -------
    numpy.ndarray
        Pressure gradient [Pa/m].
    """
    u = np.asarray(u0, dtype=float)
    e = np.asarray(eps, dtype=float)
    _check_porosity(e)
    if np.any(np.asarray(container_diameter) <= 0.0):
        raise ValueError(f"container_diameter must be > 0 m, got {container_diameter}")
    re_m = rho * np.abs(u) * d / (mu * (1.0 - e))
    a_w = 1.0 + 2.0 * d / (3.0 * container_diameter * (1.0 - e))
    b_w = (EISFELD_k1 * (d / container_diameter) ** 2 + EISFELD_k2) ** 2
    return rho * u * np.abs(u) * (1.0 - e) / (e**3 * d) * (EISFELD_K1 * a_w**2 / re_m + a_w / b_w)


def bed_reynolds_bfi(
    u0: ArrayLike, d32: ArrayLike, eps: ArrayLike, rho: ArrayLike, mu: ArrayLike
) -> np.ndarray:
    """Bed Reynolds number as used by BFI (D2.2): ``Re = (2/3) rho u0 d32 / ((1-eps) mu)``.

    The (2/3) d/(1-eps) factor is the hydraulic diameter of the pore space (Carman, Trans. Inst.
    Chem. Eng. 15 (1937) 150, doi:10.1016/S0263-8762(97)80003-2, the 1997 reprint). Inputs as
    in :func:`ergun_pressure_gradient`; returns [-].
    """
    return (2.0 / 3.0) * rho * np.abs(np.asarray(u0, dtype=float)) * d32 / ((1.0 - eps) * mu)


def particle_reynolds(
    u_slip_superficial: ArrayLike, d: ArrayLike, rho: ArrayLike, mu: ArrayLike
) -> np.ndarray:
    """Particle Reynolds number on the superficial slip velocity, ``rho |U| d / mu`` [-]."""
    return rho * np.abs(np.asarray(u_slip_superficial, dtype=float)) * d / mu


def di_felice_drag(
    u_slip_superficial: ArrayLike, d: ArrayLike, eps: ArrayLike, rho: ArrayLike, mu: ArrayLike
) -> np.ndarray:
    """Di Felice drag force on one particle in a bed or suspension.

    ``f = 0.5 C_d rho (pi d^2 / 4) U^2 eps^(-chi)`` with the superficial slip velocity
    ``U = eps (u - v)`` (equivalently ``eps^(2-chi)`` on the interstitial velocity),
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
    d : array_like
        Particle diameter [m].
    eps : array_like
        Local porosity [-].
    rho, mu : array_like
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
    u0: ArrayLike, d: ArrayLike, eps: ArrayLike, rho: ArrayLike, mu: ArrayLike
) -> np.ndarray:
    """Fixed-bed pressure gradient from the Di Felice drag: ``n f / eps`` [Pa/m].

    ``n = (1 - eps) / (pi d^3 / 6)`` particles per unit volume; see :func:`di_felice_drag`.
    """
    n = (1.0 - eps) / (math.pi * d**3 / 6.0)
    return n * di_felice_drag(u0, d, eps, rho, mu) / eps


def beverloo_circular(
    orifice_diameter: ArrayLike,
    d: ArrayLike,
    bulk_density: ArrayLike,
    *,
    c: ArrayLike = BEVERLOO_C,
    k: ArrayLike = BEVERLOO_K,
    g: float = G,
    min_free_fraction: float | None = None,
) -> np.ndarray:
    """Mass discharge through a circular orifice (Beverloo's law).

    ``W = C rho_b sqrt(g) (D0 - k d)^(5/2)`` (Beverloo, Leniger & van de Velde, Chem. Eng. Sci.
    15 (1961) 260, doi:10.1016/0009-2509(61)85030-6).

    Parameters
    ----------
    orifice_diameter : array_like
        Orifice diameter D0 [m]; must exceed ``k d``.
    d : array_like
        Particle diameter [m].
    bulk_density : array_like
        Flowing bulk density [kg/m^3] (pass 1.0 for the volume flow in m^3/s).
    c, k : array_like
        Discharge and empty-annulus constants [-].
    g : float
        Gravitational acceleration [m/s^2].
    min_free_fraction : float, optional
        If given, the free diameter ``D0 - k d`` is kept at least this fraction of ``D0``
        instead of raising: a fit that explores large ``k`` then sees a small flow with a large
        residual rather than an undefined law.

    Returns
    -------
    numpy.ndarray
        Mass flow [kg/s].
    """
    d0 = np.asarray(orifice_diameter, dtype=float)
    free = d0 - k * d
    if min_free_fraction is not None:
        free = np.maximum(free, min_free_fraction * d0)
    elif np.any(free <= 0.0):
        raise ValueError(
            f"orifice diameter {d0} m must exceed k d = {np.asarray(k * d)} m for Beverloo's law"
        )
    return c * bulk_density * math.sqrt(g) * free**2.5


def beverloo_slot(
    width: ArrayLike,
    length: ArrayLike,
    d: ArrayLike,
    bulk_density: ArrayLike,
    *,
    c: ArrayLike = BEVERLOO_SLOT_C,
    k: ArrayLike = BEVERLOO_K,
    g: float = G,
) -> np.ndarray:
    """Mass discharge through a rectangular slot (Beverloo form for plane flow).

    ``W = C' rho_b sqrt(g) (L - k d) (b - k d)^(3/2)`` (Nedderman, Statics and Kinematics of
    Granular Materials, CUP 1992, ch. 10, doi:10.1017/CBO9780511600043, after Myers & Sellers
    1971), with ``b`` the slot width and ``L`` its length.

    Parameters
    ----------
    width : array_like
        Slot width b [m].
    length : array_like
        Slot length L [m] (the depth of a quasi-2D rig).
    d, bulk_density, c, k, g
        As in :func:`beverloo_circular`.

    Returns
    -------
    numpy.ndarray
        Mass flow [kg/s].
    """
    b = np.asarray(width, dtype=float)
    if np.any(b - k * d <= 0.0) or np.any(np.asarray(length - k * d) <= 0.0):
        raise ValueError(
            f"slot {b} m x {length} m must exceed k d = {np.asarray(k * d)} m on both sides"
        )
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


#: Giese, Rottschaefer & Vortmeyer's constants of the exponential wall porosity for beds of
#: spheres: amplitude C and decay N [-] (AIChE J. 44 (1998) 484, doi:10.1002/aic.690440225).
GIESE_AMPLITUDE = 1.36
GIESE_DECAY = 5.0
#: Cap of the exponential wall porosity [-]: ``eps_b (1 + C)`` exceeds 1 for ``eps_b > 0.424``.
WALL_POROSITY_CAP = 0.99


def giese_wall_porosity(
    wall_distance: ArrayLike,
    d: ArrayLike,
    eps_bulk: ArrayLike,
    *,
    amplitude: ArrayLike = GIESE_AMPLITUDE,
    decay: ArrayLike = GIESE_DECAY,
    max_porosity: float = WALL_POROSITY_CAP,
) -> np.ndarray:
    """Exponential near-wall porosity ``eps = min(eps_b (1 + C exp(-N y / d)), cap)``.

    The non-oscillating wall-voidage form of Vortmeyer & Schuster (Chem. Eng. Sci. 38 (1983)
    1691) with the constants C = 1.36, N = 5.0 that Giese, Rottschaefer & Vortmeyer fitted for
    beds of spheres of bulk porosity about 0.4 (AIChE J. 44 (1998) 484,
    doi:10.1002/aic.690440225). At a plane wall a packing of spheres has local porosity 1
    (point contacts): ``eps_b (1 + C)`` is 0.99 for ``eps_b = 0.42``; looser beds exceed 1, hence
    the cap.

    Parameters
    ----------
    wall_distance : array_like
        Distance y from the nearest wall [m], >= 0.
    d : array_like
        Particle diameter [m].
    eps_bulk : array_like
        Bulk porosity eps_b far from the wall [-].
    amplitude, decay : array_like
        C and N [-].
    max_porosity : float
        Cap [-], below 1 so that Ergun's resistance stays finite.

    Returns
    -------
    numpy.ndarray
        Local porosity [-], broadcast over the arguments.
    """
    y = np.asarray(wall_distance, dtype=float)
    eps = eps_bulk * (1.0 + amplitude * np.exp(-decay * y / d))
    return np.minimum(eps, max_porosity)


def de_klerk_wall_porosity(wall_distance_d: ArrayLike, eps_bulk: ArrayLike) -> np.ndarray:
    """Oscillating radial porosity near a wall, in particle diameters from the wall.

    ``eps = 2.14 z^2 - 2.53 z + 1`` for ``z <= 0.637`` and
    ``eps = eps_b + 0.29 exp(-0.6 z) cos(2.3 pi (z - 0.16)) + 0.15 exp(-0.9 z)`` beyond, with
    ``z`` the wall distance over the particle diameter (de Klerk, AIChE J. 49 (2003) 2022,
    doi:10.1002/aic.690490812): 1 at the wall, a damped oscillation of about 1.5 d wavelength
    relaxing to ``eps_b``.

    Parameters
    ----------
    wall_distance_d : array_like
        Wall distance z in particle diameters [-], >= 0.
    eps_bulk : array_like
        Bulk porosity [-].

    Returns
    -------
    numpy.ndarray
        Local porosity [-], broadcast over the arguments (not clipped).
    """
    z = np.asarray(wall_distance_d, dtype=float)
    inner = 2.14 * z**2 - 2.53 * z + 1.0
    outer = (
        eps_bulk
        + 0.29 * np.exp(-0.6 * z) * np.cos(2.3 * math.pi * (z - 0.16))
        + 0.15 * (np.exp(-0.9 * z))
    )
    return np.where(z <= 0.637, inner, outer)
