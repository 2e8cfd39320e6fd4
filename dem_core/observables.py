"""Observables: outlet mass flow, descent-velocity profiles, porosity and granular temperature
fields, wall stress, snapshots.

Descent-velocity profiles use particle-based spatio-temporal coarse graining (Weinhart, Thornton,
Luding & Bokhove 2012, Granular Matter 14:289, doi:10.1007/s10035-012-0317-4): a field at point
``p`` is ``sum_i m_i v_i W(p - x_i) / sum_i m_i W(p - x_i)`` with a Gaussian kernel ``W`` of
width ``w`` (about 2.5 d), averaged over snapshots in time; profiles are folded at the symmetry
axis (distance ``|x - x_axis|``), so that the two halves of a symmetric bed average together.
"""

from __future__ import annotations

import datetime
import json
from collections.abc import Callable
from dataclasses import dataclass

import h5py
import numpy as np

from ._kernels import diagnostics as k_diag
from ._kernels.neighbors import FIXED, MOBILE, REMOVED
from .simulation import Simulation


def discharged_mass(sim: Simulation, outlet_z_m: float) -> float:
    """Mass [kg] that has left: removed particles plus live ones below ``outlet_z_m`` [m].

    Fixed (rough-wall) particles and particles still pending insertion never count.
    """
    state = sim.array("alive")
    m = sim.array("mass")
    below = (state == MOBILE) & (sim.array("x")[:, 2] < outlet_z_m)
    gone = (state == REMOVED) & (sim.array("pending") == 0)
    return float(m[gone].sum() + m[below].sum())


@dataclass(frozen=True)
class MassFlow:
    """Discharged mass over time and the mass flow fitted to it.

    Attributes
    ----------
    time_s : ndarray, shape (K,)
        Sample times [s].
    mass_kg : ndarray, shape (K,)
        Discharged mass at those times [kg].
    """

    time_s: np.ndarray
    mass_kg: np.ndarray

    def rate_kg_s(self, t_from_s: float | None = None) -> float:
        """Least-squares slope of mass over time from ``t_from_s`` on [kg/s]."""
        sel = self.time_s >= (self.time_s[0] if t_from_s is None else t_from_s)
        if np.count_nonzero(sel) < 2:
            raise ValueError("need at least two samples to fit a mass flow")
        return float(np.polyfit(self.time_s[sel], self.mass_kg[sel], 1)[0])

    def rate_signal_kg_s(self) -> tuple[np.ndarray, np.ndarray]:
        """Mass flow between samples: mid-interval times [s] and rates [kg/s]."""
        return 0.5 * (self.time_s[1:] + self.time_s[:-1]), np.diff(self.mass_kg) / np.diff(
            self.time_s
        )

    def steady_from_s(self, window: int, rel_tol: float) -> float | None:
        """Start time [s] of the first steady stretch of the rate signal (see
        :func:`stationary_index`), or None if it never becomes steady."""
        t, q = self.rate_signal_kg_s()
        k = stationary_index(q, window, rel_tol)
        return None if k is None else float(t[k - window])


def stationary_index(signal, window: int, rel_tol: float) -> int | None:
    """First index ``k`` at which a signal has become stationary, or None.

    The signal is stationary at ``k`` when the means of the two windows ``signal[k - 2w:k - w]``
    and ``signal[k - w:k]`` (``w = window`` samples) differ by less than ``rel_tol`` times the
    magnitude of the later one; ``signal[k - w:k]`` is then the first steady window.
    """
    q = np.asarray(signal, dtype=float).ravel()
    if int(window) != window or window < 1:
        raise ValueError(f"window must be a positive integer, got {window}")
    if not rel_tol > 0.0:
        raise ValueError(f"rel_tol must be > 0, got {rel_tol}")
    if not np.all(np.isfinite(q)):
        raise ValueError("signal contains non-finite values")
    if q.size < 2 * window:
        return None
    c = np.concatenate([[0.0], np.cumsum(q)])
    late = (c[2 * window :] - c[window:-window]) / window
    early = (c[window:-window] - c[: -2 * window]) / window
    ok = np.abs(late - early) < rel_tol * np.abs(late)
    hits = np.flatnonzero(ok)
    return None if hits.size == 0 else int(hits[0] + 2 * window)


def run_discharge(
    sim: Simulation,
    n_samples: int,
    steps_per_sample: int,
    outlet_z_m: float,
    on_sample: Callable[[Simulation], None] | None = None,
) -> MassFlow:
    """Run ``n_samples * steps_per_sample`` steps, recording the discharged mass.

    ``on_sample(sim)`` is called after each sample (e.g. a profile accumulator's ``add``).
    """
    t = np.empty(n_samples + 1)
    m = np.empty(n_samples + 1)
    t[0] = sim.time_s
    m[0] = discharged_mass(sim, outlet_z_m)
    for k in range(n_samples):
        sim.run(steps_per_sample)
        t[k + 1] = sim.time_s
        m[k + 1] = discharged_mass(sim, outlet_z_m)
        if on_sample is not None:
            on_sample(sim)
    return MassFlow(t, m)


class DescentProfile:
    """Time-averaged, coarse-grained vertical velocity on horizontal levels, folded at an axis.

    Parameters
    ----------
    levels_z_m : sequence of float
        Heights of the evaluation levels [m].
    distances_m : array_like, shape (B,)
        Distances from the symmetry axis at which the profile is evaluated [m].
    width_m : float
        Coarse-graining width w (standard deviation of the Gaussian kernel) [m], about 2.5 d.
    axis_x_m : float
        x of the symmetry axis [m] (profiles along x; y is averaged over, the slab depth).
    """

    def __init__(self, levels_z_m, distances_m, width_m: float, axis_x_m: float) -> None:
        self.levels = np.asarray(levels_z_m, dtype=float)
        self.dist = np.asarray(distances_m, dtype=float)
        self.width = float(width_m)
        self.axis = float(axis_x_m)
        shape = (len(self.levels), len(self.dist))
        self._mw = np.zeros(shape)
        self._mwv = np.zeros(shape)
        self._mwv2 = np.zeros(shape)
        self.n_snapshots = 0

    def add(self, sim: Simulation) -> None:
        """Accumulate one snapshot of ``sim`` (its mobile particles)."""
        alive = sim.mobile_mask()
        x = sim.array("x")[alive]
        v = -sim.array("v")[alive, 2]  # descent velocity: downward positive
        m = sim.array("mass")[alive]
        self.add_particles(x, v, m)

    def add_particles(self, x: np.ndarray, v_down: np.ndarray, m: np.ndarray) -> None:
        """Accumulate particles: positions (N, 3) [m], downward speeds (N,) [m/s], masses (N,)."""
        inv2w2 = 0.5 / self.width**2
        for li, z in enumerate(self.levels):
            near = np.abs(x[:, 2] - z) < 4.0 * self.width
            if not np.any(near):
                continue
            xn, vn, mn = x[near], v_down[near], m[near]
            wz = np.exp(-((xn[:, 2] - z) ** 2) * inv2w2)
            d = np.abs(xn[:, 0] - self.axis)
            wx = np.exp(-((d[None, :] - self.dist[:, None]) ** 2) * inv2w2)
            # the folded kernel also gets the mirror image's weight near the axis
            wx += np.exp(-((d[None, :] + self.dist[:, None]) ** 2) * inv2w2)
            wt = wx * (mn * wz)[None, :]
            self._mw[li] += wt.sum(axis=1)
            self._mwv[li] += wt @ vn
            self._mwv2[li] += wt @ (vn * vn)
        self.n_snapshots += 1

    def velocity_m_s(self) -> np.ndarray:
        """Mean downward velocity, shape (levels, distances) [m/s]; nan where no particles."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return self._mwv / self._mw

    def std_m_s(self) -> np.ndarray:
        """Mass-weighted standard deviation of the downward velocity [m/s]."""
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = self._mwv / self._mw
            return np.sqrt(np.maximum(self._mwv2 / self._mw - mean**2, 0.0))


def _grid(lo_m, hi_m, shape) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Checked grid origin, cell size [m] and cell counts, each shape (3,)."""
    lo = np.asarray(lo_m, dtype=float).reshape(3)
    hi = np.asarray(hi_m, dtype=float).reshape(3)
    nc = np.asarray(shape).reshape(3)
    if not np.all(np.isfinite(lo)) or not np.all(np.isfinite(hi)) or np.any(hi <= lo):
        raise ValueError(f"grid needs finite bounds with hi > lo, got lo={lo}, hi={hi}")
    if nc.dtype.kind not in "iu" or np.any(nc < 1):
        raise ValueError(f"grid shape must be 3 positive integers, got {tuple(nc)}")
    nc = nc.astype(np.int64)
    return lo, (hi - lo) / nc, nc


def solid_fraction_field(
    x_m, radius_m, lo_m, hi_m, shape, *, samples_per_diameter: int = 24
) -> np.ndarray:
    """Solid volume fraction of spheres in the cells of a regular grid.

    Parameters
    ----------
    x_m : array_like, shape (N, 3)
        Sphere centres [m].
    radius_m : array_like, shape (N,)
        Radii [m].
    lo_m, hi_m : sequence of 3 float
        Grid bounds [m].
    shape : sequence of 3 int
        Cells per axis.
    samples_per_diameter : int
        A sphere inside one cell adds its exact volume; a sphere cut by cell faces shares its
        exact volume among the cells it touches in proportion to a midpoint-rule sampling with
        this many points per diameter and axis (error of the shares O(1/samples); the total
        solid volume is exact). Contact overlaps (lenses of ~1e-4 sphere volumes) count twice.

    Returns
    -------
    ndarray, shape ``shape``
        Solid fraction per cell [-] (``1 - porosity``).
    """
    lo, cell, nc = _grid(lo_m, hi_m, shape)
    if int(samples_per_diameter) != samples_per_diameter or samples_per_diameter < 1:
        raise ValueError(
            f"samples_per_diameter must be a positive integer, got {samples_per_diameter}"
        )
    x = np.ascontiguousarray(x_m, dtype=float).reshape(-1, 3)
    r = np.ascontiguousarray(radius_m, dtype=float).reshape(-1)
    if r.shape[0] != x.shape[0]:
        raise ValueError(f"{x.shape[0]} centres but {r.shape[0]} radii")
    use = np.ones(len(r), dtype=np.bool_)
    return k_diag.solid_fraction(x, r, use, lo, cell, nc, int(samples_per_diameter))


def porosity_field(
    sim: Simulation,
    lo_m,
    hi_m,
    shape,
    *,
    samples_per_diameter: int = 24,
    include_fixed: bool = True,
) -> np.ndarray:
    """Porosity (void fraction) of the particles of ``sim`` on a regular grid, shape ``shape``.

    Fixed (rough-wall) particles count as solid unless ``include_fixed`` is False. See
    :func:`solid_fraction_field` for the sampling.
    """
    state = sim.array("alive")
    use = (state == MOBILE) | ((state == FIXED) & include_fixed)
    phi = solid_fraction_field(
        sim.array("x")[use],
        sim.array("radius")[use],
        lo_m,
        hi_m,
        shape,
        samples_per_diameter=samples_per_diameter,
    )
    return 1.0 - phi


@dataclass(frozen=True)
class CellTemperature:
    """Granular temperature on a grid (particles binned by centre).

    Attributes
    ----------
    temperature_m2_s2 : ndarray
        ``T = sum m |v - u|^2 / (3 sum m)`` per cell [m^2/s^2], ``u`` the cell's mass-weighted
        mean velocity; nan in cells with fewer than ``min_particles`` particles.
    mean_velocity_m_s : ndarray, shape ``shape + (3,)``
        ``u`` [m/s] (nan where T is).
    count : ndarray of int
        Particles per cell.
    """

    temperature_m2_s2: np.ndarray
    mean_velocity_m_s: np.ndarray
    count: np.ndarray


def granular_temperature_field(
    x_m, v_m_s, mass_kg, lo_m, hi_m, shape, *, min_particles: int = 2
) -> CellTemperature:
    """Granular temperature: the velocity fluctuation about the local (cell) mean.

    Particles are binned by centre into the cells of the grid ``lo_m``..``hi_m`` [m] with
    ``shape`` cells; those outside are ignored. Arrays: centres (N, 3) [m], velocities (N, 3)
    [m/s], masses (N,) [kg].
    """
    lo, cell, nc = _grid(lo_m, hi_m, shape)
    if min_particles < 2:
        raise ValueError(f"min_particles must be >= 2 (a fluctuation needs two): {min_particles}")
    x = np.asarray(x_m, dtype=float).reshape(-1, 3)
    v = np.asarray(v_m_s, dtype=float).reshape(-1, 3)
    m = np.asarray(mass_kg, dtype=float).reshape(-1)
    if not (len(x) == len(v) == len(m)):
        raise ValueError(f"{len(x)} centres, {len(v)} velocities and {len(m)} masses differ")
    idx = np.floor((x - lo) / cell).astype(np.int64)
    inside = np.all((idx >= 0) & (idx < nc), axis=1)
    flat = np.ravel_multi_index(tuple(idx[inside].T), tuple(nc))
    v, m = v[inside], m[inside]
    size = int(np.prod(nc))
    cnt = np.bincount(flat, minlength=size)
    msum = np.bincount(flat, weights=m, minlength=size)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = (
            np.column_stack(
                [np.bincount(flat, weights=m * v[:, a], minlength=size) for a in range(3)]
            )
            / msum[:, None]
        )
        # two-pass: fluctuations about the mean (no cancellation)
        dv = v - u[flat]
        t = np.bincount(flat, weights=m * np.sum(dv * dv, axis=1), minlength=size) / (3 * msum)
    few = cnt < min_particles
    t[few] = np.nan
    u[few] = np.nan
    shp = tuple(int(a) for a in nc)
    return CellTemperature(t.reshape(shp), u.reshape(shp + (3,)), cnt.reshape(shp))


def granular_temperature(
    sim: Simulation, lo_m, hi_m, shape, *, min_particles: int = 2
) -> CellTemperature:
    """Granular temperature of the mobile particles of ``sim`` on a grid (see
    :func:`granular_temperature_field`)."""
    a = sim.mobile_mask()
    return granular_temperature_field(
        sim.array("x")[a],
        sim.array("v")[a],
        sim.array("mass")[a],
        lo_m,
        hi_m,
        shape,
        min_particles=min_particles,
    )


@dataclass(frozen=True)
class WallStress:
    """Load of the mobile particles on one wall in the current state.

    Attributes
    ----------
    force_N : ndarray, shape (3,)
        Total contact force on the wall [N].
    normal_N : float
        Sum of the contacts' normal components pressing on the wall [N].
    shear_N : ndarray, shape (3,)
        Sum of their tangential parts [N] (friction on the wall).
    n_contacts : int
    area_m2 : float
        Area the stresses are referred to [m^2].
    """

    force_N: np.ndarray
    normal_N: float
    shear_N: np.ndarray
    n_contacts: int
    area_m2: float

    @property
    def normal_stress_Pa(self) -> float:
        """Mean normal stress ``normal_N / area`` [Pa] (compression positive)."""
        return self.normal_N / self.area_m2

    @property
    def shear_stress_Pa(self) -> float:
        """Mean shear stress ``|shear_N| / area`` [Pa]."""
        return float(np.linalg.norm(self.shear_N)) / self.area_m2


def wall_stress(sim: Simulation, wall_index: int, area_m2: float) -> WallStress:
    """Normal and shear load of wall ``wall_index`` (its place in the ``walls`` list), referred
    to ``area_m2`` [m^2] (the wall's wetted area: the code cannot know it for an infinite plane).

    The forces are the last step's contact forces (stored histories, current velocities in the
    dashpot); average over snapshots for a mean stress. Rough walls of fixed particles: sum
    ``sim.array("force")[sim.fixed_mask()]`` instead.
    """
    s = sim._s
    nw = s["wall_kind"].shape[0]
    if not 0 <= wall_index < nw:
        raise ValueError(f"wall_index {wall_index} out of range: the simulation has {nw} walls")
    if not area_m2 > 0.0:
        raise ValueError(f"area_m2 must be > 0, got {area_m2}")
    force, normal, shear, count = k_diag.wall_loads(
        s["x"],
        s["v"],
        s["w"],
        s["radius"],
        s["mass"],
        s["inertia"],
        s["alive"],
        s["wmask"],
        s["whist"],
        s["wall_kind"],
        s["wall_f"],
        s["wall_law"],
        s["wall_active"],
    )
    k = wall_index
    return WallStress(force[k].copy(), float(normal[k]), shear[k].copy(), int(count[k]), area_m2)


def write_snapshot(path, sim: Simulation, provenance: dict | None = None) -> None:
    """Append the particle state of ``sim`` to the HDF5 file ``path`` (group ``step_<n>``).

    Stores positions [m], velocities [m/s], angular velocities [rad/s], radii [m] and the state
    flags ``alive`` (0 removed, 1 mobile, 2 fixed), the time [s] and the provenance (JSON) as
    attributes.
    """
    with h5py.File(path, "a") as f:
        if "provenance" not in f.attrs:
            f.attrs["provenance"] = json.dumps(provenance or {}, default=str)
            f.attrs["created_utc"] = datetime.datetime.now(datetime.UTC).isoformat()
        g = f.create_group(f"step_{sim.step:09d}")
        g.attrs["time_s"] = sim.time_s
        g.attrs["dt_s"] = sim.dt
        for name, unit in (("x", "m"), ("v", "m/s"), ("w", "rad/s"), ("radius", "m")):
            ds = g.create_dataset(name, data=sim.array(name), compression="gzip")
            ds.attrs["unit"] = unit
        g.create_dataset("alive", data=sim.array("alive"))
