"""``shaftrom dem ...``: DEM commands (benchmark, tube-rig discharge, shaft demonstrator).

Registered in ``rom.cli`` as the ``dem`` group. Heavy imports (numba kernels) happen inside the
commands so that ``shaftrom --help`` stays fast.
"""

from __future__ import annotations

import time
from pathlib import Path

import click

from rom.provenance import write_json


def dem_reduction_options(f):
    """The DEM shaft reduction and run-length options shared by ``dem shaft`` and ``compare``:
    ``--depth-d``, ``--front-back``, ``--coarse``, ``--sim-time``."""
    for opt in reversed(_REDUCTION_OPTIONS):
        f = opt(f)
    return f


def bed_options(f):
    """The tube-bed options shared by ``dem tube`` and the ``coupling`` commands:
    ``--packing``, ``--rolling-unit``."""
    for opt in reversed(_BED_OPTIONS):
        f = opt(f)
    return f


_BED_OPTIONS = [
    click.option(
        "--packing",
        type=click.Choice(["measured", "settle"]),
        default="measured",
        show_default=True,
        help="Pack the bed to the measured bulk porosity, or only settle it.",
    ),
    click.option(
        "--rolling-unit",
        type=click.Choice(["coefficient", "length"]),
        default="coefficient",
        show_default=True,
        help="How the measured rolling resistance is read.",
    ),
]


_REDUCTION_OPTIONS = [
    click.option(
        "--depth-d",
        type=click.FloatRange(min=1.0),
        default=4.0,
        show_default=True,
        help="Slab depth in scaled particle diameters.",
    ),
    click.option(
        "--front-back",
        type=click.Choice(["periodic", "plates"]),
        default="periodic",
        show_default=True,
        help="Periodic front/back or frictional plates.",
    ),
    click.option(
        "--coarse",
        type=click.FloatRange(min=1.0),
        default=2.0,
        show_default=True,
        help="Coarse-graining factor on the particle diameters.",
    ),
    click.option(
        "--sim-time",
        type=click.FloatRange(min=0.0, min_open=True),
        default=6.0,
        show_default=True,
        help="Simulated discharge time after the gate opens [s].",
    ),
]


def sim_seconds_bar(label: str, enabled: bool):
    """A tqdm bar over simulated seconds: ``(progress(done_s, total_s), bar)``, or
    ``(None, None)`` when disabled; the bar says "settling" until the discharge starts."""
    if not enabled:
        return None, None
    from tqdm import tqdm

    fmt = "{l_bar}{bar}| {n:.2f}/{total:.2f} sim s [{elapsed}<{remaining}]"
    bar = tqdm(total=1.0, desc=label, unit="sim s", dynamic_ncols=True, bar_format=fmt)
    bar.set_postfix_str("settling")
    state = {"last": 0.0}

    def progress(done_s: float, total_s: float) -> None:
        if state["last"] == 0.0:
            bar.set_postfix_str("discharging")
        bar.total = total_s
        bar.update(done_s - state["last"])
        state["last"] = done_s

    return progress, bar


@click.group("dem")
def dem() -> None:
    """Discrete element runs with dem_core."""


@dem.command("bench")
@click.argument("case", type=click.Choice(["slab_silo"]))
@click.option(
    "--n",
    "n",
    type=click.IntRange(min=100),
    default=20000,
    show_default=True,
    help="Particle count.",
)
@click.option(
    "--steps",
    type=click.IntRange(min=1),
    default=5000,
    show_default=True,
    help="Timed discharge steps (phase B).",
)
@click.option(
    "--threads",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="1: serial build; more: prange build with that many threads.",
)
@click.option(
    "--cache",
    "cache_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("runs/dem_bench"),
    show_default=True,
    help="Folder for the settled state (phase A runs once per N).",
)
@click.option(
    "--json",
    "json_path",
    type=click.Path(dir_okay=False, path_type=Path),
    required=True,
    help="Output file.",
)
def bench(case: str, n: int, steps: int, threads: int, cache_dir: Path, json_path: Path) -> None:
    """Time the slab_silo benchmark (SPEC v2): settle once, then a timed discharge."""
    from dem_core import Simulation
    from rom.validation import slab_silo

    cache_dir.mkdir(parents=True, exist_ok=True)
    settled = cache_dir / f"slab_silo_N{n}_settled.h5"
    phase_a_s = None
    if not settled.exists():
        sim = slab_silo.build(n, threads)
        phase_a_s = slab_silo.settle(sim, n)
        sim.save(settled, provenance={"case": "slab_silo v2", "phase": "A"})
    Simulation.load(settled, threads=threads).run(2)  # compile outside the timing
    res = slab_silo.phase_b(Simulation.load(settled, threads=threads), steps)
    out = res.as_dict()
    out.update(
        case=case, phase_a_wall_s=phase_a_s, utc=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    )
    write_json(json_path, out)
    click.echo(
        f"{case}: N={res.n_particles} threads={threads} "
        f"{res.particle_steps_per_s / 1e6:.3f} M particle-steps/s, Z_pp {res.mean_contacts:.4f}, "
        f"discharged {res.discharged_particles} ({res.discharged_kg:.5f} kg)"
    )


@dem.command("tube")
@click.option("--material", required=True, help="Built-in material (wood_12, wood_15, clay, ...).")
@click.option(
    "--orifice",
    "orifice_m",
    type=click.FloatRange(min=0.0, min_open=True),
    required=True,
    help="Circular orifice diameter [m].",
)
@click.option(
    "--fill-height",
    "fill_m",
    type=click.FloatRange(min=0.05),
    default=0.6,
    show_default=True,
    help="Height of the initial lattice [m].",
)
@click.option(
    "--density-kg-m3",
    "density",
    type=click.FloatRange(min=10.0),
    default=None,
    help="Particle density where the material has none (wood_15).",
)
@click.option(
    "--contact-from",
    "contact_from",
    default=None,
    help="Material whose DEM contact parameters to use (wood_15 has none: wood_12).",
)
@click.option("--threads", type=click.IntRange(min=1), default=1, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option(
    "--json",
    "json_path",
    type=click.Path(dir_okay=False, path_type=Path),
    required=True,
    help="Output file.",
)
@bed_options
def tube(
    material: str,
    orifice_m: float,
    fill_m: float,
    density: float | None,
    contact_from: str | None,
    threads: int,
    seed: int,
    json_path: Path,
    packing: str,
    rolling_unit: str,
) -> None:
    """DEM discharge of the 300 mm tube rig through a circular orifice."""
    from rom.case import CaseError
    from rom.case.defaults import tube_case
    from rom.engines.dem_tube import tube_discharge
    from rom.measured.reader import builtin_material

    try:
        case = tube_case(material, orifice_m)
        t0 = time.perf_counter()
        src = builtin_material(contact_from) if contact_from else None
        res = tube_discharge(
            case,
            fill_height_m=fill_m,
            density_kg_m3=density,
            contact_from=src,
            seed=seed,
            threads=threads,
            packing=packing,
            rolling_unit=rolling_unit,
        )
    except (CaseError, KeyError, ValueError) as exc:
        raise click.UsageError(str(exc)) from exc
    out = dict(res.__dict__)
    out.update(
        averaged_over_s=res.averaged_over_s,
        material=material,
        orifice_m=orifice_m,
        wall_s=time.perf_counter() - t0,
        seed=seed,
        contact_from=contact_from,
        density_kg_m3=density,
    )
    write_json(json_path, out)
    click.echo(
        f"{material} orifice {orifice_m:g} m: {res.mass_flow_kg_s:.3f} kg/s over "
        f"{res.averaged_over_s:.2f} s simulated ({res.n_particles} particles, porosity "
        f"{res.porosity:.3f})"
    )


@dem.command("shaft")
@click.option(
    "--case",
    "case_path",
    type=click.Path(exists=True, dir_okay=False),
    default=None,
    help="Case TOML (default: the demonstrator with the slide gates fully open).",
)
@click.option(
    "--opening-mm",
    type=click.FloatRange(min=0.0, min_open=True),
    default=None,
    help="Slide opening [mm] (default: the case's; 200 mm for the default case).",
)
@dem_reduction_options
@click.option(
    "--refill",
    type=click.Choice(["top", "none"]),
    default="top",
    show_default=True,
    help="Re-insert leaving particles at the top, or remove them.",
)
@click.option(
    "--gas-flow-m3-h",
    "gas_flow_m3_h",
    type=click.FloatRange(min=0.0),
    default=None,
    help="Cold air through the side inlets [m3/h at the case depth], coupled to the "
    "DEM (default: the case's gas flow).",
)
@click.option("--threads", type=click.IntRange(min=1), default=1, show_default=True)
@click.option(
    "--backend",
    type=click.Choice(["dem_core", "lammps"]),
    default="dem_core",
    show_default=True,
    help="Engine: dem_core, or LAMMPS (needs the 'lammps' package; deck and dump in "
    "--out/lammps or a temporary folder; no gas, no --snapshots).",
)
@click.option(
    "--mpi-ranks",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="MPI ranks of the LAMMPS run (mpirun -np N).",
)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--snapshots", is_flag=True, help="Also write particle snapshots (HDF5) to --out.")
@click.option("--no-progress", is_flag=True, help="No progress bar.")
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Folder for profiles.csv, rtd.csv and run.json.",
)
@click.option(
    "--json",
    "json_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Summary and provenance as JSON.",
)
def shaft(
    case_path: str | None,
    opening_mm: float | None,
    depth_d: float,
    front_back: str,
    coarse: float,
    refill: str,
    sim_time: float,
    gas_flow_m3_h: float | None,
    threads: int,
    backend: str,
    mpi_ranks: int,
    seed: int,
    snapshots: bool,
    no_progress: bool,
    out_dir: Path | None,
    json_path: Path | None,
) -> None:
    """DEM run of the shaft demonstrator on a documented reduction: profiles, discharge, RTD.

    Fills the shaft of the case to its fill height, settles, opens the slide gate and
    discharges for --sim-time simulated seconds; reports the descent profiles on the evaluation
    levels (the FEM's folded x grid), the discharge scaled to the case depth, the residence
    times of the surface layer and the simulated time to a steady state. With --backend lammps
    the same bed runs in LAMMPS and is read back into the same outputs.
    """
    import dataclasses

    from rom.case import Case, CaseError
    from rom.case.defaults import demonstrator_case
    from rom.engines.dem_shaft import ShaftReduction, default_reduced_case, run_shaft
    from rom.engines.lammps import LammpsUnavailableError
    from rom.reporting.files import write_dem_shaft_run

    try:
        case = Case.load(case_path) if case_path else default_reduced_case(demonstrator_case())
        if opening_mm is not None:
            op = dataclasses.replace(case.operating, slide_opening_m=1e-3 * opening_mm)
            case = case.with_(operating=op)
        if gas_flow_m3_h is not None:
            op = dataclasses.replace(case.operating, gas_flow_m3_s=gas_flow_m3_h / 3600.0)
            case = case.with_(operating=op)
        red = ShaftReduction(depth_d=depth_d, front_back=front_back, coarse=coarse, refill=refill)
        if out_dir is not None:
            out_dir.mkdir(parents=True, exist_ok=True)
        snap = out_dir / "snapshots.h5" if (snapshots and out_dir is not None) else None
        if snapshots and out_dir is None:
            raise click.UsageError("--snapshots needs --out")
        if backend == "lammps":
            extra = {
                "backend": "lammps",
                "ranks": mpi_ranks,
                "lammps_dir": out_dir / "lammps" if out_dir is not None else None,
            }
        elif mpi_ranks != 1:
            raise click.UsageError("--mpi-ranks is for --backend lammps (dem_core: --threads)")
        else:
            extra = {}
        prog, bar = sim_seconds_bar(f"DEM shaft ({backend})", not no_progress)
        try:
            run = run_shaft(
                case,
                red,
                sim_time_s=sim_time,
                threads=threads,
                seed=seed,
                snapshot_path=snap,
                progress=prog,
                **extra,
            )
        finally:
            if bar is not None:
                bar.close()
    except LammpsUnavailableError as exc:
        raise click.ClickException(str(exc)) from exc
    except (CaseError, ValueError) as exc:
        raise click.UsageError(str(exc)) from exc
    summary = run.summary()
    if out_dir is not None:
        write_dem_shaft_run(out_dir, run)
    if json_path is not None:
        write_json(json_path, summary)
    state_s = f"steady after {run.steady_time_s:.2f} s" if run.steady else "not steady"
    click.echo(
        f"{case.name} opening {case.operating.slide_opening_m * 1e3:g} mm, {run.n_particles} "
        f"particles: {run.discharge_kg_s:.3f} kg/s ({run.discharge_m3_s * 1e3:.3f} dm3/s at the "
        f"case depth), {state_s}{', JAMMED' if run.jammed else ''}, continuity "
        f"{run.continuity_error:.3f}, {run.wall_s_per_simulated_s:.1f} s wall per simulated s"
    )
    if backend == "lammps":
        lmp = run.provenance["inputs"]["lammps"]
        click.echo(f"LAMMPS {lmp['lammps']}, {lmp['ranks']} rank(s), deck {lmp['deck']}")
    if run.gas_updates:
        taps = ", ".join(
            f"{n} {p:.0f} Pa" for (n, _), p in zip(run.levels, run.level_pressure_Pa, strict=True)
        )
        click.echo(f"gas {run.gas_flow_m3_s * 3600:.0f} m3/h, pressure against the surface: {taps}")
