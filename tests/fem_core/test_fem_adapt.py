"""Solution-adaptive meshing: size fields, indicators, marking, solution transfer, warm start,
and the adapted Bingham channel against the analytic plug solution."""

from __future__ import annotations

import numpy as np
import pytest

from fem_core.adapt import (
    AdaptSettings,
    adaptive_solve,
    element_sizes,
    error_indicator,
    marked_size_field,
    recovered_gradient_indicator,
    transfer_velocity,
)
from fem_core.domain import rectangle
from fem_core.mesh import MeshOptions, SizeField, build_mesh
from fem_core.rheology import BinghamPapanastasiou
from fem_core.solid import SolidNumerics, SolidResult, solve_viscoplastic
from fem_core.stokes import SlipWall, StokesSystem, VelocityBC

GRADIENT, YIELD, MU_P, WIDTH, LENGTH = 1.0, 0.2, 1.0, 1.0, 0.5  # Pa/m, Pa, Pa s, m, m
PLUG_HALF_WIDTH = YIELD / GRADIENT
TIGHT = SolidNumerics(tolerance=1e-6, stage_tolerance=1e-3, max_iterations=400)


def exact(y: np.ndarray) -> np.ndarray:
    """Bingham Poiseuille profile with no slip (Bird, Stewart & Lightfoot, Transport Phenomena)."""
    yy = np.maximum(np.abs(y), PLUG_HALF_WIDTH)
    return GRADIENT / (2 * MU_P) * (WIDTH**2 / 4 - yy**2) - YIELD / MU_P * (WIDTH / 2 - yy)


def _channel():
    """The channel [0, L] x [-W/2, W/2] as a gmsh domain: walls at y = +-W/2."""
    return rectangle(LENGTH, WIDTH, ("wall", "outlet", "wall", "inlet"), 0.0, -0.5 * WIDTH)


def _solve(mesh, numerics=TIGHT, initial=None, m_p: float = 1e3) -> SolidResult:
    def zero(x):
        return np.zeros_like(x)

    return solve_viscoplastic(
        mesh,
        {"wall": SlipWall(0.0), "inlet": VelocityBC(zero, (1,)), "outlet": VelocityBC(zero, (1,))},
        BinghamPapanastasiou(0.0, MU_P, m_p, cohesion_Pa=YIELD),
        lambda x: np.array([GRADIENT + 0.0 * x[0], 0.0 * x[0]]),
        lambda x: 0.0 * x[0],
        numerics,
        initial_velocity=initial,
    )


def _l2_error(result: SolidResult) -> float:
    """L2 norm of u_h - u_exact over the channel (m^2/s), by the solver's quadrature."""
    ub = result.system.ub
    u = np.asarray(ub.interpolate(result.velocity))
    y = np.asarray(ub.global_coordinates())[1]
    return float(np.sqrt(np.sum(((u[0] - exact(y)) ** 2 + u[1] ** 2) * ub.dx)))


def test_meshes_follow_a_size_field_and_keep_the_tags(tmp_path) -> None:
    domain = rectangle(1.0, 1.0, ("bottom", "right", "top", "left"))
    base = build_mesh(domain, MeshOptions(0.1), cache_dir=tmp_path)
    sizes = np.where(base.p[0] < 0.5, 0.025, 0.1)
    field = SizeField(base.p, base.t, sizes, 0.01, 0.1)
    mesh = build_mesh(domain, MeshOptions(0.1), cache_dir=tmp_path, size_field=field)
    h = element_sizes(mesh)
    centre = mesh.p[:, mesh.t].mean(axis=1)
    left, right = centre[0] < 0.4, centre[0] > 0.6
    assert 0.02 < np.median(h[left]) < 0.032, np.median(h[left])
    assert 0.07 < np.median(h[right]) < 0.12, np.median(h[right])
    assert set(mesh.boundaries) == {"bottom", "right", "top", "left"}
    for tag in ("left", "right"):  # the left side is finer: 0.025 against 0.1 m facets
        ends = mesh.p[:, mesh.facets[:, mesh.boundaries[tag]]]  # (2, 2, n_facets)
        length = np.linalg.norm(ends[:, 1] - ends[:, 0], axis=0).sum()
        assert length == pytest.approx(1.0)
    assert mesh.boundaries["left"].size > 3 * mesh.boundaries["right"].size
    # the field is part of the cache key; the default mesh is unchanged
    again = build_mesh(domain, MeshOptions(0.1), cache_dir=tmp_path)
    assert np.array_equal(again.p, base.p) and np.array_equal(again.t, base.t)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"sizes_m": -1.0},
        {"sizes_m": np.nan},
        {"min_size_m": 0.0},
        {"min_size_m": 0.2, "max_size_m": 0.1},
        {"triangles": np.array([[0], [1], [7]])},
    ],
)
def test_size_field_rejects_bad_input(kwargs) -> None:
    args = {
        "points": np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),
        "triangles": np.array([[0], [1], [2]]),
        "sizes_m": 0.1,
        "min_size_m": 0.01,
        "max_size_m": 0.5,
    }
    args.update(kwargs)
    args["sizes_m"] = np.full(3, args["sizes_m"])
    with pytest.raises(ValueError):
        SizeField(**args)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"cycles": 0},
        {"cycles": 1.5},
        {"fraction": 0.0},
        {"fraction": 1.2},
        {"refine": 1.0},
        {"min_size_m": 0.0},
        {"indicator": "residual"},
    ],
)
def test_adapt_settings_reject_bad_values(kwargs) -> None:
    with pytest.raises(ValueError):
        AdaptSettings(**kwargs)


def test_marking_halves_the_largest_fraction(tmp_path) -> None:
    mesh = build_mesh(_channel(), MeshOptions(0.1), cache_dir=tmp_path)
    eta = mesh.p[:, mesh.t].mean(axis=1)[0]  # grows along the channel
    field = marked_size_field(mesh, eta, AdaptSettings(fraction=0.25, refine=2.0))
    h = element_sizes(mesh)
    marked = np.argsort(-eta)[: int(np.ceil(0.25 * eta.size))]
    # every vertex of a marked element asks for at most half that element's size
    assert np.all(field.sizes_m[mesh.t[:, marked]] <= 0.5 * h[marked] + 1e-12)
    far = mesh.p[0] < 0.2  # vertices far from the marked end keep the local sizes
    assert np.all(field.sizes_m[far] > 0.5 * h.min())
    with pytest.raises(ValueError, match="one finite, non-negative value per element"):
        marked_size_field(mesh, eta[:-1], AdaptSettings())


def _fake_result(mesh, velocity) -> SolidResult:
    system = StokesSystem(mesh, {}, lambda x: np.zeros_like(x))
    return SolidResult(
        mesh, velocity, np.zeros(system.np_), system, 0, (), (), system.ndofs, 0.0, 0.0, TIGHT
    )


def test_transfer_is_exact_for_a_quadratic_field(tmp_path) -> None:
    domain = _channel()
    a = build_mesh(domain, MeshOptions(0.2), cache_dir=tmp_path)
    b = build_mesh(domain, MeshOptions(0.07), cache_dir=tmp_path)

    def field(x):
        return np.array([x[1] ** 2 - 0.3 * x[0], x[0] * x[1] + 1.0])

    sa = StokesSystem(a, {}, lambda x: np.zeros_like(x))
    ua = sa.ub.project(field)
    ub_ = StokesSystem(b, {}, lambda x: np.zeros_like(x)).ub
    moved = transfer_velocity(_fake_result(a, ua), b)
    assert np.allclose(moved, ub_.project(field), atol=1e-10)


def test_warm_start_converges_to_the_cold_solution(tmp_path) -> None:
    coarse = build_mesh(_channel(), MeshOptions(0.2), cache_dir=tmp_path)
    fine = build_mesh(_channel(), MeshOptions(0.1), cache_dir=tmp_path)
    cold = _solve(fine)
    warm = _solve(fine, initial=transfer_velocity(_solve(coarse), fine))
    assert warm.iterations < cold.iterations
    assert len(warm.stages) == 1 and warm.stages[0][0] == 1e3
    diff = np.linalg.norm(warm.velocity - cold.velocity) / np.linalg.norm(cold.velocity)
    assert diff < 1e-4
    with pytest.raises(ValueError, match="initial_velocity needs"):
        _solve(fine, initial=np.zeros(3))


def test_zz_indicator_vanishes_for_a_quadratic_velocity(tmp_path) -> None:
    """P2 holds a quadratic field exactly and its gradient is continuous: G* = grad u_h."""
    mesh = build_mesh(_channel(), MeshOptions(0.15), cache_dir=tmp_path)
    system = StokesSystem(mesh, {}, lambda x: np.zeros_like(x))
    u = system.ub.project(lambda x: np.array([x[1] ** 2, x[0] * x[1]]))
    eta = recovered_gradient_indicator(_fake_result(mesh, u))
    assert eta.max() < 1e-10
    kinked = system.ub.project(lambda x: np.array([np.abs(x[1] - 0.13), 0.0 * x[0]]))
    assert recovered_gradient_indicator(_fake_result(mesh, kinked)).max() > 1e-3


def test_bingham_adaptation_refines_the_yield_surface_and_beats_uniform(tmp_path) -> None:
    """The recovered-gradient indicator marks the kink of the velocity gradient at the yield
    surface |y| = tau_y / G; at the same number of unknowns the adapted mesh has a smaller L2
    error against the analytic Bingham profile than a uniform one. m_p = 1e5 s keeps the
    regularisation error below the discretisation error (at 1e3 s it is 7e-5 m^2/s, the
    error of either mesh). Picard tolerance 1e-8: at m_p = 1e5 s the change per iteration
    jumps by up to 100x from one iteration to the next, so at 1e-6 a single low change can
    stop the solve with a relative velocity error of 2e-4, above the discretisation error
    that the test compares."""
    domain = _channel()
    m_p = 1e5
    numerics = SolidNumerics(
        mesh=MeshOptions(0.2),
        tolerance=1e-8,
        stage_tolerance=1e-3,
        max_iterations=400,
        cache_dir=str(tmp_path),
    )
    first = []

    def record(index, result, cycle):
        if index == 0:
            first.append(error_indicator(result, "zz_gradient"))
            first.append(result.mesh.p[:, result.mesh.t].mean(axis=1)[1])

    settings = AdaptSettings(cycles=3, fraction=0.2, indicator="zz_gradient")
    adapted = adaptive_solve(
        domain,
        lambda mesh, u0: _solve(mesh, numerics, u0, m_p),
        numerics.mesh,
        settings,
        cache_dir=str(tmp_path),
        on_solve=record,
    )
    eta, y_centre = first
    top = np.argsort(-eta)[: eta.size // 10]
    # the top tenth of the indicator sits within one coarse element of the yield surface
    assert np.all(np.abs(np.abs(y_centre[top]) - PLUG_HALF_WIDTH) < 0.2), y_centre[top]
    result = adapted.result
    h_fine = element_sizes(result.mesh)
    y_fine = result.mesh.p[:, result.mesh.t].mean(axis=1)[1]
    near = np.abs(np.abs(y_fine) - PLUG_HALF_WIDTH) < 0.05
    plug = np.abs(y_fine) < 0.1
    assert np.median(h_fine[near]) < 0.5 * np.median(h_fine[plug])
    # uniform mesh with at least as many unknowns
    size = 0.2
    while True:
        uniform = build_mesh(domain, MeshOptions(size), cache_dir=tmp_path)
        if uniform.t.shape[1] >= result.mesh.t.shape[1]:
            break
        size *= 0.95
    reference = _solve(uniform, numerics, m_p=m_p)
    assert reference.dofs >= result.dofs
    assert _l2_error(result) < 0.5 * _l2_error(reference), (_l2_error(result), _l2_error(reference))
    summary = adapted.summary()
    assert summary["elements"][-1] == result.mesh.t.shape[1] and len(summary["dofs"]) == 4
