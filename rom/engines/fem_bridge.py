"""One-way translation of a :class:`rom.case.Case` into ``fem_core`` inputs.

``fem_core`` knows domains, rheology and boundary conditions, not shafts: this module builds
them from the one case model. Nothing flows back; ``fem_core`` never imports ``rom``.

Conventions: x across the width (symmetric about x = 0), z up from the outlet plane. The solid
and gas domains are the bed below its surface (``fill_height_m``). The 2D solvers work per unit
depth: volume flows of the case are divided by the rig depth.
"""

from __future__ import annotations

from dataclasses import dataclass

from fem_core.domain import (
    GAS_INLET,
    INTERNAL,
    OUTLET,
    TOP,
    WALL,
    CircleHole,
    Domain2D,
    PolygonHole,
    tube_domain,
)
from fem_core.gas import GasProperties, PackedBed
from fem_core.rheology import BinghamPapanastasiou
from fem_core.solid import PlateFriction, SolidParams
from rom.case import Case, CaseError, ShaftGeometry, TubeGeometry
from rom.case.walls import WallFriction, builtin_wall_friction
from rom.physics.correlations import beverloo_slot


@dataclass(frozen=True)
class FemInputs:
    """Everything ``fem_core`` needs for one shaft case.

    Attributes
    ----------
    domain : Domain2D
        Bed cross-section with tagged walls, outlet, top, gas inlets and internals.
    solid : SolidParams
        Solid-flow physics (outlet flux per unit depth).
    bed : PackedBed or None
        Packed bed for the gas solve (None when the porosity is not known).
    gas : GasProperties
        Gas state.
    gas_inflow_m2_s : float
        Gas inflow per unit depth (m^2/s), 0 without gas.
    discharge_m3_s : float
        Bulk volume discharge (m^3/s), imposed or from Beverloo.
    discharge_source : str
        ``"operating point"`` or ``"Beverloo slot"``.
    depth_m : float
        Rig depth (m), to convert per-unit-depth results back.
    levels : tuple of (str, float)
        Evaluation level names and heights (m).
    half_width_m : float
        Half width of the vertical section (m).
    fill_height_m : float
        Bed surface height (m).
    walls : WallFriction or None
        Wall friction used (None: Navier slip walls, no plate friction).
    walls_source : str
        Where it came from (``"case"``, the built-in table, or why there is none).
    """

    domain: Domain2D
    solid: SolidParams
    bed: PackedBed | None
    gas: GasProperties
    gas_inflow_m2_s: float
    discharge_m3_s: float
    discharge_source: str
    depth_m: float
    levels: tuple[tuple[str, float], ...]
    half_width_m: float
    fill_height_m: float
    walls: WallFriction | None = None
    walls_source: str = ""


#: Boundary tags of the hopper panels and of the slide-gate plates (the other walls: ``wall``,
#: ``gas_inlet``, ``internal``); each wall kind has its own wall friction.
HOPPER = "hopper"
SLIDE = "slide"
#: Wall kind (rom.case.walls.WALL_KINDS) of each wall tag of the shaft domain.
WALL_KIND_OF_TAG = {
    WALL: "side_wall",
    GAS_INLET: "side_wall",
    HOPPER: "hopper",
    SLIDE: "slide",
    INTERNAL: "internal",
}


def shaft_domain(geometry: ShaftGeometry, slide_opening_m: float) -> Domain2D:
    """The bed cross-section of the shaft: slide-gate outlet, tagged walls and gas inlets.

    Tags: ``outlet``, ``slide`` (the slide plates beside the opening), ``hopper`` (the hopper
    panels), ``wall`` (vertical side walls), ``gas_inlet``, ``top``; internals ``internal``.
    """
    hb = 0.5 * geometry.hopper_outlet_width_m
    hw = 0.5 * geometry.width_m
    zh = geometry.hopper_height_m
    top = geometry.fill_height_m
    s = 0.5 * slide_opening_m
    for inlet in geometry.gas_inlets:
        if inlet.z_bottom_m < zh or inlet.z_top_m > top:
            raise ValueError(
                f"gas inlet {inlet} must lie on the vertical wall between the hopper top "
                f"({zh:.3f} m) and the bed surface ({top:.3f} m)"
            )

    def wall_side(sign: float) -> list[tuple[tuple[float, float], str]]:
        """Vertical wall from the hopper top to the surface, split at the inlets (upwards)."""
        side = "right" if sign > 0 else "left"
        cuts = sorted((i.z_bottom_m, i.z_top_m) for i in geometry.gas_inlets if i.side == side)
        points: list[tuple[tuple[float, float], str]] = []
        z = zh
        for zb, zt in cuts:
            if zb > z:
                points.append(((sign * hw, z), WALL))
            points.append(((sign * hw, zb), GAS_INLET))
            z = zt
        points.append(((sign * hw, z), WALL))
        return points

    # Counter-clockwise, each vertex tagged with the segment that starts there.
    chain: list[tuple[tuple[float, float], str]] = [((-s, 0.0), OUTLET)]
    if s < hb:
        chain.append(((s, 0.0), SLIDE))
    chain.append(((hb, 0.0), HOPPER))
    chain.extend(wall_side(+1.0))
    chain.append(((hw, top), TOP))
    # The left wall is walked downwards: each point carries the tag of the segment below it.
    left = wall_side(-1.0) + [((-hw, top), WALL)]
    for k in range(len(left) - 1, 0, -1):
        chain.append((left[k][0], left[k - 1][1]))
    chain.append(((-hw, zh), HOPPER))
    if s < hb:
        chain.append(((-hb, 0.0), SLIDE))
    # Drop duplicates produced by inlets touching the hopper top.
    vertices, seg_tags = [], []
    for p, t in chain:
        if vertices and p == vertices[-1]:
            seg_tags[-1] = t
            continue
        vertices.append(p)
        seg_tags.append(t)
    holes = tuple(CircleHole(c.x_m, c.z_m, c.radius_m) for c in geometry.cylinders)
    polys = ()
    if geometry.christmas_tree is not None:
        polys = (PolygonHole(geometry.christmas_tree.vertices()),)
    return Domain2D(tuple(vertices), tuple(seg_tags), circles=holes, polygons=polys)


def discharge_m3_s(case: Case) -> tuple[float, str]:
    """Bulk volume discharge (m^3/s): the operating point's value, or Beverloo for the slot.

    Raises
    ------
    CaseError
        For a shaft case with neither an imposed discharge nor ``discharge_model =
        "beverloo_slot"`` (no silent Beverloo default).
    """
    op = case.operating
    if op.discharge_rate_m3_s is not None:
        return op.discharge_rate_m3_s, "operating point"
    geo = case.geometry
    if isinstance(geo, ShaftGeometry) and op.discharge_model != "beverloo_slot":
        raise CaseError(
            f"case {case.name!r}: OperatingPoint.discharge_rate_m3_s is not given; impose the "
            f'discharge or set discharge_model = "beverloo_slot"'
        )
    depth = geo.depth_m if isinstance(geo, ShaftGeometry) else geo.inner_diameter_m
    # bulk_density = 1 gives the volume flow (see rom.physics.correlations.beverloo_slot).
    q = float(beverloo_slot(op.slide_opening_m, depth, case.material.sauter_diameter_m, 1.0))
    return q, "Beverloo slot"


def fem_inputs(case: Case) -> FemInputs:
    """Translate a shaft case into ``fem_core`` inputs.

    Raises
    ------
    TypeError
        For a tube case (the tube rig is a gas-only axisymmetric problem, see
        :func:`tube_inputs`).
    ValueError
        If the material's bulk density is unknown.
    """
    geo = case.geometry
    if not isinstance(geo, ShaftGeometry):
        raise TypeError("fem_inputs needs a ShaftGeometry case")
    mat, op = case.material, case.operating
    rho_b = mat.bulk_density_kg_m3
    if rho_b is None:
        raise ValueError(
            f"material {mat.name!r} has no bulk density (particle density and porosity needed)"
        )
    rh = mat.rheology
    q, source = discharge_m3_s(case)
    walls, walls_source = case_walls(case)
    friction: tuple[tuple[str, float], ...] = ()
    plates = None
    if walls is not None:
        friction = tuple((tag, walls.coefficient(kind)) for tag, kind in WALL_KIND_OF_TAG.items())
        if walls.plate_friction:
            plates = PlateFriction(walls.coefficient("plates"), geo.depth_m)
    solid = SolidParams(
        rheology=BinghamPapanastasiou(
            friction_angle_rad=rh.internal_friction_angle_rad,
            plastic_viscosity_Pa_s=rh.plastic_viscosity_Pa_s,
            papanastasiou_m_s=rh.papanastasiou_m_s,
        ),
        bulk_density_kg_m3=rho_b,
        outlet_flux_m2_s=q / geo.depth_m,
        slip_length_m=rh.wall_slip_length_m,
        plate_friction=plates,
        wall_friction=friction,
    )
    bed = None
    if mat.bulk_porosity is not None:
        bed = PackedBed(mat.effective_diameter_m, mat.bulk_porosity)
    return FemInputs(
        domain=shaft_domain(geo, op.slide_opening_m),
        solid=solid,
        bed=bed,
        gas=GasProperties(op.gas_density_kg_m3, op.gas_viscosity_Pa_s),
        gas_inflow_m2_s=op.gas_flow_m3_s / geo.depth_m,
        discharge_m3_s=q,
        discharge_source=source,
        depth_m=geo.depth_m,
        levels=tuple((lv.name, lv.z_m) for lv in geo.evaluation_levels),
        half_width_m=0.5 * geo.width_m,
        fill_height_m=geo.fill_height_m,
        walls=walls,
        walls_source=walls_source,
    )


def case_walls(case: Case) -> tuple[WallFriction | None, str]:
    """The wall friction of a case and where it came from.

    The case's own ``walls``; else the built-in table of its material; else None (Navier slip
    walls of the rheology's slip length, no plate friction), said so in the returned source.
    """
    if case.walls is not None:
        return case.walls, "case"
    try:
        return builtin_wall_friction(case.material.name), "built-in table (data/wall_friction.csv)"
    except CaseError:
        return None, f"none for material {case.material.name!r}: Navier slip walls, no plates"


@dataclass(frozen=True)
class TubeInputs:
    """Axisymmetric gas-flow inputs of the tube rig.

    Attributes
    ----------
    domain : Domain2D
        (r, z) half-plane of the bed: inlet at the bottom, wall, top, axis.
    bed : PackedBed
        Packed bed.
    gas : GasProperties
        Gas state.
    gas_flow_m3_s : float
        Gas flow through the tube (m^3/s).
    taps : dict of str to (float, float)
        Wall pressure taps ``tap_<height>`` at (r = R, z) (m), from the bottom up.
    """

    domain: Domain2D
    bed: PackedBed
    gas: GasProperties
    gas_flow_m3_s: float
    taps: dict[str, tuple[float, float]]


def tube_inputs(case: Case) -> TubeInputs:
    """Translate a tube-rig case into axisymmetric gas-flow inputs.

    Raises
    ------
    TypeError
        For a shaft case.
    ValueError
        If the material's porosity is not measured.
    """
    geo = case.geometry
    if not isinstance(geo, TubeGeometry):
        raise TypeError("tube_inputs needs a TubeGeometry case")
    mat, op = case.material, case.operating
    if mat.bulk_porosity is None:
        raise ValueError(f"material {mat.name!r} has no measured porosity")
    radius = 0.5 * geo.inner_diameter_m
    return TubeInputs(
        domain=tube_domain(radius, geo.fill_height_m),
        bed=PackedBed(mat.effective_diameter_m, mat.bulk_porosity),
        gas=GasProperties(op.gas_density_kg_m3, op.gas_viscosity_Pa_s),
        gas_flow_m3_s=op.gas_flow_m3_s,
        taps={f"tap_{z:.3f}": (radius, z) for z in geo.tap_heights_m},
    )
