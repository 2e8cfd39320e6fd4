"""rom/engines/coupling/: kernel porosity, Darcy-Forchheimer gas solve, drag, two-way coupling."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dem_core.insertion import lattice_in_cylinder
from rom.engines.coupling import (
    DRAG_MODELS,
    CouplingError,
    CouplingSettings,
    GasCoupling,
    GasInflow,
    GasState,
    particle_forces,
    planar_grid,
    porosity_field,
    settle_bed,
    solve_gas,
    tube_grid,
)
from rom.measured import load_measured
from rom.physics.correlations import di_felice_pressure_gradient, ergun_pressure_gradient

D = 0.012
AIR = GasState(density_kg_m3=1.18, viscosity_Pa_s=1.83e-5)


def _cubic_lattice(spacing: float, nx: int, ny: int, nz: int) -> np.ndarray:
    g = [(np.arange(n) + 0.5) * spacing for n in (nx, ny, nz)]
    x, y, z = np.meshgrid(*g, indexing="ij")
    return np.column_stack([x.ravel(), y.ravel(), z.ravel()])


def _lattice_column(spacing=1.1 * D, n=(4, 3, 20)):
    """Simple cubic lattice filling a box exactly; one lateral cell, cells one period high."""
    x = _cubic_lattice(spacing, *n)
    grid = planar_grid([0.0, n[0] * spacing], np.arange(n[2] + 1) * spacing, n[1] * spacing)
    return grid, x, np.full(len(x), 0.5 * D)


def _tube_packing(seed=0, radius=0.06, height=0.2):
    rng = np.random.default_rng(seed)
    x = lattice_in_cylinder(radius, 0.6 * D, height, D, rng, spacing_factor=1.05)
    return x, np.full(len(x), 0.5 * D) * rng.uniform(0.85, 1.0, len(x))


def test_kernel_conserves_solid_volume_next_to_walls_and_axis():
    x, r = _tube_packing()
    vol = np.sum(4.0 / 3.0 * math.pi * r**3)
    for grid in (tube_grid(0.06, 0.0, 0.22, 0.015, n_radial=5), tube_grid(0.06, 0.0, 0.22, 0.02)):
        f = porosity_field(grid, x, r, 2.0 * D)
        assert f.solid_volume_m3.sum() == pytest.approx(vol, rel=1e-12)
        np.testing.assert_allclose(
            np.bincount(f.weights.particle, f.weights.weight, len(x)), 1.0, rtol=1e-12
        )
    # planar grid cut by a circular container: cells partly outside use their fluid volume
    grid = planar_grid(np.linspace(-0.07, 0.07, 8), np.linspace(0.0, 0.22, 12), 0.05,
                       inside=lambda px, pz: px**2 + (pz - 0.11) ** 2 < 0.065**2)  # fmt: skip
    assert 0.0 < grid.open_fraction.min() < 1.0 or grid.open_fraction.min() == 0.0
    pts = np.column_stack([0.04 * np.cos(np.linspace(0, 6, 50)), np.zeros(50),
                           0.11 + 0.04 * np.sin(np.linspace(0, 6, 50))])  # fmt: skip
    f = porosity_field(grid, pts, np.full(50, 0.004), 2.0 * D)
    assert f.solid_volume_m3.sum() == pytest.approx(50 * 4.0 / 3.0 * math.pi * 0.004**3, rel=1e-12)
    assert np.all(f.solid_volume_m3[grid.open_fraction == 0.0] == 0.0)


@pytest.mark.parametrize("spacing", [1.0 * D, 1.2 * D])
def test_lattice_gives_its_exact_porosity_away_from_the_ends(spacing):
    grid, x, r = _lattice_column(spacing)
    f = porosity_field(grid, x, r, 2.0 * D)
    eps = 1.0 - math.pi / 6.0 * (D / spacing) ** 3
    np.testing.assert_allclose(f.porosity[0, 7:-7], eps, rtol=1e-9)  # kernel reach: 3 cells
    # the mean over all cells is exact too (volume conservation)
    vf = grid.fluid_volume_m3()
    assert np.sum(f.porosity * vf) / vf.sum() == pytest.approx(eps, rel=1e-12)


@pytest.mark.parametrize("drag", DRAG_MODELS)
def test_total_drag_equals_pressure_drop_force_on_a_fixed_packing(drag):
    """Newton's third law: sum of the particle forces = (p_in - p_out) A = gas momentum sink."""
    x, r = _tube_packing(seed=1)
    grid = tube_grid(0.06, 0.0, 0.22, 0.015, n_radial=4)
    cfg = CouplingSettings(drag=drag)
    f = porosity_field(grid, x, r, 2.0 * D)
    q = 0.5 * math.pi * 0.06**2  # 0.5 m/s superficial
    sol = solve_gas(grid, f, AIR, [GasInflow(q)], cfg)
    assert sol.outflow_m3_s == pytest.approx(q, rel=1e-10)
    force = particle_forces(grid, f, sol, x, np.zeros_like(x), r, AIR, drag=drag)
    tol = 1e-6 if drag == "ergun" else 0.02  # Di Felice: the cell uses its Sauter diameter
    assert force[:, 2].sum() == pytest.approx(sol.inlet_force_N[1], rel=tol)
    assert abs(force[:, 0].sum()) < 5e-3 * force[:, 2].sum()  # radial parts cancel
    # the wall-side rings are looser: the gas channels there
    assert sol.velocity_m_s[-1, 5, 1] > sol.velocity_m_s[0, 5, 1]


@pytest.mark.parametrize("drag", DRAG_MODELS)
def test_uniform_packing_gives_the_closed_form_pressure_gradient(drag, measured_dir):
    grid, x, r = _lattice_column(1.1 * D)
    f = porosity_field(grid, x, r, 2.0 * D)
    eps = 1.0 - math.pi / 6.0 * (1 / 1.1) ** 3
    area = float(grid.cross_section_m2()[0])
    closed = ergun_pressure_gradient if drag == "ergun" else di_felice_pressure_gradient
    rows = [p for p in load_measured(measured_dir).pressure_drop if p.material == "wood_12"]
    assert len(rows) == 2
    for pt in rows:
        u = pt.superficial_velocity_m_s
        gas = GasState(pt.gas_density_kg_m3, pt.gas_viscosity_Pa_s)
        sol = solve_gas(grid, f, gas, [GasInflow(u * area)], CouplingSettings(drag=drag))
        z = grid.z_centres_m[5:-5]
        slope = -np.polyfit(z, sol.pressure_Pa[0, 5:-5], 1)[0]
        expected = float(closed(u, D, eps, pt.gas_density_kg_m3, pt.gas_viscosity_Pa_s))
        assert slope == pytest.approx(expected, rel=0.01)


def test_side_inlets_conserve_mass_and_keep_symmetry():
    grid, x, r = _lattice_column(1.1 * D, n=(10, 3, 20))
    w = 10 * 1.1 * D
    grid = planar_grid(np.linspace(0.0, w, 6), grid.z_edges_m, grid.depth_m)
    f = porosity_field(grid, x, r, 2.0 * D)
    q = 0.01
    inlets = [GasInflow(q, "left", (0.02, 0.06)), GasInflow(q, "right", (0.02, 0.06))]
    sol = solve_gas(grid, f, AIR, inlets)
    assert sol.outflow_m3_s == pytest.approx(2 * q, rel=1e-10)
    np.testing.assert_allclose(sol.pressure_Pa, sol.pressure_Pa[::-1], rtol=1e-6)
    assert abs(sol.inlet_force_N[0]) < 1e-9 * abs(sol.pressure_Pa).max()


def test_bad_input_is_refused_with_a_message():
    grid, x, r = _lattice_column()
    with pytest.raises(CouplingError, match="drag model 'stokes' unknown"):
        CouplingSettings(drag="stokes")
    with pytest.raises(CouplingError, match="outside the open cells"):
        porosity_field(grid, x + np.array([0.0, 0.0, 1.0]), r, 2.0 * D)
    with pytest.raises(CouplingError, match="axis: no inflow"):
        solve_gas(tube_grid(0.06, 0, 0.2, 0.02), porosity_field(
            tube_grid(0.06, 0, 0.2, 0.02), *_tube_packing(), 2.0 * D), AIR,
            [GasInflow(0.01, "left")])  # fmt: skip
    with pytest.raises(CouplingError, match="inflow must be"):
        GasInflow(-1.0)


@pytest.fixture(scope="module")
def small_settled_bed(tmp_path_factory):
    """About 600 wood spheres settled in a 100 mm tube (the DEM's first call compiles)."""
    from rom.case import Case, OperatingPoint, TubeGeometry
    from rom.engines.dem_tube import tube_simulation
    from rom.measured import builtin_material

    mat = builtin_material("wood_12")
    geo = TubeGeometry(inner_diameter_m=0.1, fill_height_m=0.2, tap_heights_m=(0.05, 0.1))
    case = Case("small_tube", geo, mat, OperatingPoint(slide_opening_m=0.08))
    sim = tube_simulation(case, fill_height_m=0.25).simulation
    settle_bed(sim, mat.d50_m)
    path = tmp_path_factory.mktemp("bed") / "settled.h5"
    sim.save(path)
    return path, mat


@pytest.mark.parametrize("factor", [0.7, 1.5])
def test_bed_lifts_above_minimum_fluidisation_and_stays_below(small_settled_bed, factor):
    """u_mf from Ergun with the bed's own kernel porosity: (1-eps) rho_p g = Ergun(u_mf)."""
    from dem_core import Simulation
    from rom.physics.correlations import ergun_superficial_velocity

    path, mat = small_settled_bed
    sim = Simulation.load(path)
    x, r = sim.array("x"), sim.array("radius")
    top = float(x[:, 2].max())
    grid = tube_grid(0.05, 0.0, 0.3, D)
    f = porosity_field(grid, x, r, 2.0 * D)
    zc = grid.z_centres_m
    eps = float(f.porosity[0, (zc > 2 * D) & (zc < top - 2 * D)].mean())
    assert 0.40 < eps < 0.50
    rho_p = mat.particle_density_kg_m3
    weight = (1.0 - eps) * (rho_p - AIR.density_kg_m3) * 9.81
    u_mf = float(ergun_superficial_velocity(weight, D, eps, AIR.density_kg_m3, AIR.viscosity_Pa_s))
    z0 = float(np.mean(x[:, 2]))
    coupling = GasCoupling(grid, AIR, [GasInflow(factor * u_mf * math.pi * 0.05**2)])
    st = coupling.run(sim, round(0.2 / sim.dt))
    lift = float(np.mean(sim.array("x")[:, 2])) - z0
    assert st.momentum_imbalance < 1e-2
    if factor < 1.0:
        assert abs(lift) < 0.1 * D  # the bed stays
    else:
        assert lift > 2.0 * D  # the bed lifts


def test_cli_refuses_bad_input_in_one_line(tmp_path):
    from click.testing import CliRunner

    from rom.cli.coupling import coupling

    res = CliRunner().invoke(
        coupling, ["tube", "--material", "wood_15", "--json", str(tmp_path / "o.json")]
    )
    assert res.exit_code == 2
    assert "no DEM contact parameters" in res.output
    res = CliRunner().invoke(
        coupling, ["tube", "--material", "unobtainium", "--json", str(tmp_path / "o.json")]
    )
    assert res.exit_code == 2 and "unknown material" in res.output


@pytest.mark.slow
def test_cli_tube_pressure_drop_against_ergun_and_measured(tmp_path):
    """wood_12, both measured flows (T12.1, T12.2): coupled = Ergun on the same porosity."""
    import json

    from click.testing import CliRunner

    from rom.cli.coupling import coupling

    out = tmp_path / "dp.json"
    res = CliRunner().invoke(coupling, ["tube", "--material", "wood_12", "--json", str(out)])
    assert res.exit_code == 0, res.output
    data = json.loads(out.read_text())
    assert [p["case_id"] for p in data["points"]] == ["T12.1", "T12.2"]
    for p in data["points"]:
        assert p["ratio_to_ergun"] == pytest.approx(1.0, abs=0.1)
        assert 0.7 < p["ratio_to_measured"] < 1.5  # the RUB DEM-CFD: 1.1-1.2
        assert p["momentum_imbalance"] < 1e-3
    assert data["provenance"]["inputs"]["drag"] == "ergun"
    # per flow rows beside the bed's porosity and the measured one (packed to it by default)
    assert [r["case_id"] for r in data["rows"]] == ["T12.1", "T12.2"]
    assert all(r["measured_Pa_m"] > 0 and r["predicted_Pa_m"] > 0 for r in data["rows"])
    assert data["measured_porosity"] == 0.435
    assert abs(data["porosity"] - data["measured_porosity"]) <= 0.01
    assert data["provenance"]["inputs"]["packing"] == "measured"


@pytest.mark.slow
def test_cli_tube_dr_pellets_packed_to_the_measured_porosity_match_both_rows(tmp_path):
    """DR pellets (TDR.1, TDR.2): the poured DEM bed (porosity 0.49) gave 0.53-0.58 of the
    measured rows; packed to the measured 0.421 the coupled pressure drop is within 15 %."""
    import json

    from click.testing import CliRunner

    from rom.cli.coupling import coupling

    out = tmp_path / "dp.json"
    res = CliRunner().invoke(coupling, ["tube", "--material", "dr_pellet", "--json", str(out)])
    assert res.exit_code == 0, res.output
    data = json.loads(out.read_text())
    assert abs(data["porosity"] - 0.421) <= 0.01
    assert data["packing"]["stages"][0]["porosity"] > 0.46  # poured at the measured friction
    for r in data["rows"]:
        assert r["case_id"] in ("TDR.1", "TDR.2")
        assert r["predicted_Pa_m"] == pytest.approx(r["measured_Pa_m"], rel=0.15)


def test_shaft_grid_and_side_inlets_give_the_pressure_between_sections():
    """Demonstrator slab (one geometry definition): open area = outline minus internals;
    gas from the two side inlets leaves at the top, the bed below the inlets is stagnant."""
    from rom.case import ShaftGeometry
    from rom.engines.coupling import shaft_grid, shaft_inflows, uniform_porosity

    geo = ShaftGeometry()
    grid = shaft_grid(geo, 0.06)
    zh = geo.hopper_height_m
    hb, hw = 0.5 * geo.hopper_outlet_width_m, 0.5 * geo.width_m
    area = (hb + hw) * zh + 2 * hw * (geo.fill_height_m - zh)
    area -= sum(math.pi * c.radius_m**2 for c in geo.cylinders)
    tree = geo.christmas_tree
    area -= 0.5 * tree.base_width_m * tree.height_m
    assert grid.fluid_volume_m3().sum() / geo.depth_m == pytest.approx(area, rel=5e-3)
    q = 1200.0 / 3600.0
    sol = solve_gas(grid, uniform_porosity(grid, 0.42, 0.0134), AIR, shaft_inflows(geo, q))
    assert sol.outflow_m3_s == pytest.approx(q, rel=1e-10)
    p = sol.pressure_Pa
    np.testing.assert_allclose(p, p[::-1], rtol=1e-8, atol=1e-9 * np.nanmax(p))
    row = sol.mean_pressure_Pa(grid)
    zc = grid.z_centres_m
    below = row[(zc > 0.2) & (zc < 0.8)]
    assert np.ptp(below) < 0.05 * row.max()  # dead zone under the inlets
    above = row[zc > 1.1]
    assert np.all(np.diff(above) < 0.0)  # the pressure falls towards the outlet
