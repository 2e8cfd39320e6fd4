"""Layouts of the engine's packed tables, for code that reads the state (exporters, converters).

The kernels store a contact law as a float64 row of ``LAW_SIZE`` entries
(:meth:`dem_core.params.ContactParameters.as_array`), a wall as a kind code plus a float row
(:func:`dem_core.walls.wall_table`) and a particle's status in ``Simulation.array("alive")``.
These are the names of those fields and codes; they are defined once, with the kernels.

Law row, indices: ``KN`` normal stiffness per unit effective mass (1/s^2), ``GN`` normal
damping rate (1/s), ``KAPPA`` tangential over normal stiffness (-), ``MU`` sliding friction
(-), ``MUR`` rolling friction (-), ``ROLL_MODEL`` the rolling model (``ROLL_CONSTANT`` or
``ROLL_EPSD``), ``ETA_R`` rolling damping ratio (-), ``CLIP`` 1 where the normal force is
clipped at zero (0 otherwise), ``RESTITUTION`` the restitution the law was made for (-).

Wall kinds: ``PLANE``, ``POLYGON``, ``BOX``, ``REVOLVED``.

Particle status: ``REMOVED`` (left the removal box, or pending insertion), ``MOBILE``,
``FIXED`` (immobile rough-wall particle).
"""

from __future__ import annotations

from ._kernels.contact import (
    BOX,
    CLIP,
    ETA_R,
    GN,
    KAPPA,
    KN,
    LAW_SIZE,
    MU,
    MUR,
    PLANE,
    POLYGON,
    RESTITUTION,
    REVOLVED,
    ROLL_CONSTANT,
    ROLL_EPSD,
    ROLL_MODEL,
)
from ._kernels.neighbors import FIXED, MOBILE, REMOVED

__all__ = [
    "BOX",
    "CLIP",
    "ETA_R",
    "FIXED",
    "GN",
    "KAPPA",
    "KN",
    "LAW_SIZE",
    "MOBILE",
    "MU",
    "MUR",
    "PLANE",
    "POLYGON",
    "REMOVED",
    "RESTITUTION",
    "REVOLVED",
    "ROLL_CONSTANT",
    "ROLL_EPSD",
    "ROLL_MODEL",
]
