"""The one case model: shaft and tube geometry, material, operating point (frozen, SI, TOML)."""

from rom.case.model import (
    ARCHING_CIRCLE_DIAMETERS,
    DEMONSTRATOR_MAX_PARTICLE_M,
    SLOT_TO_CIRCLE_ARCHING,
    Case,
    CaseError,
    ChristmasTree,
    ContactParameters,
    Cylinder,
    EvaluationLevel,
    GasInlet,
    Material,
    OperatingPoint,
    QuantilePSD,
    Rheology,
    ShaftGeometry,
    TablePSD,
    TubeGeometry,
)
from rom.physics.constants import G

__all__ = [
    "ARCHING_CIRCLE_DIAMETERS",
    "Case",
    "CaseError",
    "ChristmasTree",
    "ContactParameters",
    "Cylinder",
    "DEMONSTRATOR_MAX_PARTICLE_M",
    "EvaluationLevel",
    "G",
    "GasInlet",
    "Material",
    "OperatingPoint",
    "QuantilePSD",
    "Rheology",
    "SLOT_TO_CIRCLE_ARCHING",
    "ShaftGeometry",
    "TablePSD",
    "TubeGeometry",
]
