"""The shaft demonstrator at particle scale: ``run_shaft``, the dem_core engine, and its gas.

:func:`run_shaft` builds the reduced shaft (:mod:`rom.engines.shaft_setup`), runs it in an
engine and reduces the samples with the one post-processing (:mod:`rom.engines.shaft_post`):
:class:`DemCoreEngine` steps dem_core in this process (optionally with the gas coupling of
:mod:`rom.engines.coupling`), ``backend="lammps"`` runs the same bed in LAMMPS
(:func:`rom.engines.lammps.rigs.shaft_discharge_lammps`, for MPI clusters). Both results carry
the engine in ``provenance["inputs"]["backend"]``. The names of the setup, the result types and
the post-processing are re-exported here, where users import them.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Iterator

import numpy as np

import dem_core as dc
from dem_core.observables import write_snapshot
from rom.case import Case
from rom.engines.coupling.gas import CouplingSettings, GasState
from rom.engines.coupling.grid import shaft_grid, shaft_inflows
from rom.engines.coupling.state import CouplingState, GasCoupling
from rom.engines.lammps.rigs import shaft_discharge_lammps
from rom.engines.settle import settle
from rom.engines.shaft_post import (
    PROFILE_WIDTH_D50,
    RTD_MIN_ARRIVED,
    TRACER_LAYER_D,
    beverloo_size_factor,
    discharge_result,
    run_provenance,
)
from rom.engines.shaft_setup import (
    MIN_OPENING_DIAMETERS,
    ReductionError,
    ShaftReduction,
    ShaftSetup,
    default_reduced_case,
    internals_clearance,
    settle_protocol,
    shaft_simulation,
    shaft_walls,
)
from rom.engines.types import (
    DemShaftRun,
    DischargePlan,
    ShaftEngine,
    ShaftSample,
    SteadyCriterion,
    discharge_plan,
)

__all__ = [
    "BACKENDS",
    "GAS_CELL_D",
    "GAS_UPDATE_S",
    "MIN_OPENING_DIAMETERS",
    "PROFILE_WIDTH_D50",
    "RTD_MIN_ARRIVED",
    "TRACER_LAYER_D",
    "DemCoreEngine",
    "DemShaftRun",
    "DischargePlan",
    "ReductionError",
    "ShaftEngine",
    "ShaftReduction",
    "ShaftSample",
    "ShaftSetup",
    "SteadyCriterion",
    "beverloo_size_factor",
    "default_reduced_case",
    "discharge_plan",
    "discharge_result",
    "internals_clearance",
    "run_provenance",
    "run_shaft",
    "settle_protocol",
    "shaft_simulation",
    "shaft_walls",
]

#: Engines that run the shaft (:func:`run_shaft`'s ``backend``).
BACKENDS = ("dem_core", "lammps")


#: Coupling update interval [s] (well below the particles' drag relaxation time) and the gas
#: grid's cell size in scaled diameters.
GAS_UPDATE_S, GAS_CELL_D = 0.01, 2.0


def _gas_coupling(
    case: Case, setup: ShaftSetup, settings: CouplingSettings | None, dt_s: float
) -> GasCoupling | None:
    """The :class:`rom.engines.coupling.GasCoupling` of a run, or None without gas flow."""
    op, geo = case.operating, case.geometry
    if op.gas_flow_m3_s <= 0.0:
        return None
    if settings is None:
        settings = CouplingSettings(interval_steps=max(1, round(GAS_UPDATE_S / dt_s)))
    grid = shaft_grid(geo, GAS_CELL_D * setup.diameter_m, depth_m=setup.slab_depth_m)
    flow = op.gas_flow_m3_s * setup.slab_depth_m / geo.depth_m
    return GasCoupling(
        grid,
        GasState(op.gas_density_kg_m3, op.gas_viscosity_Pa_s),
        shaft_inflows(geo, flow),
        settings,
        shape_factor=case.material.sphericity / setup.reduction.coarse,
    )


class DemCoreEngine:
    """dem_core's in-process stepping of a :class:`ShaftSetup` (with optional gas coupling and
    HDF5 snapshots) as a :class:`ShaftEngine`."""

    name = "dem_core"

    def __init__(
        self,
        case: Case,
        setup: ShaftSetup,
        plan: DischargePlan,
        *,
        gas: CouplingSettings | None = None,
        snapshot_path: str | os.PathLike | None = None,
        snapshot_every_s: float = 0.5,
        provenance: dict | None = None,
        progress: Callable[[float, float], None] | None = None,
    ) -> None:
        self.case, self.setup, self.plan = case, setup, plan
        self.sim = setup.simulation
        self.gas = gas
        self.snapshot_path = snapshot_path
        self.snap_every = max(1, round(snapshot_every_s / plan.sample_s))
        self.provenance = provenance or {}
        self.progress = progress
        self.coupling = None
        self.t_open = math.nan
        self._t0 = self._c0 = math.nan
        self._step0 = 0
        levels = case.geometry.evaluation_levels
        self._level_z = np.array([lv.z_m for lv in levels])
        self._p_sum, self._n_gas = np.zeros(len(self._level_z)), 0

    def _sample(self) -> ShaftSample:
        sim = self.sim
        return ShaftSample(sim.time_s, sim.step, sim.array("x"), sim.array("v"), sim.mobile_mask())

    def open(self) -> tuple[ShaftSample, bool]:
        sim = self.sim
        settled = settle(sim, settle_protocol(self.setup))
        self.t_open = sim.time_s
        sim.set_wall_window(self.setup.gate_index, 0.0, self.t_open)
        self.coupling = _gas_coupling(self.case, self.setup, self.gas, sim.dt)
        return self._sample(), settled

    def _on_gas(self, st: CouplingState) -> None:
        grid = self.coupling.grid
        z_rows = 0.5 * (grid.z_edges_m[1:] + grid.z_edges_m[:-1])
        self._p_sum = self._p_sum + np.interp(
            self._level_z, z_rows, st.solution.mean_pressure_Pa(grid)
        )
        self._n_gas += 1

    def samples(self) -> Iterator[ShaftSample]:
        sim, plan = self.sim, self.plan
        self._t0, self._c0, self._step0 = time.perf_counter(), time.process_time(), sim.step
        for done in range(1, plan.n_samples + 1):
            if self.coupling is None:
                sim.run(plan.steps)
            else:
                self.coupling.run(sim, plan.steps, on_update=self._on_gas)
            if self.snapshot_path is not None and done % self.snap_every == 0:
                write_snapshot(self.snapshot_path, sim, self.provenance)
            if self.progress is not None:
                self.progress(min(sim.time_s - self.t_open, plan.sim_time_s), plan.sim_time_s)
            yield self._sample()

    def cost(self) -> tuple[float, float, int]:
        return (
            time.perf_counter() - self._t0,
            time.process_time() - self._c0,
            self.sim.step - self._step0,
        )

    def gas_outputs(self) -> tuple[float, np.ndarray | None, int]:
        if self.coupling is None:
            return 0.0, None, 0
        return self.case.operating.gas_flow_m3_s, self._p_sum, self._n_gas


def run_shaft(
    case: Case,
    reduction: ShaftReduction | None = None,
    *,
    sim_time_s: float = 6.0,
    steady: SteadyCriterion | None = None,
    numerics: dc.Numerics | None = None,
    sample_s: float = 0.02,
    seed: int = 0,
    threads: int = 1,
    snapshot_path: str | os.PathLike | None = None,
    snapshot_every_s: float = 0.5,
    progress: Callable[[float, float], None] | None = None,
    gas: CouplingSettings | None = None,
    rolling_model: str | None = None,
    backend: str = "dem_core",
    lammps_dir: str | os.PathLike | None = None,
    ranks: int = 1,
) -> DemShaftRun:
    """Fill, settle, open the gate and discharge the shaft; profiles, flows, residence times.

    Parameters
    ----------
    case : Case
        A shaft case.
    reduction : ShaftReduction, optional
        Default :class:`ShaftReduction()` (coarse 2, 4 d periodic slab, refill at the top).
    sim_time_s : float
        Simulated discharge time after the gate opens [s].
    steady : SteadyCriterion, optional
        Steady-state windows and tolerance (default 3 windows of 1 s within 10 %).
    numerics : dem_core.Numerics, optional
    sample_s : float
        Interval of the samples (exit detection, profile snapshots) [s].
    seed, threads : int
    snapshot_path : path, optional
        HDF5 file to append particle snapshots to (:func:`dem_core.observables.write_snapshot`).
    snapshot_every_s : float
        Interval of the snapshots [s].
    progress : callable, optional
        ``progress(done_s, total_s)`` after every sample of the discharge (simulated seconds).
    gas : rom.engines.coupling.CouplingSettings, optional
        Settings of the gas-solid coupling, used when the operating point has a gas flow
        (default: Ergun drag, 2 d kernel, an update every :data:`GAS_UPDATE_S`). The gas enters
        through the case's side inlets with the flow scaled to the slab depth, leaves at the
        bed surface and acts on the particles from the gate opening on (:mod:`rom.engines.coupling`:
        kernel porosity on a grid of :data:`GAS_CELL_D` scaled diameters, Darcy-Forchheimer
        gas pressure, drag on each particle from its slip velocity). The result then carries
        the gas pressure at the evaluation levels (row means against the bed surface).
    rolling_model : {"constant", "epsd"}, optional
        Overrides the material's rolling-resistance model (:func:`shaft_simulation`).
    backend : {"dem_core", "lammps"}
        The engine: dem_core in this process, or LAMMPS (:func:`rom.engines.lammps.
        shaft_discharge_lammps`: the same bed exported, settled and discharged in LAMMPS, its
        snapshots read back through the same post-processing; needs the ``lammps`` package, no
        gas coupling, no HDF5 snapshots, ``threads`` 1).
    lammps_dir : path, optional
        Folder of the LAMMPS deck and its output (default: a new temporary folder, kept).
    ranks : int
        MPI ranks of the LAMMPS run (``mpirun -np ranks``); 1 with dem_core.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend = {backend!r} is not one of {BACKENDS}")
    if backend == "lammps":
        if threads != 1:
            raise ValueError(
                f"threads = {threads}: the LAMMPS backend runs MPI ranks (ranks=...), not threads"
            )
        if snapshot_path is not None:
            raise ValueError(
                "snapshot_path: the LAMMPS backend writes its snapshots to dump.case in its deck "
                "folder (lammps_dir), not to HDF5"
            )
        if gas is not None:
            raise ValueError("gas: the LAMMPS backend has no gas-solid coupling")
        return shaft_discharge_lammps(
            case,
            lammps_dir,
            reduction,
            sim_time_s=sim_time_s,
            steady=steady,
            numerics=numerics,
            sample_s=sample_s,
            seed=seed,
            ranks=ranks,
            progress=progress,
            rolling_model=rolling_model,
        )
    if ranks != 1:
        raise ValueError(f"ranks = {ranks}: MPI ranks are for backend='lammps' (dem_core: threads)")
    t_wall0 = time.perf_counter()
    setup = shaft_simulation(
        case, reduction, numerics=numerics, seed=seed, threads=threads, rolling_model=rolling_model
    )
    plan = discharge_plan(sim_time_s, steady, sample_s, setup.simulation.dt)
    prov = run_provenance(
        case,
        setup,
        plan,
        seed=seed,
        threads=threads,
        numerics=numerics,
        backend="dem_core",
        rolling_model=rolling_model,
    )
    engine = DemCoreEngine(
        case,
        setup,
        plan,
        gas=gas,
        snapshot_path=snapshot_path,
        snapshot_every_s=snapshot_every_s,
        provenance=prov,
        progress=progress,
    )
    return discharge_result(case, setup, engine, plan, prov, t_wall0=t_wall0)
