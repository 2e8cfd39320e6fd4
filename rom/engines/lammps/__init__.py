"""A LAMMPS backend for dem_core cases: export a :class:`dem_core.Simulation`, run, read back.

For systems that outgrow the 2-core numba engine (the full demonstrator, about 176 000
particles, or an industrial shaft), the same simulation is written as a LAMMPS input deck
(``in.case``) and data file (``data.case``) that run unchanged with ``mpirun -np N lmp -in
in.case`` on a cluster, or in this process through the ``lammps`` Python package. The modules:
:mod:`~rom.engines.lammps.library` (loading LAMMPS), :mod:`~rom.engines.lammps.deck` (the export
and its mapping of walls and laws), :mod:`~rom.engines.lammps.run` (running and reading back),
:mod:`~rom.engines.lammps.rigs` (the tube rig and the shaft). Their public names are re-exported
here.

Usage (``python -m pip install "lammps[mpi]"`` in the environment; the main environment does
not need it)::

    setup = rom.engines.dem_tube.tube_simulation(case, fill_height_m=0.12)
    settle = rom.engines.dem_tube.tube_settle_protocol(setup.simulation, case.material.d50_m)
    deck = export_simulation(setup.simulation, "run1", n_samples=40, sample_steps=200,
                             settle=settle, gate_index=setup.gate_index)  # in.case, data.case
    run_deck(deck, ranks=1)               # or on a cluster: mpirun -np 64 lmp -in in.case
    res = read_run(deck, outlet_z_m=0.0, profile=DescentProfile(levels, dist, w, 0.0))
    res.mass_flow.rate_kg_s(t_from), res.exit_time_s                       # MassFlow, residence
"""

from rom.engines.lammps.deck import (
    DATA_NAME,
    DISC_HEIGHT_FRACTION,
    DUMP_FIELDS,
    DUMP_NAME,
    INPUT_NAME,
    LOG_NAME,
    WALL_AWAY_M,
    LammpsDeck,
    export_simulation,
    settle_lines,
    wall_region,
    walls_from_simulation,
    with_contact_laws,
    with_rolling_model,
)
from rom.engines.lammps.library import (
    INSTALL_COMMAND,
    LammpsError,
    LammpsUnavailableError,
    import_lammps,
    lammps_available,
    lammps_version,
    lmp_executable,
)
from rom.engines.lammps.rigs import LammpsShaftEngine, shaft_discharge_lammps, tube_discharge_lammps
from rom.engines.lammps.run import (
    LammpsRun,
    Snapshot,
    read_run,
    read_snapshots,
    run_deck,
    run_lammps,
)

__all__ = [
    "DATA_NAME",
    "DISC_HEIGHT_FRACTION",
    "DUMP_FIELDS",
    "DUMP_NAME",
    "INPUT_NAME",
    "INSTALL_COMMAND",
    "LOG_NAME",
    "WALL_AWAY_M",
    "LammpsDeck",
    "LammpsError",
    "LammpsRun",
    "LammpsShaftEngine",
    "LammpsUnavailableError",
    "Snapshot",
    "export_simulation",
    "import_lammps",
    "lammps_available",
    "lammps_version",
    "lmp_executable",
    "read_run",
    "read_snapshots",
    "run_deck",
    "run_lammps",
    "settle_lines",
    "shaft_discharge_lammps",
    "tube_discharge_lammps",
    "wall_region",
    "walls_from_simulation",
    "with_contact_laws",
    "with_rolling_model",
]
