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


def _case(case_file: str | None, material: str | None, opening: float | None, gas: float | None):
    from rom.case.defaults import demonstrator_case
    from rom.measured.reader import builtin_material

    c: Case = demonstrator_case() if case_file is None else Case.load(case_file)
    if not isinstance(c.geometry, ShaftGeometry):
        raise click.UsageError("fem solve needs a shaft case (the tube rig is gas-only)")
    try:
        if material is not None:
            c = c.with_(material=builtin_material(material))
        op = c.operating
        if opening is not None:
            op = replace(op, slide_opening_m=opening)
        if gas is not None:
            op = replace(op, gas_flow_m3_s=gas / SECONDS_PER_HOUR)
        return c.with_(operating=op)
    except CaseError as err:
        name = "--material" if material is not None and "material" in str(err) else "--opening"
        if gas is not None and "gas_flow" in str(err):
            name = "--gas-flow"
        raise click.BadParameter(str(err), param_hint=name) from err


@click.group("fem")
def fem() -> None:
    """Continuum (scikit-fem) solves: Bingham-Papanastasiou descent, Ergun gas flow."""


@fem.command("solve")
@click.option("--case", "case_file", default=None, type=click.Path(dir_okay=False, exists=True))
@click.option("--material", default=None, help="Built-in material (wood_12, clay, dr_pellet...).")
@click.option("--opening", type=float, default=None, help="Slide opening [m].")
@click.option("--gas-flow", "gas_m3_h", type=float, default=None, help="Gas flow [m3/h].")
@click.option("--mesh-size", type=float, default=None, help="Element size [m] (default 0.07).")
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
    mesh_size: float | None,
    yield_pressure: str,
    adapt_cycles: int,
    out: str,
) -> None:
    """Solve the steady descent (and the gas flow) of a shaft case."""
    from fem_core import ConvergenceError
    from rom.engines.fem_run import run_fem
    from rom.reporting.files import write_fem_run

    if mesh_size is not None and not mesh_size > 0.0:
        raise click.BadParameter("must be positive", param_hint="--mesh-size")
    if adapt_cycles < 0:
        raise click.BadParameter("must be >= 0 (0: no adaptation)", param_hint="--adapt")
    adapt = None
    if adapt_cycles:
        from fem_core.adapt import AdaptSettings

        adapt = AdaptSettings(cycles=adapt_cycles)
    case = _case(case_file, material, opening, gas_m3_h)
    try:
        run = run_fem(case, mesh_size_m=mesh_size, yield_pressure=yield_pressure, adapt=adapt)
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
