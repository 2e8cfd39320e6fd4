"""Embedded default cases: the BFI demonstrator with DR pellets and the 300 mm tube rig."""

from __future__ import annotations

from rom.case import Case, OperatingPoint, ShaftGeometry, TubeGeometry
from rom.measured.reader import builtin_material

#: Surface descent of DR pellets measured ultrasonically in the demonstrator [m/s]
#: (D2.3 section 3.2, shaft_descent_summary.csv); the video figure (10.6 mm/s) is biased high.
DR_SURFACE_DESCENT_M_S = 8.9e-3


def demonstrator_case() -> Case:
    """The BFI demonstrator with DR pellets at the 106 mm slide opening, no gas.

    The discharge rate is imposed from the measured ultrasonic surface descent times the shaft
    cross-section (a Beverloo slot estimate over-predicts the measured shaft discharge several
    times).
    """
    geo = ShaftGeometry()
    q = DR_SURFACE_DESCENT_M_S * geo.width_m * geo.depth_m
    op = OperatingPoint(
        slide_opening_m=0.106,
        gas_flow_m3_s=0.0,
        discharge_rate_m3_s=q,
        sources=(
            ("slide_opening_m", "D2.3: DR-pellet trials at 106 mm"),
            (
                "discharge_rate_m3_s",
                "8.9 mm/s ultrasonic surface descent (D2.3 section 3.2) x 1.2 m x 0.3 m",
            ),
        ),
    )
    return Case("bfi_demonstrator_dr", geo, builtin_material("dr_pellet"), op)


def tube_case(
    material: str = "wood_12", orifice_m: float = 0.106, gas_flow_m3_s: float = 0.0
) -> Case:
    """The 300 mm tube rig of D2.2 with a built-in material and a circular orifice."""
    op = OperatingPoint(slide_opening_m=orifice_m, gas_flow_m3_s=gas_flow_m3_s)
    return Case(f"tube_{material}", TubeGeometry(), builtin_material(material), op)
