"""``shaftrom dem ...``: the DEM engine's commands (benchmark, tube-rig discharge).

Registered in ``rom.cli`` as the ``dem`` group. Heavy imports (numba kernels) happen inside the
commands so that ``shaftrom --help`` stays fast.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import click


def _write_json(path: Path, payload: dict) -> None:
    path.write_text(json.dumps(payload, indent=2, allow_nan=False) + "\n", encoding="utf-8")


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
@click.option("--json", "json_path", type=click.Path(dir_okay=False, path_type=Path),
              required=True, help="Output file.")  # fmt: skip
def bench(case: str, n: int, steps: int, threads: int, cache_dir: Path, json_path: Path) -> None:
    """Time the slab_silo benchmark (SPEC v2): settle once, then a timed discharge."""
    from dem_core import Simulation, slab_silo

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
    _write_json(json_path, out)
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
@click.option("--json", "json_path", type=click.Path(dir_okay=False, path_type=Path),
              required=True, help="Output file.")  # fmt: skip
def tube(material: str, orifice_m: float, fill_m: float, density: float | None,
         contact_from: str | None, threads: int, seed: int, json_path: Path) -> None:  # fmt: skip
    """DEM discharge of the 300 mm tube rig through a circular orifice."""
    from rom.case import CaseError
    from rom.defaults import tube_case
    from rom.dem_bridge import tube_discharge
    from rom.measured import builtin_material

    try:
        case = tube_case(material, orifice_m)
        t0 = time.perf_counter()
        src = builtin_material(contact_from) if contact_from else None
        res = tube_discharge(case, fill_height_m=fill_m, density_kg_m3=density,
                             contact_from=src, seed=seed, threads=threads)  # fmt: skip
    except (CaseError, KeyError, ValueError) as exc:
        raise click.UsageError(str(exc)) from exc
    out = dict(res.__dict__)
    out.update(averaged_over_s=res.averaged_over_s, material=material, orifice_m=orifice_m,
               wall_s=time.perf_counter() - t0, seed=seed, contact_from=contact_from,
               density_kg_m3=density)  # fmt: skip
    _write_json(json_path, out)
    click.echo(f"{material} orifice {orifice_m:g} m: {res.mass_flow_kg_s:.3f} kg/s over "
               f"{res.averaged_over_s:.2f} s simulated ({res.n_particles} particles)")  # fmt: skip
