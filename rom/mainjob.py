"""The main job: everything that exists of the pipeline, end to end, on embedded defaults.

Stages now: (1) the default case, validated and hashed; (2) the measured tables read and
checked; (3) closed-form models against every measured row; (4) figures and a JSON report with
provenance in ``runs/<timestamp>/``. Later stages (FEM dataset, surrogate, optimisation, loop)
are chained here as they land.
"""

from __future__ import annotations

import datetime as _dt
import json
from collections.abc import Callable
from pathlib import Path

from rom.baselines import BaselineReport, compare_closed_form
from rom.case import Case
from rom.measured import MeasuredData, MeasuredDataError, load_measured
from rom.provenance import REPO_ROOT, file_sha256, provenance
from rom.report import baseline_table, case_summary, findings_table

DEFAULT_MEASURED = REPO_ROOT / "datasets" / "measured"


def _run_dir(out: str | Path) -> Path:
    stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    path = Path(out) / stamp
    n = 1
    while path.exists():
        path = Path(out) / f"{stamp}-{n}"
        n += 1
    path.mkdir(parents=True)
    return path


def plot_baselines(data: MeasuredData, report: BaselineReport, path: Path) -> Path:
    """Pressure drop and discharge, measured against the closed forms, saved as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from rom.baselines import bed_porosity
    from rom.correlations import (
        beverloo_circular,
        eisfeld_schnitzlein_pressure_gradient,
        ergun_pressure_gradient,
    )

    fig, (ax1, ax2, ax3) = plt.subplots(1, 3, figsize=(16, 5))
    colours = dict(zip(sorted(data.materials), plt.cm.tab10.colors, strict=False))
    # (a) pressure drop vs superficial velocity
    for name in sorted({p.material for p in data.pressure_drop}):
        pts = [p for p in data.pressure_drop if p.material == name]
        mat = data.materials.get(name)
        if mat is None:
            continue
        c = colours[name]
        u = np.array([p.superficial_velocity_m_s for p in pts])
        dp = np.array([p.dp_per_m_Pa_m for p in pts])
        err = np.array([p.dp_std_Pa_m or 0.0 for p in pts])
        ax1.errorbar(u, dp, yerr=err, fmt="o", color=c, label=f"{name} measured", capsize=3)
        eps, note = bed_porosity(mat, pts[0].container_diameter_m, data)
        ug = np.linspace(0.05, 1.2 * u.max(), 60)
        rho, mu = pts[0].gas_density_kg_m3, pts[0].gas_viscosity_Pa_s
        d = mat.effective_diameter_m
        ax1.plot(ug, ergun_pressure_gradient(ug, d, eps, rho, mu), "-", color=c,
                 label=f"{name} Ergun (eps {eps:.3f}{'*' if note else ''})")  # fmt: skip
        ax1.plot(
            ug,
            eisfeld_schnitzlein_pressure_gradient(ug, d, eps, rho, mu, pts[0].container_diameter_m),
            "--", color=c, label=f"{name} Eisfeld-Schnitzlein",
        )  # fmt: skip
    ax1.set_xlabel("superficial air velocity u0 [m/s]")
    ax1.set_ylabel("pressure drop [Pa/m]")
    ax1.set_title("Tube rig pressure drop (* porosity estimated)")
    ax1.legend(fontsize=7)
    ax1.grid(alpha=0.3)
    # (b) discharge vs orifice diameter
    for name in sorted({q.material for q in data.discharge}):
        mat = data.materials.get(name)
        if mat is None:
            continue
        c = colours[name]
        pts = [q for q in data.discharge if q.material == name and q.volume_flow_m3_s]
        for gas, marker in ((False, "o"), (True, "^")):
            sel = [q for q in pts if (q.gas_flow_m3_s > 0.0) == gas]
            if sel:
                ax2.plot(
                    [q.orifice_diameter_m * 1e3 for q in sel],
                    [q.volume_flow_m3_s * 1e3 for q in sel],  # type: ignore[operator]
                    marker, color=c, ls="none",
                    label=f"{name} measured" + (" (air up)" if gas else ""),
                )  # fmt: skip
        lo = 1.6 * mat.d50_m
        d0 = np.linspace(max(lo, 0.05), 0.13, 50)
        ax2.plot(d0 * 1e3, beverloo_circular(d0, mat.d50_m, 1.0) * 1e3, "-", color=c,
                 label=f"{name} Beverloo C=0.58 k=1.5")  # fmt: skip
    ax2.set_xlabel("orifice diameter [mm]")
    ax2.set_ylabel("bulk volume flow [dm3/s]")
    ax2.set_title("Tube rig discharge")
    ax2.legend(fontsize=7)
    ax2.grid(alpha=0.3)
    # (c) predicted / measured per row and model
    markers = {"ergun": "o", "eisfeld_schnitzlein": "s", "di_felice": "D", "beverloo": "^"}
    shown = [c for c in report.comparisons if c.quantity != "mass_flow"]
    ids = list(dict.fromkeys(c.case_id for c in shown))
    for model, marker in markers.items():
        sel = [c for c in shown if c.model == model]
        if sel:
            ax3.plot(
                [ids.index(c.case_id) for c in sel], [1.0 + c.rel_error for c in sel], marker,
                ls="none", label=model, alpha=0.85,
            )  # fmt: skip
    ax3.axhline(1.0, color="k", lw=0.8)
    for f in (0.8, 1.2):
        ax3.axhline(f, color="k", ls=":", lw=0.6)
    ax3.set_xticks(range(len(ids)), ids, rotation=60, fontsize=7)
    ax3.set_ylabel("closed form / measured")
    ax3.set_title("Closed form / measured per row (dotted: +-20 %)")
    ax3.legend(fontsize=7)
    ax3.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def run_main_job(
    out: str | Path = "runs",
    measured_dir: str | Path | None = None,
    case_file: str | Path | None = None,
    echo: Callable[[str], None] = print,
) -> Path:
    """Run the main job and return the run folder."""
    from rom.defaults import demonstrator_case

    folder = Path(measured_dir) if measured_dir is not None else DEFAULT_MEASURED
    if not folder.is_dir():
        raise MeasuredDataError(
            f"measured-data folder {folder} not found; pass --measured DIR (exchange format)"
        )
    stages = 4
    echo(f"[1/{stages}] case")
    case = demonstrator_case() if case_file is None else Case.load(case_file)
    run = _run_dir(out)
    case.save(run / "case.toml")
    echo(case_summary(case))
    echo(f"\n[2/{stages}] measured data: {folder}")
    data = load_measured(folder)
    echo(findings_table(data))
    echo(f"\n[3/{stages}] closed-form models vs measured")
    report = compare_closed_form(data)
    echo(baseline_table(report))
    echo(f"\n[4/{stages}] report")
    fig = plot_baselines(data, report, run / "closed_form_vs_measured.png")
    files = {name: file_sha256(folder / name) for name, _ in data.files}
    payload = {
        "case": {"name": case.name, "hash": case.hash},
        "measured": {
            "folder": str(folder),
            "files": dict(data.files),
            "findings": [f.__dict__ for f in data.findings],
        },
        "closed_form": report.to_json(),
        "provenance": provenance(
            case_hash=case.hash, measured_folder=str(folder), file_sha256=files
        ),
        "stages_not_yet_in_the_pipeline": [
            "FEM dataset", "surrogate training", "optimisation", "measured-data loop",
        ],
    }  # fmt: skip
    (run / "results.json").write_text(json.dumps(payload, indent=2) + "\n", encoding="utf-8")
    echo(f"wrote {run / 'results.json'}, {fig}, {run / 'case.toml'}")
    return run
