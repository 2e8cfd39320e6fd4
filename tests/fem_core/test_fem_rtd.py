"""Residence-time distribution of the solid flow: closed forms, convergence, the demonstrator."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.optimize import brentq
from skfem import Basis, ElementTriP2, ElementVector, MeshTri

from fem_core.post import residence_times, weighted_quantile

HALF, HEIGHT, V0, K = 0.3, 1.0, 0.01, 0.75  # m, m, m/s, - : v(x) = V0 (1 - K (x / HALF)^2)


def channel_field(nx: int = 6, nz: int = 4) -> SimpleNamespace:
    """A P2 field u = (0, -v(x)) on a rectangle: exact in P2, so every path is straight and
    takes t(x0) = HEIGHT / v(x0)."""
    mesh = MeshTri.init_tensor(np.linspace(-HALF, HALF, nx + 1), np.linspace(0.0, HEIGHT, nz + 1))
    ub = Basis(mesh, ElementVector(ElementTriP2()))
    u = np.zeros(ub.N)
    x = ub.doflocs[0, 1::2]
    u[1::2] = -V0 * (1.0 - K * (x / HALF) ** 2)
    return SimpleNamespace(mesh=mesh, system=SimpleNamespace(ub=ub), velocity=u)


def closed_form(margin_m: float) -> dict[str, float]:
    """Flux-weighted mean, CV and quantiles of t = H / v(x) over |x| <= HALF - margin."""
    xm = 1.0 - margin_m / HALF  # in xi = x / HALF
    flux = xm - K * xm**3 / 3.0  # integral of v / V0 over [0, xm]
    mean = HEIGHT * xm / (V0 * flux)
    second = (HEIGHT / V0) ** 2 * np.arctanh(np.sqrt(K) * xm) / np.sqrt(K) / flux
    out = {"mean": mean, "cv": np.sqrt(second - mean**2) / mean}
    for q in (0.1, 0.5, 0.9):
        xi = brentq(lambda s, q=q: s - K * s**3 / 3.0 - q * flux, 0.0, xm)
        out[f"p{int(100 * q)}"] = HEIGHT / (V0 * (1.0 - K * xi**2))
    return out


def relative_errors(r, exact: dict[str, float]) -> dict[str, float]:  # noqa: ANN001
    got = {"mean": r.mean_s, "cv": r.cv, "p10": r.p10_s, "p50": r.p50_s, "p90": r.p90_s}
    return {k: abs(got[k] / exact[k] - 1.0) for k in exact}


@pytest.mark.parametrize("margin_m", [0.0, 0.01])
def test_channel_rtd_matches_the_closed_form(margin_m: float) -> None:
    field = channel_field()
    exact = closed_form(margin_m)
    for n in (10, 160):
        r = residence_times(field, HEIGHT, -HALF, HALF, n_paths=n, wall_margin_m=margin_m)
        assert r.arrived_fraction == pytest.approx(1.0)
        assert r.weights.sum() == pytest.approx(1.0, rel=1e-12)
        assert np.all(np.diff(r.start_x_m) > 0.0)
        # every path is exact: straight down with the profile's speed
        np.testing.assert_allclose(
            r.times_s, HEIGHT / (V0 * (1 - K * (r.start_x_m / HALF) ** 2)), rtol=1e-6
        )
        err = relative_errors(r, exact)
        # measured: <= 9.2e-4 with 10 cells (refined to 86 near the walls), <= 8.2e-4 with 160
        assert max(err.values()) < (2e-3 if n == 10 else 1.5e-3), (n, err)
    # the mean residence time theorem without margin: volume / flow rate
    if margin_m == 0.0:
        assert exact["mean"] == pytest.approx(2 * HALF * HEIGHT / (2 * HALF * V0 * (1 - K / 3)))


def test_channel_rtd_converges_at_second_order_without_refinement() -> None:
    """Equal-flux cells are a midpoint rule in the cumulative flux: mean and CV converge at
    second order (measured between 40 and 160 cells: order 1.85 and 1.76; the
    wall cells, where t changes fastest, are still coarse at 40)."""
    field = channel_field()
    exact = closed_form(0.0)
    e = [
        relative_errors(
            residence_times(field, HEIGHT, -HALF, HALF, n_paths=n, refine_levels=0), exact
        )
        for n in (40, 160)
    ]
    for key in ("mean", "cv"):
        assert np.log(e[0][key] / e[1][key]) / np.log(4.0) > 1.5, key


def test_margin_removes_the_wall_inflow_and_refinement_resolves_the_wall_layer() -> None:
    field = channel_field()
    r = residence_times(field, HEIGHT, -HALF, HALF, n_paths=20, wall_margin_m=0.03)
    assert r.start_x_m.min() > -HALF + 0.03 and r.start_x_m.max() < HALF - 0.03
    xi = 1.0 - 0.03 / HALF
    assert r.excluded_fraction == pytest.approx(1.0 - (xi - K * xi**3 / 3) / (1 - K / 3), rel=1e-4)
    # times change fastest near the walls: the cells there are refined (narrower)
    assert r.times_s.size > 20
    assert r.weights[0] < r.weights[r.weights.size // 2]


def test_slow_material_counts_as_stagnant() -> None:
    """Paths slower than the stagnant speed leave the arrived fraction: here the wall layers
    where v < V0 / 2, a flux fraction known in closed form; the arrived times stay exact."""
    field = channel_field()
    r = residence_times(field, HEIGHT, -HALF, HALF, n_paths=40, stagnant_speed_m_s=0.5 * V0)
    xs = np.sqrt(0.5 / K)
    assert r.arrived_fraction == pytest.approx((xs - K * xs**3 / 3) / (1 - K / 3), abs=2e-3)
    ok = np.isfinite(r.times_s)
    assert np.all(np.abs(r.start_x_m[ok]) < xs * HALF) and r.times_s[ok].max() <= 2 * HEIGHT / V0
    # 9.3 % of the inflow is stagnant: the 90 % quantile arrives, the 95 % never does
    assert r.p90_s <= 2 * HEIGHT / V0 and r.quantile(0.95) == np.inf
    with pytest.raises(ValueError, match="stagnant_speed_m_s"):
        residence_times(field, HEIGHT, -HALF, HALF, stagnant_speed_m_s=-1.0)


def test_weighted_quantile() -> None:
    v = np.array([3.0, 1.0, 2.0, np.inf])
    w = np.array([1.0, 1.0, 1.0, 1.0])
    # cell midpoints of the sorted sample sit at 1/8, 3/8, 5/8: linear between them
    np.testing.assert_allclose(
        weighted_quantile(v, w, np.array([0.125, 0.25, 0.625])), [1.0, 1.5, 3.0]
    )
    # a quarter never arrives: quantiles beyond 3/4 are infinite
    assert weighted_quantile(v, w, 0.8) == np.inf
    with pytest.raises(ValueError, match="non-negative"):
        weighted_quantile(v, -w, 0.5)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        weighted_quantile(v, w, 1.5)


def test_bad_arguments_are_refused() -> None:
    field = channel_field(2, 2)
    with pytest.raises(ValueError, match="wall_margin_m"):
        residence_times(field, HEIGHT, -HALF, HALF, wall_margin_m=HALF)
    with pytest.raises(ValueError, match="n_paths"):
        residence_times(field, HEIGHT, -HALF, HALF, n_paths=0)
    with pytest.raises(ValueError, match="above"):
        residence_times(field, 0.0, -HALF, HALF)


@pytest.mark.slow
def test_demonstrator_rtd_statistics_converge_in_the_number_of_paths(tmp_path) -> None:
    """The default demonstrator (solved yield pressure, h = 0.07 m), tracers of the median size:
    the reported statistics at 201 and 801 cells agree (measured: mean 0.02 %, CV 0.2 %,
    quantiles below 0.3 %; 51 to 1601 cells: CV 0.378-0.382); the mean stays below the
    hold-up time (the slow wall layer inside the margin and the creeping caps on the inserts,
    slower than 1 % of the mean descent, carry the rest)."""
    from fem_core import SolidNumerics, solve_solid
    from rom.case.defaults import demonstrator_case
    from rom.engines.fem_bridge import fem_inputs

    case = demonstrator_case()
    inp = fem_inputs(case)
    solid = solve_solid(inp.domain, inp.solid, SolidNumerics(cache_dir=str(tmp_path)))
    hw, holdup = inp.half_width_m, inp.domain.area_m2 / inp.solid.outlet_flux_m2_s
    runs = [
        residence_times(
            solid,
            inp.fill_height_m,
            -hw,
            hw,
            n_paths=n,
            wall_margin_m=0.5 * case.material.d50_m,
            max_time_s=20 * holdup,
            stagnant_speed_m_s=0.01 * inp.solid.outlet_flux_m2_s / (2 * hw),
        )
        for n in (201, 801)
    ]
    a, b = runs
    assert a.arrived_fraction > 0.99 and b.arrived_fraction > 0.99
    assert a.mean_s == pytest.approx(b.mean_s, rel=5e-3)
    assert a.cv == pytest.approx(b.cv, rel=2e-2)
    for q in ("p10_s", "p50_s", "p90_s"):
        assert getattr(a, q) == pytest.approx(getattr(b, q), rel=2e-2), q
    assert a.p10_s < a.p50_s < a.mean_s < a.p90_s  # a long tail along the walls
    assert 0.85 * holdup < b.mean_s < holdup
