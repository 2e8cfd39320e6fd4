"""Verification of the Stokes core: Navier-slip channel flow against the analytic profile."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from skfem import Functional

from fem_core.mesh import MeshOptions, channel_mesh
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


def _demo_system():
    from fem_core.domain import CircleHole, Domain2D
    from fem_core.mesh import build_mesh
    from fem_core.solid import outlet_profile

    domain = Domain2D(
        vertices=((-0.1, 0), (0.1, 0), (0.5, 0.5), (0.5, 1), (-0.5, 1), (-0.5, 0.5)),
        segment_tags=("outlet", "wall", "side", "top", "noslip", "wall"),
        circles=(CircleHole(0.0, 0.6, 0.1),),
    )
    mesh = build_mesh(domain, MeshOptions(0.12), use_cache=False)
    conditions = {
        "outlet": VelocityBC(outlet_profile(-0.1, 0.1, 1.0)),
        "wall": SlipWall(0.05),
        "noslip": SlipWall(0.0),
        "internal": SlipWall(np.inf),
        "side": SlipWall(0.3),
    }
    return StokesSystem(mesh, conditions, lambda x: np.array([0 * x[0], -1 + 0 * x[0]]))


def test_fast_wall_assembly_matches_plain_forms() -> None:
    system = _demo_system()
    rng = np.random.default_rng(1)
    u = rng.normal(size=system.nu)
    for tag, (beta, fu, _fp, _pv) in system.slip.items():
        mu_f = np.exp(rng.normal(size=fu.dx.shape))
        ft = system._facet[tag]
        fast = sp.coo_matrix(
            (ft.nitsche(mu_f, 7.0, beta).ravel(), (ft.rows, ft.cols)), shape=(system.nu,) * 2
        ).tocsr()
        plain = system.nitsche_reference(fu, mu_f, 7.0, beta)
        assert abs(fast - plain).max() < 1e-12 * abs(plain).max()
        tangent = -np.abs(rng.normal(size=fu.dx.shape))
        n_fast = system.facet_newton_term(tag, u, tangent)
        n_plain = system.facet_newton_reference(tag, u, tangent)
        assert abs(n_fast - n_plain).max() < 1e-12 * abs(n_plain).max()


def test_pattern_assembly_and_condensation_match_generic_path() -> None:
    """The fixed-pattern CSC assembly equals a plain COO sum of the element and wall terms
    plus the pressure blocks, and its condensed solve equals slicing the full matrix."""
    system = _demo_system()
    rng = np.random.default_rng(4)
    mu = np.exp(rng.normal(size=system.ub.dx.shape))
    mu_f = {t: np.exp(rng.normal(size=v[1].dx.shape)) for t, v in system.slip.items()}
    fric = np.exp(rng.normal(size=system.ub.dx.shape))
    a = system.assemble(mu, mu_f, fric, penalty_viscosity=9.0)
    ke = np.matmul(system._tvis * np.tile(mu, (1, 3))[:, None, :], system._tvis.transpose(0, 2, 1))
    tm = system._tmass * np.tile(fric, (1, 2))[:, None, :]
    ke = ke + np.matmul(tm, system._tmass.transpose(0, 2, 1))
    k = sp.coo_matrix((ke.ravel(), (system._rows, system._cols)), shape=(system.nu,) * 2)
    for tag, (beta, _fu, _fp, _pv) in system.slip.items():
        ft = system._facet[tag]
        k = k + sp.coo_matrix(
            (ft.nitsche(mu_f[tag], 9.0, beta).ravel(), (ft.rows, ft.cols)), shape=k.shape
        )
    bt = system._bt_total
    ref = sp.bmat([[k, bt], [bt.T, None]], format="csc")
    assert abs(a - ref).max() < 1e-12 * abs(ref).max()
    rhs = system.full_rhs()
    x_fast = system.solve(a, rhs)
    x_plain = system.solve(ref, rhs)  # not the pattern's matrix: the generic slicing path
    np.testing.assert_allclose(x_fast, x_plain, rtol=1e-9, atol=1e-12 * np.abs(x_plain).max())
    assert np.abs(x_fast[system.fixed] - system.fixed_values).max() == 0.0


def test_newton_jacobian_matches_finite_differences() -> None:
    from fem_core.rheology import BinghamPapanastasiou, shear_rate_from_strain

    system = _demo_system()
    law = BinghamPapanastasiou(0.5, 1.0, 10.0, cohesion_Pa=3.0)
    p_el = np.full(system.ub.dx.shape, 2.0)
    p_f = {t: np.full(v[1].dx.shape, 2.0) for t, v in system.slip.items()}
    rng = np.random.default_rng(2)

    def residual(x):
        u = x[: system.nu]
        gd = shear_rate_from_strain(system.velocity_gradient(u))
        mu_f = {
            t: law.apparent_viscosity(system.facet_shear_rate(t, u), p_f[t]) for t in system.slip
        }
        return system.assemble(law.apparent_viscosity(gd, p_el), mu_f, penalty_viscosity=50.0) @ x

    x = rng.normal(size=system.ndofs)
    u = x[: system.nu]
    strain = system.velocity_gradient(u)
    gd = shear_rate_from_strain(strain)
    mu_f = {t: law.apparent_viscosity(system.facet_shear_rate(t, u), p_f[t]) for t in system.slip}
    jac = system.assemble(law.apparent_viscosity(gd, p_el), mu_f, penalty_viscosity=50.0)
    jac = jac + system.newton_term(law.tangent(gd, p_el), strain)
    for t in system.slip:
        jac = jac + system.facet_newton_term(
            t, u, law.tangent(system.facet_shear_rate(t, u), p_f[t])
        )
    d = rng.normal(size=system.ndofs)
    eps = 1e-6  # central differences: truncation O(eps^2), round-off O(1e-16 / eps)
    fd = (residual(x + eps * d) - residual(x - eps * d)) / (2 * eps)
    assert np.linalg.norm(fd - jac @ d) < 1e-7 * np.linalg.norm(fd)


def test_enclosed_channel_with_pinned_pressure() -> None:
    """Velocity given on both ends: the pressure is only fixed by the mean-zero constraint."""
    beta = 0.05
    mesh = channel_mesh(LENGTH, WIDTH, 16, 8)

    def profile(x):
        return np.array([exact_profile(x[1], beta), 0.0 * x[1]])

    conditions = {
        "wall": SlipWall(beta),
        "inlet": VelocityBC(profile),
        "outlet": VelocityBC(profile),
    }
    system = StokesSystem(
        mesh,
        conditions,
        lambda x: np.array([FORCE * np.cos(WAVENUMBER * x[1]), 0.0 * x[1]]),
        pin_pressure=True,
    )
    mu = np.full(system.ub.dx.shape, MU)
    mu_f = {t: np.full(v[1].dx.shape, MU) for t, v in system.slip.items()}
    x = system.solve(system.assemble(mu, mu_f), system.full_rhs())

    @Functional
    def sq(w):
        return (w["u"][0] - exact_profile(w.x[1], beta)) ** 2 + w["u"][1] ** 2

    err = np.sqrt(sq.assemble(system.ub, u=system.ub.interpolate(x[: system.nu])))
    # Same P2 discretisation error as the open channel on this mesh (about 1.1e-4 relative).
    assert err < 2e-4 * np.max(np.abs(exact_profile(np.zeros(1), beta)))
    p = x[system.nu : system.nu + system.np_]
    assert abs(system._pin @ p) < 1e-10 * np.abs(p).max() + 1e-14
    assert np.abs(p).max() < 1e-3 * FORCE * WIDTH  # exact pressure is zero
