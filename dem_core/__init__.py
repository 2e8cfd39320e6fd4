"""dem_core: a compact soft-sphere discrete element engine (numba).

Spheres, fixed walls, contacts and a per-particle external force (e.g. gas drag). Physics
inputs are :class:`ContactParameters` (mass-related form) and the walls of
:mod:`dem_core.walls`; numerical settings are :class:`Numerics`; the time step is derived
(:func:`time_step`). :mod:`dem_core.layout` names the fields of the packed state tables.
"""

from . import layout
from .openmp import set_default_wait_policy
from .params import (
    MIN_STEPS_PER_COLLISION,
    ContactParameters,
    Numerics,
    TimeStepError,
    time_step,
)
from .simulation import DEFAULT_GRAVITY_M_S2, ContactCount, Simulation
from .walls import Box, ConvexPolygon, Plane, RevolvedSegment, cone, cylinder, rectangle, slide_gate

__all__ = [
    "DEFAULT_GRAVITY_M_S2",
    "MIN_STEPS_PER_COLLISION",
    "Box",
    "ContactCount",
    "ContactParameters",
    "ConvexPolygon",
    "Numerics",
    "Plane",
    "RevolvedSegment",
    "Simulation",
    "TimeStepError",
    "cone",
    "cylinder",
    "layout",
    "rectangle",
    "set_default_wait_policy",
    "slide_gate",
    "time_step",
]
