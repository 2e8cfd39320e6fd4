"""The coupling grid: structured (lateral, z) cells with open fractions, and gas inflows.

Axisymmetric (lateral = radius, the tube) or planar (lateral = x, averaged over a depth: the
quasi-2D shaft slab); each cell's *open fraction* is the part inside the container, so that cells
cut by a wall use their fluid volume. The shaft's grid and side inlets come from the one
:class:`rom.case.ShaftGeometry` (outline minus cylinders and Christmas tree).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from rom.case import ShaftGeometry
from rom.case.polygon import inside_polygon

#: Grid kinds of :class:`CouplingGrid`.
GRID_KINDS = ("axisymmetric", "planar")
#: Boundaries an inflow may enter through (the top is the pressure outlet).
INFLOW_SIDES = ("bottom", "left", "right")


class CouplingError(ValueError):
    """A coupling request is inconsistent: the message says what and what is allowed."""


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


def shaft_grid(
    geometry: ShaftGeometry,
    cell_m: float,
    z_max_m: float | None = None,
    depth_m: float | None = None,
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
        ok = inside_polygon(x, z, poly)
        for c in geometry.cylinders:
            ok &= (x - c.x_m) ** 2 + (z - c.z_m) ** 2 > c.radius_m**2
        if tree is not None:
            ok &= ~inside_polygon(x, z, tree)
        return ok

    depth = geometry.depth_m if depth_m is None else float(depth_m)
    return planar_grid(np.linspace(-hw, hw, nx + 1), np.linspace(0.0, top, nz + 1), depth, inside)


def shaft_inflows(geometry: ShaftGeometry, flow_m3_s: float) -> tuple[GasInflow, ...]:
    """The shaft's side gas inlets as grid inflows, the flow split equally between them."""
    inlets = geometry.gas_inlets
    if flow_m3_s > 0.0 and not inlets:
        raise CouplingError("the shaft geometry has no gas inlets for a gas flow > 0")
    return tuple(
        GasInflow(flow_m3_s / len(inlets), g.side, (g.z_bottom_m, g.z_top_m)) for g in inlets
    )
