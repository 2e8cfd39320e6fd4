"""Gas-solid coupling: dem_core particles and a porous-media gas flow on a coarse grid.

The pieces, each usable alone: the grid (:mod:`rom.engines.coupling.grid`), the kernel porosity
(:mod:`rom.engines.coupling.kernel`), the finite-volume Darcy-Forchheimer gas solve
(:mod:`rom.engines.coupling.gas`), the particle forces and the coupled loop
(:mod:`rom.engines.coupling.state`), and the tube rig with air
(:mod:`rom.engines.coupling.tube`). Their public names are re-exported here.

The gas solve is this package's own rather than :func:`fem_core.gas.solve_gas_on_mesh`: the
porosity is a field per cell on the same structured grid the kernel fills (no interpolation
between meshes), and the resistance law is Ergun's or Di Felice's per cell.
"""

from rom.engines.coupling.gas import (
    DRAG_MODELS,
    CouplingSettings,
    GasSolution,
    GasState,
    resistance,
    solve_gas,
)
from rom.engines.coupling.grid import (
    GRID_KINDS,
    INFLOW_SIDES,
    CouplingError,
    CouplingGrid,
    GasInflow,
    planar_grid,
    shaft_grid,
    shaft_inflows,
    tube_grid,
)
from rom.engines.coupling.kernel import (
    KERNEL_CUTOFF_SIGMA,
    MIN_OPEN_FRACTION,
    KernelWeights,
    PorosityField,
    kernel_weights,
    porosity_field,
    uniform_porosity,
)
from rom.engines.coupling.state import CouplingState, GasCoupling, particle_forces, solid_velocity
from rom.engines.coupling.tube import (
    TUBE_FIT_MARGIN_D,
    CoupledDischarge,
    TubePressureDrop,
    TubePressurePoint,
    tube_discharge_coupled,
    tube_pressure_drop,
)
from rom.engines.dem_tube import settle_bed

__all__ = [
    "DRAG_MODELS",
    "GRID_KINDS",
    "INFLOW_SIDES",
    "KERNEL_CUTOFF_SIGMA",
    "MIN_OPEN_FRACTION",
    "TUBE_FIT_MARGIN_D",
    "CoupledDischarge",
    "CouplingError",
    "CouplingGrid",
    "CouplingSettings",
    "CouplingState",
    "GasCoupling",
    "GasInflow",
    "GasSolution",
    "GasState",
    "KernelWeights",
    "PorosityField",
    "TubePressureDrop",
    "TubePressurePoint",
    "kernel_weights",
    "particle_forces",
    "planar_grid",
    "porosity_field",
    "resistance",
    "settle_bed",
    "shaft_grid",
    "shaft_inflows",
    "solid_velocity",
    "solve_gas",
    "tube_discharge_coupled",
    "tube_grid",
    "tube_pressure_drop",
    "uniform_porosity",
]
