"""Field observables: porosity on a grid, granular temperature, wall stress."""

from __future__ import annotations

import math

import numpy as np
import pytest

import dem_core as dc
from dem_core import observables as ob

RHO = 2500.0
G = 9.81


def _lattice(kind: str, n_cells: int, a: float, shift: float) -> np.ndarray:
    """Centres of a simple cubic or body-centred cubic lattice of period ``a``, ``n_cells`` per
    axis, shifted by ``shift * a`` (with images so the grid cube is filled periodically)."""
    g = np.arange(-1, n_cells + 1)
    base = np.array(np.meshgrid(g, g, g, indexing="ij")).reshape(3, -1).T.astype(float)
    pts = [base]
    if kind == "bcc":
        pts.append(base + 0.5)
    return (np.vstack(pts) + shift) * a


@pytest.mark.parametrize(
    ("kind", "phi", "d_over_a"),
    [("sc", math.pi / 6, 1.0), ("bcc", math.pi * math.sqrt(3) / 8, math.sqrt(3) / 2)],
)
@pytest.mark.parametrize("shift", [0.5, 0.27])
def test_solid_fraction_of_lattices(kind, phi, d_over_a, shift):
    """Cells of two lattice periods hold the lattice's packing fraction, also when the spheres
    are cut by the cell faces (shift 0.27)."""
    a = 0.01
    x = _lattice(kind, 4, a, shift)
    r = np.full(len(x), 0.5 * d_over_a * a)
    f = ob.solid_fraction_field(x, r, (0, 0, 0), (4 * a,) * 3, (2, 2, 2), samples_per_diameter=24)
    assert f.shape == (2, 2, 2)
    assert np.allclose(f, phi, rtol=0.01)


def test_solid_volume_is_conserved_and_cut_spheres_are_shared():
    """Random spheres inside the grid: the cells' solid volumes sum to the spheres' volume
    exactly; a sphere centred on a face or a corner is shared 1/2 or 1/8 exactly."""
    rng = np.random.default_rng(4)
    x = rng.uniform(0.02, 0.08, (60, 3))
    r = rng.uniform(0.002, 0.01, 60)
    f = ob.solid_fraction_field(x, r, (0, 0, 0), (0.1,) * 3, (4, 5, 3), samples_per_diameter=12)
    cell_vol = 0.1**3 / 60
    assert f.sum() * cell_vol == pytest.approx(np.sum(4 / 3 * np.pi * r**3), rel=1e-12)
    one = 4 / 3 * np.pi * 0.01**3
    half = ob.solid_fraction_field(
        [[0.05, 0.025, 0.025]], [0.01], (0, 0, 0), (0.1, 0.05, 0.05), (2, 1, 1)
    )
    assert half[:, 0, 0] * 0.05**3 == pytest.approx([one / 2, one / 2], rel=1e-12)
    corner = ob.solid_fraction_field([[0.05, 0.05, 0.05]], [0.01], (0, 0, 0), (0.1,) * 3, (2, 2, 2))
    assert np.allclose(corner * 0.05**3, one / 8, rtol=1e-12)


def test_porosity_field_of_a_simulation_and_bad_grids():
    law = dc.ContactParameters(friction=0.3, collision_time_s=1e-3, restitution=0.5)
    a = 0.01
    x = _lattice("sc", 2, a, 0.5)
    inside = np.all((x > 0) & (x < 2 * a), axis=1)
    x = x[inside]
    fixed = np.zeros(len(x), dtype=bool)
    fixed[0] = True
    sim = dc.Simulation(
        radius_m=np.full(len(x), 0.5 * a),
        density_kg_m3=RHO,
        positions_m=x,
        contact_pp=law,
        contact_pw=law,
        fixed=fixed,
    )
    eps = ob.porosity_field(sim, (0, 0, 0), (2 * a,) * 3, (1, 1, 1), samples_per_diameter=32)
    assert eps[0, 0, 0] == pytest.approx(1 - math.pi / 6, rel=0.01)
    eps_m = ob.porosity_field(
        sim, (0, 0, 0), (2 * a,) * 3, (1, 1, 1), samples_per_diameter=32, include_fixed=False
    )
    assert 1 - eps_m[0, 0, 0] == pytest.approx(7 / 8 * math.pi / 6, rel=0.01)
    with pytest.raises(ValueError, match="hi > lo"):
        ob.porosity_field(sim, (0, 0, 0), (0, 1, 1), (1, 1, 1))
    with pytest.raises(ValueError, match="positive integers"):
        ob.porosity_field(sim, (0, 0, 0), (1, 1, 1), (1, 0, 1))
    with pytest.raises(ValueError, match="samples_per_diameter"):
        ob.porosity_field(sim, (0, 0, 0), (1, 1, 1), (1, 1, 1), samples_per_diameter=0)


def test_granular_temperature_is_the_fluctuation_about_the_cell_mean():
    rng = np.random.default_rng(5)
    n = 4000
    x = rng.uniform(0.0, 1.0, (n, 3))
    cell = (x[:, 0] > 0.5).astype(int)
    sigma = np.array([0.1, 0.3])[cell]
    u = np.array([[1.0, 0.0, -2.0], [0.0, 0.5, 0.0]])[cell]
    v = u + sigma[:, None] * rng.standard_normal((n, 3))
    m = rng.uniform(1.0, 2.0, n)
    res = ob.granular_temperature_field(x, v, m, (0, 0, 0), (1, 1, 1), (2, 1, 1))
    for c in (0, 1):
        sel = cell == c
        um = np.average(v[sel], axis=0, weights=m[sel])
        t = np.sum(m[sel] * np.sum((v[sel] - um) ** 2, axis=1)) / (3 * m[sel].sum())
        assert res.temperature_m2_s2[c, 0, 0] == pytest.approx(t, rel=1e-12)
        assert res.temperature_m2_s2[c, 0, 0] == pytest.approx([0.01, 0.09][c], rel=0.08)
        assert res.mean_velocity_m_s[c, 0, 0] == pytest.approx(um, rel=1e-12)
    assert res.count.sum() == n
    # Galilean invariance: a uniform drift changes the mean, not the temperature
    moved = ob.granular_temperature_field(
        x, v + [3.0, -1.0, 7.0], m, (0, 0, 0), (1, 1, 1), (2, 1, 1)
    )
    assert np.allclose(moved.temperature_m2_s2, res.temperature_m2_s2, rtol=1e-9)
    # a cell with a single particle has no temperature
    one = ob.granular_temperature_field(x[:1], v[:1], m[:1], (0, 0, 0), (1, 1, 1), (1, 1, 1))
    assert np.isnan(one.temperature_m2_s2[0, 0, 0]) and one.count[0, 0, 0] == 1


def _hcp_bed(n: int, layers: int, d: float):
    """Close-packed (HCP) layers of spheres, n x n per layer, periodic in x and y, resting on
    z = 0 with a hair of clearance; returns centres and the two periods [m]."""
    s = 1.0005 * d
    pts = []
    for k in range(layers):
        ox, oy = (0.5 * s, s / (2 * math.sqrt(3))) if k % 2 else (0.0, 0.0)
        for j in range(n):
            for i in range(n):
                pts.append(
                    (
                        (i + 0.5 * (j % 2)) * s + ox,
                        j * s * math.sqrt(3) / 2 + oy,
                        0.5 * d + 1e-5 + k * s * math.sqrt(2 / 3),
                    )
                )
    return np.array(pts), n * s, n * s * math.sqrt(3) / 2


def test_settled_column_floor_stress_balances_its_weight():
    """A bed periodic in x and y on a floor: once settled, the floor's normal load is the
    bed's weight, its shear load vanishes, and every bottom-layer sphere touches the floor."""
    d = 0.006
    law = dc.ContactParameters(friction=0.4, collision_time_s=5e-4, restitution=0.3)
    x, px, py = _hcp_bed(8, 4, d)
    sim = dc.Simulation(
        radius_m=np.full(len(x), d / 2),
        density_kg_m3=RHO,
        positions_m=x,
        contact_pp=law,
        contact_pw=law,
        walls=[dc.Plane(point_m=(0, 0, 0), normal=(0, 0, 1))],
        periodic_m=[(0.0, px), (0.0, py), None],
        viscous_damping_time_s=0.01,
    )
    assert sim.run_until_settled(1e-20, 1000, 20_000)
    weight = float(sim.array("mass").sum()) * G
    ws = ob.wall_stress(sim, 0, px * py)
    assert ws.normal_N == pytest.approx(weight, rel=1e-5)
    assert ws.force_N == pytest.approx([0.0, 0.0, -weight], abs=1e-5 * weight)
    assert ws.normal_stress_Pa == pytest.approx(weight / (px * py), rel=1e-5)
    assert ws.shear_stress_Pa < 1e-6 * ws.normal_stress_Pa
    assert ws.n_contacts == 64
    with pytest.raises(ValueError, match="out of range"):
        ob.wall_stress(sim, 1, 1.0)
    with pytest.raises(ValueError, match="area_m2"):
        ob.wall_stress(sim, 0, 0.0)
