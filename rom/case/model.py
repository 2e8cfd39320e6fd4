"""The one case model: geometry, material and operating point of a shaft or tube experiment.

Everything a solver needs to know about *what* is simulated is defined here, once, as frozen
dataclasses in SI units; each engine (``fem_core``, ``dem_core``) gets its inputs through a
one-way translation in ``rom``. Numerics (mesh size, time-step safety, tolerances) are not part
of the case.

Coordinates of the shaft cross-section: ``x`` across the width, symmetric about ``x = 0``;
``z`` upwards from the outlet plane ``z = 0``; ``y`` through the depth (front plate at ``y = 0``).

Every object validates itself on construction: a non-physical value raises :class:`CaseError`
naming the field, the value and the allowed range. Cross-checks that need several objects (an
opening below the arching limit, particles too large for the demonstrator) run in :class:`Case`.

Dimensions of the BFI demonstrator that the reports do not give (hopper angle and outlet gap,
positions and sizes of the cylinders and the Christmas tree, gas inlet heights) are *assumed*
defaults, marked so in the docstrings; all are fields a user can change.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import ClassVar

import tomli_w

from rom.case.codec import CaseFormatError, content_hash, from_dict, to_dict
from rom.physics.constants import G
from rom.physics.gas import T_RANGE_K, air_density, air_viscosity

#: Standard gravity [m/s^2] (CGPM 1901).

#: Largest particle size the demonstrator accepts [m] (reference README section 2: "< 20 mm").
DEMONSTRATOR_MAX_PARTICLE_M = 0.020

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


class CaseError(ValueError):
    """A case value is non-physical or inconsistent; the message names field and allowed range."""


def _require(
    owner: str,
    name: str,
    value: float,
    lo: float,
    hi: float,
    unit: str,
    *,
    lo_inclusive: bool = False,
    hi_inclusive: bool = True,
    why: str = "",
) -> None:
    """Raise :class:`CaseError` unless ``lo < value <= hi`` (inclusiveness configurable)."""
    ok_lo = value >= lo if lo_inclusive else value > lo
    ok_hi = value <= hi if hi_inclusive else value < hi
    if not (math.isfinite(value) and ok_lo and ok_hi):
        left = "[" if lo_inclusive else "("
        right = "]" if hi_inclusive else ")"
        unit_s = f" {unit}" if unit else ""
        reason = f": {why}" if why else ""
        raise CaseError(
            f"{owner}.{name} = {value:g}{unit_s} is outside the allowed range "
            f"{left}{lo:g}, {hi:g}{right}{unit_s}{reason}"
        )


# --------------------------------------------------------------------------------------------
# Geometry
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Cylinder:
    """A cylindrical insert ("bolt") spanning the depth: a circle in the cross-section.

    Parameters
    ----------
    x_m, z_m : float
        Centre of the circle [m].
    diameter_m : float
        Diameter [m].
    """

    x_m: float
    z_m: float
    diameter_m: float

    def __post_init__(self) -> None:
        _require("Cylinder", "diameter_m", self.diameter_m, 0.0, 1.0, "m")

    @property
    def radius_m(self) -> float:
        """Radius [m]."""
        return 0.5 * self.diameter_m


@dataclass(frozen=True)
class ChristmasTree:
    """The central "Christmas tree" above the outlet: an isosceles wedge, apex up, on x = 0.

    In the cross-section it is the triangle with base ``[-b/2, b/2]`` at ``base_z_m`` and apex at
    ``base_z_m + height_m``; it spans the depth.
    """

    base_z_m: float
    height_m: float
    base_width_m: float

    def __post_init__(self) -> None:
        _require("ChristmasTree", "base_z_m", self.base_z_m, 0.0, 10.0, "m")
        _require("ChristmasTree", "height_m", self.height_m, 0.0, 10.0, "m")
        _require("ChristmasTree", "base_width_m", self.base_width_m, 0.0, 10.0, "m")

    @property
    def top_z_m(self) -> float:
        """Height of the apex [m]."""
        return self.base_z_m + self.height_m

    def vertices(self) -> tuple[tuple[float, float], ...]:
        """Triangle vertices (x, z) [m], counter-clockwise."""
        h = 0.5 * self.base_width_m
        return ((-h, self.base_z_m), (h, self.base_z_m), (0.0, self.top_z_m))


@dataclass(frozen=True)
class GasInlet:
    """A gas inlet slot on a vertical side wall, spanning the depth.

    Parameters
    ----------
    side : {"left", "right"}
        Which side wall (x < 0 is left).
    z_bottom_m, z_top_m : float
        Vertical extent on the wall [m].
    """

    side: str
    z_bottom_m: float
    z_top_m: float

    SIDES: ClassVar[tuple[str, ...]] = ("left", "right")

    def __post_init__(self) -> None:
        if self.side not in self.SIDES:
            raise CaseError(f"GasInlet.side = {self.side!r} is not one of {self.SIDES}")
        _require("GasInlet", "z_bottom_m", self.z_bottom_m, 0.0, 10.0, "m", lo_inclusive=True)
        _require(
            "GasInlet", "z_top_m", self.z_top_m, self.z_bottom_m, 10.0, "m", why="above z_bottom_m"
        )


@dataclass(frozen=True)
class EvaluationLevel:
    """A horizontal level on which descent profiles are evaluated."""

    name: str
    z_m: float
    definition: str


def _default_cylinders() -> tuple[Cylinder, ...]:
    return (
        Cylinder(x_m=-0.30, z_m=1.20, diameter_m=0.15),
        Cylinder(x_m=0.30, z_m=1.20, diameter_m=0.15),
    )


def _default_inlets() -> tuple[GasInlet, ...]:
    return (
        GasInlet(side="left", z_bottom_m=0.90, z_top_m=1.00),
        GasInlet(side="right", z_bottom_m=0.90, z_top_m=1.00),
    )


@dataclass(frozen=True)
class ShaftGeometry:
    """Quasi-2D shaft with hopper, slide-gate outlet and internals; defaults: BFI demonstrator.

    Given by the reports (D2.2, D2.3): height 2.9 m, width 1.2 m, depth 0.3 m, fill height 2.3 m
    (DEM), one central bottom outlet with slide gates, cylindrical inserts, a Christmas tree
    above the outlet, two side gas inlets low in the shaft, evaluation levels 10 cm above the
    inserts, at their mid-height, 10 cm above the tree and at its top.

    *Assumed* (not published, all changeable): hopper panels at 60 deg to the horizontal ending
    in a 0.2 m bottom gap that the slide gates close down to the slide opening; two cylinders of
    0.15 m diameter at x = +-0.30 m, z = 1.20 m; a tree 0.30 m wide and 0.30 m tall with its base
    at z = 0.30 m; gas inlets on both side walls from z = 0.90 m to 1.00 m.

    Parameters
    ----------
    height_m, width_m, depth_m : float
        Outer dimensions [m].
    fill_height_m : float
        Height of the bed surface above the outlet plane [m].
    hopper_outlet_width_m : float
        Width of the gap at the lower end of the hopper panels [m]; the slide opening of the
        operating point must not exceed it.
    hopper_panel_angle_rad : float
        Angle of the hopper panels against the horizontal [rad].
    cylinders : tuple of Cylinder
        Cylindrical inserts.
    christmas_tree : ChristmasTree or None
        The central tree (None: no tree).
    gas_inlets : tuple of GasInlet
        Gas inlets on the side walls.
    level_offset_m : float
        Offset of levels 1 and 3 above the inserts and the tree [m] (10 cm in D2.3).
    """

    KIND: ClassVar[str] = "shaft"

    height_m: float = 2.9
    width_m: float = 1.2
    depth_m: float = 0.3
    fill_height_m: float = 2.3
    hopper_outlet_width_m: float = 0.20
    hopper_panel_angle_rad: float = math.radians(60.0)
    cylinders: tuple[Cylinder, ...] = field(default_factory=_default_cylinders)
    christmas_tree: ChristmasTree | None = field(
        default_factory=lambda: ChristmasTree(base_z_m=0.30, height_m=0.30, base_width_m=0.30)
    )
    gas_inlets: tuple[GasInlet, ...] = field(default_factory=_default_inlets)
    level_offset_m: float = 0.10

    def __post_init__(self) -> None:
        o = "ShaftGeometry"
        _require(
            o, "hopper_panel_angle_rad", self.hopper_panel_angle_rad, 0.0, 0.5 * math.pi, "rad",
            hi_inclusive=False, why="0 is a flat bottom (use a small angle), pi/2 vertical",
        )  # fmt: skip
        _require(o, "height_m", self.height_m, 0.0, 100.0, "m")
        _require(o, "width_m", self.width_m, 0.0, 20.0, "m")
        _require(o, "depth_m", self.depth_m, 0.0, 20.0, "m")
        _require(
            o, "fill_height_m", self.fill_height_m, self.hopper_height_m, self.height_m, "m",
            why="the bed surface must lie above the hopper and inside the shaft",
        )  # fmt: skip
        _require(
            o, "hopper_outlet_width_m", self.hopper_outlet_width_m, 0.0, self.width_m, "m",
            hi_inclusive=False, why="the bottom gap must be narrower than the shaft",
        )  # fmt: skip
        _require(o, "level_offset_m", self.level_offset_m, 0.0, self.height_m, "m")
        self._check_internals()

    # -- derived geometry --------------------------------------------------------------------
    @property
    def hopper_height_m(self) -> float:
        """Height at which the hopper panels meet the vertical walls [m]."""
        return (
            0.5
            * (self.width_m - self.hopper_outlet_width_m)
            * math.tan(self.hopper_panel_angle_rad)
        )

    def half_width_at(self, z_m: float) -> float:
        """Half width of the free cross-section at height ``z_m`` [m] (internals ignored)."""
        if z_m >= self.hopper_height_m:
            return 0.5 * self.width_m
        return 0.5 * self.hopper_outlet_width_m + max(z_m, 0.0) / math.tan(
            self.hopper_panel_angle_rad
        )

    def outline(self) -> tuple[tuple[float, float], ...]:
        """Container polygon (x, z) [m], counter-clockwise, from the bottom gap to the top."""
        hb = 0.5 * self.hopper_outlet_width_m
        hw = 0.5 * self.width_m
        zh = self.hopper_height_m
        return (
            (-hb, 0.0),
            (hb, 0.0),
            (hw, zh),
            (hw, self.height_m),
            (-hw, self.height_m),
            (-hw, zh),
        )

    @property
    def evaluation_levels(self) -> tuple[EvaluationLevel, ...]:
        """The four evaluation levels of D2.3, from the top down.

        Level 1 is ``level_offset_m`` above the highest insert, level 2 the mid-height of the
        inserts, level 3 ``level_offset_m`` above the tree, level 4 the top of the tree. Levels
        whose reference internal is absent are omitted.
        """
        levels: list[EvaluationLevel] = []
        if self.cylinders:
            top = max(c.z_m + c.radius_m for c in self.cylinders)
            mid = sum(c.z_m for c in self.cylinders) / len(self.cylinders)
            levels.append(EvaluationLevel("level_1", top + self.level_offset_m, "inserts + offset"))
            levels.append(EvaluationLevel("level_2", mid, "mid-height of the inserts"))
        if self.christmas_tree is not None:
            t = self.christmas_tree.top_z_m
            levels.append(EvaluationLevel("level_3", t + self.level_offset_m, "tree + offset"))
            levels.append(EvaluationLevel("level_4", t, "top of the Christmas tree"))
        return tuple(levels)

    # -- validation --------------------------------------------------------------------------
    def _check_internals(self) -> None:
        poly = self.outline()
        segs = list(zip(poly, poly[1:] + poly[:1], strict=False))
        for i, c in enumerate(self.cylinders):
            where = (
                f"ShaftGeometry.cylinders[{i}] (x={c.x_m:g} m, z={c.z_m:g} m, d={c.diameter_m:g} m)"
            )
            if not _point_in_polygon((c.x_m, c.z_m), poly):
                raise CaseError(f"{where}: centre lies outside the shaft")
            gap = min(_point_segment_distance((c.x_m, c.z_m), a, b) for a, b in segs) - c.radius_m
            if gap <= 0.0:
                raise CaseError(f"{where} overlaps a wall (gap {gap:.4g} m); it must lie inside")
            if c.z_m + c.radius_m >= self.fill_height_m:
                raise CaseError(
                    f"{where} reaches above the bed surface at {self.fill_height_m:g} m"
                )
            for j, other in enumerate(self.cylinders[:i]):
                dist = math.hypot(c.x_m - other.x_m, c.z_m - other.z_m)
                if dist <= c.radius_m + other.radius_m:
                    raise CaseError(f"{where} overlaps ShaftGeometry.cylinders[{j}]")
        tree = self.christmas_tree
        if tree is None:
            return
        tri = tree.vertices()
        where = "ShaftGeometry.christmas_tree"
        for v in tri:
            if (
                not _point_in_polygon(v, poly)
                or min(_point_segment_distance(v, a, b) for a, b in segs) <= 0.0
            ):
                raise CaseError(f"{where}: vertex {v} touches or crosses a wall")
        # A convex triangle inside a polygon whose edges it does not cross: check edge crossings.
        tri_segs = list(zip(tri, tri[1:] + tri[:1], strict=False))
        for a, b in tri_segs:
            for p, q in segs:
                if _segments_intersect(a, b, p, q):
                    raise CaseError(f"{where} crosses a wall")
        if tree.top_z_m >= self.fill_height_m:
            raise CaseError(f"{where} reaches above the bed surface at {self.fill_height_m:g} m")
        for i, c in enumerate(self.cylinders):
            inside = _point_in_polygon((c.x_m, c.z_m), tri)
            dist = min(_point_segment_distance((c.x_m, c.z_m), a, b) for a, b in tri_segs)
            if inside or dist <= c.radius_m:
                raise CaseError(f"{where} overlaps ShaftGeometry.cylinders[{i}]")


def _point_segment_distance(
    p: tuple[float, float], a: tuple[float, float], b: tuple[float, float]
) -> float:
    ax, az = a
    bx, bz = b
    px, pz = p
    dx, dz = bx - ax, bz - az
    L2 = dx * dx + dz * dz
    t = 0.0 if L2 == 0.0 else max(0.0, min(1.0, ((px - ax) * dx + (pz - az) * dz) / L2))
    return math.hypot(px - (ax + t * dx), pz - (az + t * dz))


def _point_in_polygon(p: tuple[float, float], poly: tuple[tuple[float, float], ...]) -> bool:
    """Even-odd ray casting; points on the boundary may go either way (callers add a gap test)."""
    x, z = p
    inside = False
    n = len(poly)
    for i in range(n):
        x1, z1 = poly[i]
        x2, z2 = poly[(i + 1) % n]
        if (z1 > z) != (z2 > z):
            x_cross = x1 + (z - z1) * (x2 - x1) / (z2 - z1)
            if x < x_cross:
                inside = not inside
    return inside


def _segments_intersect(a, b, c, d) -> bool:  # type: ignore[no-untyped-def]
    def orient(p, q, r):  # type: ignore[no-untyped-def]
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])

    o1, o2 = orient(a, b, c), orient(a, b, d)
    o3, o4 = orient(c, d, a), orient(c, d, b)
    return (o1 * o2 < 0.0) and (o3 * o4 < 0.0)


@dataclass(frozen=True)
class TubeGeometry:
    """The 300 mm tubular rig of D2.2: vertical tube, circular bottom orifice, pressure taps.

    *Assumed*: taps at 0.2 m and 1.2 m above the orifice plane (the reports give pressure drop
    per metre over a 1.0 m bed section).

    Parameters
    ----------
    inner_diameter_m : float
        Inner tube diameter [m].
    fill_height_m : float
        Bed height above the orifice plane [m].
    tap_heights_m : tuple of float
        Heights of the wall pressure taps [m], increasing.
    """

    KIND: ClassVar[str] = "tube"

    inner_diameter_m: float = 0.300
    fill_height_m: float = 1.400
    tap_heights_m: tuple[float, ...] = (0.2, 1.2)

    def __post_init__(self) -> None:
        _require("TubeGeometry", "inner_diameter_m", self.inner_diameter_m, 0.0, 10.0, "m")
        _require("TubeGeometry", "fill_height_m", self.fill_height_m, 0.0, 100.0, "m")
        for i, z in enumerate(self.tap_heights_m):
            _require(
                "TubeGeometry", f"tap_heights_m[{i}]", z, 0.0, self.fill_height_m, "m",
                lo_inclusive=True, why="taps must lie within the bed",
            )  # fmt: skip
        if list(self.tap_heights_m) != sorted(set(self.tap_heights_m)):
            raise CaseError(
                f"TubeGeometry.tap_heights_m = {self.tap_heights_m} must be strictly increasing"
            )

    @property
    def cross_section_m2(self) -> float:
        """Inner cross-section [m^2]."""
        return 0.25 * math.pi * self.inner_diameter_m**2


# --------------------------------------------------------------------------------------------
# Material
# --------------------------------------------------------------------------------------------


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
        _require(o, "d50_m", self.d50_m, 0.0, 1.0, "m")
        if self.d10_m is not None and self.d90_m is not None:
            _require(o, "d10_m", self.d10_m, 0.0, self.d50_m, "m", why="d10 <= d50")
            _require(o, "d90_m", self.d90_m, self.d50_m, 1.0, "m", lo_inclusive=True)
        if self.d32_m is not None:
            lo = self.d10_m if self.d10_m is not None else 0.0
            hi = self.d90_m if self.d90_m is not None else 1.0
            _require(
                o, "d32_m", self.d32_m, lo, hi, "m",
                lo_inclusive=True, why="the Sauter diameter lies between d10 and d90",
            )  # fmt: skip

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
            _require("TablePSD", f"sizes_m[{i}]", d, 0.0, 1.0, "m")
            _require("TablePSD", f"mass_fractions[{i}]", w, 0.0, 1.0, "", lo_inclusive=True)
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
        _require(o, "friction", self.friction, 0.0, 10.0, "", lo_inclusive=True)
        _require(o, "collision_time_s", self.collision_time_s, 0.0, 1.0, "s")
        _require(o, "restitution", self.restitution, 0.0, 1.0, "")
        _require(o, "stiffness_ratio", self.stiffness_ratio, 0.0, 10.0, "")
        _require(o, "rolling_resistance", self.rolling_resistance, 0.0, 10.0, "", lo_inclusive=True)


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
        _require(
            o, "internal_friction_angle_rad", self.internal_friction_angle_rad, 0.0,
            math.radians(70.0), "rad", why="granular friction angles lie well below 70 deg",
        )  # fmt: skip
        _require(o, "plastic_viscosity_Pa_s", self.plastic_viscosity_Pa_s, 0.0, 1e9, "Pa s")
        _require(o, "papanastasiou_m_s", self.papanastasiou_m_s, 0.0, 1e9, "s")
        _require(o, "wall_slip_length_m", self.wall_slip_length_m, 0.0, 1e6, "m", lo_inclusive=True)
        _check_sources(o, self, self.sources)

    def source(self, name: str) -> str:
        """Provenance of field ``name`` ("unspecified" when none was given)."""
        return dict(self.sources).get(name, "unspecified")


def _check_sources(owner: str, obj: object, sources: tuple[tuple[str, str], ...]) -> None:
    """Check that provenance names real fields, and store it sorted (canonical, hashable)."""
    names = {f for f in type(obj).__dataclass_fields__ if f != "sources"}  # type: ignore[attr-defined]
    for key, _ in sources:
        if key not in names:
            raise CaseError(
                f"{owner}.sources names unknown field {key!r}; allowed: {', '.join(sorted(names))}"
            )
    object.__setattr__(obj, "sources", tuple(sorted(tuple(p) for p in sources)))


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
        _require(o, "d50_m", self.d50_m, 0.0, 0.5, "m")
        _require(o, "sphericity", self.sphericity, 0.0, 1.0, "", why="Wadell sphericity")
        if self.particle_density_kg_m3 is not None:
            _require(
                o, "particle_density_kg_m3", self.particle_density_kg_m3, 10.0, 25000.0, "kg/m3"
            )
        if self.bulk_porosity is not None:
            _require(
                o, "bulk_porosity", self.bulk_porosity, 0.2, 0.8, "",
                why="random packings of rigid particles lie between about 0.26 and 0.7",
            )  # fmt: skip
        psd = self.size_distribution
        if isinstance(psd, QuantilePSD) and abs(psd.d50_m - self.d50_m) > 1e-12:
            raise CaseError(
                f"{o}.size_distribution.d50_m = {psd.d50_m:g} m differs from d50_m = "
                f"{self.d50_m:g} m; they must agree"
            )
        if self.minimum_circular_opening_m is not None:
            _require(
                o, "minimum_circular_opening_m", self.minimum_circular_opening_m, 0.0, 10.0, "m"
            )
        _check_sources(o, self, self.sources)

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


# --------------------------------------------------------------------------------------------
# Operating point and case
# --------------------------------------------------------------------------------------------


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
        Imposed bulk volume discharge [m^3/s]; None: the Beverloo prediction for the opening.
    sources : tuple of (field, source)
        Provenance of the values.
    """

    slide_opening_m: float = 0.106
    gas_flow_m3_s: float = 0.0
    gas_temperature_K: float = 293.15
    gas_pressure_Pa: float = 101325.0
    discharge_rate_m3_s: float | None = None
    sources: tuple[tuple[str, str], ...] = ()

    def __post_init__(self) -> None:
        o = "OperatingPoint"
        _require(o, "slide_opening_m", self.slide_opening_m, 0.0, 10.0, "m")
        _require(o, "gas_flow_m3_s", self.gas_flow_m3_s, 0.0, 1e3, "m3/s", lo_inclusive=True)
        _require(o, "gas_temperature_K", self.gas_temperature_K, *T_RANGE_K, "K")
        _require(o, "gas_pressure_Pa", self.gas_pressure_Pa, 1e3, 1e7, "Pa")
        if self.discharge_rate_m3_s is not None:
            _require(o, "discharge_rate_m3_s", self.discharge_rate_m3_s, 0.0, 100.0, "m3/s")
        _check_sources(o, self, self.sources)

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
    """

    name: str
    geometry: ShaftGeometry | TubeGeometry
    material: Material
    operating: OperatingPoint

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

    def with_(self, **changes: object) -> Case:
        """Copy with top-level fields replaced (validated again)."""
        return replace(self, **changes)  # type: ignore[arg-type]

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


__all__ = [
    "G",
    "Case",
    "CaseError",
    "CaseFormatError",
    "ChristmasTree",
    "ContactParameters",
    "Cylinder",
    "EvaluationLevel",
    "GasInlet",
    "Material",
    "OperatingPoint",
    "QuantilePSD",
    "Rheology",
    "ShaftGeometry",
    "TablePSD",
    "TubeGeometry",
]
