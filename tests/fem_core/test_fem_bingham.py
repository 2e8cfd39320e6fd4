"""Bingham plug flow in a channel (large m_p) against the analytic plug width and profile."""

from __future__ import annotations

import numpy as np
import pytest

from fem_core.errors import ConvergenceError
from fem_core.mesh import channel_mesh
from fem_core.post import VelocityEvaluator
from fem_core.rheology import BinghamPapanastasiou
from fem_core.solid import SolidNumerics, solve_viscoplastic
from fem_core.stokes import SlipWall, VelocityBC

GRADIENT, YIELD, MU_P, WIDTH = 1.0, 0.2, 1.0, 1.0  # Pa/m, Pa, Pa s, m
PLUG_HALF_WIDTH = YIELD / GRADIENT  # shear stress G |y| equals tau_y at the plug edge


def exact(y: np.ndarray) -> np.ndarray:
    """Bingham Poiseuille profile with no slip (Bird, Stewart & Lightfoot, Transport Phenomena)."""
    yy = np.maximum(np.abs(y), PLUG_HALF_WIDTH)
    return GRADIENT / (2 * MU_P) * (WIDTH**2 / 4 - yy**2) - YIELD / MU_P * (WIDTH / 2 - yy)


def _conditions():
    def zero(x):
        return np.zeros_like(x)

    return {
        "wall": SlipWall(0.0),
        "inlet": VelocityBC(zero, (1,)),
        "outlet": VelocityBC(zero, (1,)),
    }


def _solve(numerics: SolidNumerics):
    mesh = channel_mesh(0.5, WIDTH, 4, 24)
    rheology = BinghamPapanastasiou(0.0, MU_P, 1e3, cohesion_Pa=YIELD)
    return solve_viscoplastic(
        mesh,
        _conditions(),
        rheology,
        lambda x: np.array([GRADIENT + 0.0 * x[0], 0.0 * x[0]]),
        lambda x: 0.0 * x[0],
        numerics,
    )


def test_bingham_plug_width_and_profile() -> None:
    result = _solve(SolidNumerics(tolerance=1e-6, stage_tolerance=1e-3))
    y = np.linspace(-0.499, 0.499, 999)
    u = VelocityEvaluator(result)(np.vstack([np.full_like(y, 0.25), y]))[0]
    assert np.sqrt(np.mean((u - exact(y)) ** 2)) < 0.01 * exact(np.zeros(1))[0]
    # Plug: shear rate below 1 % of the Newtonian scale G W / mu_p.
    plug = np.abs(np.gradient(u, y)) < 0.01 * GRADIENT * WIDTH / MU_P
    half = 0.5 * (y[plug].max() - y[plug].min())
    cell = WIDTH / 24
    assert abs(half - PLUG_HALF_WIDTH) < cell, half
    assert result.iterations == len(result.history)


def test_non_convergence_raises_with_history() -> None:
    with pytest.raises(ConvergenceError) as info:
        _solve(SolidNumerics(tolerance=1e-8, max_iterations=3))
    assert info.value.history.size == 3
    assert info.value.history[0] == 1.0


@pytest.mark.parametrize("law", ["slip_layer", "bulk"])
def test_bingham_channel_wall_slip(law: str) -> None:
    """Yielded material at a Navier wall slips by u_w = beta (tau_w - tau_y) / mu_p for both
    slip laws (tau_w = G W / 2 from the momentum balance); the profile is the no-slip one
    shifted by u_w."""
    beta = 0.1
    mesh = channel_mesh(0.5, WIDTH, 4, 24)
    conditions = _conditions()
    conditions["wall"] = SlipWall(beta, law)
    rheology = BinghamPapanastasiou(0.0, MU_P, 1e3, cohesion_Pa=YIELD)
    result = solve_viscoplastic(
        mesh,
        conditions,
        rheology,
        lambda x: np.array([GRADIENT + 0.0 * x[0], 0.0 * x[0]]),
        lambda x: 0.0 * x[0],
        SolidNumerics(tolerance=1e-6, stage_tolerance=1e-3),
    )
    u_wall = beta * (GRADIENT * WIDTH / 2 - YIELD) / MU_P
    y = np.linspace(-0.499, 0.499, 999)
    u = VelocityEvaluator(result)(np.vstack([np.full_like(y, 0.25), y]))[0]
    assert u[0] == pytest.approx(u_wall + exact(y[:1])[0], rel=0.01)
    assert np.sqrt(np.mean((u - exact(y) - u_wall) ** 2)) < 0.01 * (exact(np.zeros(1))[0] + u_wall)
