"""``shaftrom fem``: continuum solves of the demonstrator (solid descent and gas flow).

The lead's ``rom.cli`` registers the :data:`fem` group. ``fem solve`` translates the case with
:mod:`rom.fem_bridge`, runs :func:`fem_core.solve_solid` (and :func:`fem_core.solve_gas` when
gas flows) and writes ``summary.json``, ``result.h5`` and ``solid.vtu`` into ``--out``.
"""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import click
import numpy as np

from rom.case import Case, CaseError, ShaftGeometry

#: Seconds per hour, for the gas flow given in m^3/h on the command line.
SECONDS_PER_HOUR = 3600.0
#: Spacing of the fixed x grid of the descent profiles (m), from the axis to the wall.
PROFILE_SPACING_M = 0.025
#: Speed below which material counts as stagnant, as a fraction of the mean surface descent.
STAGNANT_FRACTION_OF_DESCENT = 0.01


def _case(case_file: str | None, material: str | None, opening: float | None, gas: float | None):
    from rom.defaults import demonstrator_case
    from rom.measured import builtin_material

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
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Output folder.")
def solve(
    case_file: str | None,
    material: str | None,
    opening: float | None,
    gas_m3_h: float | None,
    mesh_size: float | None,
    out: str,
) -> None:
    """Solve the steady descent (and the gas flow) of a shaft case."""
    from fem_core import GasNumerics, MeshOptions, SolidNumerics, solve_gas, solve_solid
    from fem_core.post import (
        VelocityEvaluator,
        descent_profile,
        export_vtu,
        level_flux,
        residence_times,
        stagnant_fraction,
    )
    from rom.fem_bridge import fem_inputs

    if mesh_size is not None and not mesh_size > 0.0:
        raise click.BadParameter("must be positive", param_hint="--mesh-size")
    case = _case(case_file, material, opening, gas_m3_h)
    try:
        inputs = fem_inputs(case)
    except ValueError as err:
        raise click.UsageError(str(err)) from err
    t0 = time.perf_counter()
    numerics = SolidNumerics() if mesh_size is None else SolidNumerics(mesh=MeshOptions(mesh_size))
    solid = solve_solid(inputs.domain, inputs.solid, numerics)
    ev = VelocityEvaluator(solid)
    hw, q2d = inputs.half_width_m, inputs.solid.outlet_flux_m2_s
    x_grid = np.round(np.arange(0.0, hw, PROFILE_SPACING_M), 9)  # exact decimal grid values
    profiles, fluxes = {}, {}
    for name, z in inputs.levels:
        prof = descent_profile(ev, name, z, x_grid)
        profiles[name] = {"z_m": z, "x_m": prof.x_m.tolist(), "v_m_s": _nan_none(prof.v_m_s)}
        fluxes[name] = level_flux(ev, z, -hw, hw)
    continuity = max(abs(f / q2d - 1.0) for f in fluxes.values()) if fluxes else 0.0
    rtd = residence_times(solid, inputs.fill_height_m, -hw, hw)
    descent = q2d / (2.0 * hw)
    summary = {
        "case": case.name,
        "case_hash": case.hash,
        "profiles": profiles,
        "discharge_m3_s": inputs.discharge_m3_s,
        "discharge_source": inputs.discharge_source,
        "level_flux_m3_s": {k: v * inputs.depth_m for k, v in fluxes.items()},
        "continuity_error": continuity,
        "rtd_mean_s": rtd.mean_s,
        "rtd_cv": rtd.cv,
        "rtd_arrived_fraction": rtd.arrived_fraction,
        "stagnant_fraction": stagnant_fraction(solid, STAGNANT_FRACTION_OF_DESCENT * descent),
        "iterations": solid.iterations,
        "dofs": int(solid.dofs),
        "solid_wall_s": solid.wall_s,
    }
    gas = None
    if case.operating.gas_flow_m3_s > 0.0:
        if inputs.bed is None:
            raise click.UsageError(f"material {case.material.name!r} has no porosity: no gas solve")
        gas = solve_gas(
            inputs.domain, inputs.bed, inputs.gas, inputs.gas_inflow_m2_s,
            GasNumerics(mesh=numerics.mesh),
        )  # fmt: skip
        # Taps on the axis at the evaluation levels; the bed surface is the 0 Pa reference.
        summary["dp_Pa"] = gas.taps({name: (0.0, z) for name, z in inputs.levels})
        summary["gas_dofs"] = int(gas.dofs)
        summary["gas_iterations"] = gas.iterations
    summary["wall_s"] = time.perf_counter() - t0

    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "summary.json").write_text(
        json.dumps(summary, indent=2, allow_nan=False) + "\n", encoding="utf-8"
    )
    _write_h5(folder / "result.h5", case, solid, gas, profiles)
    export_vtu(solid, folder / "solid.vtu")
    click.echo(
        f"{case.name}: {solid.dofs} dofs, {solid.iterations} iterations, "
        f"{summary['wall_s']:.1f} s, continuity {continuity:.2%}, wrote {folder}"
    )


def _nan_none(values: np.ndarray) -> list[float | None]:
    """JSON has no NaN: points inside internals become null."""
    return [None if np.isnan(v) else float(v) for v in values]


def _write_h5(path: Path, case: Case, solid, gas, profiles) -> None:
    import h5py

    nodal = solid.system.ub.nodal_dofs
    with h5py.File(path, "w") as h5:
        h5.attrs["case_toml"] = case.to_toml()
        h5.attrs["case_hash"] = case.hash
        h5.attrs["solid_numerics"] = repr(solid.numerics)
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
