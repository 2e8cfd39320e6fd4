"""Coulomb wall friction: closed-form Janssen stress and plug velocity in a vertical channel, a
monotone response of a hopper flow to the wall friction, and the front-plate velocity model."""

from __future__ import annotations

import numpy as np
import pytest
from skfem import MeshTri

from fem_core.domain import OUTLET, TOP, WALL, Domain2D
from fem_core.mesh import MeshOptions
from fem_core.post import VelocityEvaluator, descent_profile, front_plate_factor
from fem_core.rheology import BinghamPapanastasiou
from fem_core.solid import SolidNumerics, SolidParams, solve_solid, solve_viscoplastic
from fem_core.stokes import SlipWall, VelocityBC

WIDTH, HEIGHT, RHO, G, DESCENT = 0.3, 1.0, 1000.0, 9.81, 0.01
NX = 7


def janssen_channel(depth: np.ndarray, mu_w: float) -> np.ndarray:
    """Plug between two Coulomb walls a width W apart, wall normal stress = the mean pressure
    (K = 1): dp/dd = rho g - 2 mu_w p / W, so p = rho g W / (2 mu_w) (1 - exp(-2 mu_w d / W))
    (Janssen 1895, Z. Ver. Dtsch. Ing. 39:1045, in plane form)."""
    return RHO * G * WIDTH / (2 * mu_w) * (1.0 - np.exp(-2.0 * mu_w * depth / WIDTH))


def channel() -> MeshTri:
    return MeshTri.init_tensor(
        np.linspace(-WIDTH / 2, WIDTH / 2, NX), np.linspace(0.0, HEIGHT, 21)
    ).with_boundaries(
        {
            "bottom": lambda x: x[1] < 1e-9,
            "top": lambda x: x[1] > HEIGHT - 1e-9,
            "wall": lambda x: np.abs(np.abs(x[0]) - WIDTH / 2) < 1e-9,
        }
    )


@pytest.mark.parametrize("mu_w", [0.2, 0.4])
def test_coulomb_channel_gives_janssen_stress_and_plug_velocity(mu_w: float) -> None:
    """With mu_w below sin(phi) = 0.64 the bed slides along the walls as a plug: the mean
    pressure averaged across the width follows plane Janssen with K = 1 (within 2.5 %, a nearly
    constant offset of about 45 Pa below the free top; on the
    axis alone about 2 % higher) and the descent is uniform across the channel."""
    result = solve_viscoplastic(
        channel(),
        {
            "bottom": VelocityBC(lambda x: np.array([0 * x[0], -DESCENT + 0 * x[0]]), (1,)),
            "wall": SlipWall(0.02, "coulomb", mu_w),
        },
        BinghamPapanastasiou(np.radians(40.0), 10.0, 1000.0),
        lambda x: np.array([0 * x[0], -RHO * G + 0 * x[0]]),
        lambda x: RHO * G * (HEIGHT - x[1]),
        SolidNumerics(pressure_feedback=True, pressure_filter_m=0.0),
        velocity_scale_m_s=DESCENT,
    )
    # Janssen's slice: the pressure averaged across the width at each height
    z = np.array([0.1, 0.3, 0.5, 0.7])
    xs = np.linspace(-WIDTH / 2, WIDTH / 2, 13)
    pts = np.vstack([np.tile(xs, z.size), np.repeat(z, xs.size)])
    p = (result.system.pb.probes(pts) @ result.pressure).reshape(z.size, xs.size).mean(axis=1)
    np.testing.assert_allclose(p, janssen_channel(HEIGHT - z, mu_w), rtol=0.025)
    assert p[0] < 0.85 * RHO * G * (HEIGHT - z[0])  # the walls carry part of the weight
    ev = VelocityEvaluator(result)
    x = np.linspace(0.0, WIDTH / 2 - 1e-6, 7)
    v = descent_profile(ev, "mid", 0.5, x).v_m_s
    # a plug to the regularisation (a finite m_p shears the near-rigid bed slightly)
    np.testing.assert_allclose(v, DESCENT, rtol=0.03)


def test_friction_changes_the_janssen_stress_as_predicted() -> None:
    """The two friction levels differ as the closed form says (no shared offset can pass)."""
    depth = np.array([0.5])
    ratio = janssen_channel(depth, 0.4) / janssen_channel(depth, 0.2)
    assert ratio[0] < 0.85


HALF, FILL, GAP, OPEN = 0.25, 0.8, 0.1, 0.06
HOPPER_Z = (HALF - GAP / 2) * np.tan(np.radians(60.0))


def hopper() -> Domain2D:
    return Domain2D(
        vertices=(
            (-OPEN / 2, 0.0),
            (OPEN / 2, 0.0),
            (GAP / 2, 0.0),
            (HALF, HOPPER_Z),
            (HALF, FILL),
            (-HALF, FILL),
            (-HALF, HOPPER_Z),
            (-GAP / 2, 0.0),
        ),
        segment_tags=(OUTLET, WALL, WALL, WALL, TOP, WALL, WALL, WALL),
    )


def test_profiles_respond_monotonically_to_wall_friction(tmp_path) -> None:
    """Identifiability: over mu_w = 0.05-0.5 the descent next to the wall falls and the centre
    descent rises, strictly, at a level above the hopper (continuity fixes the mean)."""
    wall_v, centre_v = [], []
    x = np.array([0.0, HALF - 0.01])
    for mu_w in (0.05, 0.25, 0.5):
        params = SolidParams(
            rheology=BinghamPapanastasiou(np.radians(35.0), 10.0, 100.0),
            bulk_density_kg_m3=1000.0,
            outlet_flux_m2_s=0.002,
            slip_length_m=0.02,
            wall_friction=((WALL, mu_w),),
        )
        num = SolidNumerics(mesh=MeshOptions(0.04), cache_dir=str(tmp_path))
        result = solve_solid(hopper(), params, num)
        v = descent_profile(VelocityEvaluator(result), "l", HOPPER_Z + 0.05, x).v_m_s
        centre_v.append(v[0])
        wall_v.append(v[1])
    assert np.all(np.diff(wall_v) < 0.0), wall_v
    assert np.all(np.diff(centre_v) > 0.0), centre_v


def test_coulomb_wall_needs_a_coefficient() -> None:
    with pytest.raises(ValueError, match="friction_coefficient"):
        SlipWall(0.02, "coulomb")
    with pytest.raises(ValueError, match="regularisation"):
        SlipWall(np.inf, "coulomb", 0.3)
    with pytest.raises(ValueError, match="coulomb"):
        SlipWall(0.02, "slip_layer", 0.3)


def test_front_plate_factor_matches_newtonian_gap_flow() -> None:
    """Without a yield stress (phi = 0) the gap flow is plane Poiseuille-like with a linear
    shear stress: u_plate = u - W tau_w / (6 mu_p), tau_w = mu_w p (closed form)."""
    rh = BinghamPapanastasiou(0.0, 50.0, 100.0)
    p, u, mu_w, gap = np.array([10.0, 30.0]), np.array([0.02, 0.05]), 0.3, 0.3
    factor = front_plate_factor(p, u, rh, mu_w, gap)
    expected = 1.0 - gap * mu_w * p / (6.0 * 50.0) / u
    np.testing.assert_allclose(factor, expected, rtol=1e-6)


def test_front_plate_is_a_sliding_plug_below_the_bulk_yield() -> None:
    """mu_w below sin(phi): the bed barely shears across the gap (layer at the plate within
    1 % of the depth average); above it the bed shears at the plate and the layer stops."""
    rh = BinghamPapanastasiou(np.radians(38.0), 10.0, 1000.0)
    p, u = np.array([5e3, 2e4]), np.array([0.01, 0.01])
    low = front_plate_factor(p, u, rh, np.tan(np.radians(18.0)), 0.3)
    assert np.all((low > 0.99) & (low < 1.0))
    high = front_plate_factor(p, u, rh, 0.8, 0.3)
    assert np.all(high < 0.5)
