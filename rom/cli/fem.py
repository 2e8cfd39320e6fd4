"""``shaftrom fem``: continuum solves of the demonstrator (solid descent and gas flow).

``rom.cli`` registers the :data:`fem` group. ``fem solve`` runs the case through
:func:`rom.engines.fem_run.run_fem` (solid descent, post-processing, and the gas solve when gas
flows) and writes ``summary.json``, ``result.h5`` and ``solid.vtu`` into ``--out``.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import click

from rom.case import Case, CaseError, ShaftGeometry

#: Seconds per hour, for the gas flow given in m^3/h on the command line.
SECONDS_PER_HOUR = 3600.0
#: Cubic decimetres per cubic metre, for the discharge given in dm^3/s as the reports do.
DM3_PER_M3 = 1000.0
#: Element sizes the command accepts [m], the bounds of a sweep spec's numerics.mesh_size_m.
MESH_SIZE_BOUNDS_M = (0.005, 0.5)


def _case(
    case_file: str | None,
    material: str | None,
    opening: float | None,
    gas: float | None,
    discharge: float | None = None,
):
    from rom.case.defaults import demonstrator_case, rig_materials
    from rom.case.walls import builtin_wall_friction
    from rom.measured.reader import builtin_material

    if case_file is None:
        name = material or "dr_pellet"
        if name in rig_materials():
            c: Case = demonstrator_case(name)
        else:
            # No rig operating point: the material on the DR case, opening and discharge given.
            if opening is None or discharge is None:
                raise click.BadParameter(
                    f"{name!r} has no demonstrator operating point (those of "
                    f"{', '.join(rig_materials())} are built in): give --opening and --discharge",
                    param_hint="--material",
                )
            base = demonstrator_case()
            try:
                c = base.with_(
                    name=f"bfi_demonstrator_{name}",
                    material=builtin_material(name),
                    walls=builtin_wall_friction(name),
                    operating=replace(base.operating, slide_opening_m=opening),
                )
            except CaseError as err:
                raise click.BadParameter(str(err), param_hint="--material") from err
    else:
        c = Case.load(case_file)
    if not isinstance(c.geometry, ShaftGeometry):
        raise click.UsageError("fem solve needs a shaft case (the tube rig is gas-only)")
    try:
        if material is not None and case_file is not None:
            walls = None if c.walls is None else builtin_wall_friction(material)
            c = c.with_(
                name=f"{c.name}_{material}", material=builtin_material(material), walls=walls
            )
        op = c.operating
        if opening is not None:
            op = replace(op, slide_opening_m=opening)
        if gas is not None:
            op = replace(op, gas_flow_m3_s=gas / SECONDS_PER_HOUR)
        if discharge is not None:
            op = replace(op, discharge_rate_m3_s=discharge / DM3_PER_M3, discharge_model=None)
            op = replace(
                op,
                sources=tuple(kv for kv in op.sources if kv[0] != "discharge_rate_m3_s")
                + (("discharge_rate_m3_s", "command line --discharge"),),
            )
        return c.with_(operating=op)
    except CaseError as err:
        name = "--material" if material is not None and "material" in str(err) else "--opening"
        if gas is not None and "gas_flow" in str(err):
            name = "--gas-flow"
        if discharge is not None and "discharge" in str(err):
            name = "--discharge"
        raise click.BadParameter(str(err), param_hint=name) from err


@click.group("fem")
def fem() -> None:
    """Continuum (scikit-fem) solves: Bingham-Papanastasiou descent, Ergun gas flow."""


@fem.command("solve")
@click.option("--case", "case_file", default=None, type=click.Path(dir_okay=False, exists=True))
@click.option(
    "--material",
    default=None,
    help="Built-in material (wood_12, clay, dr_pellet...), at its own rig operating point.",
)
@click.option("--opening", type=float, default=None, help="Slide opening [m].")
@click.option("--gas-flow", "gas_m3_h", type=float, default=None, help="Gas flow [m3/h].")
@click.option(
    "--discharge",
    "discharge_dm3_s",
    type=float,
    default=None,
    help="Imposed bulk discharge [dm3/s] (default: the operating point's).",
)
@click.option("--mesh-size", type=float, default=None, help="Element size [m] (default 0.07).")
@click.option(
    "--max-dofs",
    type=int,
    default=None,
    help="Cap on the unknowns of the solve (default 100000); a finer mesh is refused.",
)
@click.option(
    "--yield-pressure",
    type=click.Choice(["lithostatic", "solved"]),
    default="solved",
    show_default=True,
    help="Pressure in the yield stress: the solved pressure, or lithostatic (about 2.3x faster).",
)
@click.option(
    "--adapt",
    "adapt_cycles",
    type=int,
    default=0,
    show_default=True,
    help="Solution-adaptive remeshings of the solid solve (0: the fixed mesh; slower).",
)
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Output folder.")
def solve(
    case_file: str | None,
    material: str | None,
    opening: float | None,
    gas_m3_h: float | None,
    discharge_dm3_s: float | None,
    mesh_size: float | None,
    max_dofs: int | None,
    yield_pressure: str,
    adapt_cycles: int,
    out: str,
) -> None:
    """Solve the steady descent (and the gas flow) of a shaft case."""
    from fem_core import ConvergenceError
    from fem_core.errors import FluidisationError, ProblemSizeError
    from rom.engines.fem_run import DEFAULT_MAX_DOFS, run_fem
    from rom.reporting.files import write_fem_run

    lo, hi = MESH_SIZE_BOUNDS_M
    if mesh_size is not None and not lo <= mesh_size <= hi:
        raise click.BadParameter(
            f"{mesh_size:g} m is outside [{lo:g}, {hi:g}] m (the bounds of a sweep spec's "
            f"numerics.mesh_size_m; finer meshes also meet the --max-dofs cap)",
            param_hint="--mesh-size",
        )
    if max_dofs is None:
        max_dofs = DEFAULT_MAX_DOFS
    if max_dofs < 1000:
        raise click.BadParameter("must be >= 1000", param_hint="--max-dofs")
    if discharge_dm3_s is not None and not discharge_dm3_s > 0.0:
        raise click.BadParameter("must be positive [dm3/s]", param_hint="--discharge")
    if adapt_cycles < 0:
        raise click.BadParameter("must be >= 0 (0: no adaptation)", param_hint="--adapt")
    adapt = None
    if adapt_cycles:
        from fem_core.adapt import AdaptSettings

        adapt = AdaptSettings(cycles=adapt_cycles)
    case = _case(case_file, material, opening, gas_m3_h, discharge_dm3_s)
    try:
        run = run_fem(
            case,
            mesh_size_m=mesh_size,
            yield_pressure=yield_pressure,
            adapt=adapt,
            max_dofs=max_dofs,
        )
    except (FluidisationError, ProblemSizeError):
        raise  # typed toolkit errors: the root group prints them on one line, exit 2
    except ValueError as err:
        raise click.UsageError(str(err)) from err
    except ConvergenceError as err:
        raise click.ClickException(f"the FEM did not converge: {err}") from err
    summary = write_fem_run(out, case, run, yield_pressure)
    solid, folder = run.solid, Path(out)
    click.echo(
        f"{case.name}: {solid.dofs} dofs, {solid.iterations} iterations, "
        f"{summary['wall_s']:.1f} s, continuity {run.continuity_error:.2%}, wrote {folder}"
    )
