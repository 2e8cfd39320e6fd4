"""Embedded default cases: the BFI demonstrator (from ``data/demonstrator.toml``) and the tube rig.

The demonstrator's geometry and the rig operating point of each material (slide opening and bulk
discharge of its trials) are data with a source per value; :func:`demonstrator_case` builds the
case of one material at its own operating point.
"""

from __future__ import annotations

import math
import tomllib
from functools import cache
from importlib import resources
from typing import Any

from rom.case import Case, Cylinder, GasInlet, OperatingPoint, ShaftGeometry, TubeGeometry
from rom.case.geometry import ChristmasTree
from rom.case.validate import CaseError
from rom.case.walls import builtin_wall_friction
from rom.measured.reader import builtin_material

#: Surface descent of DR pellets measured ultrasonically in the demonstrator [m/s]
#: (D2.3 section 3.2, shaft_descent_summary.csv); the video figure (10.6 mm/s) is biased high.
DR_SURFACE_DESCENT_M_S = 8.9e-3


@cache
def _data() -> dict[str, Any]:
    text = resources.files("rom.case").joinpath("data/demonstrator.toml").read_text("utf-8")
    return tomllib.loads(text)


def demonstrator_geometry() -> ShaftGeometry:
    """The demonstrator's geometry with the source of every value (``data/demonstrator.toml``)."""
    g = dict(_data()["geometry"])
    sources = tuple(sorted(g.pop("sources").items()))
    return ShaftGeometry(
        height_m=g["height_m"],
        width_m=g["width_m"],
        depth_m=g["depth_m"],
        fill_height_m=g["fill_height_m"],
        hopper_outlet_width_m=g["hopper_outlet_width_m"],
        hopper_panel_angle_rad=math.radians(g["hopper_panel_angle_deg"]),
        level_offset_m=g["level_offset_m"],
        cylinders=tuple(Cylinder(**c) for c in g["cylinders"]),
        christmas_tree=ChristmasTree(**g["christmas_tree"]),
        gas_inlets=tuple(GasInlet(**i) for i in g["gas_inlets"]),
        sources=sources,
    )


def rig_materials() -> tuple[str, ...]:
    """Materials with a rig operating point in the demonstrator data."""
    return tuple(_data()["operating"])


def rig_operating_point(material: str) -> OperatingPoint:
    """The demonstrator's operating point of a material's trials (opening, discharge), no gas.

    Raises
    ------
    CaseError
        If the data give no operating point for the material.
    """
    ops = _data()["operating"]
    if material not in ops:
        raise CaseError(
            f"the demonstrator data have no operating point for {material!r}; known: "
            f"{', '.join(ops)} (give --opening and --discharge, or a case file)"
        )
    op = ops[material]
    return OperatingPoint(
        slide_opening_m=op["slide_opening_m"],
        gas_flow_m3_s=0.0,
        discharge_rate_m3_s=op["discharge_rate_m3_s"],
        sources=(
            ("slide_opening_m", op["source_opening"]),
            ("discharge_rate_m3_s", op["source_discharge"]),
        ),
    )


def demonstrator_case(material: str = "dr_pellet") -> Case:
    """The BFI demonstrator with a built-in material at that material's rig operating point.

    The discharge is imposed from the measured surface descent (a Beverloo slot estimate
    over-predicts the shaft discharge several times); the walls carry the built-in wall-friction
    angles of the material (assumed, ``data/wall_friction.csv``). Named
    ``bfi_demonstrator_<material>`` (``bfi_demonstrator_dr`` for DR pellets).
    """
    name = "bfi_demonstrator_dr" if material == "dr_pellet" else f"bfi_demonstrator_{material}"
    return Case(
        name,
        demonstrator_geometry(),
        builtin_material(material),
        rig_operating_point(material),
        walls=builtin_wall_friction(material),
    )


def tube_case(
    material: str = "wood_12", orifice_m: float = 0.106, gas_flow_m3_s: float = 0.0
) -> Case:
    """The 300 mm tube rig of D2.2 with a built-in material and a circular orifice."""
    op = OperatingPoint(slide_opening_m=orifice_m, gas_flow_m3_s=gas_flow_m3_s)
    return Case(f"tube_{material}", TubeGeometry(), builtin_material(material), op)
