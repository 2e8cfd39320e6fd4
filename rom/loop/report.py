"""Reports of the measured-data loop: JSON, markdown and residual plots.

Units are converted here, at the edge: errors in per cent in the markdown, SI in the JSON.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from rom.loop.engine import Dependence, error_metric, relative_residual
from rom.loop.select import LoopResult
from rom.measured.schema import MeasuredData
from rom.provenance import write_json


def _num(x: float) -> float | None:
    """JSON-safe number (None for NaN and infinities)."""
    x = float(x)
    return x if math.isfinite(x) else None


def _pars(p: Mapping[str, tuple[float, float]]) -> dict[str, dict[str, float | None]]:
    return {k: {"value": _num(v), "std": _num(s)} for k, (v, s) in p.items()}


def _structure(deps: Sequence[Dependence]) -> list[dict[str, object]]:
    return [
        {
            "descriptor": d.descriptor,
            "pearson": _num(d.pearson),
            "spearman": _num(d.spearman),
            "partial": _num(d.partial),
            "bins": [
                {"x": _num(x), "mean_rel_residual": _num(r), "count": c} for x, r, c in d.bins
            ],
        }
        for d in deps
    ]


def quantity_json(r: LoopResult) -> dict[str, object]:
    """The loop result of one quantity as a JSON-ready dict (SI, NaN as null)."""
    base = r.baseline_fit
    base_pars = {
        n: (float(v), float(s)) for n, v, s in zip(base.names, base.theta, base.std, strict=True)
    }
    final = r.parameters()
    checks = {c.effect: c for c in r.selection.form_checks}
    added = []
    for e in r.added:
        c = checks.get(e.name)
        added.append(
            {
                "name": e.name,
                "category": e.category,
                "physical": e.physical,
                "parameters": _pars({p.name: final[p.name] for p in e.parameters}),
                "rationale": e.rationale,
                "reference": e.reference,
                "form_check": None
                if c is None
                else {
                    "descriptor": c.descriptor,
                    "r": _num(c.r),
                    "p_value": _num(c.p_value),
                    "form_fits": c.fits,
                },
            }
        )
    obs = r.obs
    sel = r.selection
    cal_names = [p.name for p in sel.model.parameters(obs) if p.owner is None]
    calibration = {
        "level": sel.calibration_level,
        "levels_tried": [
            {"level": lv, "cv_error": _num(e), "chosen": ok, "reason": why}
            for lv, e, ok, why in sel.calibration_trials
        ],
        "terms": [
            {
                "name": n,
                "category": "calibration",
                "value": _num(final[n][0]),
                "std": _num(final[n][1]),
            }
            for n in cal_names
        ],
    }
    disc = r.discrepancy
    metric, definition = error_metric(obs)
    return {
        "error_metric": metric,
        "error_metric_definition": definition,
        "unit": r.unit,
        "n_points": obs.n,
        "cv_scheme": r.outer_scheme,
        "inner_cv_scheme": r.cv_scheme,
        "error_before": _num(r.error_before),
        "error_after": _num(r.error_after),
        "cv_error_before": _num(r.cv_error_before),
        "cv_error_after": _num(r.cv_error_after),
        "inner_cv_error_before": _num(r.inner_cv_error_before),
        "inner_cv_error_after": _num(r.inner_cv_error_after),
        "cv_points": int(np.isfinite(r.baseline_cv).sum()),
        "fold_selections": [list(f) for f in r.fold_selections],
        "noise": "relative standard deviation from the file"
        if obs.noise is not None
        else "not given in the file",
        "noise_chi2_p_before": _num(r.noise_chi2_p_before),
        "noise_chi2_p_after": _num(r.noise_chi2_p_after),
        "baseline_parameters": _pars(base_pars),
        "final_parameters": _pars(final),
        "calibration": calibration,
        "effects_added": added,
        "effects_tried": [
            {
                "round": t.round,
                "name": t.name,
                "category": t.category,
                "trace_score": _num(t.score),
                "error": _num(t.error),
                "cv_error": _num(t.cv_error),
                "delta_aicc": _num(t.delta_aicc),
                "paired_z": _num(t.paired_z),
                "parameters": _pars(t.parameters),
                "accepted": t.accepted,
                "passed": t.passed,
                "reason": t.reason,
            }
            for t in r.trials
        ],
        "unexplained": [
            {
                "descriptor": u.descriptor,
                "partial_r": _num(u.partial_r),
                "p_value": _num(u.p_value),
                "significant": u.significant,
                "controls": list(u.controls),
                "suggestion": u.suggestion,
            }
            for u in r.unexplained
        ],
        "unexplained_reason": r.unexplained_reason,
        "discrepancy": None
        if disc is None
        else {
            "method": disc.method,
            "terms": list(disc.terms),
            "loo_r2": _num(disc.loo_r2),
            "p_value": _num(disc.p_value),
            "verdict": disc.verdict,
        },
        "not_applicable": [
            {"name": n, "category": c, "reason": why} for n, c, why in r.not_applicable
        ],
        "stop_reason": r.stop_reason,
        "residual_structure": {
            "before": _structure(r.structure_before),
            "after": _structure(r.structure_after),
        },
        "points": [
            {
                "case_id": obs.case_ids[i],
                "material": obs.materials[i],
                "measured": _num(obs.measured[i]),
                "baseline": _num(r.baseline_fit.predicted[i]),
                "baseline_cv": _num(r.baseline_cv[i]),
                "final": _num(r.final_fit.predicted[i]),
                "final_cv": _num(r.final_cv[i]),
            }
            for i in range(obs.n)
        ],
        "skipped": [{"case_id": c, "reason": why} for c, why in obs.skipped],
        "notes": list(r.notes),
    }


def loop_json(data: MeasuredData, results: Mapping[str, LoopResult]) -> dict[str, object]:
    """``{"folder", "quantities": {...}, "findings": [...]}`` for ``--json``."""
    return {
        "folder": data.folder,
        "quantities": {q: quantity_json(r) for q, r in results.items()},
        "findings": [f.__dict__ for f in data.findings if f.severity == "warning"],
    }


def _pct(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{100.0 * x:.2f} %"


def _g(x: float) -> str:
    if not math.isfinite(x):
        return "n/a"
    return "0" if abs(x) < 1e-12 else f"{x:.4g}"


def _table(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    out = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    out += ["| " + " | ".join(str(c).replace("|", "/") for c in r) + " |" for r in rows]
    return out


def quantity_markdown(r: LoopResult, plot: str | None) -> list[str]:
    """Markdown section of one quantity."""
    obs = r.obs
    lines = [f"## {r.quantity} ({obs.n} points, {r.unit})", ""]
    lines += _table(
        ["", "in-sample", f"outer held-out ({r.outer_scheme})", f"inner ({r.cv_scheme})"],
        [
            [
                "baseline (calibrated)",
                _pct(r.error_before),
                _pct(r.cv_error_before),
                _pct(r.inner_cv_error_before),
            ],
            [
                "after the loop",
                _pct(r.error_after),
                _pct(r.cv_error_after),
                _pct(r.inner_cv_error_after),
            ],
        ],
    )
    lines += [
        "",
        "The outer folds repeat the whole selection without seeing their points; the inner "
        "figures are those of the selection on all points. Selections in the outer folds: "
        + "; ".join(" + ".join(f) for f in r.fold_selections)
        + ".",
    ]
    noise = (
        f"noise from the file; chi-square p of the held-out misfit {_g(r.noise_chi2_p_before)} "
        f"before, {_g(r.noise_chi2_p_after)} after"
        if obs.noise is not None
        else "noise not given in the file"
    )
    metric, definition = error_metric(obs)
    lines += ["", f"Error metric: {metric} = {definition}; {noise}.", ""]
    base = r.baseline_fit
    if base.names:
        lines.append(
            "Baseline calibration: "
            + ", ".join(
                f"{n} = {_g(v)} +- {_g(s)}"
                for n, v, s in zip(base.names, base.theta, base.std, strict=True)
            )
            + "."
        )
    else:
        lines.append("Baseline calibration: nothing free (all inputs measured).")
    lines.append(
        f"Calibration level: {r.selection.calibration_level} ("
        + "; ".join(f"{lv}: {why}" for lv, _, _, why in r.selection.calibration_trials)
        + ")."
    )
    lines += ["", "### Effects added", ""]
    checks = {c.effect: c for c in r.selection.form_checks}
    if r.added:
        final = r.parameters()
        for e in r.added:
            pars = ", ".join(
                f"{p.name} = {_g(final[p.name][0])} +- {_g(final[p.name][1])}" for p in e.parameters
            )
            c = checks.get(e.name)
            form = (
                ""
                if c is None or c.fits
                else f" Its form does not fit: the residual still correlates r = {c.r:+.2f} "
                f"(p = {c.p_value:.2g}) with {c.descriptor}."
            )
            lines.append(f"- **{e.name}** (`{e.category}`): {pars}. {e.rationale}{form}")
    else:
        lines.append("None.")
    lines += ["", "### What remains", "", f"{r.unexplained_reason}."]
    if r.unexplained:
        lines += [""] + _table(
            ["descriptor", "partial r", "p", "significant", "could be"],
            [
                [
                    u.descriptor,
                    f"{u.partial_r:+.2f}",
                    f"{u.p_value:.2g}",
                    "yes" if u.significant else "no",
                    u.suggestion,
                ]
                for u in r.unexplained
            ],
        )
    lines += ["", f"Stop: {r.stop_reason}.", "", "### Effects tried", ""]
    if r.trials:
        lines += _table(
            [
                "round",
                "effect",
                "category",
                "trace score",
                "held-out",
                "dAICc",
                "paired z",
                "parameters",
                "added",
                "reason",
            ],
            [
                [
                    str(t.round),
                    t.name,
                    t.category,
                    f"{t.score:.3f}",
                    _pct(t.cv_error),
                    _g(t.delta_aicc),
                    _g(t.paired_z),
                    ", ".join(f"{k} = {_g(v)} +- {_g(s)}" for k, (v, s) in t.parameters.items()),
                    "yes" if t.accepted else "no",
                    t.reason,
                ]
                for t in r.trials
            ],
        )
    else:
        lines.append("None applicable.")
    if r.not_applicable:
        lines += ["", "Not identifiable from these data:", ""]
        lines += [f"- {n} (`{c}`): {why}" for n, c, why in r.not_applicable]
    lines += ["", "### Residual structure (log residual vs descriptor)", ""]
    after = {d.descriptor: d for d in r.structure_after}
    lines += _table(
        [
            "descriptor",
            "correlation before",
            "partial before",
            "correlation after",
            "partial after",
        ],
        [
            [
                d.descriptor,
                _g(d.pearson),
                _g(d.partial),
                _g(after[d.descriptor].pearson) if d.descriptor in after else "n/a",
                _g(after[d.descriptor].partial) if d.descriptor in after else "n/a",
            ]
            for d in r.structure_before
        ],
    )
    if plot:
        lines += ["", f"![residuals]({plot})"]
    lines += ["", "### Points", ""]
    lines += _table(
        [
            "case",
            "material",
            f"measured [{r.unit}]",
            "baseline",
            "baseline held-out",
            "final",
            "final held-out",
        ],
        [
            [
                obs.case_ids[i],
                obs.materials[i],
                _g(obs.measured[i]),
                _g(r.baseline_fit.predicted[i]),
                _g(r.baseline_cv[i]),
                _g(r.final_fit.predicted[i]),
                _g(r.final_cv[i]),
            ]
            for i in range(obs.n)
        ],
    )
    if obs.skipped:
        lines += ["", "Rows skipped:", ""] + [f"- {c}: {why}" for c, why in obs.skipped]
    if r.notes:
        lines += ["", "Notes:", ""] + [f"- {n}" for n in r.notes]
    return lines + [""]


def residual_plot(r: LoopResult, path: str | Path) -> Path:
    """Relative residual against each descriptor, before and after (Agg backend, PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    obs = r.obs
    names = [d.descriptor for d in r.structure_before] or ["index"]
    ncol = min(3, len(names))
    nrow = math.ceil(len(names) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.2 * nrow), squeeze=False)
    before = 100.0 * relative_residual(obs, r.baseline_fit.predicted)
    after = 100.0 * relative_residual(obs, r.final_fit.predicted)
    for ax, name in zip(axes.flat, names, strict=False):
        x = obs.descriptors.get(name, np.arange(obs.n, dtype=float))
        ax.axhline(0.0, color="k", lw=0.6)
        ax.plot(x, before, "o", color="0.6", ms=4, label="baseline")
        ax.plot(x, after, "x", color="C0", ms=5, label="after the loop")
        ax.set_xlabel(name)
        ax.set_ylabel(
            "measured / predicted - 1 [%]"
            if obs.residual == "log"
            else "(measured - predicted) / mean [%]"
        )
    for ax in list(axes.flat)[len(names) :]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=8)
    added = ", ".join(e.category for e in r.added) or "none"
    fig.suptitle(
        f"{r.quantity}: held-out {_pct(r.cv_error_before)} -> {_pct(r.cv_error_after)} "
        f"(effects added: {added})",
        fontsize=10,
    )
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_report(
    data: MeasuredData, results: Mapping[str, LoopResult], out: str | Path
) -> dict[str, Path]:
    """Write ``loop.md``, ``loop.json`` and ``<quantity>_residuals.png`` into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}
    lines = [f"# Measured-data loop: {data.folder}", ""]
    for q, r in results.items():
        png = residual_plot(r, out / f"{q}_residuals.png")
        files[f"{q}_plot"] = png
        lines += quantity_markdown(r, png.name)
    warnings = [f for f in data.findings if f.severity == "warning"]
    if warnings:
        lines += ["## Data findings (from the reader)", ""]
        lines += [f"- {f.file} {f.where}: {f.message}" for f in warnings]
        lines.append("")
    md = out / "loop.md"
    md.write_text("\n".join(lines), encoding="utf-8")
    files["markdown"] = md
    js = out / "loop.json"
    write_json(js, loop_json(data, results))
    files["json"] = js
    return files


def summary_lines(results: Mapping[str, LoopResult]) -> list[str]:
    """One line per quantity for the command line."""
    out = []
    for q, r in results.items():
        added = ", ".join(f"{e.name} ({e.category})" for e in r.added) or "none"
        left = ", ".join(u.descriptor for u in r.unexplained) or "nothing beyond the noise"
        out.append(
            f"{q}: {r.obs.n} points; {error_metric(r.obs)[0]} in-sample {_pct(r.error_before)} -> "
            f"{_pct(r.error_after)}, held-out {_pct(r.cv_error_before)} -> "
            f"{_pct(r.cv_error_after)}; effects added: {added}; unexplained: {left}"
        )
    return out


__all__ = ["loop_json", "quantity_json", "residual_plot", "summary_lines", "write_report"]
