"""Kernel averaging of particles onto the coupling grid: weights and the porosity field.

Each particle's volume is spread over the cells by a Gaussian kernel integrated exactly over
each cell (error functions along x and z, the horizontal 2D Gaussian's ring shares on
axisymmetric grids), multiplied by the cells' open fractions and normalised per particle, so the
solid volume on the grid equals the particle volume (to round-off) also next to walls. The kernel
width is the smoothing: cell-assignment methods give porosity jumps between cells, which bias the
pressure drop.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy.special import erf
from scipy.stats import ncx2

from rom.engines.coupling.grid import CouplingError, CouplingGrid

#: The Gaussian kernel is truncated at this many standard deviations (then renormalised).
KERNEL_CUTOFF_SIGMA = 3.0
#: Cells whose open fraction is below this are treated as solid container (no gas, no grains).
MIN_OPEN_FRACTION = 1e-6


@dataclass(frozen=True, eq=False)
class KernelWeights:
    """Sparse particle-to-cell weights: entry k gives ``weight[k]`` of ``particle[k]`` to
    ``cell[k]`` (flat index ``i_lat * n_z + j_z``); each particle's weights sum to 1."""

    particle: np.ndarray
    cell: np.ndarray
    weight: np.ndarray
    n_particles: int
    n_cells: int

    def to_cells(self, per_particle: np.ndarray) -> np.ndarray:
        """Sum ``weight * per_particle[particle]`` into cells, shape (n_cells,)."""
        vals = np.asarray(per_particle, dtype=float)[self.particle] * self.weight
        return np.bincount(self.cell, weights=vals, minlength=self.n_cells)


def _axis_weights(s: np.ndarray, edges: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """Truncated Gaussian integrated over each cell of one axis: (indices, weights), (N, m)."""
    cut = KERNEL_CUTOFF_SIGMA * sigma
    n_cells = edges.size - 1
    lo = np.clip(np.searchsorted(edges, s - cut, side="right") - 1, 0, n_cells - 1)
    hi = np.clip(np.searchsorted(edges, s + cut, side="right") - 1, 0, n_cells - 1)
    m = int(np.max(hi - lo)) + 1 if s.size else 1
    idx = lo[:, None] + np.arange(m)[None, :]
    valid = idx <= hi[:, None]
    idx = np.minimum(idx, n_cells - 1)
    a = np.maximum(edges[idx], (s - cut)[:, None])
    b = np.minimum(edges[idx + 1], (s + cut)[:, None])
    scale = 1.0 / (math.sqrt(2.0) * sigma)
    w = 0.5 * (erf((b - s[:, None]) * scale) - erf((a - s[:, None]) * scale))
    w = np.where(valid & (b > a), np.maximum(w, 0.0), 0.0)
    return idx, w


#: Sample spacing of the tabulated ring shares, in kernel standard deviations.
_RING_TABLE_STEP = 0.01


@functools.lru_cache(maxsize=16)
def _ring_table(sigma: float, edges: tuple[float, ...]) -> np.ndarray:
    """Ring shares of a horizontal 2D Gaussian against its distance from the axis.

    Row k, column n: the share of a Gaussian of standard deviation ``sigma`` centred at
    ``r = n * _RING_TABLE_STEP * sigma`` that falls in ring k. The squared distance from the axis
    over sigma^2 is non-central chi-square with 2 degrees of freedom and non-centrality
    ``(r / sigma)^2``, so a share is a difference of that distribution's CDF at the ring edges.
    """
    e = np.asarray(edges)
    n = int(math.ceil((e[-1] / sigma + KERNEL_CUTOFF_SIGMA) / _RING_TABLE_STEP)) + 2
    a = np.arange(n) * _RING_TABLE_STEP
    cdf = ncx2.cdf((e[:, None] / sigma) ** 2, 2, a[None, :] ** 2)
    return np.maximum(np.diff(cdf, axis=0), 0.0)


def _radial_weights(
    r: np.ndarray, edges: np.ndarray, sigma: float
) -> tuple[np.ndarray, np.ndarray]:
    """Rings of an axisymmetric grid: the share of a horizontal 2D Gaussian centred at
    distance ``r`` from the axis that falls in each ring near it, (indices, weights), (N, m).

    Exact also on the axis, where a 1D kernel in r would pile volume into the small inner
    rings; the shares are interpolated linearly in r from :func:`_ring_table` (spacing
    sigma / 100: relative error about 1e-5), rings beyond 3 sigma left out.
    """
    cut = KERNEL_CUTOFF_SIGMA * sigma
    n_cells = edges.size - 1
    lo = np.clip(np.searchsorted(edges, r - cut, side="right") - 1, 0, n_cells - 1)
    hi = np.clip(np.searchsorted(edges, r + cut, side="right") - 1, 0, n_cells - 1)
    m = int(np.max(hi - lo)) + 1 if r.size else 1
    raw = lo[:, None] + np.arange(m)[None, :]
    idx = np.minimum(raw, n_cells - 1)
    table = _ring_table(float(sigma), tuple(float(v) for v in edges))
    t = np.minimum(r / (sigma * _RING_TABLE_STEP), table.shape[1] - 1.000001)
    i0 = t.astype(int)
    f = (t - i0)[:, None]
    w = table[idx, i0[:, None]] * (1.0 - f) + table[idx, i0[:, None] + 1] * f
    return idx, np.where(raw <= hi[:, None], w, 0.0)


def kernel_weights(
    grid: CouplingGrid, positions_m: np.ndarray, width_m: float, alive: np.ndarray | None = None
) -> KernelWeights:
    """Weights that spread each particle over the cells near it.

    The kernel is a Gaussian of standard deviation ``width_m / 2``, truncated at 3 standard
    deviations and integrated exactly over each cell (error functions along x and z; in the
    rings of an axisymmetric grid the horizontal 2D Gaussian's share, see
    :func:`_radial_weights`); it is multiplied
    by the cells' open fractions and normalised per particle, so a particle next to a wall keeps
    its whole volume inside the container (volume conservation).

    Parameters
    ----------
    grid : CouplingGrid
    positions_m : ndarray, shape (N, 3)
        Particle centres [m].
    width_m : float
        Kernel width [m] (twice the standard deviation; about 1.5-3 particle diameters).
    alive : ndarray of bool, shape (N,), optional
        Particles to include (removed particles get no weight).

    Raises
    ------
    CouplingError
        If a live particle has no open cell within the kernel's reach (outside the grid).
    """
    if not width_m > 0.0:
        raise CouplingError(f"kernel width must be > 0 m, got {width_m}")
    x = np.asarray(positions_m, dtype=float)
    n = x.shape[0]
    use = np.ones(n, dtype=bool) if alive is None else np.asarray(alive, dtype=bool)
    ids = np.nonzero(use)[0]
    sigma = 0.5 * width_m
    lat = grid.lateral_coordinate(x[ids])
    if grid.shape[0] == 1:  # one column: the lateral share is 1 (exact, and cheaper)
        il, wl = np.zeros((ids.size, 1), dtype=int), np.ones((ids.size, 1))
    elif grid.kind == "axisymmetric":
        il, wl = _radial_weights(lat, grid.lateral_edges_m, sigma)
    else:
        il, wl = _axis_weights(lat, grid.lateral_edges_m, sigma)
    iz, wz = _axis_weights(x[ids, 2], grid.z_edges_m, sigma)
    n_z = grid.shape[1]
    w = wl[:, :, None] * wz[:, None, :] * grid.open_fraction[il[:, :, None], iz[:, None, :]]
    total = w.sum(axis=(1, 2))
    bad = total <= 0.0
    if np.any(bad):
        k = ids[np.argmax(bad)]
        raise CouplingError(
            f"{int(bad.sum())} particle(s) lie outside the open cells of the coupling grid "
            f"(e.g. particle {k} at {x[k]} m); extend the grid to cover all particles"
        )
    w /= total[:, None, None]
    cell = il[:, :, None] * n_z + iz[:, None, :]
    part = np.broadcast_to(ids[:, None, None], w.shape)
    keep = w > 0.0
    return KernelWeights(
        particle=part[keep].astype(np.int64),
        cell=cell[keep].astype(np.int64),
        weight=w[keep],
        n_particles=n,
        n_cells=grid.shape[0] * n_z,
    )


@dataclass(frozen=True, eq=False)
class PorosityField:
    """Porosity on a grid and the weights it was made with.

    Attributes
    ----------
    porosity : ndarray, shape (n_lat, n_z)
        ``1 - solid volume / fluid volume`` [-]; 1 in closed cells (open fraction 0).
    solid_volume_m3 : ndarray, shape (n_lat, n_z)
        Particle volume deposited in each cell [m^3].
    inverse_diameter_m : ndarray, shape (n_lat, n_z)
        Volume-weighted mean of 1/d in each cell [1/m] (1 / Sauter diameter; 0 if empty).
    inverse_diameter2_m2 : ndarray, shape (n_lat, n_z)
        Volume-weighted mean of 1/d^2 [1/m^2] (0 if empty).
    weights : KernelWeights
    width_m : float
        Kernel width used [m].
    """

    porosity: np.ndarray
    solid_volume_m3: np.ndarray
    inverse_diameter_m: np.ndarray
    inverse_diameter2_m2: np.ndarray
    weights: KernelWeights
    width_m: float


def porosity_field(
    grid: CouplingGrid,
    positions_m: np.ndarray,
    radii_m: np.ndarray,
    width_m: float,
    alive: np.ndarray | None = None,
) -> PorosityField:
    """Kernel-averaged porosity of spheres on ``grid`` (see :func:`kernel_weights`).

    Parameters
    ----------
    grid : CouplingGrid
    positions_m : ndarray, shape (N, 3)
        Sphere centres [m].
    radii_m : ndarray, shape (N,)
        Sphere radii [m].
    width_m : float
        Kernel width [m].
    alive : ndarray of bool, shape (N,), optional
        Spheres to include.

    Raises
    ------
    CouplingError
        If a cell gets a solid fraction >= 1 (kernel too narrow for the cells).
    """
    r = np.asarray(radii_m, dtype=float)
    wts = kernel_weights(grid, positions_m, width_m, alive)
    vol = (4.0 / 3.0) * math.pi * r**3
    d = 2.0 * r
    vs = wts.to_cells(vol).reshape(grid.shape)
    inv_d = wts.to_cells(vol / d).reshape(grid.shape)
    inv_d2 = wts.to_cells(vol / d**2).reshape(grid.shape)
    vf = grid.fluid_volume_m3()
    open_ = grid.open_fraction >= MIN_OPEN_FRACTION
    phi = np.divide(vs, vf, out=np.zeros_like(vs), where=open_)
    if np.any(phi >= 1.0):
        i, j = np.unravel_index(np.argmax(phi), phi.shape)
        raise CouplingError(
            f"solid fraction {phi[i, j]:.3f} >= 1 in cell ({i}, {j}): the kernel width "
            f"{width_m:g} m is too narrow for cells cut this small; widen it or coarsen the grid"
        )
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_inv_d = np.where(vs > 0.0, inv_d / vs, 0.0)
        mean_inv_d2 = np.where(vs > 0.0, inv_d2 / vs, 0.0)
    return PorosityField(1.0 - phi, vs, mean_inv_d, mean_inv_d2, wts, float(width_m))


def uniform_porosity(grid: CouplingGrid, porosity: float, diameter_m: float) -> PorosityField:
    """A packed bed of one porosity and one particle diameter in every open cell, without
    particles (for gas-only solves, e.g. the shaft's pressure drop between sections)."""
    if not 0.0 < porosity < 1.0 or not diameter_m > 0.0:
        raise CouplingError(
            f"porosity must lie in (0, 1) and diameter be > 0 m, got {porosity}, {diameter_m}"
        )
    open_ = grid.open_fraction >= MIN_OPEN_FRACTION
    eps = np.where(open_, porosity, 1.0)
    vs = (1.0 - eps) * grid.fluid_volume_m3()
    empty = KernelWeights(np.zeros(0, int), np.zeros(0, int), np.zeros(0), 0, eps.size)
    return PorosityField(
        eps,
        vs,
        np.where(open_, 1.0 / diameter_m, 0.0),
        np.where(open_, diameter_m**-2, 0.0),
        empty,
        0.0,
    )
