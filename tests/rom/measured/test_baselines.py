"""Closed-form models against the measured tube tables: the errors per row are recorded facts."""

from __future__ import annotations

import json
import math

from rom.measured import load_measured
from rom.measured.baselines import compare_closed_form
from rom.reporting.tables import baseline_table


def test_every_tube_row_is_compared_and_reported(measured_dir, tmp_path, capsys):
    data = load_measured(measured_dir)
    report = compare_closed_form(data)
    print(baseline_table(report))  # the per-row errors, visible with pytest -s
    assert report.skipped == ()
    by_case = {}
    for c in report.comparisons:
        by_case.setdefault(c.case_id, set()).add((c.quantity, c.model))
        assert math.isfinite(c.rel_error)
        assert c.predicted > 0.0
    for p in data.pressure_drop:
        assert {m for q, m in by_case[p.case_id]} == {"ergun", "eisfeld_schnitzlein", "di_felice"}
    for q in data.discharge:
        quantities = {qq for qq, _ in by_case[q.case_id]}
        # mass flow only where the bulk density was measured (not wood_15)
        assert ("mass_flow" in quantities) == (
            data.materials[q.material].bulk_density_kg_m3 is not None
        )
    out = json.loads(json.dumps(report.to_json()))
    assert set(out) == {"rows", "mean_abs_rel_error", "skipped"}
    assert set(out["mean_abs_rel_error"]) == {
        "pressure_gradient:ergun",
        "pressure_gradient:eisfeld_schnitzlein",
        "pressure_gradient:di_felice",
        "volume_flow:beverloo",
        "mass_flow:beverloo",
    }


def test_missing_porosity_is_estimated_and_said(measured_dir):
    data = load_measured(measured_dir)
    report = compare_closed_form(data)
    wood15 = [
        c
        for c in report.comparisons
        if c.material == "wood_15" and c.quantity == "pressure_gradient"
    ]
    assert wood15 and all("porosity not measured" in c.notes for c in wood15)
    eps = dict(wood15[0].conditions)["porosity"]
    # u0 / v_bulk of D15.2 and D15.4: (213/3600/A)/2.0 and (202/3600/A)/1.9
    area = math.pi * 0.3**2 / 4
    expected = 0.5 * (213 / 3600 / area / 2.0 + 202 / 3600 / area / 1.9)
    assert math.isclose(eps, expected, rel_tol=1e-9)
    # the same rule applied to wood_12 (porosity measured: 0.435) recovers it closely
    area_rows = [q for q in data.discharge if q.material == "wood_12" and q.gas_flow_m3_s > 0]
    implied = sum(
        q.gas_flow_m3_s / q.container_area_m2 / q.air_velocity_in_bulk_m_s for q in area_rows
    ) / len(area_rows)
    assert abs(implied - 0.435) < 0.01
