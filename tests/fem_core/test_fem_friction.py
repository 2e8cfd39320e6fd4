"""Quasi-2D plate friction against the closed-form Janssen-type pressure of a plug column."""

from __future__ import annotations

import numpy as np
import pytest
from skfem import MeshTri

from fem_core.rheology import BinghamPapanastasiou
from fem_core.solid import PlateFriction, SolidNumerics, solve_viscoplastic
from fem_core.stokes import SlipWall, VelocityBC

WIDTH, HEIGHT, RHO, G = 0.3, 1.0, 1000.0, 9.81
MU_W, GAP, DESCENT = 0.3, 0.3, 0.01


def janssen_2d(depth: np.ndarray) -> np.ndarray:
    """Plug descending between free-slip walls with plate friction 2 mu_w p / W opposing it:
    dp/dd = rho g - 2 mu_w p / W, p(0) = 0, so p = rho g W / (2 mu_w) (1 - exp(-2 mu_w d / W))
    (the quasi-2D form of Janssen 1895, Z. Ver. Dtsch. Ing. 39:1045, with K = 1)."""
    return RHO * G * GAP / (2 * MU_W) * (1.0 - np.exp(-2.0 * MU_W * depth / GAP))


@pytest.mark.parametrize("filter_m", [0.0, 0.1])
def test_plate_friction_gives_janssen_pressure(filter_m: float) -> None:
    """Unfiltered feedback matches Janssen to 0.2 %; the default 0.1 m yield-pressure filter
    (natural boundaries, so its slope vanishes at the top and bottom) biases it by about 1 %."""
    mesh = MeshTri.init_tensor(
        np.linspace(-WIDTH / 2, WIDTH / 2, 5), np.linspace(0.0, HEIGHT, 21)
    ).with_boundaries(
        {
            "bottom": lambda x: x[1] < 1e-9,
            "top": lambda x: x[1] > HEIGHT - 1e-9,
            "wall": lambda x: np.abs(np.abs(x[0]) - WIDTH / 2) < 1e-9,
        }
    )
    conditions = {
        "bottom": VelocityBC(lambda x: np.array([0 * x[0], -DESCENT + 0 * x[0]])),
        "wall": SlipWall(np.inf),
    }
    result = solve_viscoplastic(
        mesh,
        conditions,
        BinghamPapanastasiou(np.radians(30.0), 10.0, 10.0),
        lambda x: np.array([0 * x[0], -RHO * G + 0 * x[0]]),
        lambda x: RHO * G * (HEIGHT - x[1]),
        SolidNumerics(pressure_feedback=True, pressure_filter_m=filter_m),
        plate_friction=PlateFriction(MU_W, GAP),
        velocity_scale_m_s=DESCENT,
    )
    z = np.array([0.0, 0.25, 0.5])
    p = result.system.pb.probes(np.vstack([0 * z, z])) @ result.pressure
    np.testing.assert_allclose(p, janssen_2d(HEIGHT - z), rtol=2e-3 if filter_m == 0.0 else 0.015)
    # Far below the lithostatic value: the plates carry part of the weight.
    assert p[0] < 0.5 * RHO * G * HEIGHT
    assert result.stages[-1][1] is True


def test_plug_flow_residence_time_is_exact() -> None:
    from fem_core.post import residence_times

    mesh = MeshTri.init_tensor(
        np.linspace(-WIDTH / 2, WIDTH / 2, 5), np.linspace(0.0, HEIGHT, 11)
    ).with_boundaries(
        {
            "bottom": lambda x: x[1] < 1e-9,
            "top": lambda x: x[1] > HEIGHT - 1e-9,
            "wall": lambda x: np.abs(np.abs(x[0]) - WIDTH / 2) < 1e-9,
        }
    )
    conditions = {
        "bottom": VelocityBC(lambda x: np.array([0 * x[0], -DESCENT + 0 * x[0]])),
        "wall": SlipWall(np.inf),
    }
    result = solve_viscoplastic(
        mesh,
        conditions,
        BinghamPapanastasiou(np.radians(30.0), 10.0, 10.0),
        lambda x: np.array([0 * x[0], -RHO * G + 0 * x[0]]),
        lambda x: RHO * G * (HEIGHT - x[1]),
        # the tracer, not the rheology, is under test: lithostatic keeps the field uniform to
        # round-off (with the feedback it is uniform to the linear-solve tolerance only)
        SolidNumerics(pressure_feedback=False),
    )
    rtd = residence_times(result, HEIGHT, -WIDTH / 2, WIDTH / 2, n_paths=11)
    assert rtd.arrived_fraction == pytest.approx(1.0)
    # Heun steps are exact in a uniform field; the first half step and the cut last step too.
    assert rtd.mean_s == pytest.approx(HEIGHT / DESCENT, rel=1e-9)
    assert rtd.cv < 1e-9


def test_without_friction_pressure_is_lithostatic() -> None:
    assert janssen_2d(np.array([1e-6]))[0] == pytest.approx(RHO * G * 1e-6, rel=1e-5)
