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
