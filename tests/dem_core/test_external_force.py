"""The per-particle external force (the hook the gas-solid coupling uses)."""

import numpy as np
import pytest

from dem_core import ContactParameters, Simulation

LAW = ContactParameters(collision_time_s=1e-3, restitution=0.5, friction=0.3)


def _free(n=3, seed=0):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1.0, 1.0, (n, 3)) * np.array([[10.0, 0.0, 0.0]]) + np.arange(n)[:, None]
    return Simulation(
        radius_m=np.full(n, 0.01),
        density_kg_m3=1000.0,
        positions_m=x,
        contact_pp=LAW,
        contact_pw=LAW,
    )


def test_force_balancing_weight_keeps_particles_at_rest():
    sim = _free()
    m = sim.array("mass")
    f = np.zeros((3, 3))
    f[:, 2] = 9.81 * m
    sim.set_external_force(f)
    x0 = sim.array("x").copy()
    sim.run(500)
    assert np.max(np.abs(sim.array("x") - x0)) < 1e-12


def test_constant_force_gives_uniform_acceleration():
    sim = _free()
    m = sim.array("mass")
    a = np.array([0.3, -0.2, 9.81 + 1.5])  # net upward 1.5 m/s^2 plus a horizontal push
    sim.set_external_force(m[:, None] * a[None, :])
    n = 400
    sim.run(n)
    t = n * sim.dt
    expected = a - np.array([0.0, 0.0, 9.81])
    assert np.allclose(sim.array("v"), expected[None, :] * t, rtol=1e-9, atol=1e-12)


def test_external_force_survives_checkpoint(tmp_path):
    sim = _free()
    f = np.tile([0.0, 0.0, 1e-3], (3, 1))
    sim.set_external_force(f)
    sim.save(tmp_path / "s.h5")
    back = Simulation.load(tmp_path / "s.h5")
    sim.run(50)
    back.run(50)
    assert np.array_equal(sim.array("x"), back.array("x"))


@pytest.mark.parametrize("bad", [np.zeros((2, 3)), np.full((3, 3), np.nan)])
def test_bad_external_force_is_refused(bad):
    with pytest.raises(ValueError, match="external force"):
        _free().set_external_force(bad)
