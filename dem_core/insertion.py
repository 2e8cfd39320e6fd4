"""Initial packings: jittered lattices that fill a region without overlaps.

A lattice with spacing a little above the largest diameter, with a random jitter per site and
random velocities, collapses under gravity into a random packing (the slab_silo spec uses the
same idea); it is much cheaper than pouring particles in one by one.
"""

from __future__ import annotations

import numpy as np


def lattice_in_cylinder(
    radius_m: float,
    z_min_m: float,
    z_max_m: float,
    d_max_m: float,
    rng: np.random.Generator,
    *,
    spacing_factor: float = 1.1,
    jitter_fraction: float = 0.02,
    center_xy_m: tuple[float, float] = (0.0, 0.0),
) -> np.ndarray:
    """Jittered simple cubic lattice inside a vertical cylinder.

    Parameters
    ----------
    radius_m : float
        Cylinder (tube) radius [m]; sites keep ``d_max_m`` clear of the wall.
    z_min_m, z_max_m : float
        Height range of the sites' centres [m].
    d_max_m : float
        Largest particle diameter [m].
    rng : numpy.random.Generator
        Source of the jitter.
    spacing_factor : float
        Lattice spacing in units of ``d_max_m`` (> 1 + 2 jitter_fraction: no overlaps).
    jitter_fraction : float
        Jitter amplitude per coordinate in units of ``d_max_m``.
    center_xy_m : tuple of float
        Axis position [m].

    Returns
    -------
    ndarray, shape (n, 3)
        Site centres [m], ordered by height.
    """
    if spacing_factor <= 1.0 + 2.0 * jitter_fraction:
        raise ValueError("spacing_factor must exceed 1 + 2 jitter_fraction (overlaps)")
    a = spacing_factor * d_max_m
    # radial jitter reaches sqrt(2) times the per-coordinate amplitude
    r_in = radius_m - 0.5 * d_max_m - 1.5 * jitter_fraction * d_max_m - 1e-3 * d_max_m
    g = np.arange(-r_in, r_in + 1e-12, a)
    gx, gy = np.meshgrid(g, g, indexing="ij")
    inside = gx**2 + gy**2 <= r_in**2
    xy = np.column_stack([gx[inside], gy[inside]]) + np.asarray(center_xy_m)
    zs = np.arange(z_min_m, z_max_m + 1e-12, a)
    pts = np.column_stack([np.tile(xy, (len(zs), 1)), np.repeat(zs, len(xy))])
    pts += rng.uniform(-jitter_fraction * d_max_m, jitter_fraction * d_max_m, pts.shape)
    return pts
