"""Observables of a discharge: outlet mass flow, descent-velocity profiles, snapshots.

Descent-velocity profiles use particle-based spatio-temporal coarse graining (Weinhart, Thornton,
Luding & Bokhove 2012, Granular Matter 14:289, doi:10.1007/s10035-012-0317-4): a field at point
``p`` is ``sum_i m_i v_i W(p - x_i) / sum_i m_i W(p - x_i)`` with a Gaussian kernel ``W`` of
width ``w`` (about 2.5 d), averaged over snapshots in time; profiles are folded at the symmetry
axis (distance ``|x - x_axis|``), as the measured profiles of D2.3 are.
"""

from __future__ import annotations

import datetime
import json
from collections.abc import Callable
from dataclasses import dataclass

import h5py
import numpy as np

from ._kernels.neighbors import MOBILE, REMOVED
from .simulation import Simulation


def discharged_mass(sim: Simulation, outlet_z_m: float) -> float:
    """Mass [kg] that has left: removed particles plus live ones below ``outlet_z_m`` [m].

    Fixed (rough-wall) particles never count.
    """
    state = sim.array("alive")
    m = sim.array("mass")
    below = (state == MOBILE) & (sim.array("x")[:, 2] < outlet_z_m)
    return float(m[state == REMOVED].sum() + m[below].sum())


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
        v = -sim.array("v")[alive, 2]  # downward positive, as the measured profiles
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
