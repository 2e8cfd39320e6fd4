"""The tube rig and the shaft in LAMMPS: the dem_core runs' beds, protocols and result types.

:func:`tube_discharge_lammps` returns the dem_core run's :class:`rom.engines.types.TubeDischarge`;
:func:`shaft_discharge_lammps` (``run_shaft(case, backend="lammps", ranks=N)``, ``shaftrom dem
shaft --backend lammps --mpi-ranks N``) returns its :class:`rom.engines.types.DemShaftRun`: the
dump is read back snapshot by snapshot (:class:`LammpsShaftEngine`) through the same
post-processing (:func:`rom.engines.shaft_post.discharge_result`), with the backend, LAMMPS
version, deck and ranks in its provenance.
"""

from __future__ import annotations

import math
import os
import re
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

import dem_core as dc
from rom.case import Case
from rom.engines.dem_tube import fit_start_s, tube_settle_protocol, tube_simulation
from rom.engines.lammps.deck import LOG_NAME, export_simulation, with_rolling_model
from rom.engines.lammps.library import LammpsError, lammps_version
from rom.engines.lammps.run import Snapshot, read_snapshots, run_deck, run_lammps
from rom.engines.shaft_post import discharge_result, run_provenance
from rom.engines.shaft_setup import ShaftReduction, ShaftSetup, settle_protocol, shaft_simulation
from rom.engines.types import (
    DemShaftRun,
    DischargePlan,
    ShaftSample,
    SteadyCriterion,
    TubeDischarge,
    discharge_plan,
)

#: ``OPEN`` line of a settled deck's log and ``Loop time`` line of each LAMMPS ``run``.
_OPEN_RE = re.compile(r"^OPEN step=(\d+) time=(\S+) kepp=(\S+)", re.MULTILINE)
_LOOP_RE = re.compile(r"^Loop time of (\S+) on (\d+) procs for (\d+) steps", re.MULTILINE)


def tube_discharge_lammps(
    case: Case,
    directory,
    *,
    fill_height_m: float = 0.6,
    transient_s: float = 0.5,
    measure_s: float = 1.5,
    density_kg_m3: float | None = None,
    contact_from=None,
    seed: int = 0,
    ranks: int = 1,
    rolling_model: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> TubeDischarge:
    """:func:`rom.engines.dem_tube.tube_discharge` with LAMMPS: the same bed, protocol and result.

    The bed of :func:`rom.engines.dem_tube.tube_simulation` (same seed: same particles) collapses
    and settles by the same protocol (:func:`rom.engines.dem_tube.tube_settle_protocol`), the gate
    opens and the mass flow is fitted from the end of the start-up
    transient (:func:`rom.engines.dem_tube.fit_start_s`, at least ``transient_s`` after opening; the
    deck runs ``transient_s + measure_s`` in one piece, so a late start shortens the fitted
    span). ``rolling_model`` overrides the case's rolling model in both codes' law description (see
    :func:`with_rolling_model`). Returns a :class:`rom.engines.dem_tube.TubeDischarge`.
    """
    setup = tube_simulation(
        case,
        fill_height_m=fill_height_m,
        density_kg_m3=density_kg_m3,
        contact_from=contact_from,
        seed=seed,
    )
    sim = setup.simulation
    if rolling_model is not None:
        sim = with_rolling_model(sim, rolling_model)
    n_samples = 40
    steps = max(1, round((transient_s + measure_s) / n_samples / sim.dt))
    run = run_lammps(
        sim,
        directory,
        n_samples=n_samples,
        sample_steps=steps,
        outlet_z_m=0.0,
        settle=tube_settle_protocol(sim, case.material.d50_m),
        gate_index=setup.gate_index,
        ranks=ranks,
        progress=progress,
    )
    t_open = run.open_time_s
    flow = run.mass_flow
    # the fit starts where the dem_core run's does (end of the start-up transient, not before
    # transient_s); the deck ran as one piece, so a late start shortens the fitted span
    try:
        t_from, t_steady = fit_start_s(flow, t_open + transient_s)
    except ValueError:  # a run too short for one detection window
        t_from, t_steady = t_open + transient_s, None
    if t_from >= float(flow.time_s[-1]) - steps * sim.dt:
        t_from = t_open + transient_s
    return TubeDischarge(
        mass_flow_kg_s=flow.rate_kg_s(t_from),
        averaged_from_s=t_from - t_open,
        averaged_to_s=float(flow.time_s[-1]) - t_open,
        n_particles=run.n_particles,
        bed_height_m=run.bed_height_m,
        bed_mass_kg=run.deck.total_mass_kg,
        settle_time_s=t_open,
        steady_from_s=None if t_steady is None else t_steady - t_open,
    )


class LammpsShaftEngine:
    """A shaft setup exported to LAMMPS, settled and discharged there, its snapshots read back:
    a :class:`rom.engines.types.ShaftEngine` for :func:`rom.engines.shaft_post.discharge_result`.

    :meth:`open` exports the deck (the setup's particles, walls, law, step and skin; the
    settling protocol :func:`rom.engines.shaft_setup.settle_protocol`; one snapshot at the
    opening and one per sample), runs it to the end and returns the opening snapshot;
    :meth:`samples` reads the rest. Particle ``id`` ``k + 1`` is the setup's particle ``k``; a
    particle LAMMPS has lost keeps its last position and counts as not alive. The cost is
    LAMMPS's own ``Loop time`` of the discharge runs (CPU: loop time x ranks, busy MPI ranks).
    """

    name = "lammps"

    def __init__(
        self,
        setup: ShaftSetup,
        plan: DischargePlan,
        directory: str | os.PathLike,
        *,
        ranks: int = 1,
        progress: Callable[[float, float], None] | None = None,
    ) -> None:
        sim = setup.simulation
        self.settle = settle_protocol(setup)
        self.setup, self.plan, self.ranks, self.progress = setup, plan, ranks, progress
        self.deck = export_simulation(
            sim,
            directory,
            n_samples=plan.n_samples,
            sample_steps=plan.steps,
            settle=self.settle,
            gate_index=setup.gate_index,
        )
        inp = self.deck.provenance["inputs"]
        if inp["n_particles"] != setup.n_inserted or inp["n_fixed"]:
            raise LammpsError(
                f"{inp['n_particles']} particles exported ({inp['n_fixed']} fixed) from a setup "
                f"of {setup.n_inserted}: atom ids map to the setup's particles only when all "
                "are exported, mobile, before any step"
            )
        self.wall_s = math.nan
        self._x = np.array(sim.array("x"))
        self._v = np.zeros_like(self._x)
        self._snaps: Iterator[Snapshot] | None = None
        self._loops: list[tuple[float, int, int]] = []

    def _progress(self, done: int, total: int) -> None:
        if self.progress is not None and done > 1:  # snapshots written; the first: the opening
            t = self.plan.steps * self.plan.dt_s
            self.progress(min((done - 1) * t, self.plan.sim_time_s), self.plan.sim_time_s)

    def _sample(self, snap: Snapshot) -> ShaftSample:
        c = snap.columns
        keep = c["type"] <= self.deck.n_mobile_types
        idx = c["id"][keep].astype(np.int64) - 1
        if np.any((idx < 0) | (idx >= len(self._x))):
            raise LammpsError(f"{self.deck.dump_path}: atom ids outside 1..{len(self._x)}")
        self._x = self._x.copy()
        self._x[idx] = np.column_stack([c["x"][keep], c["y"][keep], c["z"][keep]])
        v = np.zeros_like(self._x)
        v[idx] = np.column_stack([c["vx"][keep], c["vy"][keep], c["vz"][keep]])
        alive = np.zeros(len(self._x), dtype=bool)
        alive[idx] = True
        return ShaftSample(snap.time_s, snap.step, self._x, v, alive)

    def open(self) -> tuple[ShaftSample, bool]:
        self.wall_s = run_deck(self.deck, ranks=self.ranks, progress=self._progress)
        log = (self.deck.directory / LOG_NAME).read_text(errors="replace")
        m = _OPEN_RE.search(log)
        if m is None:
            raise LammpsError(f"{self.deck.directory / LOG_NAME} has no OPEN line: not settled")
        kepp = float(m.group(3))
        self._loops = [(float(a), int(p), int(n)) for a, p, n in _LOOP_RE.findall(log[m.end() :])]
        self._snaps = read_snapshots(self.deck)
        first = next(self._snaps, None)
        if first is None or first.step != int(m.group(1)):
            raise LammpsError(f"{self.deck.dump_path}: no snapshot at the opening")
        return self._sample(first), kepp < self.settle.kinetic_energy_per_particle_J

    def samples(self) -> Iterator[ShaftSample]:
        if self._snaps is None:
            raise LammpsError("LammpsShaftEngine.samples before open")
        for snap in self._snaps:
            yield self._sample(snap)

    def cost(self) -> tuple[float, float, int]:
        wall = sum(a for a, _, _ in self._loops)
        return wall, sum(a * p for a, p, _ in self._loops), sum(n for _, _, n in self._loops)

    def gas_outputs(self) -> tuple[float, np.ndarray | None, int]:
        return 0.0, None, 0


def shaft_discharge_lammps(
    case: Case,
    directory: str | os.PathLike | None = None,
    reduction: ShaftReduction | None = None,
    *,
    sim_time_s: float = 6.0,
    steady: SteadyCriterion | None = None,
    numerics: dc.Numerics | None = None,
    sample_s: float = 0.02,
    seed: int = 0,
    ranks: int = 1,
    progress: Callable[[float, float], None] | None = None,
    rolling_model: str | None = None,
) -> DemShaftRun:
    """``rom.engines.dem_shaft.run_shaft`` with LAMMPS: the same bed, protocol and
    :class:`DemShaftRun`.

    The bed of :func:`rom.engines.shaft_setup.shaft_simulation` (same seed: the same particles) is
    exported with its walls, law, time step and skin (:func:`export_simulation`), collapses for
    0.3 s and settles to the same kinetic-energy criterion (at most 5 s) in LAMMPS, the gate
    opens, and ``sim_time_s`` of discharge are sampled every ``sample_s``; the snapshots go
    through :func:`rom.engines.shaft_post.discharge_result`, the post-processing of the dem_core run
    (profiles, flows, continuity, steady state, residence times). The provenance names the
    backend: LAMMPS version, deck folder, ranks and the export's notes (law differences: the
    rolling resistance runs as LAMMPS ``rolling sds``, dem_core's ``epsd``; pass
    ``rolling_model="epsd"`` to :func:`rom.engines.dem_shaft.run_shaft` for the same law in
    dem_core).

    Parameters
    ----------
    directory : path, optional
        Folder of ``in.case``, ``data.case``, ``dump.case``, ``log.case`` (created; default a
        new temporary folder, kept: its path is in the provenance).
    reduction, sim_time_s, steady, numerics, sample_s, seed :
        As :func:`rom.engines.dem_shaft.run_shaft`.
    ranks : int
        MPI ranks (1: in this process through the ``lammps`` module; more: ``mpirun``).
    progress : callable, optional
        ``progress(done_s, total_s)`` in simulated seconds of the discharge, as snapshots are
        written.
    rolling_model : {"constant", "epsd"}, optional
        The material's rolling model is overridden in the law description (LAMMPS runs
        ``rolling sds`` for both; recorded in the provenance).

    Raises
    ------
    LammpsUnavailableError
        Without the ``lammps`` package (before anything is exported).
    LammpsError
        For a case the export refuses (gas flow: no coupling in LAMMPS) or bad sampling.
    """
    version = lammps_version()
    if ranks < 1:
        raise LammpsError(f"ranks must be >= 1, got {ranks}")
    if case.operating.gas_flow_m3_s > 0.0:
        raise LammpsError(
            f"gas flow {case.operating.gas_flow_m3_s:g} m3/s: the LAMMPS backend has no gas-solid "
            "coupling; run the dem_core backend, or set the case's gas flow to 0"
        )
    t_wall0 = time.perf_counter()
    setup = shaft_simulation(
        case, reduction, numerics=numerics, seed=seed, rolling_model=rolling_model
    )
    try:
        plan = discharge_plan(sim_time_s, steady, sample_s, setup.simulation.dt)
    except ValueError as exc:
        raise LammpsError(str(exc)) from exc
    if directory is None:
        directory = tempfile.mkdtemp(prefix="shaftrom_lammps_")
    engine = LammpsShaftEngine(setup, plan, directory, ranks=ranks, progress=progress)
    lmp = {
        **version,
        "deck": str(Path(engine.deck.input_path).resolve()),
        "ranks": ranks,
        "atom_types": engine.deck.provenance["inputs"]["atom_types"],
        "exact_types": engine.deck.provenance["inputs"]["exact_types"],
        "notes": list(engine.deck.notes),
    }
    prov = run_provenance(
        case,
        setup,
        plan,
        seed=seed,
        threads=1,
        numerics=numerics,
        backend="lammps",
        rolling_model=rolling_model,
        lammps=lmp,
    )
    run = discharge_result(case, setup, engine, plan, prov, t_wall0=t_wall0)
    prov["inputs"]["lammps"]["wall_s"] = engine.wall_s  # whole deck: settling included
    return run
