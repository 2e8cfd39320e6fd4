"""The one case model: shaft and tube geometry, material, operating point (frozen, SI, TOML)."""

from rom.case.geometry import (
    ChristmasTree,
    Cylinder,
    EvaluationLevel,
    GasInlet,
    ShaftGeometry,
    TubeGeometry,
)
from rom.case.material import (
    ARCHING_CIRCLE_DIAMETERS,
    SLOT_TO_CIRCLE_ARCHING,
    ContactParameters,
    Material,
    QuantilePSD,
    Rheology,
    TablePSD,
)
from rom.case.model import DEMONSTRATOR_MAX_PARTICLE_M, Case, OperatingPoint
from rom.case.validate import CaseError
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
