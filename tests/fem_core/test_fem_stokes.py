"""Verification of the Stokes core: Navier-slip channel flow against the analytic profile."""

from __future__ import annotations

import numpy as np
import pytest
from skfem import Functional

from fem_core.mesh import channel_mesh
from fem_core.stokes import SlipWall, StokesSystem, VelocityBC

LENGTH, WIDTH, MU, FORCE = 1.0, 0.5, 2.0, 3.0
WAVENUMBER = np.pi / WIDTH  # cos forcing: the exact profile is not a polynomial


def exact_profile(y: np.ndarray, beta: float) -> np.ndarray:
    """u(y) for -mu u'' = F cos(k y) with u = -beta u' at y = +-W/2 (Navier slip)."""
    k, h2 = WAVENUMBER, 0.5 * WIDTH
    c = beta * FORCE / (MU * k) * np.sin(k * h2) - FORCE / (MU * k**2) * np.cos(k * h2)
    return FORCE / (MU * k**2) * np.cos(k * y) + c


def channel_error(n: int, beta: float) -> float:
    mesh = channel_mesh(LENGTH, WIDTH, 2 * n, n)

    def zero(x):
        return np.zeros_like(x)

    # Ends: no cross flow, normal traction free (exact for the fully developed profile).
    conditions = {
        "wall": SlipWall(beta),
        "inlet": VelocityBC(zero, (1,)),
        "outlet": VelocityBC(zero, (1,)),
    }
    system = StokesSystem(
        mesh, conditions, lambda x: np.array([FORCE * np.cos(WAVENUMBER * x[1]), 0.0 * x[1]])
    )
    mu = np.full(system.ub.dx.shape, MU)
    mu_f = {t: np.full(v[1].dx.shape, MU) for t, v in system.slip.items()}
    x = system.solve(system.assemble(mu, mu_f), system.full_rhs())

    @Functional
    def sq(w):
        return (w["u"][0] - exact_profile(w.x[1], beta)) ** 2 + w["u"][1] ** 2

    return float(np.sqrt(sq.assemble(system.ub, u=system.ub.interpolate(x[: system.nu]))))


@pytest.mark.parametrize("beta", [0.05, 0.0])
def test_navier_slip_channel_converges_at_p2_rate(beta: float) -> None:
    errors = np.array([channel_error(n, beta) for n in (4, 8, 16)])
    rates = np.log2(errors[:-1] / errors[1:])
    assert errors[-1] < 5e-5 * np.max(np.abs(exact_profile(np.zeros(1), beta)))
    # Taylor-Hood P2 velocity: L2 error O(h^3); the coarsest pair is still pre-asymptotic.
    assert rates[-1] > 2.8 and np.all(rates > 2.6), rates


def test_slip_length_changes_the_wall_velocity() -> None:
    # Sanity of the analytic reference: no slip vanishes at the wall, slip does not.
    assert exact_profile(np.array([0.5 * WIDTH]), 0.0)[0] == pytest.approx(0.0, abs=1e-12)
    assert exact_profile(np.array([0.5 * WIDTH]), 0.05)[0] > 0.0
