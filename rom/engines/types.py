"""Result types of the DEM engines and the protocol a shaft engine follows.

The shaft's post-processing (:func:`rom.engines.shaft_post.discharge_result`) reads a stream of
:class:`ShaftSample` from any :class:`ShaftEngine`: dem_core stepping in this process
(:class:`rom.engines.dem_shaft.DemCoreEngine`) or a LAMMPS run read back
(:class:`rom.engines.lammps.rigs.LammpsShaftEngine`). The types here import no engine, so the
engines and the post-processing meet only through them.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class SteadyCriterion:
    """When a discharge counts as steady.

    Windows of ``window_s`` are formed after the gate opens; the flow is steady from the first
    of ``windows`` consecutive windows whose outlet mass flow and whose level-1 mean descent
    each lie within ``tolerance`` (relative) of their mean over those windows.
    """

    window_s: float = 1.0
    windows: int = 3
    tolerance: float = 0.10

    def __post_init__(self) -> None:
        if not (self.window_s > 0.0 and self.windows >= 2 and 0.0 < self.tolerance < 1.0):
            raise ValueError(
                f"SteadyCriterion: window_s > 0, windows >= 2 and 0 < tolerance < 1 are needed, "
                f"got {self.window_s}, {self.windows}, {self.tolerance}"
            )


@dataclass(frozen=True)
class DischargePlan:
    """Sampling of a discharge: ``n_windows`` windows of ``per_window`` samples, each sample
    ``steps`` time steps of ``dt_s`` after the last (:func:`discharge_plan`)."""

    sim_time_s: float
    sample_s: float
    window_s: float
    n_windows: int
    per_window: int
    steps: int
    dt_s: float
    steady: SteadyCriterion

    @property
    def n_samples(self) -> int:
        """Samples of the whole discharge."""
        return self.n_windows * self.per_window


def discharge_plan(
    sim_time_s: float, steady: SteadyCriterion | None, sample_s: float, dt_s: float
) -> DischargePlan:
    """The windows and samples of a ``sim_time_s`` discharge (a run shorter than one window is
    one window of the run's length); ``ValueError`` for a bad time or sample interval."""
    crit = steady or SteadyCriterion()
    if not sim_time_s > 0.0:
        raise ValueError(f"sim_time_s = {sim_time_s} must be > 0")
    window_s = min(crit.window_s, sim_time_s)
    if not 0.0 < sample_s <= window_s:
        raise ValueError(f"sample_s = {sample_s} must lie in (0, window = {window_s}] s")
    return DischargePlan(
        sim_time_s=sim_time_s,
        sample_s=sample_s,
        window_s=window_s,
        n_windows=max(1, int(math.floor(sim_time_s / window_s + 1e-9))),
        per_window=max(1, round(window_s / sample_s)),
        steps=max(1, round(sample_s / dt_s)),
        dt_s=dt_s,
        steady=crit,
    )


@dataclass(frozen=True)
class ShaftSample:
    """The particles at one sample of a shaft run, in the setup's particle order.

    What an engine (:class:`ShaftEngine`) gives the shared post-processing
    (:func:`discharge_result`): dem_core's arrays after stepping, or a LAMMPS snapshot read
    back (:mod:`rom.engines.lammps`).

    Attributes
    ----------
    time_s : float
        Simulated time [s].
    step : int
        Time step count.
    x, v : ndarray, shape (n, 3)
        Positions [m] (the last known one for a particle that has left) and velocities [m/s].
    alive : ndarray of bool, shape (n,)
        Mobile particles still in the simulation.
    """

    time_s: float
    step: int
    x: np.ndarray = field(repr=False)
    v: np.ndarray = field(repr=False)
    alive: np.ndarray = field(repr=False)


class ShaftEngine(Protocol):
    """What runs a shaft setup: settles and opens the gate, then gives the discharge samples.

    :func:`discharge_result` calls :meth:`open` once, iterates :meth:`samples` (it may stop
    early), then reads :meth:`cost` and :meth:`gas_outputs`.
    """

    name: str

    def open(self) -> tuple[ShaftSample, bool]:
        """Settle, open the gate; the state at the opening and whether the bed settled."""
        ...

    def samples(self) -> Iterator[ShaftSample]:
        """The plan's samples of the discharge, in order."""
        ...

    def cost(self) -> tuple[float, float, int]:
        """Wall [s], CPU [s] and time steps of the discharge run so far."""
        ...

    def gas_outputs(self) -> tuple[float, np.ndarray | None, int]:
        """Gas flow at the case depth [m3/s], level pressures summed over the updates [Pa]
        (None without gas), number of coupling updates."""
        ...


@dataclass(frozen=True)
class DemShaftRun:
    """Results of :func:`run_shaft` (SI units; flows scaled to the case depth where so named).

    Attributes
    ----------
    levels : tuple of (name, z_m)
    x_m : ndarray
        Folded profile grid (the FEM's, :func:`rom.engines.fem_run.profile_grid`).
    profiles_m_s : ndarray, shape (levels, x)
        Mean downward velocity over the steady windows (over the second half of the windows
        when no steady state was found); NaN inside internals and outside the container.
    profiles_std_m_s : ndarray
        Standard deviation of the window means (statistical spread of the profiles).
    mass_flow_kg_s : float
        Outlet mass flow of the slab.
    discharge_kg_s, discharge_m3_s : float
        Mass and bulk-volume discharge scaled to the case depth (bulk volume at the measured
        bed bulk density).
    level_flux_kg_s : ndarray, shape (levels,)
        Mass flux of the slab through each level (kernel-weighted, time-averaged).
    continuity_error : float
        Largest relative deviation of a level flux from the outlet flow.
    bulk_density_kg_m3 : float
        Bulk density of the bed measured between level 1 and the surface.
    beverloo_size_factor : float
        Beverloo discharge ratio of the coarse-grained to the real particles at this opening.
    rtd_mean_s, rtd_cv, rtd_arrived_fraction : float
        Residence-time distribution defined as the FEM's (``rom.engines.fem_run``): tracers of the
        settled surface layer, each timed from its first descent through the case's fill
        height ``rtd_start_height_m`` to its exit, flux-weighted (weight: the steady descent
        velocity at the highest evaluation level at the tracer's x; the FEM weights by the
        surface velocity); mean, CV and the arrived fraction of the flux. Mean and CV are NaN
        when less than :data:`RTD_MIN_ARRIVED` has left.
    rtd_times_s, rtd_weights : ndarray
        Residence times [s] of the tracers that left, sorted, and their flux weights (over all
        tracers, so they sum to the arrived fraction).
    rtd_p10_s, rtd_p50_s, rtd_p90_s : float
        Flux-weighted 10 %, 50 % and 90 % quantiles of the residence time [s] of all the
        tracers (those still inside count as later than any); NaN as mean and CV.
    rtd_start_height_m : float
    rtd_number_mean_s, rtd_number_cv, rtd_number_arrived_fraction : float
        The same tracers number-weighted and timed from the gate opening (from the DEM's own
        settled surface).
    steady : bool
    jammed : bool
        No particle left the outlet during the last window (an arch formed).
    steady_time_s : float
        Simulated time from the gate opening to the start of the steady state (NaN if none).
    window_time_s, window_mass_flow_kg_s, window_level1_m_s : ndarray
        Window start times after opening, outlet flow and level-1 mean descent of each window.
    settle_time_s, simulated_s, wall_s, wall_s_per_simulated_s, steps_per_s : float
        Simulated settling time before the gate opened, simulated discharge time, wall time of
        the whole run, wall time per simulated second and time steps per wall second of the
        discharge.
    cpu_s_per_simulated_s : float
        Process CPU time per simulated second of the discharge (all threads; on a shared host
        the figure that load does not inflate).
    n_particles : int
    bed_height_m : float
        Surface height of the settled bed (99th percentile of the centres).
    inserted_mass_kg, discharged_mass_kg, bed_mass_kg : float
        Mass inserted, mass that left the outlet after the gate opened (every passage counted;
        with refill at the top particles pass more than once), and mass of the live particles
        above the exit height at the end. Without refill ``discharged + bed = inserted``.
    n_escaped : int
        Live particles whose centre ended inside an internal or outside the container (0 for
        walls that hold).
    provenance : dict
        Inputs include the reduction, seed, step, sampling and the engine: ``backend``
        (``"dem_core"`` or ``"lammps"``; LAMMPS runs add ``lammps``: version, deck, ranks,
        export notes).
    gas_flow_m3_s : float
        Gas flow of the coupled run at the case depth (0: no gas).
    level_pressure_Pa : ndarray, shape (levels,)
        Gas pressure against the bed surface at each evaluation level (row mean over the
        width, averaged over all coupling updates) [Pa]; zeros without gas.
    gas_updates : int
        Coupling updates of the gas force.
    """

    levels: tuple[tuple[str, float], ...]
    x_m: np.ndarray
    profiles_m_s: np.ndarray
    profiles_std_m_s: np.ndarray
    mass_flow_kg_s: float
    discharge_kg_s: float
    discharge_m3_s: float
    level_flux_kg_s: np.ndarray
    continuity_error: float
    bulk_density_kg_m3: float
    beverloo_size_factor: float
    rtd_mean_s: float
    rtd_cv: float
    rtd_arrived_fraction: float
    rtd_times_s: np.ndarray
    steady: bool
    jammed: bool
    steady_time_s: float
    window_time_s: np.ndarray
    window_mass_flow_kg_s: np.ndarray
    window_level1_m_s: np.ndarray
    settle_time_s: float
    simulated_s: float
    wall_s: float
    wall_s_per_simulated_s: float
    cpu_s_per_simulated_s: float
    steps_per_s: float
    n_particles: int
    bed_height_m: float
    inserted_mass_kg: float
    discharged_mass_kg: float
    bed_mass_kg: float
    n_escaped: int
    provenance: dict = field(default_factory=dict)
    gas_flow_m3_s: float = 0.0
    level_pressure_Pa: np.ndarray = field(default_factory=lambda: np.zeros(0))
    gas_updates: int = 0
    rtd_weights: np.ndarray = field(default_factory=lambda: np.zeros(0))
    rtd_start_height_m: float = math.nan
    rtd_number_mean_s: float = math.nan
    rtd_number_cv: float = math.nan
    rtd_number_arrived_fraction: float = math.nan
    rtd_p10_s: float = math.nan
    rtd_p50_s: float = math.nan
    rtd_p90_s: float = math.nan

    def summary(self) -> dict:
        """JSON-ready scalars and profiles (NaN as None)."""

        def clean(v: object) -> object:
            if isinstance(v, np.ndarray):
                return [clean(u) for u in v.tolist()]
            if isinstance(v, list):
                return [clean(u) for u in v]
            if isinstance(v, float) and not math.isfinite(v):
                return None
            return v

        out = {}
        for k, v in asdict(self).items():
            if k in ("rtd_times_s", "rtd_weights"):
                continue
            out[k] = clean(v.tolist() if isinstance(v, np.ndarray) else v)
        return out


@dataclass(frozen=True)
class TubeDischarge:
    """Result of a DEM tube discharge.

    Times are from the gate opening [s]: the mass flow is fitted over ``averaged_from_s`` to
    ``averaged_to_s``; ``steady_from_s`` is where the rate signal became steady (None if it did
    not, or if the protocol had no steady-state detection); the fit starts at the later of it
    and the minimum transient. ``porosity`` is the bed's bulk porosity before opening [-],
    ``measured_porosity`` the material's, ``packing`` the packing protocol's record (None for
    plain settling), ``rolling_unit`` how the rolling resistance was read.
    """

    mass_flow_kg_s: float
    averaged_from_s: float
    averaged_to_s: float
    n_particles: int
    bed_height_m: float
    bed_mass_kg: float
    settle_time_s: float
    steady_from_s: float | None = None
    porosity: float = math.nan
    measured_porosity: float | None = None
    packing: dict | None = None
    rolling_unit: str = "coefficient"

    @property
    def averaged_over_s(self) -> float:
        """Simulated time the mass flow was fitted over [s]."""
        return self.averaged_to_s - self.averaged_from_s
