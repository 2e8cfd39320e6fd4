"""Gas solver: tube rig against closed-form Ergun, mass conservation, near-wall porosity."""

from __future__ import annotations

import numpy as np
import pytest
from skfem import MeshTri

from fem_core import gas
from fem_core.domain import GAS_INLET, TOP, WALL, Domain2D
from fem_core.errors import ConvergenceError
from fem_core.gas import (
    GasNumerics,
    GasProperties,
    PackedBed,
    WallPorosity,
    ergun_coefficients,
    ergun_pressure_gradient,
    ergun_velocity,
    solve_gas,
    solve_gas_on_mesh,
)
from fem_core.mesh import MeshOptions

RADIUS, HEIGHT = 0.15, 1.4  # the 300 mm tube rig, 1.4 m fill
AIR = GasProperties(density_kg_m3=1.2, viscosity_Pa_s=1.8e-5)
PELLETS = PackedBed(particle_diameter_m=0.0134, porosity=0.42)


def tube_mesh(nr: int, nz: int, grading: float = 1.0) -> MeshTri:
    """Tube (r, z) mesh; ``grading`` > 1 clusters the radial cells at the wall."""
    s = np.linspace(0.0, 1.0, nr + 1)
    r = RADIUS * (1.0 - (1.0 - s) ** grading)
    mesh = MeshTri.init_tensor(r, np.linspace(0, HEIGHT, nz + 1))
    return mesh.with_boundaries(
        {
            "inlet": lambda x: x[1] < 1e-9,
            "top": lambda x: x[1] > HEIGHT - 1e-9,
            "wall": lambda x: x[0] > RADIUS - 1e-9,
        }
    )


@pytest.mark.parametrize("u0", [0.5, 1.0])
def test_tube_reproduces_ergun_and_conserves_mass(u0: float) -> None:
    result = solve_gas_on_mesh(
        tube_mesh(6, 14), PELLETS, AIR, {"inlet": u0}, {"top": 0.0}, axisymmetric=True
    )
    taps = result.taps({"bottom": (0.05, 0.0), "mid": (0.1, 0.7)})
    expected = ergun_pressure_gradient(u0, PELLETS.porosity, PELLETS.particle_diameter_m, AIR)
    assert taps["bottom"] / HEIGHT == pytest.approx(expected, rel=5e-3)
    assert taps["mid"] / (HEIGHT - 0.7) == pytest.approx(expected, rel=5e-3)
    # Axisymmetric fluxes are for the whole tube: inflow = u0 pi R^2.
    assert result.inflow == pytest.approx(u0 * np.pi * RADIUS**2, rel=1e-12)
    assert abs(result.outflow - result.inflow) < 1e-8 * result.inflow


def test_ergun_inverse_is_consistent() -> None:
    a, b = ergun_coefficients(0.42, 0.0134, AIR)
    g = ergun_pressure_gradient(0.8, 0.42, 0.0134, AIR)
    assert ergun_velocity(g, a, b) == pytest.approx(0.8, rel=1e-12)


def test_discretised_ergun_is_the_closed_form_of_rom_physics() -> None:
    """fem_core keeps its own Ergun (engines import nothing of rom): the same constants, the
    same coefficients (a viscous, b inertial), pressure gradient and inverse as the closed form."""
    from rom.physics import correlations as closed

    assert (gas.ERGUN_VISCOUS, gas.ERGUN_INERTIAL) == (closed.ERGUN_VISCOUS, closed.ERGUN_INERTIAL)
    assert (gas.ERGUN_VISCOUS, gas.ERGUN_INERTIAL) == (150.0, 1.75)
    d, rho, mu = PELLETS.particle_diameter_m, AIR.density_kg_m3, AIR.viscosity_Pa_s
    eps = np.array([0.3, 0.38, 0.42, 0.6, 0.9, 0.99])  # bulk to near-wall porosities
    a, b = ergun_coefficients(eps, d, AIR)
    a_ref, b_ref = closed.ergun_coefficients(d, eps, rho, mu)
    np.testing.assert_allclose(a, a_ref, rtol=1e-14, atol=0.0)
    np.testing.assert_allclose(b, b_ref, rtol=1e-14, atol=0.0)
    assert np.all(a > 0.0) and np.all(b > 0.0)
    # the viscous term is linear in the velocity: a alone is the creeping-flow limit
    assert closed.ergun_pressure_gradient(1e-9, d, 0.42, rho, mu) == pytest.approx(
        a[2] * 1e-9, rel=1e-8
    )
    for u0 in (0.01, 0.5, 1.0, 3.0):
        for e in (0.38, 0.42, 0.6):
            g = ergun_pressure_gradient(u0, e, d, AIR)
            assert g == pytest.approx(
                float(closed.ergun_pressure_gradient(u0, d, e, rho, mu)), rel=1e-14
            )
    g = np.geomspace(1.0, 1e5, 11)  # Pa/m
    a, b = ergun_coefficients(0.42, d, AIR)
    np.testing.assert_allclose(
        ergun_velocity(g, a, b),
        closed.ergun_superficial_velocity(g, d, 0.42, rho, mu),
        rtol=1e-14,
        atol=0.0,
    )


def test_wall_porosity_tube_matches_parallel_channel_integral() -> None:
    """With a radial porosity profile and an imposed pressure drop the flow is axial and each
    radius carries u(r) = Ergun^-1(dp/H; eps(r)); the flux is the radial integral of that."""
    bed = PackedBed(0.0134, 0.42, WallPorosity())
    dp = 1000.0
    result = solve_gas_on_mesh(
        tube_mesh(30, 4, grading=3.0), bed, AIR, {}, {"inlet": dp, "top": 0.0}, axisymmetric=True
    )
    r = np.linspace(0.0, RADIUS, 20001)
    y = RADIUS - r
    eps = np.minimum(0.42 * (1 + 1.36 * np.exp(-5.0 * y / 0.0134)), 0.99)
    a, b = ergun_coefficients(eps, 0.0134, AIR)
    u = ergun_velocity(dp / HEIGHT, a, b)
    flux = 2 * np.pi * np.trapezoid(u * r, r)
    assert result.outflow == pytest.approx(flux, rel=5e-3)
    uniform = solve_gas_on_mesh(
        tube_mesh(30, 4), PELLETS, AIR, {}, {"inlet": dp, "top": 0.0}, axisymmetric=True
    )
    assert result.outflow > uniform.outflow  # wall channelling raises the flow


def test_shaft_gas_solve_side_inlets(tmp_path) -> None:
    domain = Domain2D(
        vertices=(
            (-0.6, 0.0),
            (0.6, 0.0),
            (0.6, 0.3),
            (0.6, 0.5),
            (0.6, 2.3),
            (-0.6, 2.3),
            (-0.6, 0.5),
            (-0.6, 0.3),
        ),
        segment_tags=(WALL, WALL, GAS_INLET, WALL, TOP, WALL, GAS_INLET, WALL),
    )
    q = 0.1  # m^2/s per unit depth
    result = solve_gas(
        domain, PELLETS, AIR, q, GasNumerics(mesh=MeshOptions(0.1), cache_dir=str(tmp_path))
    )
    assert result.inflow == pytest.approx(q, rel=1e-12)
    assert abs(result.outflow - q) < 1e-8 * q
    p = result.taps({"low": (0.0, 0.2), "high": (0.0, 2.0)})
    assert p["low"] > p["high"] > 0.0


def test_gas_non_convergence_raises() -> None:
    with pytest.raises(ConvergenceError) as info:
        solve_gas_on_mesh(
            tube_mesh(2, 4),
            PELLETS,
            AIR,
            {"inlet": 1.0},
            {"top": 0.0},
            GasNumerics(tolerance=1e-30, max_iterations=2),
        )
    assert info.value.history.size == 2


def test_wall_porosity_constants_and_bad_input() -> None:
    """Giese et al.'s constants give nearly 1 at a wall for the pellets' bulk porosity (a plane
    wall touches spheres only at points) and the excess decays to 1/e within 0.2 d."""
    wp = WallPorosity()
    assert 0.42 * (1.0 + wp.amplitude) == pytest.approx(1.0, abs=0.01)
    assert np.exp(-wp.decay * 0.2) == pytest.approx(np.exp(-1.0))
    with pytest.raises(ValueError, match="amplitude"):
        WallPorosity(amplitude=-0.1)
    with pytest.raises(ValueError, match="decay"):
        WallPorosity(decay=0.0)
