"""The main job: from the default case to an optimised, FEM-verified operating point, with a report.

Stages (each is also a CLI command for users who run it at scale):

1. the default case (BFI demonstrator, DR pellets), validated and hashed;
2. the measured tables read and checked, closed-form models against every row;
3. a FEM dataset from the default sweep (``datasets/specs/default_fem.toml``; Dask, HDF5);
4. surrogate training, and its held-out accuracy on fresh FEM points;
5. optuna optimisation of the slide opening and gas flow for uniform descent under a
   pressure-drop limit, plus the uniformity-throughput Pareto front, each optimum verified by
   the FEM;
6. the measured-data loop on the shared tables;
7. the report in ``runs/<timestamp>/``: ``report.html`` (figures embedded) and
   ``results.json`` with the provenance of every number.
"""

from __future__ import annotations

import datetime as _dt
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rom.case import Case
from rom.measured.baselines import BaselineReport, compare_closed_form
from rom.measured.reader import load_measured
from rom.measured.schema import MeasuredData, MeasuredDataError
from rom.provenance import REPO_ROOT, file_sha256, provenance, write_json
from rom.reporting.tables import baseline_table, case_summary, findings_table

DEFAULT_MEASURED = REPO_ROOT / "datasets" / "measured"
DEFAULT_SPEC = REPO_ROOT / "datasets" / "specs" / "default_fem.toml"
#: Outputs the main job's surrogate learns (the ones the objectives and the report use).
MAIN_OUTPUTS = ("profiles_m_s", "discharge_m3_s", "dp_total_Pa", "rtd_mean_s", "rtd_cv")
STAGES = 7


@dataclass(frozen=True)
class MainJobSettings:
    """Sizes of the main job (defaults: the README's command; tests pass smaller ones)."""

    spec: Path = DEFAULT_SPEC
    workers: int = 2
    check_n: int = 8
    trials: int = 120
    level: str = "level_1"
    max_epochs: int = 300
    rounds: int = 2


def _run_dir(out: str | Path) -> Path:
    stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    path = Path(out) / stamp
    n = 1
    while path.exists():
        path = Path(out) / f"{stamp}-{n}"
        n += 1
    path.mkdir(parents=True)
    return path


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_baselines(data: MeasuredData, report: BaselineReport, path: Path) -> Path:
    """Pressure drop and discharge, measured against the closed forms, saved as PNG."""
    plt = _plt()
    from rom.measured.baselines import bed_porosity
    from rom.physics.correlations import (
        beverloo_circular,
        eisfeld_schnitzlein_pressure_gradient,
        ergun_pressure_gradient,
    )

    fig, (ax1, ax2, ax3) = plt.subplots(1, 3, figsize=(16, 5))
    colours = dict(zip(sorted(data.materials), plt.cm.tab10.colors, strict=False))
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
        ax1.plot(
            ug,
            ergun_pressure_gradient(ug, d, eps, rho, mu),
            "-",
            color=c,
            label=f"{name} Ergun (eps {eps:.3f}{'*' if note else ''})",
        )
        ax1.plot(
            ug,
            eisfeld_schnitzlein_pressure_gradient(ug, d, eps, rho, mu, pts[0].container_diameter_m),
            "--",
            color=c,
            label=f"{name} Eisfeld-Schnitzlein",
        )
    ax1.set_xlabel("superficial air velocity u0 [m/s]")
    ax1.set_ylabel("pressure drop [Pa/m]")
    ax1.set_title("Tube rig pressure drop (* porosity estimated)")
    ax1.legend(fontsize=7)
    ax1.grid(alpha=0.3)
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
                    [q.volume_flow_m3_s * 1e3 for q in sel],
                    marker,
                    color=c,
                    ls="none",
                    label=f"{name} measured" + (" (air up)" if gas else ""),
                )
        d0 = np.linspace(max(1.6 * mat.d50_m, 0.05), 0.13, 50)
        ax2.plot(
            d0 * 1e3,
            beverloo_circular(d0, mat.d50_m, 1.0) * 1e3,
            "-",
            color=c,
            label=f"{name} Beverloo C=0.58 k=1.5",
        )
    ax2.set_xlabel("orifice diameter [mm]")
    ax2.set_ylabel("bulk volume flow [dm3/s]")
    ax2.set_title("Tube rig discharge")
    ax2.legend(fontsize=7)
    ax2.grid(alpha=0.3)
    markers = {"ergun": "o", "eisfeld_schnitzlein": "s", "di_felice": "D", "beverloo": "^"}
    shown = [c for c in report.comparisons if c.quantity != "mass_flow"]
    ids = list(dict.fromkeys(c.case_id for c in shown))
    for model, marker in markers.items():
        sel = [c for c in shown if c.model == model]
        if sel:
            ax3.plot(
                [ids.index(c.case_id) for c in sel],
                [1.0 + c.rel_error for c in sel],
                marker,
                ls="none",
                label=model,
                alpha=0.85,
            )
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


def plot_profiles(
    runs: dict[str, object], surrogate_at_opt: dict[str, np.ndarray] | None, path: Path
) -> Path:
    """FEM descent profiles per level for the named runs (and the surrogate at the optimum)."""
    plt = _plt()
    first = next(iter(runs.values()))
    levels = first.levels
    fig, axes = plt.subplots(1, len(levels), figsize=(4.2 * len(levels), 4.0), squeeze=False)
    for k, (name, z) in enumerate(levels):
        ax = axes[0][k]
        for label, run in runs.items():
            ax.plot(run.x_m, run.profiles_m_s[k] * 1e3, "-", label=f"FEM {label}")
        if surrogate_at_opt is not None:
            m = surrogate_at_opt["mean"][k] * 1e3
            ax.plot(first.x_m, m, "k--", lw=1, label="surrogate at optimum")
            ax.fill_between(
                first.x_m,
                surrogate_at_opt["lower"][k] * 1e3,
                surrogate_at_opt["upper"][k] * 1e3,
                color="0.7",
                alpha=0.5,
                label="90 % interval",
            )
        ax.set_title(f"{name} (z = {z:.3f} m)", fontsize=9)
        ax.set_xlabel("distance from the axis x [m]")
        ax.set_ylabel("descent velocity [mm/s]")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_rtd(runs: dict[str, object], path: Path) -> Path:
    """Flux-weighted residence-time distributions (cumulative) of the FEM runs."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for label, run in runs.items():
        t = np.asarray(run.rtd_times_s)
        w = np.asarray(run.rtd_weights)
        ok = np.isfinite(t)
        order = np.argsort(t[ok])
        ax.step(
            t[ok][order] / 60.0,
            np.cumsum(w[ok][order]),
            where="post",
            label=f"{label}: mean {run.rtd_mean_s / 60:.1f} min, CV {run.rtd_cv:.2f}",
        )
    ax.set_xlabel("residence time [min]")
    ax.set_ylabel("cumulative flux fraction")
    ax.set_title("Residence-time distribution (FEM, traced from the bed surface)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def run_main_job(
    out: str | Path = "runs",
    measured_dir: str | Path | None = None,
    case_file: str | Path | None = None,
    echo: Callable[[str], None] = print,
    settings: MainJobSettings | None = None,
) -> Path:
    """Run the main job and return the run folder."""
    from rom.case.defaults import demonstrator_case
    from rom.engines.fem_run import run_fem
    from rom.loop import LoopSettings, run_measured
    from rom.loop.report import loop_json, write_report
    from rom.optimise.study import Goal, optimise
    from rom.reporting.html import render
    from rom.surrogate.check import run_check
    from rom.surrogate.ensemble import Surrogate, TrainConfig, train
    from rom.sweeps.runner import generate
    from rom.sweeps.spec import load_spec, parse_spec
    from rom.sweeps.store import OK

    cfg = settings or MainJobSettings()
    t_start = time.perf_counter()
    timings: dict[str, float] = {}
    folder = Path(measured_dir) if measured_dir is not None else DEFAULT_MEASURED
    if not folder.is_dir():
        raise MeasuredDataError(
            f"measured-data folder {folder} not found; pass --measured DIR (exchange format)"
        )

    def stage(k: int, text: str) -> float:
        echo(f"\n[{k}/{STAGES}] {text}  ({time.perf_counter() - t_start:.0f} s elapsed)")
        return time.perf_counter()

    t = stage(1, "case")
    case = demonstrator_case() if case_file is None else _load_case(case_file)
    run = _run_dir(out)
    case.save(run / "case.toml")
    echo(case_summary(case))
    timings["case"] = time.perf_counter() - t

    t = stage(2, f"measured data: {folder}")
    data = load_measured(folder)
    echo(findings_table(data))
    baselines = compare_closed_form(data)
    echo(baseline_table(baselines))
    fig_closed = plot_baselines(data, baselines, run / "closed_form_vs_measured.png")
    timings["measured"] = time.perf_counter() - t

    t = stage(3, f"FEM dataset from {cfg.spec.name} ({cfg.workers} Dask workers)")
    spec = load_spec(cfg.spec)
    if case_file is not None:
        spec = parse_spec(spec.source_text, origin=str(cfg.spec), case_override=case)
    ds_path = run / "dataset.h5"
    ds = generate(spec, ds_path, workers=cfg.workers, log=echo)
    n_ok = int((ds.status == OK).sum())
    timings["dataset"] = time.perf_counter() - t

    t = stage(4, "surrogate training and held-out check against the FEM")
    outputs = tuple(o for o in MAIN_OUTPUTS if o in ds.outputs)
    model = train(
        ds,
        outputs=outputs,
        dataset_hash=file_sha256(ds_path),
        progress=echo,
        config=TrainConfig(max_epochs=cfg.max_epochs),
    )
    model_dir = model.save(run / "model")
    chk = run_check(model_dir, cfg.check_n, run / "check", workers=cfg.workers, log=echo)
    pc = chk.per_output["profiles_m_s"]
    echo(
        f"held-out ({chk.n_ok} fresh FEM points): profiles median rel. L2 "
        f"{pc['median_rel_l2']:.2%}, p95 {pc['p95_rel_l2']:.2%}, 90 % coverage "
        f"{pc['coverage']:.0%}, speed-up {chk.speedup:.3g}x"
    )
    timings["surrogate"] = time.perf_counter() - t

    t = stage(5, "optimisation (optuna) verified by the FEM")
    dp_ok = ds.outputs["dp_total_Pa"][ds.status == OK]
    dp_max = float(np.median(dp_ok))  # a limit inside the sweep's range: the constraint binds
    op = case.operating
    rh = case.material.rheology
    base_fixed = {
        "discharge_rate_m3_s": op.discharge_rate_m3_s,
        "internal_friction_angle_rad": rh.internal_friction_angle_rad,
        "wall_slip_length_m": rh.wall_slip_length_m,
    }
    lo = dict(zip(model.space.numeric, model.space.low, strict=True))
    hi = dict(zip(model.space.numeric, model.space.high, strict=True))
    fixed, clamped = _into_training_box(base_fixed, lo, hi)
    for note in clamped:
        echo(f"note: {note}")
    goal = Goal(
        objectives=("uniformity",),
        level=cfg.level,
        dp_max_Pa=dp_max,
        vary=("slide_opening_m", "gas_flow_m3_s"),
        fixed=fixed,
    )
    opt = optimise(
        model_dir,
        goal,
        run / "optimise",
        trials=cfg.trials,
        rounds=cfg.rounds,
        dataset=ds_path,
        log=echo,
    )
    goal2 = Goal(
        objectives=("uniformity", "throughput"),
        level=cfg.level,
        vary=("slide_opening_m", "discharge_rate_m3_s"),
        fixed=tuple(kv for kv in fixed if kv[0] != "discharge_rate_m3_s")
        + (("gas_flow_m3_s", float(np.median(ds.inputs["gas_flow_m3_s"]))),),
    )
    pareto = optimise(model_dir, goal2, run / "pareto", trials=cfg.trials, rounds=1, log=echo)
    best = opt.optima[0]
    final_model = Surrogate.load(opt.model_dir)
    point = {**dict(fixed), **best.params}
    gas_mid = float(np.median(ds.inputs["gas_flow_m3_s"]))
    opening_fixed, opening_note = _into_training_box(
        {"slide_opening_m": op.slide_opening_m}, lo, hi
    )
    opening_default = opening_fixed[0][1]
    clamped += opening_note
    for note in opening_note:
        echo(f"note: {note} (default operating point of the comparison)")
    case_opt = spec.case_for(point)
    case_default = spec.case_for(
        {**dict(fixed), "slide_opening_m": opening_default, "gas_flow_m3_s": gas_mid}
    )
    fem_opt = run_fem(case_opt, mesh_size_m=dict(spec.numerics).get("mesh_size_m"))
    fem_def = run_fem(case_default, mesh_size_m=dict(spec.numerics).get("mesh_size_m"))
    pred = final_model.predict(
        {n: np.array([point[n]]) for n in final_model.space.numeric}, warn=False
    )
    at_opt = {k: getattr(pred, k)["profiles_m_s"][0] for k in ("mean", "lower", "upper")}
    fig_prof = plot_profiles(
        {"default operating point": fem_def, "optimum": fem_opt}, at_opt, run / "profiles.png"
    )
    fig_rtd = plot_rtd({"default": fem_def, "optimum": fem_opt}, run / "rtd.png")
    timings["optimisation"] = time.perf_counter() - t

    t = stage(6, "measured-data loop on the shared tables")
    loop_results = run_measured(data, None, LoopSettings(seed=0))
    write_report(data, loop_results, run / "loop")
    loop_doc = loop_json(data, loop_results)
    for q, r in loop_doc["quantities"].items():
        added = ", ".join(e["name"] for e in r["effects_added"]) or "none"
        echo(
            f"{q}: {r['error_metric']} held-out {r['cv_error_before']:.3g} -> "
            f"{r['cv_error_after']:.3g}; effects added: {added}"
        )
    timings["loop"] = time.perf_counter() - t

    t = stage(7, "report")
    files = {name: file_sha256(folder / name) for name, _ in data.files}
    results = {
        "case": {"name": case.name, "hash": case.hash},
        "measured": {
            "folder": str(folder),
            "files": dict(data.files),
            "findings": [f.__dict__ for f in data.findings],
        },
        "closed_form": baselines.to_json(),
        "dataset": {
            "file": str(ds_path),
            "spec": spec.name,
            "spec_hash": spec.hash,
            "samples": ds.n_samples,
            "ok": n_ok,
            "sha256": file_sha256(ds_path),
        },
        "surrogate": {
            "dir": str(model_dir),
            "scores": model.meta["scores"],
            "held_out_check": chk.to_json(),
        },
        "optimisation": opt.to_json(),
        "pareto": pareto.to_json(),
        "held_in_training_box": clamped,
        "fem_at_optimum": {
            "rtd_mean_s": fem_opt.rtd_mean_s,
            "rtd_cv": fem_opt.rtd_cv,
            "continuity_error": fem_opt.continuity_error,
            "tap_pressure_Pa": fem_opt.tap_pressure_Pa,
        },
        "loop": loop_doc,
        "timings_s": timings,
        "provenance": provenance(
            case_hash=case.hash,
            measured_folder=str(folder),
            file_sha256=files,
            spec=str(cfg.spec),
            settings=cfg.__dict__,
        ),
    }
    write_json(run / "results.json", results, default=str)
    sections = _sections(
        case,
        data,
        baselines,
        ds,
        chk,
        model,
        opt,
        pareto,
        best,
        goal,
        loop_doc,
        run,
        fig_closed,
        fig_prof,
        fig_rtd,
        timings,
    )
    (run / "report.html").write_text(
        render(f"shaftrom main job: {case.name}", sections), encoding="utf-8"
    )
    echo(
        f"wrote {run / 'report.html'} and {run / 'results.json'} "
        f"({time.perf_counter() - t_start:.0f} s in all)"
    )
    return run


def _load_case(path: str | Path) -> Case:
    """A case file; text that is not UTF-8 is a CaseFormatError naming the file."""
    from rom.case.codec import CaseFormatError

    try:
        return Case.load(path)
    except UnicodeDecodeError as exc:
        raise CaseFormatError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from exc


def _into_training_box(
    values: dict[str, float | None], lo: dict[str, float], hi: dict[str, float]
) -> tuple[tuple[tuple[str, float], ...], list[str]]:
    """Case values held fixed in the optimisation, moved into the surrogate's training box.

    A value outside the box is moved to the nearest bound; each move is returned as a sentence
    (printed and stored in results.json), never made silently. Values of inputs the model does
    not have, and unset values, are left out.
    """
    fixed, notes = [], []
    for k, v in values.items():
        if k not in lo or v is None:
            continue
        held = float(min(max(v, lo[k]), hi[k]))
        if held != v:
            notes.append(
                f"the case's {k} = {v:.6g} lies outside the surrogate's training box "
                f"[{lo[k]:.6g}, {hi[k]:.6g}]; held at {held:.6g}"
            )
        fixed.append((k, held))
    return tuple(fixed), notes


def _sections(
    case,
    data,
    baselines,
    ds,
    chk,
    model,
    opt,
    pareto,
    best,
    goal,
    loop_doc,
    run,
    fig_closed,
    fig_prof,
    fig_rtd,
    timings,
):
    from rom.reporting.html import Section

    s = []
    s.append(
        Section(
            "Case",
            [
                f"{case.name}, hash {case.hash[:16]}; geometry dimensions not "
                "given by the reports are documented assumptions (docs/models.md)."
            ],
            tables=[(("line",), [(ln,) for ln in case_summary(case).splitlines() if ln])],
        )
    )
    warn = [(f.file, f.where, f.message) for f in data.findings if f.severity == "warning"]
    s.append(
        Section(
            "Measured data and closed-form models",
            [f"{len(data.findings)} findings ({len(warn)} warnings) in {data.folder}."],
            tables=[
                (("file", "where", "warning"), warn),
                (
                    ("quantity:model", "mean |rel. error|"),
                    [(k, f"{v:.1%}") for k, v in baselines.mean_abs_rel_error().items()],
                ),
            ],
            figures=[fig_closed],
        )
    )
    n_ok = int((ds.status == 1).sum())
    s.append(
        Section(
            "FEM dataset",
            [
                f"{ds.attrs.get('spec_name')}: {ds.n_samples} samples, {n_ok} ok, solver "
                f"{ds.attrs.get('solver')}, numerics {ds.attrs.get('numerics_json')}."
            ],
            tables=[
                (
                    ("input", "min", "max"),
                    [
                        (n, float(np.min(ds.inputs[n])), float(np.max(ds.inputs[n])))
                        for n in ds.input_order
                        if ds.inputs[n].dtype != object
                    ],
                )
            ],
        )
    )
    rows = [
        (k, v["median_rel_l2"], v["p95_rel_l2"], v["coverage"]) for k, v in chk.per_output.items()
    ]
    s.append(
        Section(
            "Surrogate: held-out accuracy on fresh FEM points",
            [
                f"{chk.n_ok} fresh Latin-hypercube points inside the training box, solved by "
                f"the FEM; speed-up per evaluation {chk.speedup:.3g}x.",
                "Designs chosen by cross-validation: "
                + ", ".join(f"{k}: {v['design']}" for k, v in model.meta["scores"].items()),
            ],
            tables=[(("output", "median rel. L2", "p95 rel. L2", "90 % coverage"), rows)],
            figures=[run / "check" / "parity.png"],
        )
    )
    orow = []
    for label, res in (
        ("uniformity under dp limit", opt),
        ("Pareto uniformity/throughput", pareto),
    ):
        for o in res.optima:
            orow.append(
                (
                    label,
                    ", ".join(f"{k}={v:.4g}" for k, v in o.params.items()),
                    ", ".join(f"{v:.4g}" for v in o.surrogate),
                    ", ".join(f"{v:.4g}" for v in (o.solver or [])),
                    "unverified" if o.solver_error else ("yes" if o.agrees else "no"),
                )
            )
    s.append(
        Section(
            "Optimisation, verified by the FEM",
            [
                f"Uniformity = coefficient of variation of the descent profile at "
                f"{goal.level}; pressure-drop limit {goal.dp_max_Pa:.4g} Pa (median of the "
                f"sweep); fixed: {dict(goal.fixed)}. The FEM solid model does not couple the "
                "gas to the descent, so the gas flow acts through the pressure drop only.",
                f"Verified and agreeing: {opt.converged} after {len(opt.rounds)} round(s).",
            ],
            tables=[(("study", "optimum", "surrogate", "FEM", "inside interval"), orow)],
            figures=sorted((run / "optimise").glob("optimisation_round*.png"))
            + sorted((run / "pareto").glob("optimisation_round*.png"))
            + [fig_prof, fig_rtd],
        )
    )
    lrow = []
    for q, r in loop_doc["quantities"].items():
        lrow.append(
            (
                q,
                r["error_metric"],
                r["error_before"],
                r["error_after"],
                r["cv_error_before"],
                r["cv_error_after"],
                ", ".join(e["name"] for e in r["effects_added"]) or "none",
            )
        )
    s.append(
        Section(
            "Measured-data loop",
            [
                "Baseline calibrated on the measured tables, residual traced to candidate "
                "effects, an effect kept only if the held-out error falls beyond noise."
            ],
            tables=[
                (
                    (
                        "quantity",
                        "metric",
                        "before",
                        "after",
                        "held-out before",
                        "held-out after",
                        "effects added",
                    ),
                    lrow,
                )
            ],
            figures=sorted((run / "loop").glob("*_residuals.png")),
        )
    )
    s.append(
        Section(
            "Timings and provenance",
            [f"git {_git()}"],
            tables=[(("stage", "seconds"), [(k, v) for k, v in timings.items()])],
        )
    )
    return s


def _git() -> str:
    from rom.provenance import git_commit

    return git_commit()
