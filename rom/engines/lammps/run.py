"""Running an exported LAMMPS deck and reading its snapshots back into dem_core observables.

A deck runs in this process through the ``lammps`` module (one rank) or under ``mpirun``; its
snapshots (``dump.case``) are read back as :class:`Snapshot` and, for a discharge, into
:class:`dem_core.observables.MassFlow` and :class:`dem_core.observables.DescentProfile`.
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import dem_core as dc
from dem_core.observables import DescentProfile, MassFlow
from rom.engines.lammps.deck import (
    INPUT_NAME,
    LOG_NAME,
    LammpsDeck,
    export_simulation,
)
from rom.engines.lammps.library import (
    LammpsError,
    _mpich_libdir,
    import_lammps,
    lmp_executable,
)
from rom.engines.settle import SettleProtocol


def _count_samples(path: Path) -> int:
    try:
        with open(path, "rb") as f:
            return f.read().count(b"ITEM: TIMESTEP")
    except OSError:
        return 0


def run_deck(
    deck: LammpsDeck,
    *,
    ranks: int = 1,
    progress: Callable[[int, int], None] | None = None,
    poll_s: float = 0.5,
) -> float:
    """Run an exported deck; returns the wall time [s].

    ``ranks == 1`` runs in this process through the ``lammps`` Python module; more ranks start
    ``mpirun -np ranks lmp -in in.case`` (the MPICH of the ``lammps[mpi]`` wheel, if present).
    ``progress(done, total)`` is called with the number of snapshots written.

    Raises
    ------
    LammpsUnavailableError
        Without the ``lammps`` package.
    RuntimeError
        If LAMMPS stops with an error (the message of its log).
    """
    if ranks < 1:
        raise LammpsError(f"ranks must be >= 1, got {ranks}")
    lammps = import_lammps()
    d = deck.directory
    total = deck.n_samples + 1
    err: list[BaseException] = []
    t0 = time.perf_counter()
    if ranks == 1:

        def work() -> None:
            cwd = os.getcwd()
            # the log path is absolute: LAMMPS opens it before the working folder changes
            lmp = lammps.lammps(
                cmdargs=["-screen", "none", "-log", str(Path(d) / LOG_NAME), "-nocite"]
            )
            try:
                os.chdir(d)
                lmp.command(f"log {LOG_NAME}")
                lmp.file(INPUT_NAME)
            except BaseException as exc:  # noqa: BLE001 - re-raised in the caller's thread
                err.append(exc)
            finally:
                os.chdir(cwd)
                lmp.close()

        th = threading.Thread(target=work, daemon=True)
        th.start()
        while th.is_alive():
            th.join(poll_s)
            if progress is not None:
                progress(min(_count_samples(deck.dump_path), total), total)
    else:
        env = dict(os.environ, OMP_NUM_THREADS="1")
        lib = _mpich_libdir()
        mpirun = "mpirun"
        if lib is not None:
            env["LD_LIBRARY_PATH"] = f"{lib}:{env.get('LD_LIBRARY_PATH', '')}"
            cand = Path(sys.prefix) / "bin" / "mpirun"
            if cand.exists():
                mpirun = str(cand)
            elif (lib.parent / "bin" / "mpirun").exists():
                mpirun = str(lib.parent / "bin" / "mpirun")
        cmd = [
            mpirun,
            "-np",
            str(ranks),
            str(lmp_executable()),
            "-in",
            INPUT_NAME,
            "-log",
            LOG_NAME,
            "-screen",
            "none",
            "-nocite",
        ]
        proc = subprocess.Popen(
            cmd, cwd=d, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT
        )
        while proc.poll() is None:
            time.sleep(poll_s)
            if progress is not None:
                progress(min(_count_samples(deck.dump_path), total), total)
        if proc.returncode != 0:
            out = proc.stdout.read().decode(errors="replace") if proc.stdout else ""
            err.append(RuntimeError(f"mpirun exited with {proc.returncode}: {out[-2000:]}"))
    wall = time.perf_counter() - t0
    log = d / LOG_NAME
    text = log.read_text(errors="replace") if log.exists() else ""
    m = re.search(r"^ERROR.*$", text, re.MULTILINE)
    if err or m or "DONE" not in text:
        why = m.group(0) if m else (repr(err[0]) if err else "the deck did not finish")
        raise RuntimeError(f"LAMMPS run in {d} failed: {why} (see {log})")
    if progress is not None:
        progress(total, total)
    return wall


@dataclass(frozen=True)
class Snapshot:
    """One snapshot of a LAMMPS run: step, time [s] and per-particle columns (SI)."""

    step: int
    time_s: float
    columns: dict[str, np.ndarray] = field(repr=False)

    @property
    def x(self) -> np.ndarray:
        """Positions (n, 3) [m]."""
        c = self.columns
        return np.column_stack([c["x"], c["y"], c["z"]])

    @property
    def v(self) -> np.ndarray:
        """Velocities (n, 3) [m/s]."""
        c = self.columns
        return np.column_stack([c["vx"], c["vy"], c["vz"]])


def read_snapshots(deck: LammpsDeck) -> Iterator[Snapshot]:
    """The snapshots of ``dump.case`` in order (LAMMPS ``custom`` text format)."""
    with open(deck.dump_path) as f:
        while True:
            line = f.readline()
            if not line:
                return
            if not line.startswith("ITEM: TIMESTEP"):
                raise LammpsError(f"{deck.dump_path}: unexpected line {line[:60]!r}")
            step = int(f.readline())
            f.readline()
            n = int(f.readline())
            for _ in range(4):
                f.readline()
            names = f.readline().split()[2:]
            rows = [f.readline() for _ in range(n)]
            a = np.loadtxt(rows, ndmin=2) if n else np.zeros((0, len(names)))
            cols = {nm: a[:, i] for i, nm in enumerate(names)}
            yield Snapshot(step, step * deck.dt_s, cols)


@dataclass(frozen=True)
class LammpsRun:
    """What a LAMMPS run gives back, as dem_core observables.

    Attributes
    ----------
    mass_flow : MassFlow
        Discharged mass (lost particles plus those below the outlet) at each snapshot.
    open_time_s : float
        Time of the first snapshot (the gate opening when settled first) [s].
    bed_height_m : float
        99th percentile of the particle centres' z at the first snapshot [m].
    n_particles : int
        Particles exported.
    wall_time_s : float
        Wall time of the LAMMPS run [s].
    deck : LammpsDeck
    provenance : dict
    exit_time_s : ndarray, shape (n_particles,)
        Per particle of the first snapshot (in id order): time after it at which the particle
        first left (below the outlet, lost, or wrapped round) [s]; nan if it never did. The
        residence-time distribution of the discharge, resolved to one sample interval.
    """

    mass_flow: MassFlow
    open_time_s: float
    bed_height_m: float
    n_particles: int
    wall_time_s: float
    deck: LammpsDeck
    provenance: dict = field(repr=False)
    exit_time_s: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)


def read_run(
    deck: LammpsDeck,
    outlet_z_m: float,
    *,
    profile: DescentProfile | None = None,
    profile_from_s: float = 0.0,
    wall_time_s: float = float("nan"),
) -> LammpsRun:
    """Read the snapshots of a finished run into a :class:`LammpsRun`.

    Parameters
    ----------
    outlet_z_m : float
        Particles below this height [m] count as discharged: lost particles plus those below
        it (as :func:`dem_core.observables.discharged_mass`); with a periodic vertical axis
        (refill at the top) the mass of particles that go below it or wrap round since the last
        snapshot is summed instead (as ``rom.engines.dem_shaft``).
    profile : DescentProfile, optional
        Accumulates every snapshot from ``profile_from_s`` [s] after the first one.
    """
    t, mass = [], []
    first: Snapshot | None = None
    half = 0.5 * deck.z_period_m if deck.z_period_m else math.inf
    z_prev = out_prev = m_id = exit_t = None
    cum = 0.0
    for snap in read_snapshots(deck):
        c = snap.columns
        if deck.n_mobile_types is not None:  # rough-wall particles never count
            keep = c["type"] <= deck.n_mobile_types
            c = {k: a[keep] for k, a in c.items()}
            snap = Snapshot(snap.step, snap.time_s, c)
        ids = c["id"].astype(np.int64)
        if first is None:
            first = snap
            size = int(ids.max()) + 1
            m_id = np.zeros(size)
            m_id[ids] = c["mass"]
            exit_t = np.full(size, np.nan)
            z_prev = np.full(size, np.nan)
        z = np.full(len(m_id), np.nan)
        z[ids[ids < len(m_id)]] = c["z"][ids < len(m_id)]
        with np.errstate(invalid="ignore"):
            out = np.isnan(z) | (z < outlet_z_m)
            if out_prev is not None:
                event = ~out_prev & (out | (z - z_prev > half))
                cum += float(m_id[event].sum())
                exit_t[event & np.isnan(exit_t)] = snap.time_s - first.time_s
        out_prev, z_prev = out, z
        t.append(snap.time_s)
        if deck.z_period_m:
            mass.append(cum)
        else:
            mass.append(deck.total_mass_kg - float(np.sum(c["mass"][c["z"] >= outlet_z_m])))
        if (
            profile is not None
            and snap is not first
            and snap.time_s - first.time_s >= profile_from_s
        ):
            profile.add_particles(snap.x, -c["vz"], c["mass"])
    if first is None:
        raise LammpsError(f"{deck.dump_path} holds no snapshot: was the deck run?")
    bed = float(np.percentile(first.columns["z"], 99.0))
    flow = MassFlow(np.asarray(t), np.asarray(mass))
    prov = dict(deck.provenance, outlet_z_m=outlet_z_m, wall_time_s=wall_time_s)
    first_ids = first.columns["id"].astype(np.int64)
    return LammpsRun(
        flow, first.time_s, bed, len(first_ids), wall_time_s, deck, prov, exit_t[first_ids]
    )


def run_lammps(
    sim: dc.Simulation,
    directory,
    *,
    n_samples: int,
    sample_steps: int,
    outlet_z_m: float,
    settle: SettleProtocol | None = None,
    gate_index: int | None = None,
    profile: DescentProfile | None = None,
    profile_from_s: float = 0.0,
    ranks: int = 1,
    progress: Callable[[int, int], None] | None = None,
) -> LammpsRun:
    """Export ``sim`` (:func:`export_simulation`), run it (:func:`run_deck`), read it back."""
    deck = export_simulation(
        sim,
        directory,
        n_samples=n_samples,
        sample_steps=sample_steps,
        settle=settle,
        gate_index=gate_index,
    )
    wall = run_deck(deck, ranks=ranks, progress=progress)
    return read_run(
        deck, outlet_z_m, profile=profile, profile_from_s=profile_from_s, wall_time_s=wall
    )
