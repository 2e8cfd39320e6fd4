"""Plain-text tables for the command line and reports (units converted here, at the edge)."""

from __future__ import annotations

import math
from collections.abc import Sequence

from rom.case import Case, ShaftGeometry
from rom.measured.baselines import BaselineReport
from rom.measured.schema import MeasuredData
from rom.physics.correlations import beverloo_circular, beverloo_slot
from rom.sweeps.store import FAILED, MISSING, OK, Dataset

M3S_TO_M3H = 3600.0
M_TO_MM = 1e3


def table(headers: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """Left-aligned text table with a rule under the header."""
    cells = [[str(h) for h in headers]] + [[_fmt(v) for v in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(line.rstrip() for line in lines)


def _fmt(v: object) -> str:
    if isinstance(v, float):
        if v == 0.0 or not math.isfinite(v):
            return f"{v:g}"
        return f"{v:.4g}"
    return str(v)


def case_summary(case: Case) -> str:
    """Human-readable summary of a validated case with derived quantities."""
    g, m, op = case.geometry, case.material, case.operating
    lines = [f"case {case.name}  hash {case.hash[:16]}", ""]
    if isinstance(g, ShaftGeometry):
        lines += [
            f"shaft {g.width_m:g} m wide x {g.depth_m:g} m deep x {g.height_m:g} m tall, "
            f"fill {g.fill_height_m:g} m",
            f"hopper panels at {math.degrees(g.hopper_panel_angle_rad):.1f} deg to the "
            f"horizontal, {g.hopper_height_m:.3f} m tall, bottom gap "
            f"{g.hopper_outlet_width_m * M_TO_MM:g} mm",
            f"cylinders: {len(g.cylinders)}; Christmas tree: "
            + ("none" if g.christmas_tree is None else f"top at {g.christmas_tree.top_z_m:g} m"),
            "evaluation levels: "
            + ", ".join(f"{lv.name} z={lv.z_m:.3f} m" for lv in g.evaluation_levels),
        ]
        shape = "slot"
    else:
        lines.append(
            f"tube D = {g.inner_diameter_m * M_TO_MM:g} mm, fill {g.fill_height_m:g} m, taps at "
            + ", ".join(f"{z:g} m" for z in g.tap_heights_m)
        )
        shape = "circle"
    rho_b = m.bulk_density_kg_m3
    lines += [
        "",
        f"material {m.name}: d50 {m.d50_m * M_TO_MM:g} mm, "
        f"d32 {m.sauter_diameter_m * M_TO_MM:.4g} mm, "
        f"sphericity {m.sphericity:g}, particle density "
        + (f"{m.particle_density_kg_m3:g} kg/m3" if m.particle_density_kg_m3 else "not measured")
        + ", porosity "
        + (f"{m.bulk_porosity:g}" if m.bulk_porosity is not None else "not measured")
        + (f", bulk density {rho_b:.4g} kg/m3" if rho_b else ""),
        f"rheology: phi {math.degrees(m.rheology.internal_friction_angle_rad):g} deg, "
        f"mu_p {m.rheology.plastic_viscosity_Pa_s:g} Pa s, m_p {m.rheology.papanastasiou_m_s:g} s, "
        f"wall slip {m.rheology.wall_slip_length_m:g} m "
        f"({m.rheology.source('internal_friction_angle_rad')})",
    ]
    limit, how = m.minimum_opening_m(shape)
    lines += [
        "",
        f"opening {op.slide_opening_m * M_TO_MM:g} mm ({shape}; arching limit "
        f"{limit * M_TO_MM:.3g} mm, {how})",
        f"gas flow {op.gas_flow_m3_s * M3S_TO_M3H:g} m3/h at {op.gas_temperature_K:g} K, "
        f"{op.gas_pressure_Pa:g} Pa: density {op.gas_density_kg_m3:.4g} kg/m3, viscosity "
        f"{op.gas_viscosity_Pa_s:.4g} Pa s",
    ]
    if isinstance(g, ShaftGeometry):
        bev = float(beverloo_slot(op.slide_opening_m, g.depth_m, m.d50_m, 1.0))
    else:
        bev = float(beverloo_circular(op.slide_opening_m, m.d50_m, 1.0))
    imposed = op.discharge_rate_m3_s
    lines.append(
        "discharge: "
        + (
            f"imposed {imposed * 1e3:.4g} dm3/s; "
            if imposed is not None
            else "not imposed (solvers use Beverloo); "
        )
        + f"Beverloo {shape} estimate {bev * 1e3:.4g} dm3/s"
    )
    return "\n".join(lines)


def files_table(data: MeasuredData) -> str:
    """What was read from a measured-data folder."""
    rows = [(name, n) for name, n in data.files]
    mats = ", ".join(sorted(data.materials))
    return f"{data.folder}\n" + table(("file", "rows read"), rows) + f"\nmaterials: {mats}"


def findings_table(data: MeasuredData) -> str:
    """Findings, warnings first."""
    if not data.findings:
        return "findings: none"
    order = sorted(data.findings, key=lambda f: (f.severity != "warning", f.file))
    n_warn = len(data.warnings())
    head = f"findings: {n_warn} warning(s), {len(data.findings) - n_warn} note(s)"
    rows = [(f.severity, f.kind, f.file, f.where, f.message) for f in order]
    return head + "\n" + table(("severity", "kind", "file", "where", "message"), rows)


def baseline_table(report: BaselineReport) -> str:
    """Per-row closed-form predictions and the mean absolute relative error per model."""
    scale = {"Pa/m": (1.0, "Pa/m"), "m3/s": (1e3, "dm3/s"), "kg/s": (1.0, "kg/s")}
    rows = []
    for c in report.comparisons:
        k, unit = scale[c.unit]
        rows.append(
            (
                c.case_id,
                c.material,
                c.quantity,
                c.model,
                c.measured * k,
                c.predicted * k,
                unit,
                f"{c.rel_error:+.1%}",
            )
        )
    out = table(
        ("case", "material", "quantity", "model", "measured", "predicted", "unit", "error"), rows
    )
    summary = table(
        ("quantity:model", "mean |rel. error|"),
        [(k, f"{v:.1%}") for k, v in report.mean_abs_rel_error().items()],
    )
    notes = sorted({f"{c.case_id}: {c.notes}" for c in report.comparisons if c.notes})
    skipped = [f"{cid}: {why}" for cid, why in report.skipped]
    text = out + "\n\n" + summary
    if notes:
        text += "\n\nnotes:\n  " + "\n  ".join(notes)
    if skipped:
        text += "\n\nnot compared:\n  " + "\n  ".join(skipped)
    return text


def dataset_summary(ds: Dataset) -> str:
    """Counts, ranges, failures and provenance of a dataset."""
    import numpy as np

    a = ds.attrs
    lines = [
        f"dataset {a.get('spec_name')} (schema {a.get('schema')} v{a.get('schema_version')}), "
        f"solver {a.get('solver')}",
        f"samples: {ds.n_samples} total, {int((ds.status == OK).sum())} ok, "
        f"{int((ds.status == FAILED).sum())} failed, "
        f"{int((ds.status == MISSING).sum())} not computed",
        "integrity: "
        + (
            "SHA-256 of every array and of the attributes verified on reading"
            if "attrs_sha256" in a
            else "no checksums (written before they were added): not verified"
        ),
        "",
    ]
    rows = []
    for name in ds.input_order:
        v = ds.inputs[name]
        if v.size == 0:
            rows.append((name, "input", "-", "-"))
        elif v.dtype == object:
            rows.append((name, "categorical", ", ".join(sorted(set(v))), ""))
        else:
            rows.append((name, "input", float(np.min(v)), float(np.max(v))))
    ok = ds.status == OK
    for name, arr in ds.outputs.items():
        unit = ds.output_attrs[name].get("unit", "")
        if ok.any():
            sel = arr[ok]
            rows.append(
                (
                    f"{name} [{unit}]",
                    f"output {arr.shape[1:] or 'scalar'}",
                    float(np.nanmin(sel)),
                    float(np.nanmax(sel)),
                )
            )
        else:
            rows.append((f"{name} [{unit}]", "output", "-", "-"))
    lines.append(table(("name", "kind", "min", "max"), rows))
    failed = ds.indices(FAILED)
    if failed.size:
        lines += ["", "failures:"]
        lines += [f"  sample {i}: {ds.error[i]}" for i in failed[:20]]
        if failed.size > 20:
            lines.append(f"  ... and {failed.size - 20} more")
    if ok.any():
        lines += [
            "",
            f"wall time per ok sample: median {float(np.median(ds.wall_s[ok])):.3g} s, "
            f"total {float(np.sum(ds.wall_s[ok])):.4g} s",
        ]
    lines += ["", "provenance:"]
    for k in (
        "spec_hash",
        "base_case_hash",
        "numerics_json",
        "code_version",
        "git_commit",
        "created_utc",
        "host",
    ):
        lines.append(f"  {k}: {a.get(k)}")
    return "\n".join(lines)
