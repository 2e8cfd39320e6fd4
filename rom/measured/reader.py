"""The measured-data store: reader of the exchange format (reference README section 7).

A measured-data folder holds one CSV per kind of measurement with a header row, SI units in the
column names (``orifice_diameter_m``), one row per measured point and ``case_id`` unique across
files; ``material`` names a row of ``materials.csv``. This module reads any such folder:

- columns are matched by quantity and unit suffix; other units of the same dimension are
  converted to SI here, at the edge (``orifice_diameter_mm`` is accepted, ``_in`` is refused
  with the allowed units);
- extra columns are kept with each row;
- rows are joined with the materials (``materials.csv``, ``dem_contact_parameters.csv``,
  ``minimum_openings.csv``) into :class:`rom.case.Material` objects;
- data-quality problems (duplicate or conflicting conditions, values that cannot be read,
  implausible values, unknown materials) become :class:`Finding` objects, never crashes.
  Problems of structure (no ``materials.csv``, a required column missing, a unit that is not
  allowed) raise :class:`MeasuredDataError` naming the file and what is allowed.
"""

from __future__ import annotations

import csv
import math
import re
import tomllib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from rom.case import (
    CaseError,
    ContactParameters,
    Material,
    QuantilePSD,
    Rheology,
)
from rom.physics.correlations import ergun_pressure_gradient
from rom.physics.gas import air_density, air_viscosity

# --------------------------------------------------------------------------------------------
# Units
# --------------------------------------------------------------------------------------------

#: Unit suffixes accepted per dimension, with the factor (and offset) to SI.
UNITS: dict[str, dict[str, tuple[float, float]]] = {
    "length": {"m": (1.0, 0.0), "cm": (1e-2, 0.0), "mm": (1e-3, 0.0)},
    "velocity": {"m_s": (1.0, 0.0), "mm_s": (1e-3, 0.0), "cm_s": (1e-2, 0.0)},
    "mass_flow": {"kg_s": (1.0, 0.0), "kg_h": (1.0 / 3600.0, 0.0), "t_h": (1000.0 / 3600.0, 0.0)},
    "volume_flow": {
        "m3_s": (1.0, 0.0),
        "m3_h": (1.0 / 3600.0, 0.0),
        "l_s": (1e-3, 0.0),
        "dm3_s": (1e-3, 0.0),
        "l_min": (1e-3 / 60.0, 0.0),
    },
    "pressure": {"Pa": (1.0, 0.0), "kPa": (1e3, 0.0), "mbar": (100.0, 0.0), "bar": (1e5, 0.0)},
    "pressure_gradient": {"Pa_m": (1.0, 0.0), "kPa_m": (1e3, 0.0), "mbar_m": (100.0, 0.0)},
    "temperature": {"K": (1.0, 0.0), "C": (1.0, 273.15), "degC": (1.0, 273.15)},
    "density": {"kg_m3": (1.0, 0.0), "g_cm3": (1000.0, 0.0)},
    "time": {"s": (1.0, 0.0), "ms": (1e-3, 0.0)},
}

#: Units used in the free-text ``unit`` column of shaft_descent_summary.csv.
TEXT_UNITS: dict[str, tuple[str, float]] = {
    "m/s": ("m/s", 1.0),
    "mm/s": ("m/s", 1e-3),
    "cm/s": ("m/s", 1e-2),
    "m3/s": ("m3/s", 1.0),
    "dm3/s": ("m3/s", 1e-3),
    "l/s": ("m3/s", 1e-3),
    "m3/h": ("m3/s", 1.0 / 3600.0),
    "kg/s": ("kg/s", 1.0),
    "pa": ("Pa", 1.0),
    "pa/m": ("Pa/m", 1.0),
}

#: The standard deviations of D2.2 Table 2 are printed with unit [-]; the reference README
#: states they are most likely mbar/m. This factor converts them to Pa/m.
DP_STD_REPORTED_TO_PA_M = 100.0

SEVERITIES = ("warning", "info")


class MeasuredDataError(ValueError):
    """A measured-data folder or file cannot be read: the message says what and what is allowed."""


@dataclass(frozen=True)
class Finding:
    """A data-quality observation about one file or row.

    Attributes
    ----------
    severity : {"warning", "info"}
        ``warning``: a value is doubtful or a row could not be used; ``info``: how something
        was interpreted or estimated.
    kind : str
        ``duplicate``, ``conflict``, ``implausible``, ``unreadable``, ``unknown_material``,
        ``missing``, ``unit`` or ``interpretation``.
    file : str
        File name within the folder.
    where : str
        ``case_id``, material or line number.
    message : str
        What was found and why it matters.
    """

    severity: str
    kind: str
    file: str
    where: str
    message: str


# --------------------------------------------------------------------------------------------
# Row types
# --------------------------------------------------------------------------------------------

Extra = tuple[tuple[str, str], ...]


@dataclass(frozen=True)
class PressureDropPoint:
    """A measured pressure drop per unit bed height at one gas flow (tube_pressure_drop.csv)."""

    case_id: str
    material: str
    container_diameter_m: float
    bed_height_m: float
    gas: str
    gas_temperature_K: float
    gas_pressure_Pa: float
    gas_flow_m3_s: float
    dp_per_m_Pa_m: float
    dp_std_Pa_m: float | None
    n_repeats: int | None
    trial_index: int | None
    source: str
    extra: Extra = ()

    @property
    def superficial_velocity_m_s(self) -> float:
        """Gas flow divided by the tube cross-section [m/s]."""
        return self.gas_flow_m3_s / (0.25 * math.pi * self.container_diameter_m**2)

    @property
    def gas_density_kg_m3(self) -> float:
        """Air density at the measured state [kg/m^3]."""
        return air_density(self.gas_temperature_K, self.gas_pressure_Pa)

    @property
    def gas_viscosity_Pa_s(self) -> float:
        """Air viscosity at the measured temperature [Pa s]."""
        return air_viscosity(self.gas_temperature_K)


@dataclass(frozen=True)
class DischargePoint:
    """A measured discharge through a bottom orifice (tube_discharge.csv)."""

    case_id: str
    material: str
    container_diameter_m: float
    orifice_shape: str
    orifice_diameter_m: float
    gas_flow_m3_s: float
    air_velocity_in_bulk_m_s: float | None
    descent_rate_m_s: float | None
    mass_flow_kg_s: float
    trial_index: int | None
    source: str
    extra: Extra = ()

    @property
    def container_area_m2(self) -> float:
        """Tube cross-section [m^2]."""
        return 0.25 * math.pi * self.container_diameter_m**2

    @property
    def volume_flow_m3_s(self) -> float | None:
        """Bulk volume flow from the measured descent rate [m^3/s] (None if not measured)."""
        if self.descent_rate_m_s is None:
            return None
        return self.descent_rate_m_s * self.container_area_m2


@dataclass(frozen=True)
class MinimumOpening:
    """A measured arching limit (minimum_openings.csv)."""

    material: str
    container: str
    orifice_shape: str
    minimum_orifice_diameter_m: float
    source: str
    extra: Extra = ()


@dataclass(frozen=True)
class DescentSummary:
    """One of the few shaft figures the reports give in numbers (shaft_descent_summary.csv).

    ``value`` is in SI (``unit``); a reported range ``a-b`` gives ``low``/``high`` and its
    midpoint as ``value``; a bound ``<a`` gives ``high = a`` and ``value = None``.
    """

    quantity: str
    material: str
    slide_opening_m: float | None
    gas: str
    level: str
    value: float | None
    low: float | None
    high: float | None
    unit: str
    method: str
    source: str
    extra: Extra = ()


@dataclass(frozen=True)
class DescentProfilePoint:
    """A point of a measured descent profile (descent_profile.csv), folded at the axis."""

    case_id: str
    material: str
    slide_opening_m: float
    gas_flow_m3_s: float
    level: str
    level_height_m: float
    x_m: float
    v_m_s: float
    v_std_m_s: float | None
    trial_index: int | None
    extra: Extra = ()


@dataclass(frozen=True)
class MeasuredData:
    """Everything read from one measured-data folder, joined with the materials."""

    folder: str
    materials: Mapping[str, Material]
    material_notes: Mapping[str, str]
    pressure_drop: tuple[PressureDropPoint, ...]
    discharge: tuple[DischargePoint, ...]
    minimum_openings: tuple[MinimumOpening, ...]
    descent_summary: tuple[DescentSummary, ...]
    descent_profiles: tuple[DescentProfilePoint, ...]
    files: tuple[tuple[str, int], ...]
    findings: tuple[Finding, ...] = field(default=())

    def warnings(self) -> tuple[Finding, ...]:
        """Findings of severity ``warning``."""
        return tuple(f for f in self.findings if f.severity == "warning")


# --------------------------------------------------------------------------------------------
# Column schema
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Column:
    """A column of a measurement kind: base name and dimension (None: text or pure number)."""

    base: str
    dimension: str | None = None
    required: bool = True
    numeric: bool = True


_MATERIALS = (
    Column("material", numeric=False),
    Column("d50", "length"),
    Column("sphericity", required=False),
    Column("particle_density", "density", required=False),
    Column("bulk_density", "density", required=False),
    Column("bulk_porosity", required=False),
    Column("d10", "length", required=False),
    Column("d90", "length", required=False),
    Column("d32", "length", required=False),
    Column("size_distribution", required=False, numeric=False),
    Column("source", required=False, numeric=False),
    Column("note", required=False, numeric=False),
)
_CONTACTS = (
    Column("material", numeric=False),
    Column("pair", numeric=False),
    Column("friction_coefficient"),
    Column("collision_time", "time"),
    Column("restitution"),
    Column("stiffness_ratio_kappa"),
    Column("rolling_resistance", "length"),
    Column("source", required=False, numeric=False),
)
_MIN_OPENINGS = (
    Column("material", numeric=False),
    Column("container", numeric=False),
    Column("orifice_shape", numeric=False),
    Column("minimum_orifice_diameter", "length"),
    Column("meaning", required=False, numeric=False),
    Column("source", required=False, numeric=False),
)
_PRESSURE = (
    Column("case_id", numeric=False),
    Column("material", numeric=False),
    Column("container", required=False, numeric=False),
    Column("container_diameter", "length"),
    Column("bed_height", "length"),
    Column("gas", required=False, numeric=False),
    Column("gas_temperature", "temperature"),
    Column("gas_pressure", "pressure"),
    Column("gas_flow", "volume_flow"),
    Column("dp_per_m", "pressure_gradient"),
    Column("dp_std", "pressure_gradient", required=False),
    Column("dp_std_reported", required=False),
    Column("n_repeats", required=False),
    Column("trial_index", required=False),
    Column("source", required=False, numeric=False),
)
_DISCHARGE = (
    Column("case_id", numeric=False),
    Column("material", numeric=False),
    Column("container", required=False, numeric=False),
    Column("container_diameter", "length"),
    Column("orifice_shape", numeric=False),
    Column("orifice_diameter", "length"),
    Column("gas_flow", "volume_flow", required=False),
    Column("air_velocity_in_bulk", "velocity", required=False),
    Column("descent_rate", "velocity", required=False),
    Column("mass_flow", "mass_flow"),
    Column("trial_index", required=False),
    Column("source", required=False, numeric=False),
)
_SUMMARY = (
    Column("quantity", numeric=False),
    Column("material", numeric=False),
    Column("slide_opening", "length", required=False),
    Column("gas", required=False, numeric=False),
    Column("level", required=False, numeric=False),
    Column("value", numeric=False),
    Column("unit", numeric=False),
    Column("method", required=False, numeric=False),
    Column("source", required=False, numeric=False),
)
_PROFILE = (
    Column("case_id", numeric=False),
    Column("material", numeric=False),
    Column("slide_opening", "length"),
    Column("gas_flow", "volume_flow"),
    Column("level", numeric=False),
    Column("level_height", "length"),
    Column("x", "length"),
    Column("v", "velocity"),
    Column("v_std", "velocity", required=False),
    Column("trial_index", required=False),
)

#: File name -> columns of each known kind.
KINDS: dict[str, tuple[Column, ...]] = {
    "materials.csv": _MATERIALS,
    "dem_contact_parameters.csv": _CONTACTS,
    "minimum_openings.csv": _MIN_OPENINGS,
    "tube_pressure_drop.csv": _PRESSURE,
    "tube_discharge.csv": _DISCHARGE,
    "shaft_descent_summary.csv": _SUMMARY,
    "descent_profile.csv": _PROFILE,
}


@dataclass(frozen=True)
class _Table:
    file: str
    rows: tuple[dict[str, object], ...]  # base name -> SI value / text, plus "_line", "_extra"


def _match_columns(file: str, header: list[str], spec: tuple[Column, ...]) -> dict[str, tuple]:
    """Map each spec column to (header name, factor, offset); raise on missing/bad units."""
    mapping: dict[str, tuple] = {}
    used: set[str] = set()
    for col in spec:
        if col.dimension is None:
            if col.base in header:
                mapping[col.base] = (col.base, 1.0, 0.0)
                used.add(col.base)
            continue
        found = [
            (h, *UNITS[col.dimension][h[len(col.base) + 1 :]])
            for h in header
            if h.startswith(col.base + "_") and h[len(col.base) + 1 :] in UNITS[col.dimension]
        ]
        if len(found) > 1:
            raise MeasuredDataError(
                f"{file}: quantity {col.base!r} appears in several columns "
                f"({', '.join(f[0] for f in found)}); give it once"
            )
        if found:
            mapping[col.base] = found[0]
            used.add(found[0][0])
    for col in spec:
        if col.required and col.base not in mapping:
            allowed = (
                ", ".join(f"{col.base}_{u}" for u in UNITS[col.dimension])
                if col.dimension
                else col.base
            )
            near = [h for h in header if h.startswith(col.base) and h not in used]
            hint = f"; found {', '.join(near)} (unit not allowed)" if near else ""
            raise MeasuredDataError(
                f"{file}: required column for {col.base!r} is missing{hint}; allowed: {allowed}"
            )
    return mapping


def _read_table(
    folder: Path, file: str, findings: list[Finding], *, required_file: bool = False
) -> _Table | None:
    path = folder / file
    if not path.is_file():
        if required_file:
            raise MeasuredDataError(
                f"{folder}: {file} is missing; a measured-data folder needs it "
                f"(known files: {', '.join(KINDS)})"
            )
        return None
    spec = KINDS[file]
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            reader = csv.reader(fh)
            header = [h.strip() for h in next(reader, [])]
            lines = list(reader)
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise MeasuredDataError(f"{path}: cannot be read as CSV: {exc}") from exc
    if not header:
        raise MeasuredDataError(f"{path}: empty file; a header row is needed")
    mapping = _match_columns(file, header, spec)
    used = {m[0] for m in mapping.values()}
    extras = [h for h in header if h not in used]
    rows: list[dict[str, object]] = []
    for lineno, cells in enumerate(lines, start=2):
        if not any(c.strip() for c in cells):
            continue
        if len(cells) != len(header):
            findings.append(
                Finding(
                    "warning",
                    "unreadable",
                    file,
                    f"line {lineno}",
                    f"{len(cells)} cells for {len(header)} columns; row skipped",
                )  # fmt: skip
            )
            continue
        raw = dict(zip(header, (c.strip() for c in cells), strict=False))
        row: dict[str, object] = {"_line": lineno}
        ok = True
        for col in spec:
            if col.base not in mapping:
                row[col.base] = None
                continue
            name, factor, offset = mapping[col.base]
            text = raw[name]
            if not col.numeric:
                row[col.base] = text if text else None
                if col.required and not text:
                    ok = False
                    findings.append(
                        Finding(
                            "warning",
                            "unreadable",
                            file,
                            f"line {lineno}",
                            f"required {name} is empty; row skipped",
                        )  # fmt: skip
                    )
                continue
            if not text:
                row[col.base] = None
                if col.required:
                    ok = False
                    findings.append(
                        Finding(
                            "warning",
                            "missing",
                            file,
                            f"line {lineno}",
                            f"required value {name} is empty; row skipped",
                        )  # fmt: skip
                    )
                continue
            try:
                value = float(text)
            except ValueError:
                ok = False
                findings.append(
                    Finding(
                        "warning",
                        "unreadable",
                        file,
                        f"line {lineno}",
                        f"{name} = {text!r} is not a number; row skipped",
                    )  # fmt: skip
                )
                continue
            if not math.isfinite(value):
                ok = False
                findings.append(
                    Finding(
                        "warning",
                        "unreadable",
                        file,
                        f"line {lineno}",
                        f"{name} = {text!r} is not finite; row skipped",
                    )  # fmt: skip
                )
                continue
            row[col.base] = value * factor + offset
        row["_extra"] = tuple((h, raw[h]) for h in extras)
        if ok:
            rows.append(row)
    return _Table(file, tuple(rows))


def _where(row: Mapping[str, object]) -> str:
    cid = row.get("case_id")
    return str(cid) if cid else f"line {row['_line']}"


def _int(value: object) -> int | None:
    return None if value is None else int(round(float(value)))  # type: ignore[arg-type]


# --------------------------------------------------------------------------------------------
# Materials
# --------------------------------------------------------------------------------------------


def _rheology_defaults() -> dict[str, Rheology]:
    text = resources.files("rom.case").joinpath("data/rheology_defaults.toml").read_text("utf-8")
    out: dict[str, Rheology] = {}
    for name, entry in tomllib.loads(text).items():
        src = entry["source"]
        out[name] = Rheology(
            internal_friction_angle_rad=math.radians(entry["internal_friction_angle_deg"]),
            plastic_viscosity_Pa_s=entry["plastic_viscosity_Pa_s"],
            papanastasiou_m_s=entry["papanastasiou_m_s"],
            wall_slip_length_m=entry["wall_slip_length_m"],
            sources=tuple(
                (k, src)
                for k in (
                    "internal_friction_angle_rad",
                    "plastic_viscosity_Pa_s",
                    "papanastasiou_m_s",
                    "wall_slip_length_m",
                )
            ),
        )
    return out


#: Rheology used for a material without built-in defaults (documented starting point).
GENERIC_RHEOLOGY_SOURCE = "assumed: generic starting point (Rheology defaults), to be calibrated"

PAIRS = {"particle-particle": "contact_pp", "particle-wall": "contact_pw"}


def _build_materials(
    mat_t: _Table,
    contact_t: _Table | None,
    minopen_t: _Table | None,
    findings: list[Finding],
) -> tuple[dict[str, Material], dict[str, str]]:
    rheo = _rheology_defaults()
    contacts: dict[str, dict[str, ContactParameters]] = {}
    if contact_t is not None:
        for row in contact_t.rows:
            name, pair = str(row["material"]), str(row["pair"])
            if pair not in PAIRS:
                findings.append(
                    Finding(
                        "warning",
                        "unreadable",
                        contact_t.file,
                        f"line {row['_line']}",
                        f"pair {pair!r} is not one of {', '.join(PAIRS)}; row skipped",
                    )  # fmt: skip
                )
                continue
            if pair in contacts.get(name, {}):
                findings.append(
                    Finding(
                        "warning",
                        "duplicate",
                        contact_t.file,
                        f"{name} {pair}",
                        "pair given twice; the first row is used",
                    )  # fmt: skip
                )
                continue
            try:
                cp = ContactParameters(
                    friction=float(row["friction_coefficient"]),  # type: ignore[arg-type]
                    collision_time_s=float(row["collision_time"]),  # type: ignore[arg-type]
                    restitution=float(row["restitution"]),  # type: ignore[arg-type]
                    stiffness_ratio=float(row["stiffness_ratio_kappa"]),  # type: ignore[arg-type]
                    rolling_resistance=float(row["rolling_resistance"]),  # type: ignore[arg-type]
                    source=str(row["source"] or contact_t.file),
                )
            except CaseError as exc:
                findings.append(
                    Finding(
                        "warning",
                        "implausible",
                        contact_t.file,
                        f"{name} {pair}",
                        f"{exc}; row skipped",
                    )  # fmt: skip
                )
                continue
            contacts.setdefault(name, {})[pair] = cp
    min_open: dict[str, float] = {}
    if minopen_t is not None:
        for row in minopen_t.rows:
            if row["container"] == "tube" and row["orifice_shape"] == "circle":
                min_open[str(row["material"])] = float(row["minimum_orifice_diameter"])  # type: ignore[arg-type]

    materials: dict[str, Material] = {}
    notes: dict[str, str] = {}
    for row in mat_t.rows:
        name = str(row["material"])
        where = name
        if name in materials:
            findings.append(
                Finding(
                    "warning", "duplicate", mat_t.file, where, "material given twice; first kept"
                )
            )
            continue
        src = str(row["source"] or mat_t.file)
        sources: dict[str, str] = {}
        rho_p = row["particle_density"]
        rho_b = row["bulk_density"]
        eps = row["bulk_porosity"]
        if rho_p is not None:
            sources["particle_density_kg_m3"] = src
        if eps is not None:
            sources["bulk_porosity"] = src
        if rho_p is None and rho_b is not None and eps is not None:
            rho_p = float(rho_b) / (1.0 - float(eps))  # type: ignore[arg-type]
            sources["particle_density_kg_m3"] = f"derived as bulk_density/(1-porosity) from {src}"
            findings.append(
                Finding(
                    "info",
                    "interpretation",
                    mat_t.file,
                    where,
                    "particle density derived from bulk density and porosity",
                )
            )
        elif eps is None and rho_b is not None and rho_p is not None:
            eps = 1.0 - float(rho_b) / float(rho_p)  # type: ignore[arg-type]
            sources["bulk_porosity"] = f"derived as 1 - bulk/particle density from {src}"
            findings.append(
                Finding(
                    "info",
                    "interpretation",
                    mat_t.file,
                    where,
                    "porosity derived from bulk and particle density",
                )
            )
        elif rho_b is not None and rho_p is not None and eps is not None:
            implied = float(rho_p) * (1.0 - float(eps))  # type: ignore[arg-type]
            if abs(implied - float(rho_b)) > 0.02 * float(rho_b):  # type: ignore[arg-type]
                findings.append(
                    Finding(
                        "warning",
                        "conflict",
                        mat_t.file,
                        where,
                        f"bulk density {rho_b:g} kg/m3 differs from particle density x "
                        f"(1 - porosity) = {implied:.4g} kg/m3 by more than 2 %",
                    )  # fmt: skip
                )
        missing = [
            label
            for label, value in (("particle density", rho_p), ("bulk porosity", eps))
            if value is None
        ]
        if missing:
            findings.append(
                Finding(
                    "info",
                    "missing",
                    mat_t.file,
                    where,
                    f"{' and '.join(missing)} not measured: models that need them must "
                    f"calibrate or estimate them and say so",
                )  # fmt: skip
            )
        psd = None
        d10, d90, d32 = row["d10"], row["d90"], row["d32"]
        if d10 is not None or d90 is not None or d32 is not None:
            try:
                psd = QuantilePSD(
                    d50_m=float(row["d50"]),  # type: ignore[arg-type]
                    d10_m=None if d10 is None else float(d10),  # type: ignore[arg-type]
                    d90_m=None if d90 is None else float(d90),  # type: ignore[arg-type]
                    d32_m=None if d32 is None else float(d32),  # type: ignore[arg-type]
                )
                sources["size_distribution"] = src
            except CaseError as exc:
                findings.append(
                    Finding(
                        "warning",
                        "implausible",
                        mat_t.file,
                        where,
                        f"size distribution: {exc}; ignored",
                    )
                )
        if row["size_distribution"]:
            sources.setdefault("size_distribution", f"{row['size_distribution']} ({src})")
        sources["d50_m"] = src
        sphericity = 1.0 if row["sphericity"] is None else float(row["sphericity"])  # type: ignore[arg-type]
        sources["sphericity"] = src if row["sphericity"] is not None else "assumed spherical"
        cps = contacts.get(name, {})
        if name in min_open:
            sources["minimum_circular_opening_m"] = "minimum_openings.csv"
        rh = rheo.get(name)
        if rh is None:
            rh = Rheology(sources=tuple((k, GENERIC_RHEOLOGY_SOURCE) for k in (
                "internal_friction_angle_rad", "plastic_viscosity_Pa_s",
                "papanastasiou_m_s", "wall_slip_length_m")))  # fmt: skip
        try:
            mat = Material(
                name=name,
                d50_m=float(row["d50"]),  # type: ignore[arg-type]
                sphericity=sphericity,
                particle_density_kg_m3=None if rho_p is None else float(rho_p),  # type: ignore[arg-type]
                bulk_porosity=None if eps is None else float(eps),  # type: ignore[arg-type]
                size_distribution=psd,
                contact_pp=cps.get("particle-particle"),
                contact_pw=cps.get("particle-wall"),
                rheology=rh,
                minimum_circular_opening_m=min_open.get(name),
                sources=tuple(sorted(sources.items())),
            )
        except CaseError as exc:
            findings.append(
                Finding("warning", "implausible", mat_t.file, where, f"{exc}; material skipped")
            )
            continue
        materials[name] = mat
        if row["note"]:
            notes[name] = str(row["note"])
    for name in contacts:
        if name not in materials:
            findings.append(
                Finding(
                    "warning",
                    "unknown_material",
                    "dem_contact_parameters.csv",
                    name,
                    "contact parameters for a material not in materials.csv",
                )  # fmt: skip
            )
    _check_contacts(materials, findings)
    return materials, notes


def _check_contacts(materials: Mapping[str, Material], findings: list[Finding]) -> None:
    """Rolling lengths larger than the particle radius cannot be lengths: flag them."""
    for name, mat in materials.items():
        radius = 0.5 * mat.d50_m
        for pair, cp in (("particle-particle", mat.contact_pp), ("particle-wall", mat.contact_pw)):
            if cp is None:
                continue
            if cp.rolling_resistance > radius:
                findings.append(
                    Finding(
                        "warning",
                        "implausible",
                        "dem_contact_parameters.csv",
                        f"{name} {pair}",
                        f"rolling_resistance_m = {cp.rolling_resistance:g} m exceeds the particle "
                        f"radius {radius * 1e3:.3g} mm: not plausible as a rolling length; most "
                        f"likely a dimensionless rolling-friction coefficient mu_r "
                        f"(torque = mu_r R F_n)",
                    )  # fmt: skip
                )


# --------------------------------------------------------------------------------------------
# Measurements
# --------------------------------------------------------------------------------------------


def _known_material(
    table: _Table, materials: Mapping[str, Material], findings: list[Finding]
) -> list[dict[str, object]]:
    kept = []
    for row in table.rows:
        if row["material"] not in materials:
            findings.append(
                Finding(
                    "warning",
                    "unknown_material",
                    table.file,
                    _where(row),
                    f"material {row['material']!r} is not in materials.csv (known: "
                    f"{', '.join(sorted(materials))}); row kept but cannot be modelled",
                )  # fmt: skip
            )
        kept.append(row)
    return kept


def _group_conditions(
    rows: Iterable[object],
    key: Callable[[object], tuple],
    value: Callable[[object], float],
    spread: Callable[[object], float],
    file: str,
    label: str,
    findings: list[Finding],
) -> None:
    """Rows with the same condition: duplicate if values agree within 2 sigma, else conflict."""
    groups: dict[tuple, list[object]] = {}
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
                )  # fmt: skip
            )


def _flag_copies(
    rows: Iterable[object],
    value: Callable[[object], float],
    file: str,
    label: str,
    findings: list[Finding],
) -> None:
    """Identical values for different materials hint at a transcription copy (D2.2 Table 5)."""
    seen: dict[float, object] = {}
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
                )  # fmt: skip
            )
        seen.setdefault(v, r)


#: Plausibility window for a measured packed-bed pressure drop relative to Ergun at the
#: material's porosity: outside a factor of 3 a unit or transcription error is likelier than
#: physics (porosity +-0.05 moves Ergun by about a factor 1.6; FEM_NOTES).
ERGUN_PLAUSIBLE_FACTOR = 3.0
#: Relative deviation that makes a derived bulk density or porosity doubtful.
CONSISTENCY_TOLERANCE = 0.20


def _pressure_drop(
    t: _Table, materials: Mapping[str, Material], findings: list[Finding]
) -> tuple[PressureDropPoint, ...]:
    pts: list[PressureDropPoint] = []
    for row in _known_material(t, materials, findings):
        std = row["dp_std"]
        if std is None and row["dp_std_reported"] is not None:
            std = float(row["dp_std_reported"]) * DP_STD_REPORTED_TO_PA_M  # type: ignore[arg-type]
        p = PressureDropPoint(
            case_id=str(row["case_id"]),
            material=str(row["material"]),
            container_diameter_m=float(row["container_diameter"]),  # type: ignore[arg-type]
            bed_height_m=float(row["bed_height"]),  # type: ignore[arg-type]
            gas=str(row["gas"] or "air"),
            gas_temperature_K=float(row["gas_temperature"]),  # type: ignore[arg-type]
            gas_pressure_Pa=float(row["gas_pressure"]),  # type: ignore[arg-type]
            gas_flow_m3_s=float(row["gas_flow"]),  # type: ignore[arg-type]
            dp_per_m_Pa_m=float(row["dp_per_m"]),  # type: ignore[arg-type]
            dp_std_Pa_m=std,  # type: ignore[arg-type]
            n_repeats=_int(row["n_repeats"]),
            trial_index=_int(row["trial_index"]),
            source=str(row["source"] or t.file),
            extra=row["_extra"],  # type: ignore[arg-type]
        )
        bad = _implausible_state(p.gas_temperature_K, p.gas_pressure_Pa)
        if p.gas != "air":
            bad.append(f"gas {p.gas!r}: only air properties are implemented")
        if p.dp_per_m_Pa_m <= 0.0 or p.gas_flow_m3_s <= 0.0:
            bad.append("pressure drop and gas flow must be positive")
        mat = materials.get(p.material)
        if not bad and mat is not None and mat.bulk_porosity is not None:
            ergun = float(
                ergun_pressure_gradient(
                    p.superficial_velocity_m_s,
                    mat.effective_diameter_m,
                    mat.bulk_porosity,
                    p.gas_density_kg_m3,
                    p.gas_viscosity_Pa_s,
                )  # fmt: skip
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
            )  # fmt: skip
        )
    _group_conditions(
        pts,
        key=lambda p: (
            p.material,
            round(p.container_diameter_m, 4),
            p.gas,
            round(p.gas_flow_m3_s * 3600.0 / 5.0),
        ),  # type: ignore[attr-defined]
        value=lambda p: p.dp_per_m_Pa_m,  # type: ignore[attr-defined]
        spread=lambda p: p.dp_std_Pa_m or 0.02 * p.dp_per_m_Pa_m,  # type: ignore[attr-defined]
        file=t.file,
        label="material, tube, gas flow within 5 m3/h",
        findings=findings,
    )
    _flag_copies(pts, lambda p: p.dp_per_m_Pa_m, t.file, "pressure drop [Pa/m]", findings)  # type: ignore[attr-defined]
    return tuple(pts)


def _implausible_state(temperature_K: float, pressure_Pa: float) -> list[str]:
    out = []
    if not 200.0 <= temperature_K <= 1500.0:
        out.append(f"gas temperature {temperature_K:g} K outside 200-1500 K")
    if not 5e4 <= pressure_Pa <= 1e6:
        out.append(f"gas pressure {pressure_Pa:g} Pa outside 0.5-10 bar")
    return out


def _discharge(
    t: _Table, materials: Mapping[str, Material], findings: list[Finding]
) -> tuple[DischargePoint, ...]:
    pts: list[DischargePoint] = []
    for row in _known_material(t, materials, findings):
        p = DischargePoint(
            case_id=str(row["case_id"]),
            material=str(row["material"]),
            container_diameter_m=float(row["container_diameter"]),  # type: ignore[arg-type]
            orifice_shape=str(row["orifice_shape"]),
            orifice_diameter_m=float(row["orifice_diameter"]),  # type: ignore[arg-type]
            gas_flow_m3_s=float(row["gas_flow"] or 0.0),  # type: ignore[arg-type]
            air_velocity_in_bulk_m_s=row["air_velocity_in_bulk"],  # type: ignore[arg-type]
            descent_rate_m_s=row["descent_rate"],  # type: ignore[arg-type]
            mass_flow_kg_s=float(row["mass_flow"]),  # type: ignore[arg-type]
            trial_index=_int(row["trial_index"]),
            source=str(row["source"] or t.file),
            extra=row["_extra"],  # type: ignore[arg-type]
        )
        bad: list[str] = []
        if p.orifice_shape not in ("circle", "slot"):
            bad.append(f"orifice_shape {p.orifice_shape!r} is not one of circle, slot")
        if p.mass_flow_kg_s <= 0.0:
            bad.append("mass flow must be positive")
        if p.orifice_diameter_m >= p.container_diameter_m:
            bad.append("orifice is not smaller than the container")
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
        ),  # type: ignore[attr-defined]
        value=lambda p: p.mass_flow_kg_s,  # type: ignore[attr-defined]
        spread=lambda p: 0.02 * p.mass_flow_kg_s,  # type: ignore[attr-defined]
        file=t.file,
        label="material, tube, orifice, gas flow within 5 m3/h",
        findings=findings,
    )
    return tuple(pts)


def _minimum_openings(
    t: _Table, materials: Mapping[str, Material], findings: list[Finding]
) -> tuple[MinimumOpening, ...]:
    out = []
    for row in _known_material(t, materials, findings):
        m = MinimumOpening(
            material=str(row["material"]),
            container=str(row["container"]),
            orifice_shape=str(row["orifice_shape"]),
            minimum_orifice_diameter_m=float(row["minimum_orifice_diameter"]),  # type: ignore[arg-type]
            source=str(row["source"] or t.file),
            extra=row["_extra"],  # type: ignore[arg-type]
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
                    )  # fmt: skip
                )
        out.append(m)
    return tuple(out)


_RANGE = re.compile(r"^\s*([0-9.eE+-]+)\s*-\s*([0-9.eE+]+)\s*$")
_BOUND = re.compile(r"^\s*<\s*([0-9.eE+-]+)\s*$")


def _descent_summary(
    t: _Table, materials: Mapping[str, Material], findings: list[Finding]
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
                )  # fmt: skip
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
                )  # fmt: skip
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
                slide_opening_m=row["slide_opening"],  # type: ignore[arg-type]
                gas=str(row["gas"] or "none"),
                level=str(row["level"] or ""),
                value=value,
                low=low,
                high=high,
                unit=si_unit,
                method=str(row["method"] or ""),
                source=str(row["source"] or t.file),
                extra=row["_extra"],  # type: ignore[arg-type]
            )
        )
    return tuple(out)


def _descent_profiles(
    t: _Table, materials: Mapping[str, Material], findings: list[Finding]
) -> tuple[DescentProfilePoint, ...]:
    out = []
    for row in _known_material(t, materials, findings):
        p = DescentProfilePoint(
            case_id=str(row["case_id"]),
            material=str(row["material"]),
            slide_opening_m=float(row["slide_opening"]),  # type: ignore[arg-type]
            gas_flow_m3_s=float(row["gas_flow"]),  # type: ignore[arg-type]
            level=str(row["level"]),
            level_height_m=float(row["level_height"]),  # type: ignore[arg-type]
            x_m=float(row["x"]),  # type: ignore[arg-type]
            v_m_s=float(row["v"]),  # type: ignore[arg-type]
            v_std_m_s=row["v_std"],  # type: ignore[arg-type]
            trial_index=_int(row["trial_index"]),
            extra=row["_extra"],  # type: ignore[arg-type]
        )
        bad = []
        if p.x_m < 0.0:
            bad.append("x_m < 0: profiles are folded at the symmetry axis (distance from it)")
        if not -0.05 <= p.v_m_s <= 0.5:
            bad.append(f"descent velocity {p.v_m_s:g} m/s outside -0.05-0.5 m/s")
        if p.v_std_m_s is not None and p.v_std_m_s < 0.0:
            bad.append("v_std_m_s is negative")
        for msg in bad:
            findings.append(Finding("warning", "implausible", t.file, _where(row), msg))
        out.append(p)
    _group_conditions(
        out,
        key=lambda p: (p.case_id, p.level, round(p.x_m, 4)),  # type: ignore[attr-defined]
        value=lambda p: p.v_m_s,  # type: ignore[attr-defined]
        spread=lambda p: p.v_std_m_s or 0.0,  # type: ignore[attr-defined]
        file=t.file,
        label="case, level, x",
        findings=findings,
    )
    return tuple(out)


def _unique_case_ids(tables: Iterable[_Table], findings: list[Finding]) -> None:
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
                    )  # fmt: skip
                )
            else:
                seen[cid] = t.file


def load_measured(folder: str | Path) -> MeasuredData:
    """Read a measured-data folder in the exchange format.

    Parameters
    ----------
    folder : str or Path
        Folder holding ``materials.csv`` and any of the other known CSV files.

    Returns
    -------
    MeasuredData
        Typed rows in SI units, materials, and the findings.

    Raises
    ------
    MeasuredDataError
        The folder or ``materials.csv`` is missing, or a file lacks a required column or uses a
        unit that is not allowed.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise MeasuredDataError(f"{folder} is not a folder")
    findings: list[Finding] = []
    known = set(KINDS)
    for path in sorted(folder.glob("*.csv")):
        if path.name not in known:
            findings.append(
                Finding(
                    "info",
                    "unknown_file",
                    path.name,
                    "-",
                    f"not a known kind (known: {', '.join(KINDS)}); not read",
                )  # fmt: skip
            )
    mat_t = _read_table(folder, "materials.csv", findings, required_file=True)
    assert mat_t is not None
    contact_t = _read_table(folder, "dem_contact_parameters.csv", findings)
    minopen_t = _read_table(folder, "minimum_openings.csv", findings)
    materials, notes = _build_materials(mat_t, contact_t, minopen_t, findings)
    tables = {
        name: _read_table(folder, name, findings)
        for name in (
            "tube_pressure_drop.csv",
            "tube_discharge.csv",
            "shaft_descent_summary.csv",
            "descent_profile.csv",
        )
    }
    pd_t, dis_t, sum_t, prof_t = tables.values()
    data = MeasuredData(
        folder=str(folder),
        materials=materials,
        material_notes=notes,
        pressure_drop=_pressure_drop(pd_t, materials, findings) if pd_t else (),
        discharge=_discharge(dis_t, materials, findings) if dis_t else (),
        minimum_openings=_minimum_openings(minopen_t, materials, findings) if minopen_t else (),
        descent_summary=_descent_summary(sum_t, materials, findings) if sum_t else (),
        descent_profiles=_descent_profiles(prof_t, materials, findings) if prof_t else (),
        files=tuple(
            (t.file, len(t.rows))
            for t in (mat_t, contact_t, minopen_t, pd_t, dis_t, sum_t, prof_t)
            if t is not None
        ),
        findings=(),
    )
    _unique_case_ids([t for t in (pd_t, dis_t, prof_t) if t is not None], findings)
    return MeasuredData(**{**data.__dict__, "findings": tuple(findings)})


def builtin_data() -> MeasuredData:
    """The materials shipped with shaftrom (rom/data: copies of the shared measured tables)."""
    with resources.as_file(resources.files("rom.case").joinpath("data")) as path:
        return load_measured(path)


def builtin_material(name: str) -> Material:
    """A built-in material by name (``wood_12``, ``wood_15``, ``clay``, ``dr_pellet``)."""
    mats = builtin_data().materials
    if name not in mats:
        raise CaseError(f"unknown material {name!r}; built-in: {', '.join(sorted(mats))}")
    return mats[name]
