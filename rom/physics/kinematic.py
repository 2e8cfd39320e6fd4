"""Kinematic model of the descent velocity (Nedderman & Tüzün), a fast closed-form profile.

The kinematic model postulates that the horizontal velocity is proportional to the horizontal
gradient of the vertical one, ``u = -B dv/dx``; with continuity this gives a diffusion
equation in height for the downward velocity ``v``: ``dv/dz = B d2v/dx2``, z up from the outlet
(Nedderman & Tüzün, Powder Technol. 22 (1979) 243, doi:10.1016/0032-5910(79)80030-3;
Nedderman, Statics and Kinematics of Granular Materials, CUP 1992, ch. 10,
doi:10.1017/CBO9780511600043). B is a few particle diameters (2-3 d).

For a flat-bottomed plane bin of width W with a central slot of width b discharging q per unit
depth, and no flux through the walls, the solution is the cosine series

``v(x, z) = q/W + sum_n (2 q / b) sin(n pi b / W) / (n pi) cos(2 n pi x / W) exp(-B k_n^2 z)``,
``k_n = 2 n pi / W``.

Approximations (stated so nobody mistakes this for the FEM): internals are ignored, and in the
hopper the profile at height z is that of a bin with the local width W(z), which keeps the
volume flux exact but not the shape. It is a low-fidelity baseline, fast enough for loops and
tests.
"""

from __future__ import annotations

import math

import numpy as np

from rom.case import Case, ShaftGeometry

#: Kinematic diffusion length in particle diameters (Nedderman 1992: B of 2-3 d).
DEFAULT_B_OVER_D = 2.5
#: Largest number of cosine modes of the kinematic series.
N_MODES = 400
#: Modes are kept while ``B k^2 z`` is below this (exp(-40) ~ 4e-18 of the first term).
MODE_CUTOFF = 40.0


def mode_count(z: np.ndarray, half_width: np.ndarray, diffusion_length: np.ndarray) -> int:
    """Cosine modes with ``B k^2 z`` below :data:`MODE_CUTOFF` (at most :data:`N_MODES`).

    Parameters
    ----------
    z : numpy.ndarray
        Heights above the outlet [m].
    half_width, diffusion_length : numpy.ndarray
        W and B [m], same shape as ``z``.
    """
    bz = float(np.min(diffusion_length * z))
    k_max = math.sqrt(MODE_CUTOFF / max(bz, 1e-300))
    return int(min(N_MODES, math.ceil(k_max * float(np.max(half_width)) / math.pi) + 1))


def kinematic_shape(
    x: np.ndarray,
    z: np.ndarray,
    half_width: np.ndarray,
    outlet_half_width: np.ndarray,
    diffusion_length: np.ndarray,
    n_modes: int | None = None,
) -> np.ndarray:
    """Kinematic descent velocity over its width mean, ``v(x, z) / V``.

    ``v / V = 1 + sum_n 2 sinc(k_n a) cos(k_n x) exp(-B k_n^2 z)``, ``k_n = n pi / W``,
    ``sinc(u) = sin(u) / u``: the solution of ``dv/dz = B d2v/dx2`` on ``0 <= x <= W`` with zero
    flux at the axis and the wall and a uniform outflow ``V W / a`` through ``|x| < a`` at
    ``z = 0`` (Nedderman & Tuzun, Powder Technol. 22 (1979) 243,
    doi:10.1016/0032-5910(79)80030-3).

    Parameters
    ----------
    x : numpy.ndarray, shape (n,)
        Distance from the symmetry axis [m].
    z : numpy.ndarray, shape (n,)
        Height above the outlet [m], > 0.
    half_width, outlet_half_width, diffusion_length : numpy.ndarray, shape (n,)
        W, a and B [m].
    n_modes : int, optional
        Number of cosine modes (default: :func:`mode_count`).

    Returns
    -------
    numpy.ndarray, shape (n,)
        ``v / V`` [-].
    """
    if n_modes is None:
        n_modes = mode_count(z, half_width, diffusion_length)
    n = np.arange(1, n_modes + 1)[None, :]
    k = n * math.pi / half_width[:, None]
    ka = k * outlet_half_width[:, None]
    series = 2.0 * (np.sin(ka) / ka) * np.cos(k * x[:, None])
    series *= np.exp(-diffusion_length[:, None] * k**2 * z[:, None])
    return 1.0 + series.sum(axis=1)


def descent_velocity(
    x: np.ndarray, z: float, *, width: float, slot: float, q: float, b_diff: float
) -> np.ndarray:
    """Downward velocity [m/s] at positions ``x`` [m] (|x| <= W/2) and height ``z`` [m].

    :func:`kinematic_shape` (the series on the half width, which the measured-data loop
    uses too) times the mean descent ``q / W``.

    Parameters
    ----------
    x : ndarray
        Horizontal positions from the axis [m].
    z : float
        Height above the outlet plane [m], > 0.
    width : float
        Bin width W [m].
    slot : float
        Outlet slot width b [m].
    q : float
        Discharge per unit depth [m^2/s].
    b_diff : float
        Kinematic constant B [m].
    """
    if z <= 0.0 or b_diff <= 0.0 or not 0.0 < slot <= width:
        raise ValueError(
            f"need z > 0, B > 0 and 0 < b <= W; got z={z}, B={b_diff}, b={slot}, W={width}"
        )
    xs = np.abs(np.asarray(x, dtype=float))
    ones = np.ones_like(xs)
    shape = kinematic_shape(xs, z * ones, 0.5 * width * ones, 0.5 * slot * ones, b_diff * ones)
    return (q / width) * shape


def shaft_profiles(
    case: Case, x_m: np.ndarray, *, b_over_d: float = DEFAULT_B_OVER_D
) -> tuple[np.ndarray, tuple[str, ...]]:
    """Descent profiles on the case's evaluation levels [m/s], shape (levels, len(x_m)).

    Points outside the local half width are NaN. The discharge is the operating point's
    (required: the kinematic model does not predict it).
    """
    g = case.geometry
    if not isinstance(g, ShaftGeometry):
        raise TypeError("shaft_profiles needs a shaft case")
    q_vol = case.operating.discharge_rate_m3_s
    if q_vol is None:
        raise ValueError("the kinematic model needs an imposed discharge_rate_m3_s")
    q = q_vol / g.depth_m
    b = b_over_d * case.material.d50_m
    levels = g.evaluation_levels
    out = np.full((len(levels), len(x_m)), np.nan)
    for i, lv in enumerate(levels):
        half = g.half_width_at(lv.z_m)
        inside = np.asarray(x_m) <= half + 1e-12
        out[i, inside] = descent_velocity(
            np.asarray(x_m)[inside],
            lv.z_m,
            width=2.0 * half,
            slot=case.operating.slide_opening_m,
            q=q,
            b_diff=b,
        )
    return out, tuple(lv.name for lv in levels)


__all__ = [
    "DEFAULT_B_OVER_D",
    "MODE_CUTOFF",
    "N_MODES",
    "descent_velocity",
    "kinematic_shape",
    "mode_count",
    "shaft_profiles",
]
