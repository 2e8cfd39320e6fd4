"""Schema of the measured-data exchange format: units, column specs, typed rows and findings."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from rom.case import Material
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

#: Physically possible SI values per dimension (inclusive), applied to every numeric column:
#: a value outside is a unit or transcription error and its row is skipped with a warning.
#: Wide on purpose (a lab rig to an industrial shaft); plausibility is judged later per kind.
PHYSICAL_RANGE: dict[str, tuple[float, float]] = {
    "length": (-100.0, 100.0),  # positions may be signed; sizes are in POSITIVE_COLUMNS
    "velocity": (-10.0, 10.0),
    "mass_flow": (0.0, 1e4),
    "volume_flow": (0.0, 100.0),
    "pressure": (0.0, 1e8),
    "pressure_gradient": (0.0, 1e8),
    "temperature": (0.0, 5000.0),
    "density": (0.0, 3e4),
    "time": (0.0, 1e6),
}
#: Columns whose value must be strictly positive (sizes, densities, absolute gas state, the
#: measured discharge and pressure drop that errors are relative to): a zero would divide the
#: models or the relative errors by zero.
POSITIVE_COLUMNS = frozenset(
    {
        "d50",
        "d10",
        "d90",
        "d32",
        "particle_density",
        "bulk_density",
        "container_diameter",
        "bed_height",
        "orifice_diameter",
        "minimum_orifice_diameter",
        "gas_temperature",
        "gas_pressure",
        "collision_time",
        "level_height",
        "mass_flow",
        "dp_per_m",
        "slide_opening",
    }
)
#: Largest magnitude of a dimensionless column (porosity, sphericity, friction, ...).
DIMENSIONLESS_MAX = 1e6
#: Readings of a ``_C``/``_degC`` gas-temperature column in this window (K) look like Kelvin
#: values: the rig runs at ambient temperature, 250-350 degC air is not plausible there.
KELVIN_IN_CELSIUS_K = (250.0 + 273.15, 350.0 + 273.15)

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

#: The standard deviations of D2.2 Table 2 are printed with unit [-]; read as mbar/m, the
#: likeliest unit, they are converted to Pa/m by this factor.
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
