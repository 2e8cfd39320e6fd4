"""``shaftrom fem``: continuum solves of the demonstrator (solid descent and gas flow).

``rom.cli`` registers the :data:`fem` group. ``fem solve`` runs the case through
:func:`rom.engines.fem_run.run_fem` (solid descent, post-processing, and the gas solve when gas
flows) and writes ``summary.json``, ``result.h5`` and ``solid.vtu`` into ``--out``.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import click
import numpy as np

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
    from fem_core.post import export_vtu
    from rom.engines.fem_run import run_fem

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
    solid, gas = run.solid, run.gas
    profiles = {
        name: {"z_m": z, "x_m": run.x_m.tolist(), "v_m_s": _nan_none(run.profiles_m_s[i])}
        for i, (name, z) in enumerate(run.levels)
    }
    summary = {
        "case": case.name,
        "case_hash": case.hash,
        "profiles": profiles,
        "discharge_m3_s": run.discharge_m3_s,
        "discharge_source": run.discharge_source,
        "level_flux_m3_s": run.level_flux_m3_s,
        "continuity_error": run.continuity_error,
        "rtd_mean_s": run.rtd_mean_s,
        "rtd_cv": run.rtd_cv,
        "rtd_arrived_fraction": run.rtd_arrived_fraction,
        "rtd_p10_s": run.rtd_p10_s,
        "rtd_p50_s": run.rtd_p50_s,
        "rtd_p90_s": run.rtd_p90_s,
        "stagnant_fraction": run.stagnant_fraction,
        "yield_pressure": yield_pressure,
        "iterations": solid.iterations,
        "dofs": int(solid.dofs),
        "solid_wall_s": solid.wall_s,
    }
    if run.adaptation is not None:
        summary["adaptation"] = run.adaptation
    if gas is not None:
        # Taps on the axis at the evaluation levels; the bed surface is the 0 Pa reference.
        summary["dp_Pa"] = run.tap_pressure_Pa
        summary["gas_dofs"] = int(gas.dofs)
        summary["gas_iterations"] = gas.iterations
    summary["wall_s"] = run.wall_s

    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "summary.json").write_text(
        json.dumps(summary, indent=2, allow_nan=False) + "\n", encoding="utf-8"
    )
    _write_h5(folder / "result.h5", case, solid, gas, profiles, run.adaptation)
    export_vtu(solid, folder / "solid.vtu")
    click.echo(
        f"{case.name}: {solid.dofs} dofs, {solid.iterations} iterations, "
        f"{summary['wall_s']:.1f} s, continuity {run.continuity_error:.2%}, wrote {folder}"
    )


def _nan_none(values: np.ndarray) -> list[float | None]:
    """JSON has no NaN: points inside internals become null."""
    return [None if np.isnan(v) else float(v) for v in values]


def _write_h5(path: Path, case: Case, solid, gas, profiles, adaptation=None) -> None:
    import h5py

    nodal = solid.system.ub.nodal_dofs
    with h5py.File(path, "w") as h5:
        h5.attrs["case_toml"] = case.to_toml()
        h5.attrs["case_hash"] = case.hash
        h5.attrs["solid_numerics"] = repr(solid.numerics)
        if adaptation is not None:
            h5.attrs["adaptation"] = json.dumps(adaptation)
        g = h5.create_group("solid")
        g["points_m"] = solid.mesh.p.T
        g["triangles"] = solid.mesh.t.T
        g["velocity_m_s"] = np.stack([solid.velocity[nodal[0]], solid.velocity[nodal[1]]], axis=1)
        g["pressure_Pa"] = solid.pressure
        g["history"] = np.asarray(solid.history)
        g.attrs.update(iterations=solid.iterations, dofs=solid.dofs, wall_s=solid.wall_s)
        pg = h5.create_group("profiles")
        for name, prof in profiles.items():
            sub = pg.create_group(name)
            sub["x_m"] = np.asarray(prof["x_m"])
            sub["v_m_s"] = np.array([np.nan if v is None else v for v in prof["v_m_s"]])
            sub.attrs["z_m"] = prof["z_m"]
        if gas is not None:
            gg = h5.create_group("gas")
            gg["pressure_Pa"] = gas.pressure[gas.basis.nodal_dofs[0]]
            gg.attrs.update(iterations=gas.iterations, dofs=gas.dofs, wall_s=gas.wall_s)
