"""Pouring insertion (pending particles inserted at a rate without overlap) and steady state."""

from __future__ import annotations

import numpy as np
import pytest

import dem_core as dc
from dem_core import observables as ob
from dem_core.insertion import Pouring

LAW = dc.ContactParameters(friction=0.4, collision_time_s=5e-4, restitution=0.3)
L = 0.05


def _box_sim(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    radius = rng.choice([0.002, 0.003], n)  # a two-size "PSD", sampled by number
    walls = [dc.Plane(point_m=(0, 0, 0), normal=(0, 0, 1))]
    for a in (0, 1):
        for side, p in ((1, 0.0), (-1, L)):
            nrm = [0.0, 0.0, 0.0]
            nrm[a] = side
            pt = [0.0, 0.0, 0.0]
            pt[a] = p
            walls.append(dc.Plane(point_m=tuple(pt), normal=tuple(nrm)))
    sim = dc.Simulation(
        radius_m=radius,
        density_kg_m3=2500.0,
        positions_m=np.zeros((n, 3)),
        contact_pp=LAW,
        contact_pw=LAW,
        walls=walls,
        pending=np.ones(n, dtype=bool),
    )
    return sim, radius


def _check_new_clear(sim, before):
    new = np.setdiff1d(before, sim.pending_indices())
    live = np.flatnonzero(sim.array("alive"))
    x, r = sim.array("x"), sim.array("radius")
    for i in new:
        others = live[live != i]
        d = np.linalg.norm(x[others] - x[i], axis=1)
        assert np.all(d >= r[others] + r[i])
        assert np.all(x[i] - r[i] >= [0.0, 0.0, 0.06]) and np.all(x[i] + r[i] <= [L, L, 0.1])
    return new


def test_pouring_inserts_at_the_rate_without_overlap_in_index_order():
    sim, radius = _box_sim(120)
    assert sim.n_particles == 0 and len(sim.pending_indices()) == 120
    assert ob.discharged_mass(sim, 0.0) == 0.0  # pending particles are not discharged
    pour = Pouring(
        sim, (0, 0, 0.06), (L, L, 0.1), 1000.0, np.random.default_rng(1), velocity_m_s=(0, 0, -0.5)
    )
    order = []
    for _ in range(16):
        before = sim.pending_indices()
        sim.run(500)  # 5 ms: 5 particles due per event
        pour.insert_due()
        order.extend(_check_new_clear(sim, before))
        assert pour.n_behind == 0
        assert pour.n_inserted == min(int(1000.0 * sim.time_s + 1e-9), 120)
    assert order == list(range(80))  # index order: the pre-sampled sizes in sequence
    assert sim.n_particles == 80
    assert np.allclose(sim.array("v")[order[-5:]], [0, 0, -0.5])
    pour.run(6000, 500)
    assert sim.n_particles == 120 and len(sim.pending_indices()) == 0
    # the bed ends up on the floor, inside the box
    x = sim.array("x")
    assert np.all(x[:, 2] > 0) and np.all(x[:, :2] > 0) and np.all(x[:, :2] < L)
    assert np.allclose(sim.array("radius"), radius)


def test_crowded_region_leaves_particles_behind_and_never_overlaps():
    sim, _ = _box_sim(200, seed=2)
    pour = Pouring(sim, (0, 0, 0.06), (L, L, 0.07), 1e5, np.random.default_rng(3), max_tries=20)
    before = sim.pending_indices()
    sim.run(100)  # 1 ms: 100 due, a 1 cm layer holds far fewer
    placed = pour.insert_due()
    new = _check_new_clear(sim, before)
    assert placed == len(new) and 0 < placed < 100
    assert pour.n_behind == 100 - placed


def test_pending_survive_checkpoint_and_bad_inserts_are_refused(tmp_path):
    sim, _ = _box_sim(10)
    sim.insert([0, 1], [[0.01, 0.01, 0.01], [0.03, 0.03, 0.01]])
    sim.save(tmp_path / "c.h5")
    back = dc.Simulation.load(tmp_path / "c.h5")
    assert list(back.pending_indices()) == list(range(2, 10)) and back.n_particles == 2
    with pytest.raises(ValueError, match="only pending"):
        sim.insert([0], [[0.02, 0.02, 0.02]])
    with pytest.raises(ValueError, match="repeated"):
        sim.insert([3, 3], [[0.02, 0.02, 0.02]] * 2)
    with pytest.raises(ValueError, match="shape"):
        sim.insert([3], [[0.02, 0.02]])
    with pytest.raises(ValueError, match="no pending"):
        Pouring(
            dc.Simulation(
                radius_m=[0.002],
                density_kg_m3=2500.0,
                positions_m=[[0, 0, 0]],
                contact_pp=LAW,
                contact_pw=LAW,
            ),
            (0, 0, 0),
            (1, 1, 1),
            1.0,
            np.random.default_rng(0),
        )
    with pytest.raises(ValueError, match="thinner"):
        Pouring(sim, (0, 0, 0), (L, L, 0.004), 1.0, np.random.default_rng(0))


def test_stationary_index_finds_the_end_of_a_transient():
    rng = np.random.default_rng(0)
    t = np.arange(400)
    q = 2.0 * (1.0 - np.exp(-t / 30.0)) + 0.01 * rng.standard_normal(400)
    k = ob.stationary_index(q, 40, 0.02)
    # means of 2 e^{-t/30} over consecutive 40-sample windows differ by
    # 2 (30/40) (1 - e^{-4/3}) (e^{4/3} - 1) e^{-(k - 40)/30}: below 2 % of 2 at k ~ 170
    g = 1.5 * (1 - np.exp(-4 / 3)) * (np.exp(4 / 3) - 1)
    t_expected = 40.0 + 30.0 * np.log(g / 0.04)
    assert k == pytest.approx(t_expected, abs=10)
    assert ob.stationary_index(np.ones(100), 10, 1e-6) == 20
    assert ob.stationary_index(t.astype(float), 10, 1e-3) is None  # a ramp never settles
    assert ob.stationary_index(np.ones(10), 10, 0.1) is None  # too short for two windows
    with pytest.raises(ValueError, match="window"):
        ob.stationary_index(q, 0, 0.1)
    with pytest.raises(ValueError, match="non-finite"):
        ob.stationary_index([1.0, np.nan], 1, 0.1)
    mf = ob.MassFlow(np.linspace(0, 1, 101), np.clip(np.linspace(-0.5, 1.5, 101), 0, None))
    # rate 0 up to t = 0.25, then 2 kg/s: the later of two steady windows starts at 0.355
    assert mf.steady_from_s(10, 1e-6) == pytest.approx(0.355, abs=1e-9)
