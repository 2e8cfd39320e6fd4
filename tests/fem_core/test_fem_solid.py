"""Smoke solve of a demonstrator-like shaft: continuity, symmetry, RTD, export."""

from __future__ import annotations

import numpy as np
import pytest

from fem_core.domain import OUTLET, TOP, WALL, CircleHole, Domain2D, PolygonHole
from fem_core.mesh import MeshOptions
from fem_core.post import (
    VelocityEvaluator,
    boundary_flux,
    descent_profile,
    export_vtu,
    level_flux,
    residence_times,
    stagnant_fraction,
)
from fem_core.rheology import BinghamPapanastasiou
from fem_core.solid import SolidNumerics, SolidParams, solve_solid

HALF, FILL, OPEN = 0.6, 2.3, 0.08  # m
HOPPER = (HALF - 0.1) * np.tan(np.radians(60.0))  # panel height for a 0.2 m bottom gap


def shaft() -> Domain2D:
    return Domain2D(
        vertices=(
            (-OPEN / 2, 0.0),
            (OPEN / 2, 0.0),
            (0.1, 0.0),
            (HALF, HOPPER),
            (HALF, FILL),
            (-HALF, FILL),
            (-HALF, HOPPER),
            (-0.1, 0.0),
        ),
        segment_tags=(OUTLET, WALL, WALL, WALL, TOP, WALL, WALL, WALL),
        circles=(CircleHole(0.3, 1.4, 0.05), CircleHole(-0.3, 1.4, 0.05)),
        polygons=(PolygonHole(((-0.15, 0.7), (0.15, 0.7), (0.0, 0.95))),),
    )


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    flux = 1.22e-3 / 0.3  # wood reference 1.22 dm3/s over the 0.3 m depth
    params = SolidParams(
        rheology=BinghamPapanastasiou(np.radians(30.0), 10.0, 100.0),
        bulk_density_kg_m3=600.0,
        outlet_flux_m2_s=flux,
        slip_length_m=0.02,
    )
    numerics = SolidNumerics(
        mesh=MeshOptions(0.1), cache_dir=str(tmp_path_factory.mktemp("meshes"))
    )
    return solve_solid(shaft(), params, numerics), flux


def test_mass_conservation_through_top_and_outlet(solved) -> None:
    result, flux = solved
    out = boundary_flux(result, OUTLET)
    top = boundary_flux(result, TOP)
    assert out == pytest.approx(flux, rel=1e-10)
    assert abs(out + top) < 1e-8 * flux


def test_continuity_between_levels_and_symmetry(solved) -> None:
    result, flux = solved
    ev = VelocityEvaluator(result)
    levels = {"l1": 1.6, "l2": 1.4, "l3": 1.05, "l4": 0.95}
    for z in levels.values():
        q = level_flux(ev, z, -HALF, HALF)
        assert abs(q - flux) < 0.01 * flux, (z, q)
    x = np.linspace(0.0, HALF - 1e-3, 25)
    right = -ev(np.vstack([x, np.full_like(x, 1.6)]))[1]
    left = -ev(np.vstack([-x, np.full_like(x, 1.6)]))[1]
    assert np.max(np.abs(right - left)) < 0.02 * np.max(np.abs(right))
    prof = descent_profile(ev, "l1", 1.6, x)
    np.testing.assert_allclose(prof.v_m_s, 0.5 * (left + right), rtol=1e-12)
    inside_hole = descent_profile(ev, "l2", 1.4, np.array([0.3]))
    assert np.isnan(inside_hole.v_m_s[0])


def test_rtd_stagnant_zone_and_export(solved, tmp_path) -> None:
    result, flux = solved
    rtd = residence_times(result, FILL, -HALF, HALF, n_paths=41)
    frac = stagnant_fraction(result, 0.01 * flux / (2 * HALF))
    assert 0.0 <= frac < 0.01
    # Mean residence time theorem: the flux-weighted mean transit time of a steady flow
    # without stagnant zones is volume / flow rate.
    assert rtd.arrived_fraction > 0.99
    assert rtd.mean_s == pytest.approx(shaft().area_m2 / flux, rel=0.03)
    assert 0.1 < rtd.cv < 1.0  # the centre runs ahead of the walls
    path = export_vtu(result, tmp_path / "solid.vtu")
    import meshio

    back = meshio.read(path)
    assert back.point_data["velocity_m_s"].shape == (result.mesh.p.shape[1], 3)
    assert result.dofs > 0 and result.seconds_per_iteration > 0.0


def test_pressure_feedback_converges_at_small_m(tmp_path) -> None:
    params = SolidParams(
        rheology=BinghamPapanastasiou(np.radians(30.0), 10.0, 10.0),
        bulk_density_kg_m3=600.0,
        outlet_flux_m2_s=1.22e-3 / 0.3,
        slip_length_m=0.02,
    )
    numerics = SolidNumerics(
        mesh=MeshOptions(0.1), cache_dir=str(tmp_path), pressure_feedback=True, m_start_s=10.0
    )
    result = solve_solid(shaft(), params, numerics)
    assert result.stages[-1][1] is True
    # The solved pressure above the outlet is far below lithostatic (Staron et al. 2012).
    p_outlet = result.system.pb.probes(np.array([[0.0], [0.02]])) @ result.pressure
    assert p_outlet[0] < 0.5 * 600.0 * 9.81 * FILL


def test_pressure_filter_clips_conserves_and_smooths() -> None:
    """The yield-pressure filter of the feedback: clipping at zero, then a Helmholtz filter that
    keeps constants and the integral of the clipped pressure and damps node-to-node noise."""
    from skfem import Basis, ElementTriP1, Functional, MeshTri

    from fem_core.solid import _PressureFilter

    mesh = MeshTri.init_tensor(np.linspace(0.0, 1.0, 21), np.linspace(0.0, 2.0, 41))
    pb = Basis(mesh, ElementTriP1())
    smooth = _PressureFilter(pb, 0.1)
    np.testing.assert_allclose(smooth(np.full(pb.N, 7.0)), 7.0, rtol=1e-12)
    rng = np.random.default_rng(3)
    smooth_part = 1e3 * (2.0 - mesh.p[1])
    noisy = smooth_part + 400.0 * rng.standard_normal(pb.N) - 300.0
    out = smooth(noisy)
    assert out.min() >= 0.0

    @Functional
    def integral(w):
        return w["p"]

    clipped = np.maximum(noisy, 0.0)
    total = integral.assemble(pb, p=pb.interpolate(clipped))
    assert integral.assemble(pb, p=pb.interpolate(out)) == pytest.approx(total, rel=1e-3)
    target = np.maximum(smooth_part - 300.0, 0.0)
    assert np.std(out - target) < 0.5 * np.std(clipped - target)
    np.testing.assert_array_equal(_PressureFilter(pb, 0.0)(noisy), clipped)
