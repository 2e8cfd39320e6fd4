"""Gas drag on the solid: a bed with upward flow against the closed-form effective weight, up to
incipient fluidisation, and the fluidised fraction beyond it."""

from __future__ import annotations

import numpy as np
import pytest

from fem_core.domain import GAS_INLET, OUTLET, TOP, WALL, Domain2D
from fem_core.drag import fluidised_fraction
from fem_core.gas import (
    GasNumerics,
    GasProperties,
    PackedBed,
    ergun_coefficients,
    ergun_velocity,
    solve_gas,
)
from fem_core.mesh import MeshOptions
from fem_core.rheology import BinghamPapanastasiou
from fem_core.solid import SolidNumerics, SolidParams, solve_solid

WIDTH, HEIGHT, INLET = 0.2, 0.6, 0.05
RHO_B, G = 1000.0, 9.80665
AIR = GasProperties(1.2, 1.8e-5)
BED = PackedBed(0.01, 0.4)


def column() -> Domain2D:
    h = WIDTH / 2
    return Domain2D(
        vertices=((-h, 0.0), (h, 0.0), (h, INLET), (h, HEIGHT), (-h, HEIGHT), (-h, INLET)),
        segment_tags=(OUTLET, GAS_INLET, WALL, TOP, WALL, GAS_INLET),
    )


def gas_for(ratio: float, cache: str):
    """Gas solve whose uniform upper-column gradient is ``ratio`` times the bed weight."""
    a, b = ergun_coefficients(BED.porosity, BED.particle_diameter_m, AIR)
    u0 = float(ergun_velocity(ratio * RHO_B * G, a, b))
    num = GasNumerics(mesh=MeshOptions(0.04), cache_dir=cache)
    return solve_gas(column(), BED, AIR, u0 * WIDTH, num)


@pytest.mark.parametrize("ratio", [0.0, 0.5, 0.9])
def test_solid_pressure_is_the_effective_weight(tmp_path, ratio: float) -> None:
    """Between free-slip walls the bed carries its weight less the drag: above the inlets the
    solved mean pressure is (rho_b g - G)(H - z) with G the Ergun gradient (closed form),
    down to 10 % of the lithostatic value at 0.9 of incipient fluidisation."""
    params = SolidParams(
        rheology=BinghamPapanastasiou(np.radians(30.0), 10.0, 100.0),
        bulk_density_kg_m3=RHO_B,
        outlet_flux_m2_s=0.002,
        slip_length_m=np.inf,
    )
    num = SolidNumerics(mesh=MeshOptions(0.04), cache_dir=str(tmp_path))
    gas = gas_for(ratio, str(tmp_path)) if ratio > 0.0 else None
    result = solve_solid(column(), params, num, mesh=None if gas is None else gas.mesh, gas=gas)
    z = np.array([0.3, 0.4, 0.5])
    p = result.system.pb.probes(np.vstack([0 * z, z])) @ result.pressure
    expected = (1.0 - ratio) * RHO_B * G * (HEIGHT - z)
    np.testing.assert_allclose(p, expected, rtol=0.03, atol=0.01 * RHO_B * G * HEIGHT)
    if gas is not None:
        p_gas = gas.pressure_at(np.vstack([0 * z, z]))
        np.testing.assert_allclose(p_gas, ratio * RHO_B * G * (HEIGHT - z), rtol=0.01)


def test_fluidised_fraction_beyond_incipient_fluidisation(tmp_path) -> None:
    """Past the weight (1.2 x) the whole column above the inlets is fluidised; at 0.9 x only
    spots at the inlet corners, where the entering gas concentrates (flow singularity)."""
    below, _ = fluidised_fraction(gas_for(0.9, str(tmp_path)), RHO_B)
    above, _ = fluidised_fraction(gas_for(1.2, str(tmp_path)), RHO_B)
    assert below < 0.05
    assert above > 0.8


def test_gas_on_another_mesh_is_refused(tmp_path) -> None:
    gas = gas_for(0.5, str(tmp_path))
    params = SolidParams(
        rheology=BinghamPapanastasiou(np.radians(30.0), 10.0, 100.0),
        bulk_density_kg_m3=RHO_B,
        outlet_flux_m2_s=0.002,
    )
    num = SolidNumerics(mesh=MeshOptions(0.05), cache_dir=str(tmp_path))
    with pytest.raises(ValueError, match="same domain and mesh"):
        solve_solid(column(), params, num, gas=gas)
