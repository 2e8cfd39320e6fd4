"""``shaftrom compare``: FEM against DEM on the same case, and the FEM calibrated to the DEM.

Runs the DEM demonstrator (:mod:`rom.engines.dem_shaft`, on a documented reduction) and the FEM
(:mod:`rom.engines.fem_run`) on one case, writes the per-level profile differences (centre and
near-wall bands), discharge and residence time; with ``--calibrate`` fits the FEM rheology to
the DEM profiles and, with ``--holdout-opening-mm``, reports the profile error before and after
the calibration on a second slide opening that the fit never saw.
"""

from __future__ import annotations

from pathlib import Path

import click

from rom.cli.dem import dem_reduction_options, sim_seconds_bar
from rom.validation.compare import (
    CALIBRATION_PARAMETERS,
    run_comparison,
    write_summary_json,
)


@click.command("compare")
@click.option(
    "--case",
    "case_path",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="Case TOML (default: the demonstrator with the DEM's default reduced "
    "opening, i.e. the slide gates fully open).",
)
@click.option(
    "--opening-mm",
    type=click.FloatRange(min=0.0, min_open=True),
    help="Slide opening [mm] (default: the case's, or the hopper gap for the default case).",
)
@dem_reduction_options
@click.option(
    "--mesh-size",
    type=click.FloatRange(min=0.005, max=0.5),
    default=None,
    help="FEM element size [m] (default: the solver's).",
)
@click.option("--calibrate", is_flag=True, help="Fit the FEM rheology to the DEM profiles.")
@click.option(
    "--parameters",
    "cal_params",
    default="papanastasiou,wall_friction",
    show_default=True,
    help=f"Comma-separated calibration parameters, of {sorted(CALIBRATION_PARAMETERS)}.",
)
@click.option(
    "--max-solves",
    type=click.IntRange(min=2),
    default=30,
    show_default=True,
    help="FEM solves allowed to the calibration.",
)
@click.option(
    "--holdout-opening-mm",
    type=click.FloatRange(min=0.0, min_open=True),
    help="Second slide opening [mm], not used by the calibration, to report the error "
    "before and after on (needs --calibrate).",
)
@click.option("--threads", type=click.IntRange(min=1), default=1, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--no-progress", is_flag=True, help="No progress bars.")
@click.option(
    "--out",
    "out_dir",
    required=True,
    type=click.Path(file_okay=False, path_type=Path),
    help="Output folder.",
)
@click.option(
    "--json",
    "json_path",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Also write the summary to this file.",
)
def compare_cmd(
    case_path,
    opening_mm,
    coarse,
    depth_d,
    front_back,
    sim_time,
    mesh_size,
    calibrate,
    cal_params,
    max_solves,
    holdout_opening_mm,
    threads,
    seed,
    no_progress,
    out_dir,
    json_path,
) -> None:
    """Run FEM and DEM on one case; profile differences per level, discharge, residence time."""
    import dataclasses

    from rom.case import Case
    from rom.case.defaults import demonstrator_case
    from rom.engines.dem_shaft import ShaftReduction, default_reduced_case
    from rom.validation.compare import require_shaft

    params = tuple(p.strip() for p in cal_params.split(",") if p.strip())
    bad = [p for p in params if p not in CALIBRATION_PARAMETERS]
    if bad or not params:
        raise click.BadParameter(
            f"{bad or cal_params!r}: allowed {sorted(CALIBRATION_PARAMETERS)}",
            param_hint="--parameters",
        )
    if holdout_opening_mm is not None and not calibrate:
        raise click.UsageError("--holdout-opening-mm needs --calibrate")
    case = Case.load(case_path) if case_path else default_reduced_case(demonstrator_case())
    require_shaft(case)
    if opening_mm is not None:
        case = case.with_(
            operating=dataclasses.replace(case.operating, slide_opening_m=1e-3 * opening_mm)
        )
    reduction = ShaftReduction(depth_d=depth_d, front_back=front_back, coarse=coarse)

    def dem_progress(label: str):
        prog, bar = sim_seconds_bar(label, not no_progress)
        return prog, (bar.close if bar is not None else lambda: None)

    cmp, summary = run_comparison(
        case,
        reduction,
        out_dir,
        sim_time_s=sim_time,
        seed=seed,
        threads=threads,
        mesh_size_m=mesh_size,
        calibrate=params if calibrate else (),
        max_solves=max_solves,
        holdout_opening_m=None if holdout_opening_mm is None else 1e-3 * holdout_opening_mm,
        dem_progress=dem_progress,
        calibration_progress=None
        if no_progress
        else lambda n, e: click.echo(f"  solve {n}: rel. L2 {e:.4f}"),
        log=click.echo,
    )
    if calibrate and summary["calibration"]["not_identifiable"]:
        click.echo(
            f"warning: {', '.join(summary['calibration']['not_identifiable'])} barely change "
            "the FEM profiles: not identifiable from them",
            err=True,
        )
    click.echo(
        f"FEM vs DEM: profile rel. L2 {cmp.rel_l2:.3f}; discharge DEM "
        f"{cmp.discharge_reference_m3_s * 1e3:.3f} vs FEM "
        f"{cmp.discharge_model_m3_s * 1e3:.3f} dm3/s"
    )
    for b in cmp.bands:
        if b.band != "all":
            click.echo(
                f"  {b.level:8s} {b.band:9s} rms {1e3 * b.rms_m_s:6.2f} mm/s  "
                f"max {1e3 * b.max_abs_m_s:6.2f} mm/s  rel {b.rel_rms:.3f}"
            )
    if calibrate:
        c = summary["calibration"]
        click.echo(f"calibration: rel. L2 {c['error_before']:.4f} -> {c['error_after']:.4f}")
        if "holdout" in c:
            h = c["holdout"]
            click.echo(
                f"held-out opening {1e3 * h['slide_opening_m']:.0f} mm: rel. L2 "
                f"{h['error_before']:.4f} -> {h['error_after']:.4f}"
            )
    click.echo(f"wrote {out_dir / 'compare.csv'}, compare.json, compare.png")
    if json_path:
        write_summary_json(json_path, summary)
