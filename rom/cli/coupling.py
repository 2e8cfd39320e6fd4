"""``shaftrom coupling ...``: gas-solid coupled DEM runs of the tube rig (cold air upwards).

Registered in ``rom.cli`` as the ``coupling`` group. Gas flows in m3/h and the orifice in mm, as
the reports give them; converted to SI here. Heavy imports happen inside the commands.
"""

from __future__ import annotations

import time
from pathlib import Path

import click

from rom.cli.dem import bed_options
from rom.provenance import write_json

#: seconds per hour, for the m3/h options
_S_PER_H = 3600.0


def _material_options(f):
    opts = [
        click.option(
            "--material", required=True, help="Built-in material (wood_12, dr_pellet, ...)."
        ),
        click.option(
            "--drag",
            type=click.Choice(["ergun", "di_felice"]),
            default="ergun",
            show_default=True,
            help="Drag model.",
        ),
        click.option(
            "--kernel-width-d",
            type=click.FloatRange(0.5, 10.0),
            default=2.0,
            show_default=True,
            help="Porosity kernel width in particle diameters.",
        ),
        click.option(
            "--interval-steps",
            type=click.IntRange(min=1),
            default=50,
            show_default=True,
            help="DEM steps between coupling updates.",
        ),
        click.option(
            "--density-kg-m3",
            "density",
            type=click.FloatRange(min=10.0),
            default=None,
            help="Particle density where the material has none (wood_15).",
        ),
        click.option(
            "--contact-from",
            default=None,
            help="Material whose DEM contact parameters to use (wood_15: wood_12).",
        ),
        bed_options,
        click.option("--threads", type=click.IntRange(min=1), default=1, show_default=True),
        click.option("--seed", type=int, default=0, show_default=True),
        click.option(
            "--json",
            "json_path",
            type=click.Path(dir_okay=False, path_type=Path),
            required=True,
            help="Output file.",
        ),
    ]
    for o in reversed(opts):
        f = o(f)
    return f


@click.group("coupling")
def coupling() -> None:
    """Gas-solid coupled DEM (porosity kernel, Darcy-Forchheimer gas, Ergun/Di Felice drag)."""


@coupling.command("tube")
@_material_options
@click.option(
    "--flow-m3-h",
    "flows",
    type=click.FloatRange(min=0.0, min_open=True),
    multiple=True,
    help="Air flow [m3/h] (repeat; default: the material's measured flows).",
)
@click.option(
    "--fill-height",
    "fill_m",
    type=click.FloatRange(min=0.1),
    default=0.3,
    show_default=True,
    help="Height of the initial lattice [m].",
)
@click.option(
    "--n-radial",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Radial rings of the gas grid (1: cross-section mean).",
)
@click.option(
    "--measured",
    "measured_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Measured-data folder (default: datasets/measured).",
)
def tube(
    material: str,
    drag: str,
    kernel_width_d: float,
    interval_steps: int,
    density: float | None,
    contact_from: str | None,
    packing: str,
    rolling_unit: str,
    threads: int,
    seed: int,
    json_path: Path,
    flows: tuple[float, ...],
    fill_m: float,
    n_radial: int,
    measured_dir: Path | None,
) -> None:
    """Pressure drop per metre of a DEM packing in the 300 mm tube, air upwards."""
    from rom.case import CaseError
    from rom.case.defaults import tube_case
    from rom.engines.coupling import CouplingError, CouplingSettings, tube_pressure_drop
    from rom.engines.settle import PackingError
    from rom.measured.reader import builtin_material, load_measured
    from rom.measured.schema import MeasuredDataError

    t0 = time.perf_counter()
    try:
        case = tube_case(material)
        cfg = CouplingSettings(
            drag=drag, kernel_width_d=kernel_width_d, interval_steps=interval_steps
        )
        src = builtin_material(contact_from) if contact_from else None
        data = load_measured(measured_dir) if measured_dir is not None else None
        total = (len(flows) if flows else 2) + 1
        with click.progressbar(length=total, label=f"coupled tube {material}") as bar:
            state = {"done": 0}

            def step(done: int, n: int) -> None:
                bar.length = n
                bar.update(done - state["done"])
                state["done"] = done

            res = tube_pressure_drop(
                case,
                [q / _S_PER_H for q in flows] or None,
                fill_height_m=fill_m,
                settings=cfg,
                n_radial=n_radial,
                density_kg_m3=density,
                contact_from=src,
                seed=seed,
                threads=threads,
                measured=data,
                progress=step,
                packing=packing,
                rolling_unit=rolling_unit,
            )
    except (CaseError, CouplingError, MeasuredDataError, PackingError, KeyError) as exc:
        raise click.UsageError(str(exc)) from exc
    out = res.as_dict()
    out["wall_s"] = time.perf_counter() - t0
    write_json(json_path, out)
    meas_eps = "-" if res.measured_porosity is None else f"{res.measured_porosity:.3f}"
    click.echo(
        f"{material}: {res.n_particles} particles, bed {res.bed_height_m:.3f} m, porosity "
        f"{res.porosity:.3f} (measured {meas_eps}), drag {drag}, {n_radial} ring(s)"
    )
    click.echo(
        f"{'flow m3/h':>10} {'u m/s':>7} {'eps':>6} {'coupled Pa/m':>13} "
        f"{'Ergun Pa/m':>11} {'measured':>9} {'/Ergun':>7} {'/meas.':>7}"
    )
    for p in res.points:
        meas = "-" if p.measured_Pa_m is None else f"{p.measured_Pa_m:.0f}"
        rm = "-" if p.ratio_to_measured is None else f"{p.ratio_to_measured:.3f}"
        click.echo(
            f"{p.gas_flow_m3_s * _S_PER_H:10.0f} {p.superficial_velocity_m_s:7.3f} "
            f"{p.mean_porosity:6.3f} {p.dp_per_m_Pa_m:13.0f} {p.ergun_Pa_m:11.0f} "
            f"{meas:>9} {p.ratio_to_ergun:7.3f} {rm:>7}"
        )
    click.echo(f"wrote {json_path}")


@coupling.command("discharge")
@_material_options
@click.option(
    "--orifice-mm",
    type=click.FloatRange(min=0.0, min_open=True),
    required=True,
    help="Circular orifice diameter [mm].",
)
@click.option(
    "--flow-m3-h",
    "flow",
    type=click.FloatRange(min=0.0),
    default=0.0,
    show_default=True,
    help="Counter-flowing air [m3/h] (0: no gas).",
)
@click.option(
    "--fill-height",
    "fill_m",
    type=click.FloatRange(min=0.1),
    default=0.6,
    show_default=True,
    help="Height of the initial lattice [m].",
)
def discharge(
    material: str,
    drag: str,
    kernel_width_d: float,
    interval_steps: int,
    density: float | None,
    contact_from: str | None,
    packing: str,
    rolling_unit: str,
    threads: int,
    seed: int,
    json_path: Path,
    orifice_mm: float,
    flow: float,
    fill_m: float,
) -> None:
    """DEM discharge of the tube through a circular orifice with counter-flowing air."""
    from rom.case import CaseError
    from rom.case.defaults import tube_case
    from rom.engines.coupling import CouplingError, CouplingSettings, tube_discharge_coupled
    from rom.engines.settle import PackingError
    from rom.measured.reader import builtin_material

    t0 = time.perf_counter()
    try:
        case = tube_case(material, orifice_mm * 1e-3)
        cfg = CouplingSettings(
            drag=drag, kernel_width_d=kernel_width_d, interval_steps=interval_steps
        )
        src = builtin_material(contact_from) if contact_from else None
        with click.progressbar(length=40, label=f"discharge {material}") as bar:
            state = {"done": 0}

            def step(done: int, n: int) -> None:
                bar.update(done - state["done"])
                state["done"] = done

            res = tube_discharge_coupled(
                case,
                flow / _S_PER_H,
                fill_height_m=fill_m,
                settings=cfg,
                density_kg_m3=density,
                contact_from=src,
                seed=seed,
                threads=threads,
                progress=step,
                packing=packing,
                rolling_unit=rolling_unit,
            )
    except (CaseError, CouplingError, PackingError, KeyError) as exc:
        raise click.UsageError(str(exc)) from exc
    out = dict(res.__dict__)
    out.update(material=material, orifice_m=orifice_mm * 1e-3, wall_s=time.perf_counter() - t0)
    write_json(json_path, out)
    click.echo(
        f"{material} orifice {orifice_mm:g} mm, air {flow:g} m3/h: "
        f"{res.mass_flow_kg_s:.3f} kg/s ({res.n_particles} particles, "
        f"bed dp {res.dp_per_m_Pa_m:.0f} Pa/m)"
    )
    click.echo(f"wrote {json_path}")
