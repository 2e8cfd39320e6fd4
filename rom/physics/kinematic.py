"""Kinematic model of the descent velocity (Nedderman & Tüzün), a fast closed-form profile.

The kinematic model postulates that the horizontal velocity is proportional to the horizontal
gradient of the vertical one, ``u = -B dv/dx``; with continuity this gives a diffusion
equation in height for the downward velocity ``v``: ``dv/dz = B d2v/dx2``, z up from the outlet
(Nedderman & Tüzün, Powder Technol. 22 (1979) 243, doi:10.1016/0032-5910(79)80030-3;
Nedderman, Statics and Kinematics of Granular Materials, CUP 1992, ch. 10). B is a few particle
diameters (2-3 d; FEM_NOTES).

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

import numpy as np

from rom.case import Case, ShaftGeometry

#: Kinematic diffusion length in particle diameters (Nedderman 1992: B of 2-3 d).
DEFAULT_B_OVER_D = 2.5


def descent_velocity(
    x: np.ndarray, z: float, *, width: float, slot: float, q: float, b_diff: float
) -> np.ndarray:
    """Downward velocity [m/s] at positions ``x`` [m] (|x| <= W/2) and height ``z`` [m].

    The series is :func:`rom.loop.profiles.kinematic_shape` (one implementation of the
    kinematic solution serves the loop and the solver) times the mean descent ``q / W``.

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
    from rom.loop.profiles import kinematic_shape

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
            np.asarray(x_m)[inside], lv.z_m, width=2.0 * half,
            slot=case.operating.slide_opening_m, q=q, b_diff=b,
        )  # fmt: skip
    return out, tuple(lv.name for lv in levels)
