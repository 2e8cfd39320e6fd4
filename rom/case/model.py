"""The one case model: geometry, material and operating point of a shaft or tube experiment.

Everything a solver needs to know about *what* is simulated is defined here, once, as frozen
dataclasses in SI units; each engine (``fem_core``, ``dem_core``) gets its inputs through a
one-way translation in ``rom``. Numerics (mesh size, time-step safety, tolerances) are not part
of the case. Cross-checks that need several objects (an opening below the arching limit,
particles too large for the demonstrator) run in :class:`Case`.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, ClassVar

import tomli_w

from rom.case.codec import CaseFormatError, content_hash, from_dict, to_dict
from rom.case.geometry import ShaftGeometry, TubeGeometry
from rom.case.material import Material
from rom.case.validate import CaseError, check_sources, require
from rom.case.walls import WallFriction
from rom.physics.gas import T_RANGE_K, air_density, air_viscosity

#: Largest particle size the demonstrator accepts [m] ("< 20 mm" in its specification).
DEMONSTRATOR_MAX_PARTICLE_M = 0.020


@dataclass(frozen=True)
class OperatingPoint:
    """How the rig is run: slide opening, gas flow and state, discharge rate.

    Parameters
    ----------
    slide_opening_m : float
        Width of the slot outlet (shaft) or diameter of the orifice (tube) [m].
    gas_flow_m3_s : float
        Volumetric gas flow at the inlet state [m^3/s] (0: no gas).
    gas_temperature_K : float
        Gas temperature [K].
    gas_pressure_Pa : float
        Absolute gas pressure [Pa].
    discharge_rate_m3_s : float or None
        Imposed bulk volume discharge [m^3/s]. None only with ``discharge_model =
        "beverloo_slot"`` (or for a tube case, whose gas solve needs no discharge): a shaft
        case file without it is refused.
    discharge_model : {"beverloo_slot"} or None
        ``"beverloo_slot"``: no imposed discharge, the Beverloo estimate for the slot (it
        over-predicts the demonstrator several times); None: the discharge is imposed.
    sources : tuple of (field, source)
        Provenance of the values.
    """

    DISCHARGE_MODELS: ClassVar[tuple[str, ...]] = ("beverloo_slot",)

    slide_opening_m: float = 0.106
    gas_flow_m3_s: float = 0.0
    gas_temperature_K: float = 293.15
    gas_pressure_Pa: float = 101325.0
    discharge_rate_m3_s: float | None = None
    discharge_model: str | None = None
    sources: tuple[tuple[str, str], ...] = ()

    def __post_init__(self) -> None:
        o = "OperatingPoint"
        require(o, "slide_opening_m", self.slide_opening_m, 0.0, 10.0, "m")
        require(o, "gas_flow_m3_s", self.gas_flow_m3_s, 0.0, 1e3, "m3/s", lo_inclusive=True)
        require(o, "gas_temperature_K", self.gas_temperature_K, *T_RANGE_K, "K")
        require(o, "gas_pressure_Pa", self.gas_pressure_Pa, 1e3, 1e7, "Pa")
        if self.discharge_rate_m3_s is not None:
            require(o, "discharge_rate_m3_s", self.discharge_rate_m3_s, 0.0, 100.0, "m3/s")
        if self.discharge_model is not None:
            if self.discharge_model not in self.DISCHARGE_MODELS:
                raise CaseError(
                    f"{o}.discharge_model = {self.discharge_model!r} is not one of "
                    f"{self.DISCHARGE_MODELS} (leave it out to impose discharge_rate_m3_s)"
                )
            if self.discharge_rate_m3_s is not None:
                raise CaseError(
                    f"{o}: give discharge_rate_m3_s or discharge_model = "
                    f"{self.discharge_model!r}, not both"
                )
        check_sources(o, self, self.sources)

    @property
    def gas_density_kg_m3(self) -> float:
        """Gas (air) density from the ideal-gas law [kg/m^3]."""
        return air_density(self.gas_temperature_K, self.gas_pressure_Pa)

    @property
    def gas_viscosity_Pa_s(self) -> float:
        """Gas (air) dynamic viscosity by Sutherland's law [Pa s]."""
        return air_viscosity(self.gas_temperature_K)


@dataclass(frozen=True)
class Case:
    """A complete case: geometry (shaft or tube), material and operating point.

    Cross-checks on construction: the opening must not exceed the geometry's outlet and must lie
    above the material's arching limit; demonstrator particles must be smaller than 20 mm.
    ``walls``: Coulomb wall-friction angles per wall kind (None: the built-in table of the
    material, :func:`rom.case.walls.builtin_wall_friction`, when a solver needs them).
    """

    name: str
    geometry: ShaftGeometry | TubeGeometry
    material: Material
    operating: OperatingPoint
    walls: WallFriction | None = None

    def __post_init__(self) -> None:
        op, mat, geo = self.operating, self.material, self.geometry
        if isinstance(geo, ShaftGeometry):
            shape = "slot"
            if op.slide_opening_m > geo.hopper_outlet_width_m:
                raise CaseError(
                    f"OperatingPoint.slide_opening_m = {op.slide_opening_m:g} m exceeds the "
                    f"hopper bottom gap ShaftGeometry.hopper_outlet_width_m = "
                    f"{geo.hopper_outlet_width_m:g} m; allowed: (arching limit, gap]"
                )
            if mat.largest_particle_m >= DEMONSTRATOR_MAX_PARTICLE_M:
                raise CaseError(
                    f"Material[{mat.name}] largest particle {mat.largest_particle_m * 1e3:g} mm: "
                    f"the demonstrator takes particles below "
                    f"{DEMONSTRATOR_MAX_PARTICLE_M * 1e3:g} mm"
                )
        else:
            shape = "circle"
            if op.slide_opening_m >= geo.inner_diameter_m:
                raise CaseError(
                    f"OperatingPoint.slide_opening_m = {op.slide_opening_m:g} m must be smaller "
                    f"than the tube diameter {geo.inner_diameter_m:g} m"
                )
        limit, how = mat.minimum_opening_m(shape)
        if op.slide_opening_m < limit:
            raise CaseError(
                f"OperatingPoint.slide_opening_m = {op.slide_opening_m * 1e3:g} mm is below the "
                f"arching limit {limit * 1e3:g} mm of {mat.name} for a {shape} outlet ({how}); "
                f"smaller openings form stable arches"
            )

    @property
    def hash(self) -> str:
        """Stable SHA-256 content hash of the whole case."""
        return content_hash(self)

    def with_(self, **changes: Any) -> Case:
        """Copy with top-level fields replaced (validated again)."""
        return replace(self, **changes)

    # -- TOML --------------------------------------------------------------------------------
    def to_toml(self) -> str:
        """TOML text of the case (SI units, field names carry the unit)."""
        return tomli_w.dumps(to_dict(self))

    def save(self, path: str | Path) -> Path:
        """Write the case as TOML to ``path``."""
        path = Path(path)
        path.write_text(self.to_toml(), encoding="utf-8")
        return path

    @classmethod
    def from_toml(cls, text: str, *, origin: str = "<string>") -> Case:
        """Parse a case from TOML text; errors name the origin and the offending key."""
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise CaseFormatError(f"{origin}: not valid TOML: {exc}") from exc
        try:
            _check_required_file_keys(data)
            return from_dict(cls, data, "")
        except CaseFormatError as exc:
            raise CaseFormatError(f"{origin}: {exc}") from exc
        except CaseError as exc:
            raise CaseError(f"{origin}: {exc}") from exc

    @classmethod
    def load(cls, path: str | Path) -> Case:
        """Read a case TOML file."""
        path = Path(path)
        if not path.is_file():
            raise CaseFormatError(f"case file {path} does not exist")
        return cls.from_toml(path.read_text(encoding="utf-8"), origin=str(path))


def _check_required_file_keys(data: Any) -> None:
    """Keys a case file must give although the constructor has a default.

    A shaft case file names its discharge: a missing ``operating.discharge_rate_m3_s`` is an
    error unless ``operating.discharge_model`` asks for the Beverloo estimate (a silent
    Beverloo default over-predicts the demonstrator's 3.2 dm3/s about sevenfold).
    """
    if not isinstance(data, dict):
        return
    geo, op = data.get("geometry"), data.get("operating")
    if not isinstance(geo, dict) or geo.get("kind") != ShaftGeometry.KIND:
        return
    if not isinstance(op, dict):
        return
    if "discharge_rate_m3_s" not in op and "discharge_model" not in op:
        raise CaseFormatError(
            "operating.discharge_rate_m3_s: required key is missing in a shaft case (the "
            "imposed bulk discharge, m3/s); set operating.discharge_model = "
            '"beverloo_slot" to use the Beverloo estimate instead'
        )
