"""Geometry of the case: the quasi-2D shaft with its internals, and the tube rig.

Coordinates of the shaft cross-section: ``x`` across the width, symmetric about ``x = 0``;
``z`` upwards from the outlet plane ``z = 0``; ``y`` through the depth (front plate at ``y = 0``).

Dimensions of the BFI demonstrator that the reports do not give (hopper angle and outlet gap,
positions and sizes of the cylinders and the Christmas tree, gas inlet heights) are *assumed*
defaults, marked so in the docstrings; all are fields a user can change.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import ClassVar

from rom.case.polygon import inside_polygon, segment_distance, segments_intersect
from rom.case.validate import CaseError, check_sources, require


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
        require("Cylinder", "diameter_m", self.diameter_m, 0.0, 1.0, "m")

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
        require("ChristmasTree", "base_z_m", self.base_z_m, 0.0, 10.0, "m")
        require("ChristmasTree", "height_m", self.height_m, 0.0, 10.0, "m")
        require("ChristmasTree", "base_width_m", self.base_width_m, 0.0, 10.0, "m")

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
        require("GasInlet", "z_bottom_m", self.z_bottom_m, 0.0, 10.0, "m", lo_inclusive=True)
        require(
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
    sources : tuple of (field, source) or None
        Provenance of the values ("published: ...", "measured: ...", "assumed: ..."); the
        demonstrator case (``rom.case.defaults``) reads them from ``data/demonstrator.toml``,
        whose geometry differs from these class defaults in the hopper angle (45 deg, inferred
        from the wood descent on levels 1 and 3).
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
    sources: tuple[tuple[str, str], ...] | None = None

    def __post_init__(self) -> None:
        o = "ShaftGeometry"
        if self.sources is not None:
            check_sources(o, self, self.sources)
        require(
            o,
            "hopper_panel_angle_rad",
            self.hopper_panel_angle_rad,
            0.0,
            0.5 * math.pi,
            "rad",
            hi_inclusive=False,
            why="0 is a flat bottom (use a small angle), pi/2 vertical",
        )
        require(o, "height_m", self.height_m, 0.0, 100.0, "m")
        require(o, "width_m", self.width_m, 0.0, 20.0, "m")
        require(o, "depth_m", self.depth_m, 0.0, 20.0, "m")
        require(
            o,
            "fill_height_m",
            self.fill_height_m,
            self.hopper_height_m,
            self.height_m,
            "m",
            why="the bed surface must lie above the hopper and inside the shaft",
        )
        require(
            o,
            "hopper_outlet_width_m",
            self.hopper_outlet_width_m,
            0.0,
            self.width_m,
            "m",
            hi_inclusive=False,
            why="the bottom gap must be narrower than the shaft",
        )
        require(o, "level_offset_m", self.level_offset_m, 0.0, self.height_m, "m")
        self._check_internals()

    def source(self, name: str) -> str:
        """Provenance of field ``name`` ("unspecified" when none was given)."""
        return dict(self.sources or ()).get(name, "unspecified")

    def assumed_geometry(self) -> tuple[str, ...]:
        """Fields whose value is not published or measured (assumed or without a source)."""
        names = [
            f.name
            for f in dataclasses.fields(self)
            if f.name != "sources" and (f.name != "christmas_tree" or self.christmas_tree)
        ]
        return tuple(n for n in names if not self.source(n).startswith(("published", "measured")))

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
            if not inside_polygon(c.x_m, c.z_m, poly):
                raise CaseError(f"{where}: centre lies outside the shaft")
            gap = min(segment_distance(c.x_m, c.z_m, a, b) for a, b in segs) - c.radius_m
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
                not inside_polygon(*v, poly)
                or min(segment_distance(*v, a, b) for a, b in segs) <= 0.0
            ):
                raise CaseError(f"{where}: vertex {v} touches or crosses a wall")
        # A convex triangle inside a polygon whose edges it does not cross: check edge crossings.
        tri_segs = list(zip(tri, tri[1:] + tri[:1], strict=False))
        for a, b in tri_segs:
            for p, q in segs:
                if segments_intersect(a, b, p, q):
                    raise CaseError(f"{where} crosses a wall")
        if tree.top_z_m >= self.fill_height_m:
            raise CaseError(f"{where} reaches above the bed surface at {self.fill_height_m:g} m")
        for i, c in enumerate(self.cylinders):
            inside = inside_polygon(c.x_m, c.z_m, tri)
            dist = min(segment_distance(c.x_m, c.z_m, a, b) for a, b in tri_segs)
            if inside or dist <= c.radius_m:
                raise CaseError(f"{where} overlaps ShaftGeometry.cylinders[{i}]")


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
        require("TubeGeometry", "inner_diameter_m", self.inner_diameter_m, 0.0, 10.0, "m")
        require("TubeGeometry", "fill_height_m", self.fill_height_m, 0.0, 100.0, "m")
        for i, z in enumerate(self.tap_heights_m):
            require(
                "TubeGeometry",
                f"tap_heights_m[{i}]",
                z,
                0.0,
                self.fill_height_m,
                "m",
                lo_inclusive=True,
                why="taps must lie within the bed",
            )
        if list(self.tap_heights_m) != sorted(set(self.tap_heights_m)):
            raise CaseError(
                f"TubeGeometry.tap_heights_m = {self.tap_heights_m} must be strictly increasing"
            )

    @property
    def cross_section_m2(self) -> float:
        """Inner cross-section [m^2]."""
        return 0.25 * math.pi * self.inner_diameter_m**2
