"""Observables: discharged mass, mass flow, coarse-grained descent profiles, snapshots."""

from __future__ import annotations

import math

import h5py
import numpy as np
import pytest

import dem_core as dc
from dem_core.observables import DescentProfile, run_discharge, write_snapshot

LAW = dc.ContactParameters(friction=0.5, collision_time_s=1e-3, restitution=0.5)


def test_free_fall_discharge_counts_and_removal():
    """Separated spheres falling from rest cross the outlet at t = sqrt(2 (z0 - z_out) / g)."""
    n = 20
    r = 0.002
    z0 = 0.01 + 0.01 * np.arange(n)  # 10 mm apart: never touch
    x = np.column_stack([np.zeros(n), np.zeros(n), z0])
    sim = dc.Simulation(
        radius_m=np.full(n, r),
        density_kg_m3=1000.0,
        positions_m=x,
        contact_pp=LAW,
        contact_pw=LAW,
        removal_box_m=((-1, -1, -0.05), (1, 1, 1)),
    )
    flow = run_discharge(sim, n_samples=40, steps_per_sample=500, outlet_z_m=0.0)
    m = 1000.0 * 4.0 / 3.0 * math.pi * r**3
    g = 9.81
    for t, mass in zip(flow.time_s, flow.mass_kg, strict=True):
        crossed = np.count_nonzero(z0 - 0.5 * g * t**2 < 0.0)
        # a sample may fall within one step of a crossing: allow one particle of slack
        assert abs(mass / m - crossed) <= 1
    assert flow.mass_kg[-1] / m == pytest.approx(
        np.count_nonzero(z0 < 0.5 * g * flow.time_s[-1] ** 2)
    )
    assert sim.n_removed > 0  # those below z = -0.05 were removed
    assert flow.rate_kg_s() > 0.0


def test_descent_profile_recovers_linear_field_and_folds():
    rng = np.random.default_rng(0)
    n = 40000
    x = np.column_stack(
        [rng.uniform(-0.3, 0.3, n), rng.uniform(0, 0.03, n), rng.uniform(0.0, 0.4, n)]
    )
    axis = 0.0
    v = 0.01 + 0.02 * np.abs(x[:, 0] - axis)  # symmetric field, downward positive
    prof = DescentProfile([0.1, 0.2], np.linspace(0.05, 0.2, 7), width_m=0.015, axis_x_m=axis)
    prof.add_particles(x, v, np.ones(n))
    got = prof.velocity_m_s()
    expected = 0.01 + 0.02 * prof.dist
    np.testing.assert_allclose(got, np.broadcast_to(expected, got.shape), rtol=0.02)
    # an antisymmetric perturbation vanishes after folding only in the std, not the mean
    prof2 = DescentProfile([0.2], [0.1], width_m=0.015, axis_x_m=axis)
    prof2.add_particles(x, v + 0.005 * np.sign(x[:, 0]), np.ones(n))
    assert prof2.velocity_m_s()[0, 0] == pytest.approx(0.01 + 0.02 * 0.1, rel=0.02)
    assert prof2.std_m_s()[0, 0] == pytest.approx(0.005, rel=0.3)


def test_snapshot_file(tmp_path):
    sim = dc.Simulation(
        radius_m=[0.003, 0.003],
        density_kg_m3=2500.0,
        positions_m=[[0, 0, 0.1], [0, 0, 0.2]],
        contact_pp=LAW,
        contact_pw=LAW,
    )
    path = tmp_path / "snap.h5"
    write_snapshot(path, sim, {"case": "test"})
    sim.run(10)
    write_snapshot(path, sim)
    with h5py.File(path) as f:
        assert sorted(f) == ["step_000000000", "step_000000010"]
        assert f["step_000000010"].attrs["time_s"] == pytest.approx(10 * sim.dt)
        np.testing.assert_array_equal(f["step_000000010/x"][()], sim.array("x"))
        assert "test" in f.attrs["provenance"]
