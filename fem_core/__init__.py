"""fem_core: the scikit-fem continuum engine of shaftrom.

Self-contained: it knows 2D domains and meshes (:mod:`fem_core.domain`, :mod:`fem_core.mesh`),
the Bingham-Papanastasiou rheology (:mod:`fem_core.rheology`), Taylor-Hood Stokes systems with
weak Navier slip (:mod:`fem_core.stokes`), the viscoplastic solid-flow solver
(:mod:`fem_core.solid`), its post-processing (:mod:`fem_core.post`) and the Darcy-Forchheimer
(Ergun) gas solver (:mod:`fem_core.gas`). It never imports ``rom`` or ``dem_core``.
"""

from fem_core.domain import CircleHole, Domain2D, PolygonHole, rectangle, tube_domain
from fem_core.errors import ConvergenceError
from fem_core.gas import GasNumerics, GasProperties, GasResult, PackedBed, WallPorosity, solve_gas
from fem_core.mesh import MeshOptions, build_mesh, channel_mesh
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
    "SolidNumerics",
    "SolidParams",
    "SolidResult",
    "WallPorosity",
    "build_mesh",
    "channel_mesh",
    "solve_gas",
    "solve_solid",
    "solve_viscoplastic",
    "rectangle",
    "tube_domain",
]
