"""Material of the case: particle size distributions, DEM contact parameters, rheology.

Measured properties are used as given; ``None`` means "not measured", never a default in
disguise. Arching limits of orifices come from measurement or, failing that, from a rule in
particle diameters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

from rom.case.validate import CaseError, check_sources, require

#: Arching rule for a circular orifice when no measured minimum opening exists: D_min = 6 d.
#: The measured tube limits (minimum_openings.csv) are 6.0-7.0 d50; clogging of monodisperse
#: spheres becomes likely below about 5 d (Zuriguel et al., Phys. Rev. E 71 (2005) 051303,
#: doi:10.1103/PhysRevE.71.051303).
ARCHING_CIRCLE_DIAMETERS = 6.0

#: Ratio of the critical width of a plane-flow (slot) outlet to the critical diameter of a
#: circular one: Jenike's arching analysis gives a factor of 2 between the axisymmetric and the
#: plane case (Jenike, Bulletin 123, Utah Engineering Experiment Station, 1964; Schulze,
#: Powders and Bulk Solids, Springer 2008, section 10.3).
SLOT_TO_CIRCLE_ARCHING = 0.5


@dataclass(frozen=True)
class QuantilePSD:
    """Particle size distribution given by mass (volume) quantiles.

    Sauter diameter: the measured ``d32_m`` when given, otherwise that of the log-normal
    volume distribution through d10, d50, d90: ``sigma = ln(d90/d10) / (2 z_0.9)``,
    ``d32 = d50 exp(-sigma^2/2)`` (Hatch-Choate relations; Allen, Particle Size Measurement,
    5th ed., Chapman & Hall 1997, ch. 4).
    """

    KIND: ClassVar[str] = "quantiles"
    #: Standard normal quantile at 0.9.
    Z90: ClassVar[float] = 1.2815515655446004

    d50_m: float
    d10_m: float | None = None
    d90_m: float | None = None
    d32_m: float | None = None

    def __post_init__(self) -> None:
        o = "QuantilePSD"
        if (self.d10_m is None) != (self.d90_m is None):
            raise CaseError(f"{o}: give both d10_m and d90_m or neither")
        if self.d10_m is None and self.d32_m is None:
            raise CaseError(f"{o}: needs d10_m and d90_m, or a measured d32_m")
        require(o, "d50_m", self.d50_m, 0.0, 1.0, "m")
        if self.d10_m is not None and self.d90_m is not None:
            require(o, "d10_m", self.d10_m, 0.0, self.d50_m, "m", why="d10 <= d50")
            require(o, "d90_m", self.d90_m, self.d50_m, 1.0, "m", lo_inclusive=True)
        if self.d32_m is not None:
            lo = self.d10_m if self.d10_m is not None else 0.0
            hi = self.d90_m if self.d90_m is not None else 1.0
            require(
                o,
                "d32_m",
                self.d32_m,
                lo,
                hi,
                "m",
                lo_inclusive=True,
                why="the Sauter diameter lies between d10 and d90",
            )

    @property
    def log_sigma(self) -> float:
        """Standard deviation of ln d of the fitted log-normal [-] (0 without d10/d90)."""
        if self.d10_m is None or self.d90_m is None:
            return 0.0
        return math.log(self.d90_m / self.d10_m) / (2.0 * self.Z90)

    @property
    def sauter_diameter_m(self) -> float:
        """Sauter mean diameter d32 [m]: measured if given, else from the log-normal fit."""
        if self.d32_m is not None:
            return self.d32_m
        return self.d50_m * math.exp(-0.5 * self.log_sigma**2)

    @property
    def largest_m(self) -> float:
        """Characteristic largest size [m]: d90, or d50 when only d32 is known."""
        return self.d90_m if self.d90_m is not None else self.d50_m


@dataclass(frozen=True)
class TablePSD:
    """Particle size distribution as a table of sieve-class sizes and mass fractions.

    ``d32 = 1 / sum(w_i / d_i)`` with mass fractions ``w_i`` normalised to 1.
    """

    KIND: ClassVar[str] = "table"

    sizes_m: tuple[float, ...]
    mass_fractions: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.sizes_m) == 0 or len(self.sizes_m) != len(self.mass_fractions):
            raise CaseError(
                f"TablePSD: sizes_m ({len(self.sizes_m)}) and mass_fractions "
                f"({len(self.mass_fractions)}) must be non-empty and of equal length"
            )
        for i, (d, w) in enumerate(zip(self.sizes_m, self.mass_fractions, strict=False)):
            require("TablePSD", f"sizes_m[{i}]", d, 0.0, 1.0, "m")
            require("TablePSD", f"mass_fractions[{i}]", w, 0.0, 1.0, "", lo_inclusive=True)
        total = sum(self.mass_fractions)
        if abs(total - 1.0) > 1e-3:
            raise CaseError(
                f"TablePSD.mass_fractions sum to {total:.6g}; they must sum to 1 (within 1e-3)"
            )

    @property
    def sauter_diameter_m(self) -> float:
        """Sauter mean diameter d32 [m]."""
        total = sum(self.mass_fractions)
        return 1.0 / sum(
            w / total / d for d, w in zip(self.sizes_m, self.mass_fractions, strict=False)
        )

    @property
    def largest_m(self) -> float:
        """Largest class size with non-zero mass [m]."""
        return max(d for d, w in zip(self.sizes_m, self.mass_fractions, strict=False) if w > 0.0)


@dataclass(frozen=True)
class ContactParameters:
    """DEM contact parameters of one pair type in the mass-related form of D2.3 Table 2.

    Stiffness and damping follow per pair's reduced mass m*:
    ``k_n = m* (pi^2 + ln^2 e) / t_c^2``, ``gamma_n = -2 m* ln(e) / t_c``, ``k_t = kappa k_n``.

    Parameters
    ----------
    friction : float
        Coulomb sliding friction coefficient [-].
    collision_time_s : float
        Duration of a binary collision t_c [s].
    restitution : float
        Normal coefficient of restitution e [-], in (0, 1].
    stiffness_ratio : float
        Tangential-to-normal stiffness ratio kappa [-].
    rolling_resistance : float
        Rolling-resistance value as reported (column ``rolling_resistance_m``); the DEM
        interprets it (see ``dem_core``): values above the particle radius cannot be lengths.
    source : str
        Where the values come from.
    """

    friction: float
    collision_time_s: float
    restitution: float
    stiffness_ratio: float
    rolling_resistance: float
    source: str = "user"

    def __post_init__(self) -> None:
        o = "ContactParameters"
        require(o, "friction", self.friction, 0.0, 10.0, "", lo_inclusive=True)
        require(o, "collision_time_s", self.collision_time_s, 0.0, 1.0, "s")
        require(o, "restitution", self.restitution, 0.0, 1.0, "")
        require(o, "stiffness_ratio", self.stiffness_ratio, 0.0, 10.0, "")
        require(o, "rolling_resistance", self.rolling_resistance, 0.0, 10.0, "", lo_inclusive=True)


@dataclass(frozen=True)
class Rheology:
    """Continuum (Bingham-Papanastasiou) parameters of the bulk, with their provenance.

    ``tau_y = p sin(phi)``, ``mu = mu_p + tau_y (1 - exp(-m_p gamma_dot)) / gamma_dot``
    (Papanastasiou, J. Rheol. 31 (1987) 385, doi:10.1122/1.549926); walls: Navier slip with
    slip length ``beta`` (beta -> 0: no slip).

    Parameters
    ----------
    internal_friction_angle_rad : float
        phi [rad].
    plastic_viscosity_Pa_s : float
        mu_p [Pa s].
    papanastasiou_m_s : float
        Regularisation m_p [s].
    wall_slip_length_m : float
        Navier slip length beta [m] (a calibration parameter).
    sources : tuple of (field, source)
        Provenance of each value.
    """

    internal_friction_angle_rad: float = math.radians(30.0)
    plastic_viscosity_Pa_s: float = 10.0
    papanastasiou_m_s: float = 1000.0
    wall_slip_length_m: float = 0.02
    sources: tuple[tuple[str, str], ...] = ()

    def __post_init__(self) -> None:
        o = "Rheology"
        require(
            o,
            "internal_friction_angle_rad",
            self.internal_friction_angle_rad,
            0.0,
            math.radians(70.0),
            "rad",
            why="granular friction angles lie well below 70 deg",
        )
        require(o, "plastic_viscosity_Pa_s", self.plastic_viscosity_Pa_s, 0.0, 1e9, "Pa s")
        require(o, "papanastasiou_m_s", self.papanastasiou_m_s, 0.0, 1e9, "s")
        require(o, "wall_slip_length_m", self.wall_slip_length_m, 0.0, 1e6, "m", lo_inclusive=True)
        check_sources(o, self, self.sources)

    def source(self, name: str) -> str:
        """Provenance of field ``name`` ("unspecified" when none was given)."""
        return dict(self.sources).get(name, "unspecified")


@dataclass(frozen=True)
class Material:
    """A granular material: size, shape, density, packing, contact and rheology parameters.

    Measured properties are used as given; ``None`` means "not measured" (the porosity of
    wood_15, for example), never a default in disguise.

    Parameters
    ----------
    name : str
        Identifier (a row of materials.csv for the built-ins).
    d50_m : float
        Median particle diameter [m].
    sphericity : float
        Wadell sphericity [-], in (0, 1].
    particle_density_kg_m3 : float or None
        Particle (skeletal) density [kg/m^3].
    bulk_porosity : float or None
        Bed porosity (voidage) [-].
    size_distribution : QuantilePSD or TablePSD or None
        None: monodisperse (d32 = d50).
    contact_pp, contact_pw : ContactParameters or None
        DEM contact parameters, particle-particle and particle-wall.
    rheology : Rheology
        Continuum parameters.
    minimum_circular_opening_m : float or None
        Measured arching limit of a circular orifice [m] (smallest opening that flows).
    sources : tuple of (field, source)
        Provenance of the measured values.
    """

    name: str
    d50_m: float
    sphericity: float = 1.0
    particle_density_kg_m3: float | None = None
    bulk_porosity: float | None = None
    size_distribution: QuantilePSD | TablePSD | None = None
    contact_pp: ContactParameters | None = None
    contact_pw: ContactParameters | None = None
    rheology: Rheology = field(default_factory=Rheology)
    minimum_circular_opening_m: float | None = None
    sources: tuple[tuple[str, str], ...] = ()

    def __post_init__(self) -> None:
        o = f"Material[{self.name}]"
        if not self.name:
            raise CaseError("Material.name must not be empty")
        require(o, "d50_m", self.d50_m, 0.0, 0.5, "m")
        require(o, "sphericity", self.sphericity, 0.0, 1.0, "", why="Wadell sphericity")
        if self.particle_density_kg_m3 is not None:
            require(
                o, "particle_density_kg_m3", self.particle_density_kg_m3, 10.0, 25000.0, "kg/m3"
            )
        if self.bulk_porosity is not None:
            require(
                o,
                "bulk_porosity",
                self.bulk_porosity,
                0.2,
                0.8,
                "",
                why="random packings of rigid particles lie between about 0.26 and 0.7",
            )
        psd = self.size_distribution
        if isinstance(psd, QuantilePSD) and abs(psd.d50_m - self.d50_m) > 1e-12:
            raise CaseError(
                f"{o}.size_distribution.d50_m = {psd.d50_m:g} m differs from d50_m = "
                f"{self.d50_m:g} m; they must agree"
            )
        if self.minimum_circular_opening_m is not None:
            require(
                o, "minimum_circular_opening_m", self.minimum_circular_opening_m, 0.0, 10.0, "m"
            )
        check_sources(o, self, self.sources)

    @property
    def sauter_diameter_m(self) -> float:
        """Sauter mean diameter d32 [m] (d50 for a monodisperse material)."""
        if self.size_distribution is None:
            return self.d50_m
        return self.size_distribution.sauter_diameter_m

    @property
    def effective_diameter_m(self) -> float:
        """Equivalent diameter for packed-bed flow, sphericity times d32 [m]."""
        return self.sphericity * self.sauter_diameter_m

    @property
    def largest_particle_m(self) -> float:
        """Characteristic largest size [m]: d90 or the largest class, else d50."""
        if self.size_distribution is None:
            return self.d50_m
        return self.size_distribution.largest_m

    @property
    def bulk_density_kg_m3(self) -> float | None:
        """Bulk density ``rho_p (1 - eps)`` [kg/m^3], None when either is not known."""
        if self.particle_density_kg_m3 is None or self.bulk_porosity is None:
            return None
        return self.particle_density_kg_m3 * (1.0 - self.bulk_porosity)

    def source(self, name: str) -> str:
        """Provenance of field ``name`` ("unspecified" when none was given)."""
        return dict(self.sources).get(name, "unspecified")

    def minimum_opening_m(self, shape: str) -> tuple[float, str]:
        """Arching limit of an orifice [m] and how it was obtained.

        Parameters
        ----------
        shape : {"circle", "slot"}
            Orifice shape; for a slot the value is its width.
        """
        if self.minimum_circular_opening_m is not None:
            circle, how = self.minimum_circular_opening_m, "measured (minimum_openings.csv)"
        else:
            circle = ARCHING_CIRCLE_DIAMETERS * self.largest_particle_m
            how = f"rule D_min = {ARCHING_CIRCLE_DIAMETERS:g} d"
        if shape == "circle":
            return circle, how
        if shape == "slot":
            return SLOT_TO_CIRCLE_ARCHING * circle, f"{SLOT_TO_CIRCLE_ARCHING:g} x circle, {how}"
        raise CaseError(f"orifice shape {shape!r} is not one of ('circle', 'slot')")
