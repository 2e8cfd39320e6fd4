"""Gas-solid coupling: dem_core particles and a porous-media gas flow on a coarse grid.

The engines stay independent: this module reads particle arrays from a
:class:`dem_core.Simulation`, solves the gas on its own grid and hands the gas force back through
the engine's per-particle external-force hook (:meth:`dem_core.Simulation.set_external_force`).

The pieces, each usable alone:

* :class:`CouplingGrid`: structured cells in (lateral, z), axisymmetric (lateral = radius, the
  tube) or planar (lateral = x, averaged over a depth: the quasi-2D shaft slab), with each
  cell's *open fraction* (the part inside the container) so that cells cut by a wall use their
  fluid volume.
* :func:`kernel_weights` and :func:`porosity_field`: each particle's volume is spread over the
  cells by a Gaussian kernel integrated exactly over each cell (error functions along x and z,
  the horizontal 2D Gaussian's ring shares on axisymmetric grids), multiplied by the cells' open
  fractions and normalised per particle, so the solid volume on the grid equals
  the particle volume (to round-off) also next to walls. The kernel width is the smoothing: the
  RUB report names porosity discontinuities of cell-assignment methods as a cause of its 10-20 %
  pressure-drop over-prediction.
* :func:`solve_gas`: steady Darcy-Forchheimer flow ``-grad p = R(eps, d, |U_s|) U_s`` with the
  superficial slip ``U_s = U - eps v_s``, finite volumes on the grid, Picard iteration on the
  resistance. fem_core's :func:`fem_core.gas.solve_gas_on_mesh` is not used because its
  :class:`fem_core.gas.PackedBed` takes one bulk porosity (plus a wall law), not a porosity field
  per cell, and knows only Ergun's resistance; the structured grid is also the grid the
  porosity lives on, so no interpolation between meshes is needed.
* :func:`particle_forces`: the gas force on each particle from its own slip velocity, with the
  Ergun law (each particle's share of Ergun's momentum sink, by volume) or Di Felice's drag
  (Di Felice 1994, doi:10.1016/0301-9322(94)90011-6). The force is the *total* fluid force
  (drag plus the pressure-gradient force ``-V grad p``), so that for a fixed bed the sum over the
  particles equals the pressure-drop force on the gas (Newton's third law).
* :class:`GasCoupling`: alternates DEM steps and coupling updates at a fixed interval.
* The tube rig (:func:`tube_pressure_drop`, :func:`tube_discharge_coupled`) and, for the
  demonstrator slab, :func:`shaft_grid` / :func:`shaft_inflows` from the one
  :class:`rom.case.ShaftGeometry` (outline minus cylinders and Christmas tree, side inlets).

Choices (documented, not hidden):

* The gas is quasi-steady: its transit time through a bed is milliseconds and its inertia is
  negligible against the Ergun sink, so it is solved steadily at each update. Between updates
  the force on each particle is held constant (the engine's hook is a constant force); the
  default interval of 50 DEM steps (about 2.5 collision times) is far shorter than a particle's
  drag relaxation time (order ``u_mf / g``, tens of ms).
* The gas weight and buoyancy (air: ``rho_g / rho_p`` about 1e-3) are neglected; the gas has no
  wall shear (Darcy).
* Porosity is capped at ``CouplingSettings.max_porosity`` (0.99) in the resistance laws: Ergun's
  law has no resistance left in an empty cell; the cap only keeps the linear system regular.
* The per-cell resistance the gas feels is the volume-weighted mean of the particles' laws. For
  Ergun this is exact (its terms are linear in 1/d^2 and 1/d; the mean of 1/d is the Sauter
  diameter's inverse); for Di Felice the cell uses the Sauter diameter of its particles, exact
  for a monodisperse bed. The mismatch for moving or polydisperse beds is reported
  (:attr:`CouplingState.momentum_imbalance`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.special import erf
from scipy.stats import ncx2

from rom.physics.correlations import ERGUN_A, ERGUN_B, di_felice_drag

#: Drag models of :func:`particle_forces`.
DRAG_MODELS = ("ergun", "di_felice")
#: Grid kinds of :class:`CouplingGrid`.
GRID_KINDS = ("axisymmetric", "planar")
#: Boundaries an inflow may enter through (the top is the pressure outlet).
INFLOW_SIDES = ("bottom", "left", "right")
#: The Gaussian kernel is truncated at this many standard deviations (then renormalised).
KERNEL_CUTOFF_SIGMA = 3.0
#: Cells whose open fraction is below this are treated as solid container (no gas, no grains).
MIN_OPEN_FRACTION = 1e-6
#: Slip speed [m/s] below which the resistance laws are evaluated at this value (their limit).
_MIN_SLIP = 1e-9


class CouplingError(ValueError):
    """A coupling request is inconsistent: the message says what and what is allowed."""


# --------------------------------------------------------------------------------------------
# Grid
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class CouplingGrid:
    """Structured cells in (lateral, z) with the open (container) fraction of each cell.

    Parameters
    ----------
    kind : {"axisymmetric", "planar"}
        ``axisymmetric``: the lateral coordinate is the distance from the z axis, cells are
        rings; ``planar``: the lateral coordinate is x, cells are boxes of depth ``depth_m``
        along y (the quasi-2D slab; particles are averaged over the depth).
    lateral_edges_m : ndarray, shape (n_lat + 1,)
        Increasing cell edges in r or x [m] (r edges start at >= 0).
    z_edges_m : ndarray, shape (n_z + 1,)
        Increasing cell edges in z [m].
    open_fraction : ndarray, shape (n_lat, n_z)
        Part of each cell's volume inside the container [-], in [0, 1].
    depth_m : float
        Slab depth [m] (planar only; 1 for axisymmetric grids, unused).
    """

    kind: str
    lateral_edges_m: np.ndarray
    z_edges_m: np.ndarray
    open_fraction: np.ndarray
    depth_m: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in GRID_KINDS:
            raise CouplingError(f"grid kind {self.kind!r} unknown; allowed: {GRID_KINDS}")
        for name in ("lateral_edges_m", "z_edges_m"):
            e = np.asarray(getattr(self, name), dtype=float)
            if e.ndim != 1 or e.size < 2 or not np.all(np.diff(e) > 0.0):
                raise CouplingError(f"{name} must be >= 2 strictly increasing values, got {e}")
            object.__setattr__(self, name, e)
        if self.kind == "axisymmetric" and self.lateral_edges_m[0] < 0.0:
            raise CouplingError("axisymmetric grids need radii >= 0 (lateral_edges_m[0] < 0)")
        f = np.asarray(self.open_fraction, dtype=float)
        if f.shape != self.shape:
            raise CouplingError(f"open_fraction must have shape {self.shape}, got {f.shape}")
        if np.any(~np.isfinite(f)) or np.any((f < 0.0) | (f > 1.0)):
            raise CouplingError("open_fraction must lie in [0, 1]")
        object.__setattr__(self, "open_fraction", f)
        if not self.depth_m > 0.0:
            raise CouplingError(f"depth_m must be > 0 m, got {self.depth_m}")

    @property
    def shape(self) -> tuple[int, int]:
        """(n_lat, n_z)."""
        return (self.lateral_edges_m.size - 1, self.z_edges_m.size - 1)

    @property
    def lateral_centres_m(self) -> np.ndarray:
        """Cell centres in r or x [m], shape (n_lat,)."""
        e = self.lateral_edges_m
        return 0.5 * (e[1:] + e[:-1])

    @property
    def z_centres_m(self) -> np.ndarray:
        """Cell centres in z [m], shape (n_z,)."""
        e = self.z_edges_m
        return 0.5 * (e[1:] + e[:-1])

    def cross_section_m2(self) -> np.ndarray:
        """Horizontal area of each lateral column [m^2], shape (n_lat,)."""
        e = self.lateral_edges_m
        if self.kind == "axisymmetric":
            return math.pi * (e[1:] ** 2 - e[:-1] ** 2)
        return np.diff(e) * self.depth_m

    def cell_volume_m3(self) -> np.ndarray:
        """Geometric volume of each cell [m^3], shape (n_lat, n_z)."""
        return np.outer(self.cross_section_m2(), np.diff(self.z_edges_m))

    def fluid_volume_m3(self) -> np.ndarray:
        """Volume of each cell inside the container [m^3] (open fraction times volume)."""
        return self.open_fraction * self.cell_volume_m3()

    def lateral_coordinate(self, positions_m: np.ndarray) -> np.ndarray:
        """r (axisymmetric) or x (planar) of points of shape (N, 3) [m]."""
        x = np.asarray(positions_m, dtype=float)
        if self.kind == "axisymmetric":
            return np.hypot(x[:, 0], x[:, 1])
        return x[:, 0].copy()

    def lateral_unit(self, positions_m: np.ndarray) -> np.ndarray:
        """Unit vector of the lateral direction at points (N, 3): e_r or e_x (e_x on the axis)."""
        x = np.asarray(positions_m, dtype=float)
        e = np.zeros_like(x)
        if self.kind == "planar":
            e[:, 0] = 1.0
            return e
        r = np.hypot(x[:, 0], x[:, 1])
        on_axis = r < 1e-300
        safe = np.where(on_axis, 1.0, r)
        e[:, 0] = np.where(on_axis, 1.0, x[:, 0] / safe)
        e[:, 1] = np.where(on_axis, 0.0, x[:, 1] / safe)
        return e


def tube_grid(
    radius_m: float, z_min_m: float, z_max_m: float, cell_m: float, n_radial: int = 1
) -> CouplingGrid:
    """Axisymmetric grid of a vertical tube of radius ``radius_m`` on the z axis.

    Parameters
    ----------
    radius_m : float
        Tube inner radius [m]; the outer radial edge is the wall (all cells fully open).
    z_min_m, z_max_m : float
        Height range [m]: bottom (gas inlet) and top (outlet) of the grid.
    cell_m : float
        Target cell height [m] (rounded so that the cells fill the range).
    n_radial : int
        Radial cells (1: a 1D axial grid, cells are slabs of the whole cross-section).
    """
    if not radius_m > 0.0 or not z_max_m > z_min_m or not cell_m > 0.0:
        raise CouplingError(
            f"tube grid needs radius > 0, z_max > z_min and cell > 0; got radius {radius_m} m, "
            f"z {z_min_m}..{z_max_m} m, cell {cell_m} m"
        )
    if n_radial < 1:
        raise CouplingError(f"n_radial must be >= 1, got {n_radial}")
    n_z = max(1, round((z_max_m - z_min_m) / cell_m))
    r = np.linspace(0.0, radius_m, n_radial + 1)
    z = np.linspace(z_min_m, z_max_m, n_z + 1)
    return CouplingGrid("axisymmetric", r, z, np.ones((n_radial, n_z)))


def planar_grid(
    x_edges_m: Sequence[float],
    z_edges_m: Sequence[float],
    depth_m: float,
    inside: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    subsamples: int = 8,
) -> CouplingGrid:
    """Planar (quasi-2D slab) grid with open fractions from a container test.

    Parameters
    ----------
    x_edges_m, z_edges_m : sequence of float
        Cell edges [m].
    depth_m : float
        Slab depth along y [m].
    inside : callable, optional
        ``inside(x, z) -> bool array``: whether points of the (x, z) plane are inside the
        container (outline minus internals). Default: everything is inside.
    subsamples : int
        Points per cell and direction for the open fraction (``subsamples**2`` per cell).
    """
    xe = np.asarray(x_edges_m, dtype=float)
    ze = np.asarray(z_edges_m, dtype=float)
    shape = (xe.size - 1, ze.size - 1)
    if inside is None:
        return CouplingGrid("planar", xe, ze, np.ones(shape), depth_m)
    if subsamples < 1:
        raise CouplingError(f"subsamples must be >= 1, got {subsamples}")
    t = (np.arange(subsamples) + 0.5) / subsamples
    xs = (xe[:-1, None] + np.diff(xe)[:, None] * t[None, :]).ravel()
    zs = (ze[:-1, None] + np.diff(ze)[:, None] * t[None, :]).ravel()
    gx, gz = np.meshgrid(xs, zs, indexing="ij")
    ins = np.asarray(inside(gx, gz), dtype=float).reshape(
        shape[0], subsamples, shape[1], subsamples
    )
    return CouplingGrid("planar", xe, ze, ins.mean(axis=(1, 3)), depth_m)


def _inside_polygon(
    x: np.ndarray, z: np.ndarray, poly: Sequence[tuple[float, float]]
) -> np.ndarray:
    """Even-odd test of points against a polygon (vectorised ray casting)."""
    inside = np.zeros(np.shape(x), dtype=bool)
    n = len(poly)
    for k in range(n):
        x1, z1 = poly[k]
        x2, z2 = poly[(k + 1) % n]
        if z1 == z2:
            continue
        crosses = (z1 > z) != (z2 > z)
        x_cross = x1 + (z - z1) * (x2 - x1) / (z2 - z1)
        inside ^= crosses & (x < x_cross)
    return inside


def shaft_grid(  # type: ignore[no-untyped-def]
    geometry, cell_m: float, z_max_m: float | None = None, depth_m: float | None = None
) -> CouplingGrid:
    """Planar grid of a :class:`rom.case.ShaftGeometry` slab: outline minus the internals.

    Parameters
    ----------
    geometry : rom.case.ShaftGeometry
        The one geometry definition (outline, cylinders, Christmas tree, depth).
    cell_m : float
        Target cell size [m] in x and z.
    z_max_m : float, optional
        Top of the grid (the gas outlet) [m]; default the fill height.
    depth_m : float, optional
        Depth of the simulated slab [m] (default the geometry's). A slab thinner than the rig
        takes the gas flow scaled by ``depth_m / geometry.depth_m``.
    """
    if not cell_m > 0.0:
        raise CouplingError(f"cell_m must be > 0 m, got {cell_m}")
    top = geometry.fill_height_m if z_max_m is None else float(z_max_m)
    hw = 0.5 * geometry.width_m
    nx = max(1, round(2.0 * hw / cell_m))
    nz = max(1, round(top / cell_m))
    poly = geometry.outline()
    tree = geometry.christmas_tree.vertices() if geometry.christmas_tree is not None else None

    def inside(x: np.ndarray, z: np.ndarray) -> np.ndarray:
        ok = _inside_polygon(x, z, poly)
        for c in geometry.cylinders:
            ok &= (x - c.x_m) ** 2 + (z - c.z_m) ** 2 > c.radius_m**2
        if tree is not None:
            ok &= ~_inside_polygon(x, z, tree)
        return ok

    depth = geometry.depth_m if depth_m is None else float(depth_m)
    return planar_grid(np.linspace(-hw, hw, nx + 1), np.linspace(0.0, top, nz + 1),
                       depth, inside)  # fmt: skip


def shaft_inflows(geometry, flow_m3_s: float) -> tuple[GasInflow, ...]:  # type: ignore[no-untyped-def]
    """The shaft's side gas inlets as grid inflows, the flow split equally between them."""
    inlets = geometry.gas_inlets
    if flow_m3_s > 0.0 and not inlets:
        raise CouplingError("the shaft geometry has no gas inlets for a gas flow > 0")
    return tuple(
        GasInflow(flow_m3_s / len(inlets), g.side, (g.z_bottom_m, g.z_top_m)) for g in inlets
    )


# --------------------------------------------------------------------------------------------
# Kernel averaging and porosity
# --------------------------------------------------------------------------------------------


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
        particle=part[keep].astype(np.int64), cell=cell[keep].astype(np.int64),
        weight=w[keep], n_particles=n, n_cells=grid.shape[0] * n_z,
    )  # fmt: skip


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
    return PorosityField(eps, vs, np.where(open_, 1.0 / diameter_m, 0.0),
                         np.where(open_, diameter_m**-2, 0.0), empty, 0.0)  # fmt: skip


# --------------------------------------------------------------------------------------------
# Resistance laws
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GasState:
    """Gas density [kg/m^3] and dynamic viscosity [Pa s] (from :mod:`rom.physics.gas` for air)."""

    density_kg_m3: float
    viscosity_Pa_s: float

    def __post_init__(self) -> None:
        if not self.density_kg_m3 > 0.0 or not self.viscosity_Pa_s > 0.0:
            raise CouplingError(
                f"gas density and viscosity must be > 0, got {self.density_kg_m3} kg/m^3, "
                f"{self.viscosity_Pa_s} Pa s"
            )


def _check_drag(drag: str) -> None:
    if drag not in DRAG_MODELS:
        raise CouplingError(f"drag model {drag!r} unknown; allowed: {', '.join(DRAG_MODELS)}")


def resistance(
    drag: str,
    eps: np.ndarray,
    slip_m_s: np.ndarray,
    gas: GasState,
    *,
    inv_d: np.ndarray,
    inv_d2: np.ndarray | None = None,
) -> np.ndarray:
    """Bed resistance ``R`` [Pa s/m^2] with ``-grad p = R U_s`` (force on the solids per volume).

    Parameters
    ----------
    drag : {"ergun", "di_felice"}
        ``ergun``: ``R = A mu (1-eps)^2 <1/d^2> / eps^3 + B rho (1-eps) |U_s| <1/d> / eps^3``
        (Ergun 1952, Chem. Eng. Prog. 48:89); ``di_felice``: ``R = n f_D / (eps |U_s|)`` with
        ``n = (1-eps) / (pi d^3/6)`` and the Di Felice drag ``f_D`` of
        :func:`rom.physics.correlations.di_felice_drag` at ``d = 1 / <1/d>``.
    eps : ndarray
        Porosity [-].
    slip_m_s : ndarray
        Superficial slip speed ``|U_s|`` [m/s].
    gas : GasState
    inv_d : ndarray
        ``<1/d>`` [1/m] of the effective diameters (sphericity times diameter).
    inv_d2 : ndarray, optional
        ``<1/d^2>`` [1/m^2] (Ergun; default ``inv_d**2``).
    """
    _check_drag(drag)
    e = np.asarray(eps, dtype=float)
    s = np.maximum(np.abs(np.asarray(slip_m_s, dtype=float)), _MIN_SLIP)
    mu, rho = gas.viscosity_Pa_s, gas.density_kg_m3
    if drag == "ergun":
        i2 = inv_d * inv_d if inv_d2 is None else inv_d2
        return (ERGUN_A * mu * (1.0 - e) ** 2 * i2 + ERGUN_B * rho * (1.0 - e) * s * inv_d) / e**3
    d = 1.0 / np.asarray(inv_d, dtype=float)
    f = di_felice_drag(s, d, e, rho, mu)
    n = (1.0 - e) / (math.pi * d**3 / 6.0)
    return n * f / (e * s)


# --------------------------------------------------------------------------------------------
# Gas solve
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GasInflow:
    """Gas entering through part of a grid boundary, spread uniformly over the open area.

    Parameters
    ----------
    flow_m3_s : float
        Volumetric flow [m^3/s] (planar grids: through the slab of depth ``depth_m``).
    side : {"bottom", "left", "right"}
        Grid boundary (axisymmetric grids: "bottom" or "right", the tube wall).
    range_m : tuple of float, optional
        Coordinate range along the side [m] (x or r for the bottom, z for a side); default all.
    """

    flow_m3_s: float
    side: str = "bottom"
    range_m: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.side not in INFLOW_SIDES:
            raise CouplingError(f"inflow side {self.side!r} unknown; allowed: {INFLOW_SIDES}")
        if not math.isfinite(self.flow_m3_s) or self.flow_m3_s < 0.0:
            raise CouplingError(f"inflow must be a finite flow >= 0 m^3/s, got {self.flow_m3_s}")
        if self.range_m is not None and not self.range_m[1] > self.range_m[0]:
            raise CouplingError(f"inflow range_m must be increasing, got {self.range_m}")


@dataclass(frozen=True)
class CouplingSettings:
    """Numerical settings of the coupling.

    Parameters
    ----------
    drag : {"ergun", "di_felice"}
        Drag model.
    kernel_width_d : float
        Kernel width in mean particle diameters (twice the Gaussian's standard deviation).
    interval_steps : int
        DEM steps between coupling updates.
    max_porosity : float
        Porosity cap of the resistance laws (empty cells) [-].
    tolerance : float
        Picard iteration stops when the largest relative change of the cells' slip speed
        falls below this [-].
    max_iterations : int
        Picard iteration limit.
    relaxation : float
        Under-relaxation of the slip speed between Picard iterations (0.5 makes the Ergun
        fixed point a contraction with factor below 1/2 at any Reynolds number).
    """

    drag: str = "ergun"
    kernel_width_d: float = 2.0
    interval_steps: int = 50
    max_porosity: float = 0.99
    tolerance: float = 1e-10
    max_iterations: int = 200
    relaxation: float = 0.5

    def __post_init__(self) -> None:
        _check_drag(self.drag)
        if not 0.5 <= self.kernel_width_d <= 10.0:
            raise CouplingError(
                f"kernel_width_d must lie in [0.5, 10] diameters, got {self.kernel_width_d}"
            )
        if self.interval_steps < 1:
            raise CouplingError(f"interval_steps must be >= 1, got {self.interval_steps}")
        if not 0.5 < self.max_porosity < 1.0:
            raise CouplingError(f"max_porosity must lie in (0.5, 1), got {self.max_porosity}")
        if not 0.0 < self.relaxation <= 1.0:
            raise CouplingError(f"relaxation must lie in (0, 1], got {self.relaxation}")
        if not self.tolerance > 0.0 or self.max_iterations < 1:
            raise CouplingError("tolerance must be > 0 and max_iterations >= 1")


@dataclass(frozen=True, eq=False)
class GasSolution:
    """A converged gas flow on a coupling grid.

    Attributes
    ----------
    pressure_Pa : ndarray, shape (n_lat, n_z)
        Gauge pressure at the cell centres [Pa] (0 at the top outlet; NaN in closed cells).
    velocity_m_s : ndarray, shape (n_lat, n_z, 2)
        Superficial gas velocity (lateral, z) at the cell centres [m/s].
    slip_m_s : ndarray, shape (n_lat, n_z)
        Superficial slip speed the cells' resistance was evaluated at [m/s].
    resistance_Pa_s_m2 : ndarray, shape (n_lat, n_z)
        Converged resistance R [Pa s/m^2].
    porosity : ndarray, shape (n_lat, n_z)
        Porosity used (capped) [-].
    inflow_m3_s, outflow_m3_s : float
        Imposed inflow and the flow leaving through the top [m^3/s] (equal: mass conservation).
    inlet_force_N : ndarray, shape (2,)
        Pressure force on the gas at the inflow faces, (lateral, z) [N]; for a bottom inflow
        the z part is the pressure drop times the area (the outlet is at p = 0).
    iterations : int
        Picard iterations.
    """

    pressure_Pa: np.ndarray
    velocity_m_s: np.ndarray
    slip_m_s: np.ndarray
    resistance_Pa_s_m2: np.ndarray
    porosity: np.ndarray
    inflow_m3_s: float
    outflow_m3_s: float
    inlet_force_N: np.ndarray
    iterations: int

    def mean_pressure_Pa(self, grid: CouplingGrid) -> np.ndarray:
        """Pressure averaged over each horizontal row, fluid-volume weighted [Pa], (n_z,)."""
        vf = grid.fluid_volume_m3()
        p = np.where(np.isfinite(self.pressure_Pa), self.pressure_Pa, 0.0)
        return np.sum(p * vf, axis=0) / np.maximum(np.sum(vf, axis=0), 1e-300)


@dataclass(frozen=True, eq=False)
class _Faces:
    """Internal and boundary faces of the active cells (flat cell indices)."""

    a: np.ndarray  # cell on the low side
    b: np.ndarray  # cell on the high side
    area: np.ndarray
    dist: np.ndarray
    axis: np.ndarray  # 0 lateral, 1 z
    top: np.ndarray  # cells with an outlet face
    top_area: np.ndarray
    top_dist: np.ndarray


def _faces(grid: CouplingGrid) -> _Faces:
    n_lat, n_z = grid.shape
    le, ze = grid.lateral_edges_m, grid.z_edges_m
    f = grid.open_fraction
    dz = np.diff(ze)
    lc, zc = grid.lateral_centres_m, grid.z_centres_m
    idx = np.arange(n_lat * n_z).reshape(n_lat, n_z)
    # lateral faces between column i and i+1, at edge i+1
    if grid.kind == "axisymmetric":
        lat_area = 2.0 * math.pi * le[1:-1, None] * dz[None, :]
    else:
        lat_area = np.broadcast_to(grid.depth_m * dz[None, :], (n_lat - 1, n_z))
    lat_area = lat_area * np.minimum(f[:-1], f[1:])
    lat_dist = np.broadcast_to(np.diff(lc)[:, None], (n_lat - 1, n_z))
    ver_area = grid.cross_section_m2()[:, None] * np.minimum(f[:, :-1], f[:, 1:])
    ver_dist = np.broadcast_to(np.diff(zc)[None, :], (n_lat, n_z - 1))
    a = np.concatenate([idx[:-1].ravel(), idx[:, :-1].ravel()])
    b = np.concatenate([idx[1:].ravel(), idx[:, 1:].ravel()])
    area = np.concatenate([lat_area.ravel(), ver_area.ravel()])
    dist = np.concatenate([lat_dist.ravel(), ver_dist.ravel()])
    axis = np.concatenate([np.zeros(lat_area.size, int), np.ones(ver_area.size, int)])
    keep = area > 0.0
    top_area = grid.cross_section_m2() * f[:, -1]
    top_keep = top_area > 0.0
    return _Faces(
        a[keep], b[keep], area[keep], dist[keep], axis[keep], idx[:, -1][top_keep],
        top_area[top_keep], np.full(int(top_keep.sum()), 0.5 * dz[-1]),
    )  # fmt: skip


def _inflow_faces(grid: CouplingGrid, inflows: Sequence[GasInflow]) -> tuple[np.ndarray, ...]:
    """Inflow faces: cells, flows [m^3/s], areas [m^2], half cell widths [m], axis (0 lateral,
    1 z) and the sign of the entering direction along that axis."""
    n_lat, n_z = grid.shape
    le, ze = grid.lateral_edges_m, grid.z_edges_m
    f = grid.open_fraction
    idx = np.arange(n_lat * n_z).reshape(n_lat, n_z)
    parts: list[tuple[np.ndarray, ...]] = []
    for q in inflows:
        if q.side == "bottom":
            c = idx[:, 0]
            lo, hi = le[:-1], le[1:]
            a0, a1 = q.range_m if q.range_m is not None else (le[0], le[-1])
            if grid.kind == "axisymmetric":
                ov = math.pi * (np.clip(hi, a0, a1) ** 2 - np.clip(lo, a0, a1) ** 2)
            else:
                ov = (np.clip(hi, a0, a1) - np.clip(lo, a0, a1)) * grid.depth_m
            area = ov * f[:, 0]
            half = np.full(n_lat, 0.5 * (ze[1] - ze[0]))
            axis, sign = 1, 1.0
        else:
            if q.side == "left" and grid.kind == "axisymmetric":
                raise CouplingError("an axisymmetric grid's left side is the axis: no inflow")
            col = 0 if q.side == "left" else n_lat - 1
            edge = le[0] if q.side == "left" else le[-1]
            c = idx[col]
            a0, a1 = q.range_m if q.range_m is not None else (ze[0], ze[-1])
            seg = np.clip(ze[1:], a0, a1) - np.clip(ze[:-1], a0, a1)
            width = 2.0 * math.pi * edge if grid.kind == "axisymmetric" else grid.depth_m
            area = seg * width * f[col]
            half = np.full(n_z, 0.5 * (le[col + 1] - le[col]))
            axis, sign = 0, (1.0 if q.side == "left" else -1.0)
        total = float(area.sum())
        if q.flow_m3_s > 0.0 and total <= 0.0:
            raise CouplingError(f"inflow on side {q.side} range {q.range_m} has no open face")
        keep = area > 0.0
        k = int(keep.sum())
        parts.append((c[keep], q.flow_m3_s * area[keep] / max(total, 1e-300), area[keep],
                      half[keep], np.full(k, axis), np.full(k, sign)))  # fmt: skip
    if not parts:
        e = np.zeros(0)
        return e.astype(int), e, e, e, e.astype(int), e
    return tuple(np.concatenate(col) for col in zip(*parts, strict=True))


def solve_gas(
    grid: CouplingGrid,
    field_: PorosityField,
    gas: GasState,
    inflows: Sequence[GasInflow],
    settings: CouplingSettings | None = None,
    *,
    solid_velocity_m_s: np.ndarray | None = None,
    shape_factor: float = 1.0,
    reference_diameter_m: float | None = None,
) -> GasSolution:
    """Steady Darcy-Forchheimer gas flow through the porosity field.

    ``-grad p = R (U - eps V_s)`` in every open cell, mass conservation ``div U = 0``, the
    inflows as fluxes, p = 0 on the top of the grid, no flux through walls and the other sides.
    Finite volumes: face resistance the mean of its two cells' (resistances in series), Picard
    iteration on the cells' slip speeds with under-relaxation, a sparse direct solve each.

    Parameters
    ----------
    grid : CouplingGrid
    field_ : PorosityField
        From :func:`porosity_field` on the same grid.
    gas : GasState
    inflows : sequence of GasInflow
    settings : CouplingSettings, optional
    solid_velocity_m_s : ndarray, shape (n_lat, n_z, 2), optional
        Volume-averaged solid velocity (lateral, z) per cell [m/s] (default: fixed bed).
    shape_factor : float
        Sphericity: the effective diameter is ``shape_factor * 2 r``.
    reference_diameter_m : float, optional
        Effective diameter [m] used in cells without particles (default: the mean of the
        field's Sauter diameters).

    Raises
    ------
    CouplingError
        If the Picard iteration does not converge or no outlet is open.
    """
    cfg = settings or CouplingSettings()
    n_lat, n_z = grid.shape
    nc = n_lat * n_z
    open_ = (grid.open_fraction >= MIN_OPEN_FRACTION).ravel()
    eps = np.minimum(field_.porosity, cfg.max_porosity).ravel()
    has = field_.solid_volume_m3.ravel() > 0.0
    if reference_diameter_m is None:
        if not np.any(has):
            raise CouplingError("no particles on the grid: give reference_diameter_m")
        reference_diameter_m = 1.0 / float(np.mean(field_.inverse_diameter_m.ravel()[has]))
    inv_d_ref = 1.0 / (shape_factor * reference_diameter_m)
    inv_d = np.where(has, field_.inverse_diameter_m.ravel() / shape_factor, inv_d_ref)
    inv_d2 = np.where(has, field_.inverse_diameter2_m2.ravel() / shape_factor**2, inv_d_ref**2)
    vs = (
        np.zeros((nc, 2)) if solid_velocity_m_s is None else np.reshape(solid_velocity_m_s, (nc, 2))
    )
    faces = _faces(grid)
    if faces.top.size == 0:
        raise CouplingError("the top row of the grid has no open cell: no gas outlet")
    in_cell, in_flow, in_area, in_half, in_ax, in_sign = _inflow_faces(grid, inflows)
    total_in = float(in_flow.sum())

    act = np.nonzero(open_)[0]
    pos = np.full(nc, -1)
    pos[act] = np.arange(act.size)
    a, b = pos[faces.a], pos[faces.b]
    ax = faces.axis
    # superficial solid-carried flux eps V_s . n across each face (mean of the two cells)
    carried = 0.5 * (eps[faces.a] * vs[faces.a, ax] + eps[faces.b] * vs[faces.b, ax])
    carried_top = eps[faces.top] * vs[faces.top, 1]
    rhs = np.zeros(act.size)
    np.add.at(rhs, pos[in_cell], in_flow)
    np.add.at(rhs, a, -faces.area * carried)
    np.add.at(rhs, b, faces.area * carried)
    np.add.at(rhs, pos[faces.top], -faces.top_area * carried_top)

    u_guess = total_in / float(np.sum(faces.top_area)) if total_in > 0.0 else 0.0
    slip = np.full(nc, abs(u_guess))
    p = np.zeros(act.size)
    u_c = np.zeros((nc, 2))
    iterations = 0
    for _ in range(cfg.max_iterations):
        iterations += 1
        r_c = resistance(cfg.drag, eps, slip, gas, inv_d=inv_d, inv_d2=inv_d2)
        r_f = 0.5 * (r_c[faces.a] + r_c[faces.b])
        cond = faces.area / (r_f * faces.dist)
        cond_top = faces.top_area / (r_c[faces.top] * faces.top_dist)
        rows = np.concatenate([a, b, a, b, pos[faces.top]])
        cols = np.concatenate([a, b, b, a, pos[faces.top]])
        vals = np.concatenate([cond, cond, -cond, -cond, cond_top])
        mat = sp.csc_matrix((vals, (rows, cols)), shape=(act.size, act.size))
        p = spla.spsolve(mat, rhs)
        # face velocities, then cell-centre velocities (mean of the two faces per direction)
        flux = cond * (p[a] - p[b]) + faces.area * carried
        u_f = flux / faces.area
        acc = np.zeros((nc, 2))
        np.add.at(acc, (faces.a, ax), u_f)
        np.add.at(acc, (faces.b, ax), u_f)
        u_top = cond_top * p[pos[faces.top]] / faces.top_area + carried_top
        acc[faces.top, 1] += u_top
        in_u = in_flow / in_area
        np.add.at(acc, (in_cell, in_ax), in_sign * in_u)
        # a wall face (no flux) counts as a zero velocity on that side
        u_c = acc / 2.0
        new_slip = np.hypot(u_c[:, 0] - eps * vs[:, 0], u_c[:, 1] - eps * vs[:, 1])
        change = np.max(np.abs(new_slip - slip) / np.maximum(new_slip, _MIN_SLIP + abs(u_guess)))
        converged = change < cfg.tolerance
        slip = np.where(open_, slip + cfg.relaxation * (new_slip - slip), 0.0)
        if converged:
            break
    else:
        raise CouplingError(
            f"gas Picard iteration did not converge to {cfg.tolerance:g} in "
            f"{cfg.max_iterations} iterations (last change {change:.3g})"
        )
    r_c = resistance(cfg.drag, eps, slip, gas, inv_d=inv_d, inv_d2=inv_d2)
    pressure = np.full(nc, np.nan)
    pressure[act] = p
    outflow = float(np.sum(cond_top * p[pos[faces.top]] + faces.top_area * carried_top))
    # pressure on the inflow faces: extrapolated over the half cell with the cell's law
    s_in = in_u * in_sign - eps[in_cell] * vs[in_cell, in_ax]
    p_in = pressure[in_cell] + in_sign * r_c[in_cell] * s_in * in_half
    force = np.zeros(2)
    np.add.at(force, in_ax, in_sign * p_in * in_area)
    if grid.kind == "axisymmetric":
        force[0] = 0.0  # the ring's radial pressure forces cancel around the axis
    return GasSolution(
        pressure_Pa=pressure.reshape(n_lat, n_z), velocity_m_s=u_c.reshape(n_lat, n_z, 2),
        slip_m_s=slip.reshape(n_lat, n_z), resistance_Pa_s_m2=r_c.reshape(n_lat, n_z),
        porosity=eps.reshape(n_lat, n_z), inflow_m3_s=total_in, outflow_m3_s=outflow,
        inlet_force_N=force, iterations=iterations,
    )  # fmt: skip


# --------------------------------------------------------------------------------------------
# Forces on the particles
# --------------------------------------------------------------------------------------------


def solid_velocity(
    grid: CouplingGrid, field_: PorosityField, positions_m: np.ndarray, velocities_m_s: np.ndarray,
    radii_m: np.ndarray,
) -> np.ndarray:  # fmt: skip
    """Volume-averaged particle velocity (lateral, z) per cell [m/s], shape (n_lat, n_z, 2)."""
    w = field_.weights
    vol = (4.0 / 3.0) * math.pi * np.asarray(radii_m, dtype=float) ** 3
    v = np.asarray(velocities_m_s, dtype=float)
    v_lat = np.sum(v * grid.lateral_unit(positions_m), axis=1)
    vs = field_.solid_volume_m3.ravel()
    out = np.zeros((vs.size, 2))
    for k, comp in enumerate((v_lat, v[:, 2])):
        out[:, k] = np.divide(w.to_cells(vol * comp), vs, out=np.zeros_like(vs), where=vs > 0.0)
    return out.reshape(*grid.shape, 2)


def particle_forces(
    grid: CouplingGrid,
    field_: PorosityField,
    solution: GasSolution,
    positions_m: np.ndarray,
    velocities_m_s: np.ndarray,
    radii_m: np.ndarray,
    gas: GasState,
    *,
    drag: str = "ergun",
    shape_factor: float = 1.0,
) -> np.ndarray:
    """Total gas force on each particle [N], shape (N, 3), from its own slip velocity.

    For particle i and each cell c it overlaps (kernel weight w_ic), the superficial slip is
    ``U_s = U_c - eps_c v_i`` (``U_c`` the cell's superficial gas velocity turned into 3D with
    the particle's lateral unit vector) and the force ``w_ic V_i / (1 - eps_c) R_i(|U_s|) U_s``:
    the particle's volume share of the bed's momentum sink, with the resistance law of its own
    effective diameter (:func:`resistance`). This is drag plus the pressure-gradient force;
    summed over a fixed bed it equals the gas's pressure-drop force.
    """
    _check_drag(drag)
    w = field_.weights
    x = np.asarray(positions_m, dtype=float)
    v = np.asarray(velocities_m_s, dtype=float)
    r = np.asarray(radii_m, dtype=float)
    i, c = w.particle, w.cell
    eps_cap = solution.porosity.ravel()[c]
    phi = 1.0 - field_.porosity.ravel()[c]
    u = solution.velocity_m_s.reshape(-1, 2)[c]
    e_lat = grid.lateral_unit(x)[i]
    slip = u[:, :1] * e_lat - eps_cap[:, None] * v[i]
    slip[:, 2] += u[:, 1]
    speed = np.sqrt(np.sum(slip**2, axis=1))
    inv_d = 1.0 / (shape_factor * 2.0 * r[i])
    res = resistance(drag, eps_cap, speed, gas, inv_d=inv_d)
    vol = (4.0 / 3.0) * math.pi * r[i] ** 3
    coef = w.weight * vol / phi * res
    f = np.zeros((w.n_particles, 3))
    for k in range(3):
        f[:, k] = np.bincount(i, weights=coef * slip[:, k], minlength=w.n_particles)
    return f


# --------------------------------------------------------------------------------------------
# The coupled loop
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class CouplingState:
    """One coupling update.

    Attributes
    ----------
    time_s : float
        Simulated time of the update [s].
    field : PorosityField
    solution : GasSolution
    forces_N : ndarray, shape (N, 3)
        Force handed to the DEM [N] (zero for removed particles and those off the grid).
    particle_force_N : ndarray, shape (3,)
        Sum of ``forces_N`` [N].
    exchange_N : ndarray, shape (2,)
        Momentum sink of the gas, ``sum_c V_c R_c U_s,c`` (lateral, z) [N]: the force on the
        solids as the gas solve sees it (lateral part 0 for axisymmetric grids).
    """

    time_s: float
    field: PorosityField
    solution: GasSolution
    forces_N: np.ndarray
    particle_force_N: np.ndarray
    exchange_N: np.ndarray

    @property
    def momentum_imbalance(self) -> float:
        """``|F_particles,z - exchange_z| / |exchange_z|`` [-] (Newton's third law check)."""
        ez = float(self.exchange_N[1])
        return abs(float(self.particle_force_N[2]) - ez) / max(abs(ez), 1e-300)


@dataclass
class GasCoupling:
    """Gas-solid coupling of a :class:`dem_core.Simulation` on a grid.

    Parameters
    ----------
    grid : CouplingGrid
        Must cover the particles to couple (particles outside its z range get no gas force,
        e.g. those discharged below the orifice).
    gas : GasState
    inflows : sequence of GasInflow
    settings : CouplingSettings
    shape_factor : float
        Effective diameter over DEM diameter, ``d_eff = shape_factor * 2 r``: the sphericity of
        the real particles (divided by the coarse-graining factor for coarse-grained spheres,
        so that the drag per unit bed volume stays that of the real bed).
    """

    grid: CouplingGrid
    gas: GasState
    inflows: Sequence[GasInflow]
    settings: CouplingSettings = field(default_factory=CouplingSettings)
    shape_factor: float = 1.0
    updates: int = 0

    def __post_init__(self) -> None:
        if not 0.0 < self.shape_factor <= 1.0:
            raise CouplingError(
                f"shape_factor (sphericity) must lie in (0, 1], got {self.shape_factor}"
            )
        self.inflows = tuple(self.inflows)

    def coupled_mask(self, sim) -> np.ndarray:  # type: ignore[no-untyped-def]
        """Live particles inside the grid's z range (the ones that feel the gas)."""
        x = sim.array("x")
        z0, z1 = self.grid.z_edges_m[0], self.grid.z_edges_m[-1]
        return sim.array("alive").astype(bool) & (x[:, 2] >= z0) & (x[:, 2] <= z1)

    def state(self, sim) -> CouplingState:  # type: ignore[no-untyped-def]
        """Porosity, gas flow and particle forces for the current particle state."""
        x, v, r = sim.array("x"), sim.array("v"), sim.array("radius")
        mask = self.coupled_mask(sim)
        if not np.any(mask):
            raise CouplingError("no live particle inside the coupling grid")
        width = self.settings.kernel_width_d * 2.0 * float(np.mean(r[mask]))
        fld = porosity_field(self.grid, x, r, width, mask)
        vs = solid_velocity(self.grid, fld, x, v, r)
        sol = solve_gas(self.grid, fld, self.gas, self.inflows, self.settings,
                        solid_velocity_m_s=vs, shape_factor=self.shape_factor)  # fmt: skip
        f = particle_forces(self.grid, fld, sol, x, v, r, self.gas, drag=self.settings.drag,
                            shape_factor=self.shape_factor)  # fmt: skip
        f[~mask] = 0.0
        eps = sol.porosity
        u = sol.velocity_m_s - eps[..., None] * vs
        sink = (self.grid.fluid_volume_m3() * sol.resistance_Pa_s_m2)[..., None] * u
        sink[fld.solid_volume_m3 <= 0.0] = 0.0  # cells without grains exchange nothing
        exch = sink.reshape(-1, 2).sum(axis=0)
        if self.grid.kind == "axisymmetric":
            exch[0] = 0.0
        return CouplingState(sim.time_s, fld, sol, f, f.sum(axis=0), exch)

    def update(self, sim) -> CouplingState:  # type: ignore[no-untyped-def]
        """Compute the state and hand the forces to the simulation."""
        st = self.state(sim)
        sim.set_external_force(st.forces_N)
        self.updates += 1
        return st

    def run(
        self, sim, n_steps: int, on_update: Callable[[CouplingState], None] | None = None
    ) -> CouplingState | None:  # type: ignore[no-untyped-def]
        """Advance ``n_steps`` DEM steps, updating the gas force every ``interval_steps``.

        The forces are updated before each interval (so the first interval already feels the
        gas); returns the last state (None if ``n_steps`` <= 0).
        """
        done, last = 0, None
        k = self.settings.interval_steps
        while done < n_steps:
            last = self.update(sim)
            if on_update is not None:
                on_update(last)
            m = min(k, n_steps - done)
            sim.run(m)
            done += m
        return last


# --------------------------------------------------------------------------------------------
# The tube rig: coupled pressure drop and discharge with counter-flowing air
# --------------------------------------------------------------------------------------------

#: Rows this many mean diameters from the bed's bottom and top are left out of the pressure
#: gradient fit (the floor's and the free surface's porosity layers, and the kernel's reach).
TUBE_FIT_MARGIN_D = 3.0

Progress = Callable[[int, int], None]


def settle_bed(sim, d50_m: float) -> None:  # type: ignore[no-untyped-def]
    """Let a lattice collapse (0.3 s), then run until at rest by :mod:`rom.engines.dem_tube`'s
    kinetic-energy criterion (at most 3 s)."""
    from rom.engines.dem_tube import SETTLED_KE_FRACTION

    m_mean = float(np.mean(sim.array("mass")))
    ke_limit = SETTLED_KE_FRACTION * m_mean * 9.81 * d50_m
    sim.run(round(0.3 / sim.dt))
    sim.run_until_settled(ke_limit, max(1, round(0.05 / sim.dt)), round(3.0 / sim.dt))


def _bed_top(sim) -> float:  # type: ignore[no-untyped-def]
    alive = sim.array("alive").astype(bool)
    x, r = sim.array("x")[alive], sim.array("radius")[alive]
    return float(np.percentile(x[:, 2] + r, 99.0))


def _tube_coupling(
    case, sim, gas: GasState, flow_m3_s: float, settings: CouplingSettings, cell_d: float,
    n_radial: int,
) -> GasCoupling:  # type: ignore[no-untyped-def]  # fmt: skip
    d50 = case.material.d50_m
    x = sim.array("x")[sim.array("alive").astype(bool)]
    z_top = float(x[:, 2].max()) + 2.0 * d50
    grid = tube_grid(0.5 * case.geometry.inner_diameter_m, 0.0, z_top, cell_d * d50, n_radial)
    return GasCoupling(grid, gas, [GasInflow(flow_m3_s)], settings, case.material.sphericity)


@dataclass(frozen=True)
class TubePressurePoint:
    """Coupled pressure drop at one gas flow, with the closed form and the measurement.

    Attributes
    ----------
    gas_flow_m3_s, superficial_velocity_m_s : float
        Flow [m^3/s] and superficial velocity in the tube [m/s].
    dp_per_m_Pa_m : float
        Pressure gradient of the coupled DEM packing [Pa/m] (linear fit of the row-mean
        pressure over the bed's interior).
    mean_porosity : float
        Fluid-volume mean porosity of the same rows [-].
    ergun_Pa_m : float
        Closed-form Ergun at that mean porosity and the particles' effective diameter [Pa/m].
    measured_Pa_m : float or None
        The measured value at this flow (None where none was measured).
    case_id : str or None
        Measured row.
    momentum_imbalance : float
        Particle force sum against the gas sink [-] (:attr:`CouplingState.momentum_imbalance`).
    bed_lift_m : float
        Rise of the particles' mean height under the coupled flow [m] (> 0: the bed lifts).
    """

    gas_flow_m3_s: float
    superficial_velocity_m_s: float
    dp_per_m_Pa_m: float
    mean_porosity: float
    ergun_Pa_m: float
    measured_Pa_m: float | None
    case_id: str | None
    momentum_imbalance: float
    bed_lift_m: float

    @property
    def ratio_to_ergun(self) -> float:
        """Coupled / closed-form Ergun [-]."""
        return self.dp_per_m_Pa_m / self.ergun_Pa_m

    @property
    def ratio_to_measured(self) -> float | None:
        """Coupled / measured [-] (None without a measurement)."""
        return None if self.measured_Pa_m is None else self.dp_per_m_Pa_m / self.measured_Pa_m


@dataclass(frozen=True)
class TubePressureDrop:
    """Coupled tube-rig pressure drops of one settled DEM packing."""

    material: str
    points: tuple[TubePressurePoint, ...]
    n_particles: int
    bed_height_m: float
    effective_diameter_m: float
    settle_time_s: float
    coupled_time_s: float
    provenance: dict

    def as_dict(self) -> dict:
        """JSON-ready dictionary (ratios included)."""
        pts = []
        for p in self.points:
            d = dict(p.__dict__)
            d.update(ratio_to_ergun=p.ratio_to_ergun, ratio_to_measured=p.ratio_to_measured)
            pts.append(d)
        out = {k: v for k, v in self.__dict__.items() if k != "points"}
        out["points"] = pts
        return out


def tube_pressure_drop(
    case,  # type: ignore[no-untyped-def]
    flows_m3_s: Sequence[float] | None = None,
    *,
    fill_height_m: float = 0.3,
    settings: CouplingSettings | None = None,
    cell_d: float = 1.0,
    n_radial: int = 1,
    coupled_s: float = 0.05,
    density_kg_m3: float | None = None,
    contact_from=None,  # type: ignore[no-untyped-def]
    seed: int = 0,
    threads: int = 1,
    measured=None,  # type: ignore[no-untyped-def]
    progress: Progress | None = None,
) -> TubePressureDrop:
    """Pressure drop per metre of a settled DEM packing in the tube, cold air upwards.

    The bed of :func:`rom.engines.dem_tube.tube_simulation` (gate closed) is settled, then for each
    flow (in increasing order, as on the rig) the two-way coupling runs for ``coupled_s`` and
    the pressure gradient is fitted over the bed's interior rows (``TUBE_FIT_MARGIN_D`` mean
    diameters from the floor and the surface). Air enters uniformly over the bottom.

    Parameters
    ----------
    case : rom.case.Case
        A tube case.
    flows_m3_s : sequence of float, optional
        Gas flows [m^3/s] at the case's gas state. Default: the flows of the built-in
        ``tube_pressure_drop.csv`` rows of the case's material in ``measured``, each at its
        measured state.
    fill_height_m : float
        Height of the initial lattice [m] (the settled bed is about 60 % of it).
    settings : CouplingSettings, optional
        Drag model, kernel width, coupling interval.
    cell_d : float
        Grid cell height in mean diameters.
    n_radial : int
        Radial rings of the grid (1: the cross-section mean).
    coupled_s : float
        Simulated coupled time per flow [s].
    density_kg_m3, contact_from, seed, threads
        As in :func:`rom.engines.dem_tube.tube_simulation`.
    measured : rom.measured.MeasuredData, optional
        Measurements to compare with (default: the repository's ``datasets/measured``).
    progress : callable, optional
        ``progress(done, total)`` after each stage (settling, then each flow).
    """
    from rom.engines.dem_tube import tube_simulation
    from rom.measured.reader import load_measured
    from rom.physics.correlations import ergun_pressure_gradient
    from rom.provenance import REPO_ROOT, provenance

    cfg = settings or CouplingSettings()
    mat = case.material
    if measured is None:
        measured = load_measured(REPO_ROOT / "datasets" / "measured")
    rows = [p for p in measured.pressure_drop if p.material == mat.name]
    if flows_m3_s is None:
        if not rows:
            raise CouplingError(f"no measured pressure drops for {mat.name}: give flows_m3_s")
        runs = [(p.gas_flow_m3_s, GasState(p.gas_density_kg_m3, p.gas_viscosity_Pa_s), p)
                for p in sorted(rows, key=lambda p: p.gas_flow_m3_s)]  # fmt: skip
    else:
        if any(not q > 0.0 for q in flows_m3_s):
            raise CouplingError(f"gas flows must be > 0 m^3/s, got {list(flows_m3_s)}")
        gas = GasState(case.operating.gas_density_kg_m3, case.operating.gas_viscosity_Pa_s)
        runs = []
        for q in sorted(flows_m3_s):
            near = [p for p in rows if abs(p.gas_flow_m3_s - q) <= 0.05 * q]
            runs.append((q, gas, near[0] if near else None))
    total = len(runs) + 1
    setup = tube_simulation(case, fill_height_m=fill_height_m, density_kg_m3=density_kg_m3,
                            contact_from=contact_from, seed=seed, threads=threads)  # fmt: skip
    sim = setup.simulation
    settle_bed(sim, mat.d50_m)
    t_settled = sim.time_s
    if progress is not None:
        progress(1, total)
    top = _bed_top(sim)
    r = sim.array("radius")
    d_eff = 2.0 * mat.sphericity * float(np.sum(r**3) / np.sum(r**2))  # sphericity x Sauter
    area = case.geometry.cross_section_m2
    points = []
    z_mean0 = float(np.mean(sim.array("x")[:, 2]))
    for k, (q, gas, row) in enumerate(runs):
        coupling = _tube_coupling(case, sim, gas, q, cfg, cell_d, n_radial)
        st = coupling.run(sim, max(1, round(coupled_s / sim.dt)))
        st = coupling.update(sim)
        grid = coupling.grid
        zc = grid.z_centres_m
        margin = TUBE_FIT_MARGIN_D * mat.d50_m
        sel = (zc >= margin) & (zc <= top - margin)
        if np.count_nonzero(sel) < 3:
            raise CouplingError(
                f"bed of {top:.3f} m leaves fewer than 3 grid rows between the {margin:.3f} m "
                "margins: raise fill_height_m or refine cell_d"
            )
        p_row = st.solution.mean_pressure_Pa(grid)
        slope = -float(np.polyfit(zc[sel], p_row[sel], 1)[0])
        vf = grid.fluid_volume_m3()[:, sel]
        eps = float(np.sum(st.field.porosity[:, sel] * vf) / np.sum(vf))
        u = q / area
        erg = float(ergun_pressure_gradient(u, d_eff, eps, gas.density_kg_m3, gas.viscosity_Pa_s))
        points.append(TubePressurePoint(
            gas_flow_m3_s=q, superficial_velocity_m_s=u, dp_per_m_Pa_m=slope, mean_porosity=eps,
            ergun_Pa_m=erg, measured_Pa_m=None if row is None else row.dp_per_m_Pa_m,
            case_id=None if row is None else row.case_id,
            momentum_imbalance=st.momentum_imbalance,
            bed_lift_m=float(np.mean(sim.array("x")[:, 2])) - z_mean0,
        ))  # fmt: skip
        if progress is not None:
            progress(k + 2, total)
    sim.set_external_force(np.zeros((len(r), 3)))
    return TubePressureDrop(
        material=mat.name, points=tuple(points), n_particles=sim.n_particles, bed_height_m=top,
        effective_diameter_m=d_eff, settle_time_s=t_settled, coupled_time_s=coupled_s,
        provenance=provenance(
            case=case.name, case_hash=case.hash, fill_height_m=fill_height_m, seed=seed,
            threads=threads, cell_d=cell_d, n_radial=n_radial, drag=cfg.drag,
            kernel_width_d=cfg.kernel_width_d, interval_steps=cfg.interval_steps,
            max_porosity=cfg.max_porosity, tolerance=cfg.tolerance, dt_s=sim.dt,
            density_kg_m3=density_kg_m3,
            contact_from=None if contact_from is None else contact_from.name,
            measured_folder=measured.folder,
        ),
    )  # fmt: skip


@dataclass(frozen=True)
class CoupledDischarge:
    """DEM tube discharge with counter-flowing air (or none).

    Attributes
    ----------
    mass_flow_kg_s : float
        Fitted mass flow after the start-up transient [kg/s].
    gas_flow_m3_s : float
        Counter-flowing air [m^3/s].
    averaged_from_s, averaged_to_s : float
        Fit window after opening [s].
    n_particles : int
    bed_height_m : float
        Settled bed height [m].
    dp_per_m_Pa_m : float
        Mean pressure drop per metre of the bed at the last update [Pa/m] (0 without gas).
    updates : int
        Coupling updates.
    provenance : dict
    """

    mass_flow_kg_s: float
    gas_flow_m3_s: float
    averaged_from_s: float
    averaged_to_s: float
    n_particles: int
    bed_height_m: float
    dp_per_m_Pa_m: float
    updates: int
    provenance: dict


def tube_discharge_coupled(
    case,  # type: ignore[no-untyped-def]
    gas_flow_m3_s: float | None = None,
    *,
    fill_height_m: float = 0.6,
    transient_s: float = 0.5,
    measure_s: float = 1.5,
    preflow_s: float = 0.1,
    settings: CouplingSettings | None = None,
    cell_d: float = 1.5,
    density_kg_m3: float | None = None,
    contact_from=None,  # type: ignore[no-untyped-def]
    seed: int = 0,
    threads: int = 1,
    progress: Progress | None = None,
) -> CoupledDischarge:
    """Tube discharge (as :func:`rom.engines.dem_tube.tube_discharge`) with counter-flowing air.

    The bed is settled, the air switched on for ``preflow_s`` with the gate closed, then the
    gate opens and the coupled discharge runs; air enters uniformly over the bottom and leaves
    at the top of the grid (2 mean diameters above the settled bed). A gas flow of 0 runs the
    same loop without coupling (the reference).

    Parameters
    ----------
    case : rom.case.Case
        A tube case; ``gas_flow_m3_s`` defaults to its operating point's.
    progress : callable, optional
        ``progress(done, total)`` per mass sample (40 samples).
    Other parameters as in :func:`tube_pressure_drop` and
    :func:`rom.engines.dem_tube.tube_discharge`.
    """
    from dem_core.observables import MassFlow, discharged_mass
    from rom.engines.dem_tube import tube_simulation
    from rom.provenance import provenance

    cfg = settings or CouplingSettings()
    q = case.operating.gas_flow_m3_s if gas_flow_m3_s is None else float(gas_flow_m3_s)
    if not q >= 0.0:
        raise CouplingError(f"gas flow must be >= 0 m^3/s, got {q}")
    gas = GasState(case.operating.gas_density_kg_m3, case.operating.gas_viscosity_Pa_s)
    setup = tube_simulation(case, fill_height_m=fill_height_m, density_kg_m3=density_kg_m3,
                            contact_from=contact_from, seed=seed, threads=threads)  # fmt: skip
    sim = setup.simulation
    settle_bed(sim, case.material.d50_m)
    bed = _bed_top(sim)
    coupling = _tube_coupling(case, sim, gas, q, cfg, cell_d, 1) if q > 0.0 else None

    def advance(n: int) -> None:
        if coupling is None:
            sim.run(n)
        else:
            coupling.run(sim, n)

    advance(round(preflow_s / sim.dt))
    t_open = sim.time_s
    sim.set_wall_window(setup.gate_index, 0.0, t_open)
    n_samples = 40
    steps = max(1, round((transient_s + measure_s) / n_samples / sim.dt))
    t = [sim.time_s]
    m = [discharged_mass(sim, 0.0)]
    for k in range(n_samples):
        advance(steps)
        t.append(sim.time_s)
        m.append(discharged_mass(sim, 0.0))
        if progress is not None:
            progress(k + 1, n_samples)
    flow = MassFlow(np.asarray(t) - t_open, np.asarray(m))
    dp = 0.0
    if coupling is not None:
        st = coupling.state(sim)
        p_row = st.solution.mean_pressure_Pa(coupling.grid)
        dp = float(p_row[0] - p_row[-1]) / max(bed, 1e-300)
    return CoupledDischarge(
        mass_flow_kg_s=flow.rate_kg_s(transient_s), gas_flow_m3_s=q,
        averaged_from_s=transient_s, averaged_to_s=float(flow.time_s[-1]),
        n_particles=int(len(sim.array("x"))), bed_height_m=bed, dp_per_m_Pa_m=dp,
        updates=0 if coupling is None else coupling.updates,
        provenance=provenance(
            case=case.name, case_hash=case.hash, gas_flow_m3_s=q, fill_height_m=fill_height_m,
            seed=seed, threads=threads, cell_d=cell_d, drag=cfg.drag,
            kernel_width_d=cfg.kernel_width_d, interval_steps=cfg.interval_steps,
            preflow_s=preflow_s, transient_s=transient_s, measure_s=measure_s, dt_s=sim.dt,
            inflow="uniform over the tube bottom (assumed)",
        ),
    )  # fmt: skip
