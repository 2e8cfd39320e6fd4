"""fem_core: the scikit-fem continuum engine of shaftrom.

Self-contained: it knows 2D domains and meshes (:mod:`fem_core.domain`, :mod:`fem_core.mesh`),
the Bingham-Papanastasiou rheology (:mod:`fem_core.rheology`), Taylor-Hood Stokes systems with
weak Navier slip (:mod:`fem_core.stokes`), the viscoplastic solid-flow solver
(:mod:`fem_core.solid`), its solution-adaptive meshing (:mod:`fem_core.adapt`), its
post-processing (:mod:`fem_core.post`) and the Darcy-Forchheimer (Ergun) gas solver
(:mod:`fem_core.gas`). It never imports ``rom`` or ``dem_core``.
"""

from fem_core.adapt import AdaptiveSolid, AdaptSettings, solve_solid_adaptive
from fem_core.domain import CircleHole, Domain2D, PolygonHole, rectangle, tube_domain
from fem_core.drag import fluidised_fraction
from fem_core.errors import ConvergenceError
from fem_core.gas import GasNumerics, GasProperties, GasResult, PackedBed, WallPorosity, solve_gas
from fem_core.mesh import MeshOptions, SizeField, build_mesh, channel_mesh
from fem_core.rheology import BinghamPapanastasiou
from fem_core.solid import (
    PlateFriction,
    SolidNumerics,
    SolidParams,
    SolidResult,
    solve_solid,
    solve_viscoplastic,
)

__all__ = [
    "AdaptSettings",
    "AdaptiveSolid",
    "BinghamPapanastasiou",
    "CircleHole",
    "ConvergenceError",
    "Domain2D",
    "GasNumerics",
    "GasProperties",
    "GasResult",
    "MeshOptions",
    "PackedBed",
    "PlateFriction",
    "PolygonHole",
    "SizeField",
    "SolidNumerics",
    "SolidParams",
    "SolidResult",
    "WallPorosity",
    "build_mesh",
    "channel_mesh",
    "fluidised_fraction",
    "solve_gas",
    "solve_solid",
    "solve_solid_adaptive",
    "solve_viscoplastic",
    "rectangle",
    "tube_domain",
]
