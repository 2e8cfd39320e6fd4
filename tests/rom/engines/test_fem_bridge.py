"""The one-way case -> fem_core translation (rom/engines/fem_bridge.py)."""

from __future__ import annotations

import pytest

from fem_core.domain import GAS_INLET, OUTLET, TOP
from rom.case.defaults import demonstrator_case
from rom.engines.fem_bridge import fem_inputs, shaft_domain


def test_demonstrator_translation() -> None:
    case = demonstrator_case()
    inputs = fem_inputs(case)
    geo, op = case.geometry, case.operating
    ((a, b),) = inputs.domain.segments(OUTLET)
    assert b[0] - a[0] == pytest.approx(op.slide_opening_m)
    assert len(inputs.domain.segments(GAS_INLET)) == len(geo.gas_inlets)
    (top,) = inputs.domain.segments(TOP)
    assert top[0][1] == pytest.approx(geo.fill_height_m)
    assert inputs.solid.outlet_flux_m2_s * geo.depth_m == pytest.approx(inputs.discharge_m3_s)
    assert len(inputs.domain.circles) == len(geo.cylinders)
    assert inputs.domain.area_m2 < geo.width_m * geo.fill_height_m
    assert [n for n, _ in inputs.levels] == [lv.name for lv in geo.evaluation_levels]


def test_full_gap_opening_has_no_gate_wall() -> None:
    geo = demonstrator_case().geometry
    domain = shaft_domain(geo, geo.hopper_outlet_width_m)
    ((a, b),) = domain.segments(OUTLET)
    assert b[0] - a[0] == pytest.approx(geo.hopper_outlet_width_m)
    assert len(set(domain.vertices)) == len(domain.vertices)


@pytest.mark.slow
def test_default_demonstrator_solid_and_gas_solve(tmp_path) -> None:
    import numpy as np

    from fem_core import GasNumerics, MeshOptions, SolidNumerics, solve_gas, solve_solid
    from fem_core.post import VelocityEvaluator, boundary_flux, level_flux

    inputs = fem_inputs(demonstrator_case())
    numerics = SolidNumerics(mesh=MeshOptions(0.1), cache_dir=str(tmp_path))
    result = solve_solid(inputs.domain, inputs.solid, numerics)
    q = inputs.solid.outlet_flux_m2_s
    assert boundary_flux(result, OUTLET) == pytest.approx(q, rel=1e-10)
    ev = VelocityEvaluator(result)
    hw = inputs.half_width_m
    errors = [abs(level_flux(ev, z, -hw, hw) / q - 1.0) for _, z in inputs.levels]
    assert max(errors) < 0.02  # coarse mesh; the line quadrature crosses the internals
    assert np.isfinite(result.pressure).all()
    gas = solve_gas(
        inputs.domain,
        inputs.bed,
        inputs.gas,
        0.1,
        GasNumerics(MeshOptions(0.1), cache_dir=str(tmp_path)),
    )
    assert abs(gas.outflow - gas.inflow) < 1e-8 * gas.inflow


def test_tube_case_gas_solve_matches_rom_ergun(tmp_path) -> None:
    """Independent check: fem_core's axisymmetric solve on the gmsh tube mesh against the
    toolkit's closed-form Ergun (rom.physics.correlations) between the wall taps."""
    import numpy as np

    from fem_core import GasNumerics, MeshOptions, solve_gas
    from rom.case.defaults import tube_case
    from rom.engines.fem_bridge import tube_inputs
    from rom.physics.correlations import ergun_pressure_gradient

    case = tube_case("dr_pellet", gas_flow_m3_s=0.05)
    inputs = tube_inputs(case)
    result = solve_gas(
        inputs.domain,
        inputs.bed,
        inputs.gas,
        inputs.gas_flow_m3_s,
        GasNumerics(MeshOptions(0.05), cache_dir=str(tmp_path)),
        axisymmetric=True,
    )
    assert result.inflow == pytest.approx(inputs.gas_flow_m3_s, rel=1e-12)
    assert abs(result.outflow - result.inflow) < 1e-8 * result.inflow
    (drop,) = result.pressure_drops(inputs.taps).values()
    z = [zt for _, zt in inputs.taps.values()]
    u0 = inputs.gas_flow_m3_s / case.geometry.cross_section_m2
    expected = ergun_pressure_gradient(
        u0,
        inputs.bed.particle_diameter_m,
        inputs.bed.porosity,
        inputs.gas.density_kg_m3,
        inputs.gas.viscosity_Pa_s,
    )
    assert drop / (z[1] - z[0]) == pytest.approx(float(expected), rel=5e-3)
    u = result.cell_velocity()
    assert np.allclose(u[:, 1], u0, rtol=1e-6) and np.allclose(u[:, 0], 0.0, atol=1e-6 * u0)


@pytest.mark.slow
@pytest.mark.parametrize("yield_pressure", ["solved", "lithostatic"])
def test_descent_profile_mesh_convergence(tmp_path, yield_pressure) -> None:
    """Descent profiles on the four levels converge on solution-adapted meshes: the
    difference between successive meshes falls, the two finest within 1 %, with
    either yield pressure. The solved pressure (the default; docs/validation.md):
    8.1 k, 18.1 k, 38.9 k, 81.1 k unknowns: 2.36 %, 1.27 %, 0.67 %, about 10 minutes.

    Sequence: the default h = 0.07 m mesh, then three remeshings that halve the size of the
    15 % of elements with the largest velocity jump ``h_K |gamma_dot|`` (the shear bands of the
    nearly rigid-plastic bed, :mod:`fem_core.adapt`); Picard tolerance 1e-5 and the full
    continuation on every mesh (a warm start biases a mesh's solution towards the previous
    one by up to 0.9 %). Norm: relative L2 difference of the four profiles on the fixed 25 mm
    grid together (points inside internals excluded, nothing else). Measured
    with the lithostatic pressure (benchmarks/results/fem-adapt.md, 8.1 k, 18.1 k, 39.3 k,
    82.3 k unknowns): 2.56 %, 1.38 %, 0.62 %; about 13 minutes on the loaded 2-core host. Caveat: two other adapted
    meshes of 38.6 k and 80.3 k unknowns (from a warm-started sequence, solved cold) differ by
    1.12 %, so at these sizes the pair difference scatters by about 0.5 % with the mesh. The
    uniform pair h = 0.07 / 0.05 m (6x near outlet and internals) differed by 1.44 %.
    """
    import numpy as np

    from fem_core import MeshOptions, SolidNumerics
    from fem_core.adapt import AdaptSettings, solve_solid_adaptive
    from fem_core.post import VelocityEvaluator, descent_profile

    inputs = fem_inputs(demonstrator_case())
    x = np.arange(0.0, inputs.half_width_m, 0.025)
    profiles = []

    def record(index, result, cycle) -> None:
        ev = VelocityEvaluator(result)
        profiles.append(
            np.concatenate([descent_profile(ev, n, z, x).v_m_s for n, z in inputs.levels])
        )

    numerics = SolidNumerics(
        mesh=MeshOptions(0.07),
        tolerance=1e-5,
        max_iterations=1000,
        cache_dir=str(tmp_path),
        pressure_feedback=yield_pressure == "solved",
    )
    settings = AdaptSettings(cycles=3, fraction=0.15)
    solve_solid_adaptive(inputs.domain, inputs.solid, numerics, settings, record)
    diffs = []
    for a, b in zip(profiles[:-1], profiles[1:], strict=True):
        ok = ~np.isnan(a) & ~np.isnan(b)
        diffs.append(np.linalg.norm(a[ok] - b[ok]) / np.linalg.norm(b[ok]))
    assert all(d1 < d0 for d0, d1 in zip(diffs[:-1], diffs[1:], strict=True)), diffs
    assert diffs[-1] < 0.01, diffs


def test_wood_discharge_sanity_against_measured_descent(tmp_path, measured_dir) -> None:
    """Imposing the wood reference volume flow (1.22 dm3/s): levels 1 and 3 descend at the same
    mean, as measured (3.8 mm/s on both, shaft_descent_summary.csv), which is what the
    demonstrator's inferred hopper (top below level 3) encodes; a hopper reaching above level 3
    gives 19 % apart. The absolute mean is continuity over the 1.2 m x 0.3 m section, 3.39 mm/s,
    11 % below the video mean (the surface descent, 3.61 mm/s, lies between the two)."""
    import csv

    import numpy as np

    from fem_core import MeshOptions, SolidNumerics, solve_solid
    from fem_core.post import VelocityEvaluator, descent_profile

    with open(measured_dir / "shaft_descent_summary.csv", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    pick = {r["quantity"]: r for r in rows if r["material"] == "wood_12"}
    flow = float(pick["reference_volume_flow"]["value"]) * 1e-3  # dm3/s -> m3/s
    measured = float(pick["mean_descent_velocity"]["value"]) * 1e-3  # mm/s -> m/s
    case = demonstrator_case("wood_12")
    assert case.operating.discharge_rate_m3_s == pytest.approx(flow)
    inputs = fem_inputs(case)
    result = solve_solid(
        inputs.domain, inputs.solid, SolidNumerics(mesh=MeshOptions(0.1), cache_dir=str(tmp_path))
    )
    ev = VelocityEvaluator(result)
    x = np.arange(0.0, inputs.half_width_m, 0.025)
    levels = dict(inputs.levels)
    means = [np.nanmean(descent_profile(ev, n, levels[n], x).v_m_s) for n in ("level_1", "level_3")]
    assert means[0] == pytest.approx(means[1], rel=0.03)
    assert np.mean(means) == pytest.approx(flow / (1.2 * 0.3), rel=0.03)
    assert np.mean(means) == pytest.approx(measured, rel=0.15)


def test_run_fem_refuses_unknown_yield_pressure() -> None:
    from rom.engines.fem_run import run_fem

    with pytest.raises(ValueError, match="yield_pressure must be one of"):
        run_fem(demonstrator_case(), yield_pressure="janssen")


@pytest.mark.slow
def test_solved_pressure_feedback_on_the_default_demonstrator(tmp_path) -> None:
    """The yield stress from the solved pressure (the default) converges on the default case
    and mesh (84 Picard iterations, against 48 lithostatic); the pressure arches (the walls
    and inserts carry the bed: far below lithostatic on the axis), continuity holds.
    Measured (h = 0.07 m): profiles 6.5 % (relative L2) from the lithostatic ones."""
    import numpy as np

    from fem_core import SolidNumerics, solve_solid
    from fem_core.post import VelocityEvaluator, level_flux

    inputs = fem_inputs(demonstrator_case())
    result = solve_solid(
        inputs.domain,
        inputs.solid,
        SolidNumerics(cache_dir=str(tmp_path)),
    )
    assert result.numerics.pressure_feedback
    assert result.stages[-1][:2] == (inputs.solid.rheology.papanastasiou_m_s, True)
    assert result.history[-1] < result.numerics.tolerance
    ev = VelocityEvaluator(result)
    hw, q = inputs.half_width_m, inputs.solid.outlet_flux_m2_s
    assert max(abs(level_flux(ev, z, -hw, hw) / q - 1.0) for _, z in inputs.levels) < 0.01
    z = np.array([1.8, 1.4, 1.0])
    p = result.system.pb.probes(np.vstack([0.0 * z, z])) @ result.pressure
    rho_g = inputs.solid.bulk_density_kg_m3 * inputs.solid.gravity_m_s2
    assert np.all(p < 0.7 * rho_g * (inputs.fill_height_m - z))
