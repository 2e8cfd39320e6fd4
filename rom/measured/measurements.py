"""Measurement rows turned into typed points, with the data-quality findings on them.

Rows of unknown materials are kept and flagged; repeated conditions become duplicates or
conflicts; values outside plausible windows (gas state, Ergun ratio, arching limit in particle
diameters) are flagged, never dropped.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from rom.case import Material
from rom.measured.schema import (
    DP_STD_REPORTED_TO_PA_M,
    KELVIN_IN_CELSIUS_K,
    TEXT_UNITS,
    DescentProfilePoint,
    DescentSummary,
    DischargePoint,
    Finding,
    MinimumOpening,
    PressureDropPoint,
)
from rom.measured.table import Row, Table, as_int, row_where
from rom.physics.correlations import ergun_pressure_gradient

# --------------------------------------------------------------------------------------------
# Measurements
# --------------------------------------------------------------------------------------------


def _known_material(
    table: Table, materials: Mapping[str, Material], findings: list[Finding]
) -> list[Row]:
    kept = []
    for row in table.rows:
        if row["material"] not in materials:
            findings.append(
                Finding(
                    "warning",
                    "unknown_material",
                    table.file,
                    row_where(row),
                    f"material {row['material']!r} is not in materials.csv (known: "
                    f"{', '.join(sorted(materials))}); row kept but cannot be modelled",
                )
            )
        kept.append(row)
    return kept


def _group_conditions(
    rows: Iterable[Any],
    key: Callable[[Any], tuple],
    value: Callable[[Any], float],
    spread: Callable[[Any], float],
    file: str,
    label: str,
    findings: list[Finding],
) -> None:
    """Rows with the same condition: duplicate if values agree within 2 sigma, else conflict."""
    groups: dict[tuple, list[Any]] = {}
    for r in rows:
        groups.setdefault(key(r), []).append(r)
    for members in groups.values():
        if len(members) < 2:
            continue
        ids = ", ".join(getattr(m, "case_id", "?") for m in members)
        vals = [value(m) for m in members]
        tol = 2.0 * max(spread(m) for m in members)
        if max(vals) - min(vals) <= tol:
            findings.append(
                Finding(
                    "warning",
                    "duplicate",
                    file,
                    ids,
                    f"same condition measured twice ({label}); values agree",
                )
            )
        else:
            findings.append(
                Finding(
                    "warning",
                    "conflict",
                    file,
                    ids,
                    f"same condition ({label}) with values {', '.join(f'{v:g}' for v in vals)} "
                    f"that differ by more than twice the reported spread",
                )
            )


def _flag_copies(
    rows: Iterable[Any],
    value: Callable[[Any], float],
    file: str,
    label: str,
    findings: list[Finding],
) -> None:
    """Identical values for different materials hint at a transcription copy (D2.2 Table 5)."""
    seen: dict[float, Any] = {}
    for r in rows:
        v = value(r)
        other = seen.get(v)
        if other is not None and other.material != r.material:
            findings.append(
                Finding(
                    "warning",
                    "conflict",
                    file,
                    f"{other.case_id}, {r.case_id}",
                    f"identical {label} {v:g} for different materials "
                    f"({other.material}, {r.material}): possibly copied",
                )
            )
        seen.setdefault(v, r)


#: Plausibility window for a measured packed-bed pressure drop relative to Ergun at the
#: material's porosity: outside a factor of 3 a unit or transcription error is likelier than
#: physics (porosity +-0.05 moves Ergun by about a factor 1.6).
ERGUN_PLAUSIBLE_FACTOR = 3.0
#: Relative deviation that makes a derived bulk density or porosity doubtful.
CONSISTENCY_TOLERANCE = 0.20


def read_pressure_drop(
    t: Table, materials: Mapping[str, Material], findings: list[Finding]
) -> tuple[PressureDropPoint, ...]:
    pts: list[PressureDropPoint] = []
    for row in _known_material(t, materials, findings):
        std = row["dp_std"]
        if std is None and row["dp_std_reported"] is not None:
            std = float(row["dp_std_reported"]) * DP_STD_REPORTED_TO_PA_M
        p = PressureDropPoint(
            case_id=str(row["case_id"]),
            material=str(row["material"]),
            container_diameter_m=float(row["container_diameter"]),
            bed_height_m=float(row["bed_height"]),
            gas=str(row["gas"] or "air"),
            gas_temperature_K=float(row["gas_temperature"]),
            gas_pressure_Pa=float(row["gas_pressure"]),
            gas_flow_m3_s=float(row["gas_flow"]),
            dp_per_m_Pa_m=float(row["dp_per_m"]),
            dp_std_Pa_m=std,
            n_repeats=as_int(row["n_repeats"]),
            trial_index=as_int(row["trial_index"]),
            source=str(row["source"] or t.file),
            extra=row["_extra"],
        )
        bad = _implausible_state(p.gas_temperature_K, p.gas_pressure_Pa)
        header = t.header_of("gas_temperature")
        lo_k, hi_k = KELVIN_IN_CELSIUS_K
        if header.endswith(("_C", "_degC")) and lo_k <= p.gas_temperature_K <= hi_k:
            bad.append(
                f"{header} = {p.gas_temperature_K - 273.15:g} degC on an ambient rig: "
                f"a Kelvin value in a Celsius column?"
            )
        if p.gas != "air":
            bad.append(f"gas {p.gas!r}: only air properties are implemented")
        if p.dp_per_m_Pa_m <= 0.0 or p.gas_flow_m3_s <= 0.0:
            bad.append("pressure drop and gas flow must be positive")
        if p.dp_std_Pa_m is not None and p.dp_std_Pa_m < 0.0:
            bad.append(f"reported spread {p.dp_std_Pa_m:g} Pa/m is negative")
        if p.n_repeats is not None and p.n_repeats < 1:
            bad.append(f"n_repeats = {p.n_repeats}: a measurement is repeated at least once")
        mat = materials.get(p.material)
        if not bad and mat is not None and mat.bulk_porosity is not None:
            ergun = float(
                ergun_pressure_gradient(
                    p.superficial_velocity_m_s,
                    mat.effective_diameter_m,
                    mat.bulk_porosity,
                    p.gas_density_kg_m3,
                    p.gas_viscosity_Pa_s,
                )
            )
            ratio = p.dp_per_m_Pa_m / ergun
            if not 1.0 / ERGUN_PLAUSIBLE_FACTOR <= ratio <= ERGUN_PLAUSIBLE_FACTOR:
                bad.append(
                    f"measured {p.dp_per_m_Pa_m:g} Pa/m is {ratio:.2g} x Ergun ({ergun:.4g} Pa/m) "
                    f"at the material's porosity: check units"
                )
        for msg in bad:
            findings.append(Finding("warning", "implausible", t.file, p.case_id, msg))
        pts.append(p)
    if any(r["dp_std"] is None and r["dp_std_reported"] is not None for r in t.rows):
        findings.append(
            Finding(
                "info",
                "interpretation",
                t.file,
                "dp_std_reported",
                "column has no unit (the source prints [-]); read as mbar/m (x100 -> Pa/m) "
                "as the reference README advises",
            )
        )
    _group_conditions(
        pts,
        key=lambda p: (
            p.material,
            round(p.container_diameter_m, 4),
            p.gas,
            round(p.gas_flow_m3_s * 3600.0 / 5.0),
        ),
        value=lambda p: p.dp_per_m_Pa_m,
        spread=lambda p: p.dp_std_Pa_m or 0.02 * p.dp_per_m_Pa_m,
        file=t.file,
        label="material, tube, gas flow within 5 m3/h",
        findings=findings,
    )
    _flag_copies(pts, lambda p: p.dp_per_m_Pa_m, t.file, "pressure drop [Pa/m]", findings)
    return tuple(pts)


def _implausible_state(temperature_K: float, pressure_Pa: float) -> list[str]:
    out = []
    if not 200.0 <= temperature_K <= 1500.0:
        out.append(f"gas temperature {temperature_K:g} K outside 200-1500 K")
    if not 5e4 <= pressure_Pa <= 1e6:
        out.append(f"gas pressure {pressure_Pa:g} Pa outside 0.5-10 bar")
    return out


def read_discharge(
    t: Table, materials: Mapping[str, Material], findings: list[Finding]
) -> tuple[DischargePoint, ...]:
    pts: list[DischargePoint] = []
    for row in _known_material(t, materials, findings):
        p = DischargePoint(
            case_id=str(row["case_id"]),
            material=str(row["material"]),
            container_diameter_m=float(row["container_diameter"]),
            orifice_shape=str(row["orifice_shape"]),
            orifice_diameter_m=float(row["orifice_diameter"]),
            gas_flow_m3_s=float(row["gas_flow"] or 0.0),
            air_velocity_in_bulk_m_s=row["air_velocity_in_bulk"],
            descent_rate_m_s=row["descent_rate"],
            mass_flow_kg_s=float(row["mass_flow"]),
            trial_index=as_int(row["trial_index"]),
            source=str(row["source"] or t.file),
            extra=row["_extra"],
        )
        bad: list[str] = []
        if p.orifice_shape not in ("circle", "slot"):
            bad.append(f"orifice_shape {p.orifice_shape!r} is not one of circle, slot")
        if p.mass_flow_kg_s <= 0.0:
            bad.append("mass flow must be positive")
        if p.descent_rate_m_s is not None and p.descent_rate_m_s <= 0.0 < p.mass_flow_kg_s:
            bad.append(
                f"descent rate {p.descent_rate_m_s:g} m/s with a positive mass flow: "
                f"a discharging bed descends"
            )
        if p.orifice_diameter_m >= p.container_diameter_m:
            bad.append(
                f"orifice {p.orifice_diameter_m * 1e3:g} mm is not smaller than the container "
                f"{p.container_diameter_m * 1e3:g} mm"
            )
        mat = materials.get(p.material)
        if mat is not None and p.orifice_shape in ("circle", "slot"):
            limit, how = mat.minimum_opening_m(p.orifice_shape)
            if p.orifice_diameter_m < limit:
                bad.append(
                    f"orifice {p.orifice_diameter_m * 1e3:g} mm below the arching limit "
                    f"{limit * 1e3:g} mm ({how}) yet a flow is reported"
                )
        if mat is not None and mat.bulk_density_kg_m3 is not None and p.volume_flow_m3_s:
            implied = p.mass_flow_kg_s / p.volume_flow_m3_s
            dev = implied / mat.bulk_density_kg_m3 - 1.0
            if abs(dev) > CONSISTENCY_TOLERANCE:
                bad.append(
                    f"mass flow / (descent rate x area) = {implied:.4g} kg/m3 differs from the "
                    f"material's bulk density {mat.bulk_density_kg_m3:.4g} kg/m3 by {dev:+.0%}"
                )
        if (
            mat is not None
            and mat.bulk_porosity is not None
            and p.air_velocity_in_bulk_m_s
            and p.gas_flow_m3_s > 0.0
        ):
            expected = p.gas_flow_m3_s / p.container_area_m2 / mat.bulk_porosity
            dev = p.air_velocity_in_bulk_m_s / expected - 1.0
            if abs(dev) > CONSISTENCY_TOLERANCE:
                bad.append(
                    f"air velocity in bulk {p.air_velocity_in_bulk_m_s:g} m/s differs from "
                    f"gas flow / (area x porosity) = {expected:.3g} m/s by {dev:+.0%}"
                )
        for msg in bad:
            findings.append(Finding("warning", "implausible", t.file, p.case_id, msg))
        pts.append(p)
    _group_conditions(
        pts,
        key=lambda p: (
            p.material,
            round(p.container_diameter_m, 4),
            p.orifice_shape,
            round(p.orifice_diameter_m, 4),
            round(p.gas_flow_m3_s * 3600.0 / 5.0),
        ),
        value=lambda p: p.mass_flow_kg_s,
        spread=lambda p: 0.02 * p.mass_flow_kg_s,
        file=t.file,
        label="material, tube, orifice, gas flow within 5 m3/h",
        findings=findings,
    )
    return tuple(pts)


def read_minimum_openings(
    t: Table, materials: Mapping[str, Material], findings: list[Finding]
) -> tuple[MinimumOpening, ...]:
    out = []
    for row in _known_material(t, materials, findings):
        m = MinimumOpening(
            material=str(row["material"]),
            container=str(row["container"]),
            orifice_shape=str(row["orifice_shape"]),
            minimum_orifice_diameter_m=float(row["minimum_orifice_diameter"]),
            source=str(row["source"] or t.file),
            extra=row["_extra"],
        )
        mat = materials.get(m.material)
        if mat is not None:
            ratio = m.minimum_orifice_diameter_m / mat.d50_m
            # Arching limits of free-flowing grains lie at a few particle diameters (3-10 d for
            # circular orifices, Zuriguel et al. 2005); far outside suggests a unit error.
            if not 2.0 <= ratio <= 30.0:
                findings.append(
                    Finding(
                        "warning",
                        "implausible",
                        t.file,
                        m.material,
                        f"minimum opening {ratio:.3g} particle diameters (plausible 2-30)",
                    )
                )
        out.append(m)
    return tuple(out)


_RANGE = re.compile(r"^\s*([0-9.eE+-]+)\s*-\s*([0-9.eE+]+)\s*$")
_BOUND = re.compile(r"^\s*<\s*([0-9.eE+-]+)\s*$")


def read_descent_summary(
    t: Table, materials: Mapping[str, Material], findings: list[Finding]
) -> tuple[DescentSummary, ...]:
    out = []
    for row in _known_material(t, materials, findings):
        where = f"line {row['_line']} ({row['quantity']}, {row['material']})"
        unit_txt = str(row["unit"]).strip()
        unit = TEXT_UNITS.get(unit_txt.lower() if unit_txt.lower() in ("pa", "pa/m") else unit_txt)
        if unit is None:
            findings.append(
                Finding(
                    "warning",
                    "unit",
                    t.file,
                    where,
                    f"unit {unit_txt!r} not known (allowed: {', '.join(TEXT_UNITS)}); row skipped",
                )
            )
            continue
        si_unit, factor = unit
        text = str(row["value"])
        low = high = value = None
        try:
            if m := _RANGE.match(text):
                low, high = float(m.group(1)) * factor, float(m.group(2)) * factor
                value = 0.5 * (low + high)
                if low > high:
                    raise ValueError("range low > high")
            elif m := _BOUND.match(text):
                high = float(m.group(1)) * factor
            else:
                value = float(text) * factor
        except ValueError:
            findings.append(
                Finding(
                    "warning",
                    "unreadable",
                    t.file,
                    where,
                    f"value {text!r} is neither a number, a range a-b nor a bound <a; row skipped",
                )
            )
            continue
        if si_unit == "m/s" and value is not None and not 0.0 <= value <= 0.5:
            findings.append(
                Finding(
                    "warning",
                    "implausible",
                    t.file,
                    where,
                    f"descent velocity {value:g} m/s outside 0-0.5 m/s",
                )
            )
        out.append(
            DescentSummary(
                quantity=str(row["quantity"]),
                material=str(row["material"]),
                slide_opening_m=row["slide_opening"],
                gas=str(row["gas"] or "none"),
                level=str(row["level"] or ""),
                value=value,
                low=low,
                high=high,
                unit=si_unit,
                method=str(row["method"] or ""),
                source=str(row["source"] or t.file),
                extra=row["_extra"],
            )
        )
    return tuple(out)


def read_descent_profiles(
    t: Table, materials: Mapping[str, Material], findings: list[Finding]
) -> tuple[DescentProfilePoint, ...]:
    out = []
    for row in _known_material(t, materials, findings):
        p = DescentProfilePoint(
            case_id=str(row["case_id"]),
            material=str(row["material"]),
            slide_opening_m=float(row["slide_opening"]),
            gas_flow_m3_s=float(row["gas_flow"]),
            level=str(row["level"]),
            level_height_m=float(row["level_height"]),
            x_m=float(row["x"]),
            v_m_s=float(row["v"]),
            v_std_m_s=row["v_std"],
            trial_index=as_int(row["trial_index"]),
            extra=row["_extra"],
        )
        bad = []
        if p.x_m < 0.0:
            bad.append("x_m < 0: profiles are folded at the symmetry axis (distance from it)")
        if not -0.05 <= p.v_m_s <= 0.5:
            bad.append(f"descent velocity {p.v_m_s:g} m/s outside -0.05-0.5 m/s")
        elif p.v_m_s < 0.0 and -p.v_m_s > (p.v_std_m_s or 0.0):
            # a bed only moves down; an upward reading beyond its own spread is a sign error
            bad.append(
                f"upward descent velocity {p.v_m_s:g} m/s (beyond its spread "
                f"{p.v_std_m_s or 0.0:g} m/s): downward is positive"
            )
        if p.v_std_m_s is not None and p.v_std_m_s < 0.0:
            bad.append("v_std_m_s is negative")
        for msg in bad:
            findings.append(Finding("warning", "implausible", t.file, row_where(row), msg))
        out.append(p)
    _group_conditions(
        out,
        key=lambda p: (p.case_id, p.level, round(p.x_m, 4)),
        value=lambda p: p.v_m_s,
        spread=lambda p: p.v_std_m_s or 0.0,
        file=t.file,
        label="case, level, x",
        findings=findings,
    )
    return tuple(out)


def check_unique_case_ids(tables: Iterable[Table], findings: list[Finding]) -> None:
    seen: dict[str, str] = {}
    for t in tables:
        ids_here: set[str] = set()
        for row in t.rows:
            cid = row.get("case_id")
            if not cid:
                continue
            cid = str(cid)
            if t.file == "descent_profile.csv":
                # many points per profile share one case_id; unique across files only
                if cid in ids_here:
                    continue
                ids_here.add(cid)
            if cid in seen:
                findings.append(
                    Finding(
                        "warning",
                        "duplicate",
                        t.file,
                        cid,
                        f"case_id also used in {seen[cid]}; case_id must be unique across files",
                    )
                )
            else:
                seen[cid] = t.file
