"""The measured-data reader: shared tables, units, extra columns, findings, structural errors."""

from __future__ import annotations

import csv
import filecmp
from pathlib import Path

import pytest

from rom.measured import MeasuredDataError, load_measured

REPO = Path(__file__).resolve().parents[3]


def _rewrite(path: Path, edit) -> None:
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    rows = edit(rows)
    with path.open("w", newline="") as fh:
        csv.writer(fh).writerows(rows)


def test_shared_tables_read_completely(measured_dir):
    data = load_measured(measured_dir)
    assert dict(data.files) == {
        "materials.csv": 4,
        "dem_contact_parameters.csv": 6,
        "minimum_openings.csv": 3,
        "tube_pressure_drop.csv": 6,
        "tube_discharge.csv": 8,
        "shaft_descent_summary.csv": 13,
    }
    assert set(data.materials) == {"wood_12", "wood_15", "clay", "dr_pellet"}
    dr = data.materials["dr_pellet"]
    assert dr.contact_pp is not None and dr.contact_pp.collision_time_s == 1.0e-3
    assert dr.minimum_circular_opening_m == 0.100
    assert data.materials["wood_15"].bulk_porosity is None
    # units converted at the edge: 193 m3/h -> m3/s; mbar/m std -> Pa/m
    t121 = next(p for p in data.pressure_drop if p.case_id == "T12.1")
    assert t121.gas_flow_m3_s == pytest.approx(193 / 3600)
    assert t121.dp_std_Pa_m == pytest.approx(45.11)
    # ranges and bounds of the summary table
    peak = [s for s in data.descent_summary if s.quantity == "peak_descent_velocity"]
    assert peak[0].low == pytest.approx(0.011) and peak[0].high == pytest.approx(0.012)
    bound = next(s for s in data.descent_summary if s.value is None)
    assert bound.high == pytest.approx(0.001)
    ref = next(s for s in data.descent_summary if s.quantity == "reference_volume_flow")
    assert ref.unit == "m3/s" and ref.value == pytest.approx(1.22e-3)


def test_shared_tables_flag_only_what_is_wrong(measured_dir):
    data = load_measured(measured_dir)
    warnings = data.warnings()
    # the only doubtful values of the shared tables: rolling "lengths" larger than the radius
    assert warnings, "the rolling-resistance column holds values larger than the radius"
    for w in warnings:
        assert w.file == "dem_contact_parameters.csv" and "exceeds the particle radius" in w.message
    flagged = {w.where for w in warnings}
    assert "dr_pellet particle-wall" not in flagged  # 0.4 mm is a plausible length
    notes = {(f.kind, f.where) for f in data.findings if f.severity == "info"}
    assert ("missing", "wood_15") in notes
    assert ("interpretation", "dp_std_reported") in notes


def test_builtin_copies_match_the_shared_tables():
    for name in ("materials.csv", "dem_contact_parameters.csv", "minimum_openings.csv"):
        assert filecmp.cmp(
            REPO / "rom" / "case" / "data" / name,
            REPO / "datasets" / "measured" / name,
            shallow=False,
        )


def test_extra_columns_kept_and_other_units_converted(measured_copy):
    def edit(rows):
        h = rows[0]
        i = h.index("orifice_diameter_m")
        h[i] = "orifice_diameter_mm"
        for r in rows[1:]:
            r[i] = str(float(r[i]) * 1000)
        h.append("operator")
        for k, r in enumerate(rows[1:]):
            r.append(f"op{k}")
        return rows

    _rewrite(measured_copy / "tube_discharge.csv", edit)
    data = load_measured(measured_copy)
    d = next(p for p in data.discharge if p.case_id == "D12.3")
    assert d.orifice_diameter_m == pytest.approx(0.106)
    assert dict(d.extra)["operator"].startswith("op")
    assert not data.warnings() or all(
        w.file == "dem_contact_parameters.csv" for w in data.warnings()
    )


def test_bad_unit_and_missing_column_are_clear_errors(measured_copy):
    _rewrite(
        measured_copy / "tube_discharge.csv",
        lambda rows: (
            [[c.replace("orifice_diameter_m", "orifice_diameter_in") for c in rows[0]]] + rows[1:]
        ),
    )
    with pytest.raises(
        MeasuredDataError,
        match=r"tube_discharge.csv: required column for 'orifice_diameter' is missing; found orifice_diameter_in \(unit not allowed\); allowed: orifice_diameter_m, orifice_diameter_cm, orifice_diameter_mm",
    ):
        load_measured(measured_copy)


def test_missing_materials_and_not_a_folder(tmp_path):
    with pytest.raises(MeasuredDataError, match="materials.csv is missing"):
        load_measured(tmp_path)
    with pytest.raises(MeasuredDataError, match="is not a folder"):
        load_measured(tmp_path / "nothing")


def test_duplicate_conflict_copy_unreadable_unknown_implausible(measured_copy):
    def edit(rows):
        h = rows[0]
        t122 = next(r for r in rows if r[0] == "T12.2")
        dup = list(t122)
        dup[0] = "T12.2b"  # same condition, same value: duplicate
        conf = list(t122)
        conf[0] = "T12.2c"
        conf[h.index("dp_per_m_Pa_m")] = "3900"  # same condition, other value: conflict
        copy = next(r for r in rows if r[0] == "T15.2")
        copy[h.index("dp_per_m_Pa_m")] = "3260"  # D2.2 Table 5: equals the DR-pellet value
        bad = list(t122)
        bad[0] = "T12.9"
        bad[h.index("gas_flow_m3_h")] = "lots"  # unreadable
        ghost = list(t122)
        ghost[0] = "TX.1"
        ghost[h.index("material")] = "unobtainium"
        unit = next(r for r in rows if r[0] == "T12.1")
        unit[h.index("dp_per_m_Pa_m")] = "6.6"  # mbar/m typed as Pa/m: 1/100 of Ergun
        return rows + [dup, conf, bad, ghost]

    _rewrite(measured_copy / "tube_pressure_drop.csv", edit)
    data = load_measured(measured_copy)  # findings, never a crash
    kinds = {(f.kind, f.where) for f in data.warnings()}
    assert ("duplicate", "T12.2, T12.2b, T12.2c") not in kinds  # three rows: a conflict
    assert any(k == "conflict" and "T12.2b" in w for k, w in kinds)
    assert any(k == "conflict" and "TDR.2" in w and "T15.2" in w for k, w in kinds)
    assert any(k == "unreadable" for k, _ in kinds)
    assert ("unknown_material", "TX.1") in kinds
    assert ("implausible", "T12.1") in kinds
    # the unreadable row is reported, not silently lost; the others are kept
    ids = {p.case_id for p in data.pressure_drop}
    assert "T12.9" not in ids and {"T12.2b", "T12.2c", "TX.1"} <= ids


def test_exact_duplicate_and_case_id_clash(measured_copy):
    def edit(rows):
        t = next(r for r in rows if r[0] == "T12.2")
        d = list(t)
        d[0] = "D12.1"  # duplicate condition, and a case_id used in tube_discharge.csv
        return rows + [d]

    _rewrite(measured_copy / "tube_pressure_drop.csv", edit)
    data = load_measured(measured_copy)
    kinds = {(f.kind, f.where) for f in data.warnings()}
    assert ("duplicate", "T12.2, D12.1") in kinds
    assert any(k == "duplicate" and w == "D12.1" for k, w in kinds)


def test_size_distribution_columns_used(measured_copy):
    def edit(rows):
        rows[0] += ["d10_m", "d90_m"]
        for r in rows[1:]:
            r += ["0.0100", "0.0180"] if r[0] == "dr_pellet" else ["", ""]
        return rows

    _rewrite(measured_copy / "materials.csv", edit)
    dr = load_measured(measured_copy).materials["dr_pellet"]
    assert dr.size_distribution is not None
    assert dr.sauter_diameter_m < dr.d50_m
    assert dr.largest_particle_m == 0.018


def test_descent_profile_file(measured_copy):
    rows = [
        [
            "case_id",
            "material",
            "slide_opening_m",
            "gas_flow_m3_h",
            "level",
            "level_height_m",
            "x_m",
            "v_m_s",
            "v_std_m_s",
        ],
        ["P1", "wood_12", "0.06", "0", "level_1", "1.375", "0.0", "0.004", "0.0005"],
        ["P1", "wood_12", "0.06", "0", "level_1", "1.375", "0.1", "0.0038", "0.0005"],
        ["P1", "wood_12", "0.06", "0", "level_1", "1.375", "-0.2", "0.0031", "0.0005"],
    ]
    with (measured_copy / "descent_profile.csv").open("w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    data = load_measured(measured_copy)
    assert len(data.descent_profiles) == 3
    assert any(f.kind == "implausible" and "folded" in f.message for f in data.warnings())
