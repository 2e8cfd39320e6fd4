"""The two porous-media gas solvers on one shaft: finite volumes (DEM coupling) against P2 FEM.

Both solve steady Darcy-Forchheimer flow with Ergun's resistance, inflow through the case's side
inlets, p = 0 on the bed surface and no flux elsewhere, on the default demonstrator with a
uniform bed. The FEM (:func:`fem_core.solve_gas`, P2, Newton) is the reference; the finite
volumes (:func:`rom.engines.coupling.solve_gas`, cell-centred on a structured grid whose cells
are cut by the walls and internals) converge towards it at first order in the cell size.

The measured differences and their convergence are recorded in
benchmarks/results/gas-solvers.json (docs/validation.md); the tests assert the rates and bounds.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest
from skfem import ElementTriP2, FacetBasis, Functional

from fem_core import GasNumerics, MeshOptions
from fem_core import solve_gas as solve_gas_fem
from fem_core.domain import GAS_INLET
from rom.case import Case
from rom.case.defaults import demonstrator_case
from rom.engines.coupling import GasState, shaft_grid, shaft_inflows, uniform_porosity
from rom.engines.coupling import solve_gas as solve_gas_fv
from rom.engines.fem_bridge import fem_inputs

#: Gas flow of the comparison [m^3/s], close to the tube rig's 193 m^3/h.
GAS_FLOW_M3_S = 0.05
#: A point in the dead hopper below the inlets and the tree (x, z) [m].
HOPPER_POINT_M = (0.0, 0.02)
#: Cell sizes of the finite-volume grids [m], each half the one before.
CELLS_M = (0.1, 0.05, 0.025)
#: Largest ratio of the inlet-pressure difference after halving the cells to the one before
#: (measured 0.45 for both halvings).
HALVING_RATIO = 0.6
#: Inlet-pressure difference allowed at 2.5 cm cells [-] (measured 4.9 %).
INLET_TOLERANCE = 0.07
#: Hopper-pressure difference allowed on every grid [-] (measured at most 0.9 %).
HOPPER_TOLERANCE = 0.015
#: Mass conservation of both solvers: outflow against the imposed flow [-].
FLOW_TOLERANCE = 1e-9


@functools.cache
def _case() -> Case:
    base = demonstrator_case()
    return base.with_(operating=dataclasses.replace(base.operating, gas_flow_m3_s=GAS_FLOW_M3_S))


@functools.cache
def _fem(mesh_size_m: float | None = None) -> tuple[float, float, float]:
    """FEM: mean inlet pressure [Pa], hopper pressure [Pa], outflow of the rig [m^3/s]."""
    inputs = fem_inputs(_case())
    numerics = GasNumerics() if mesh_size_m is None else GasNumerics(MeshOptions(mesh_size_m))
    res = solve_gas_fem(inputs.domain, inputs.bed, inputs.gas, inputs.gas_inflow_m2_s, numerics)
    # the inflow is uniform along the inlets, so the flow-weighted mean is the length mean
    facets = FacetBasis(res.mesh, ElementTriP2(), facets=res.mesh.boundaries[GAS_INLET])
    integral = Functional(lambda w: w["p"]).assemble(facets, p=facets.interpolate(res.pressure))
    length = Functional(lambda w: 1.0 + 0.0 * w.x[0]).assemble(facets)
    hopper = float(res.pressure_at(np.array(HOPPER_POINT_M)[:, None])[0])
    return float(integral / length), hopper, res.outflow * inputs.depth_m


@functools.cache
def _fv(cell_m: float) -> tuple[float, float, float]:
    """Finite volumes: mean inlet pressure [Pa], hopper pressure [Pa], outflow [m^3/s].

    The inlet pressure is the solver's own value on the inflow faces: the cell-centre pressure
    extrapolated over the half cell with the cell's resistance.
    """
    case = _case()
    geo, mat, op = case.geometry, case.material, case.operating
    grid = shaft_grid(geo, cell_m)
    field = uniform_porosity(grid, mat.bulk_porosity, mat.effective_diameter_m)
    inflows = shaft_inflows(geo, op.gas_flow_m3_s)
    sol = solve_gas_fv(grid, field, GasState(op.gas_density_kg_m3, op.gas_viscosity_Pa_s), inflows)
    edges_x, edges_z = grid.lateral_edges_m, grid.z_edges_m
    weighted = 0.0
    for inflow in inflows:
        assert inflow.side in ("left", "right") and inflow.range_m is not None
        col = 0 if inflow.side == "left" else grid.shape[0] - 1
        z0, z1 = inflow.range_m
        overlap = np.clip(edges_z[1:], z0, z1) - np.clip(edges_z[:-1], z0, z1)
        area = overlap * grid.depth_m * grid.open_fraction[col]
        keep = area > 0.0
        speed = inflow.flow_m3_s / area[keep].sum()
        half = 0.5 * (edges_x[col + 1] - edges_x[col])
        face = sol.pressure_Pa[col, keep] + sol.resistance_Pa_s_m2[col, keep] * speed * half
        weighted += float(np.sum(face * speed * area[keep]))
    hopper = float(sol.mean_pressure_Pa(grid)[0])
    return weighted / op.gas_flow_m3_s, hopper, sol.outflow_m3_s


def test_both_solvers_conserve_the_gas_flow():
    assert _fem()[2] == pytest.approx(GAS_FLOW_M3_S, rel=FLOW_TOLERANCE)
    for cell in CELLS_M:
        assert _fv(cell)[2] == pytest.approx(GAS_FLOW_M3_S, rel=FLOW_TOLERANCE)


def test_inlet_pressure_converges_to_the_fem_as_the_cells_shrink():
    inlet_fem = _fem()[0]
    assert 60.0 < inlet_fem < 110.0  # Ergun over the 1.3-1.4 m of bed above the inlets
    diffs = [abs(_fv(cell)[0] / inlet_fem - 1.0) for cell in CELLS_M]
    for coarse, fine in zip(diffs[:-1], diffs[1:], strict=True):
        assert fine < HALVING_RATIO * coarse, diffs
    assert diffs[-1] < INLET_TOLERANCE, diffs


def test_hopper_pressure_agrees_on_every_grid():
    hopper_fem = _fem()[1]
    for cell in CELLS_M:
        assert _fv(cell)[1] == pytest.approx(hopper_fem, rel=HOPPER_TOLERANCE), cell


@pytest.mark.slow
def test_fine_grid_within_three_percent_of_the_refined_fem():
    # measured: FEM at 2.5 cm elements 84.4 Pa; finite volumes 87.9 Pa (2.5 cm cells, +4.1 %)
    # and 85.8 Pa (1.25 cm cells, +1.7 %)
    inlet_fem = _fem(0.025)[0]
    mid, fine = (abs(_fv(cell)[0] / inlet_fem - 1.0) for cell in (0.025, 0.0125))
    assert fine < HALVING_RATIO * mid
    assert fine < 0.03
