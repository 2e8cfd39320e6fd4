"""rom/engines/dem_tube.py and settle.py: case -> dem_core inputs, settling, the tube discharge."""

from __future__ import annotations

import math

import numpy as np
import pytest

import dem_core as dc
from dem_core.observables import MassFlow
from rom.case import CaseError, QuantilePSD
from rom.case.defaults import tube_case
from rom.engines.dem_tube import (
    TUBE_STEPS_PER_COLLISION,
    contact_law,
    fit_start_s,
    sample_diameters,
    tube_discharge,
    tube_settle_protocol,
    tube_simulation,
)
from rom.engines.settle import SettleProtocol, settle
from rom.measured import builtin_material


def test_contact_law_maps_fields_and_reads_rolling_value_as_coefficient():
    c = builtin_material("wood_12").contact_pp
    law = contact_law(c)
    assert isinstance(law, dc.ContactParameters)
    assert (law.friction, law.collision_time_s, law.restitution, law.stiffness_ratio) == (
        c.friction,
        c.collision_time_s,
        c.restitution,
        c.stiffness_ratio,
    )
    assert law.rolling_friction == c.rolling_resistance == 0.2


def test_psd_sampled_by_number_has_the_mass_median():
    mat = builtin_material("wood_12")
    rng = np.random.default_rng(1)
    np.testing.assert_array_equal(sample_diameters(mat, 5, rng), np.full(5, 0.012))
    psd = QuantilePSD(d50_m=0.0143, d10_m=0.010, d90_m=0.018)

    class _M:
        size_distribution = psd
        d50_m = 0.0143

    d = np.sort(sample_diameters(_M, 200000, rng))
    cum_mass = np.cumsum(d**3) / np.sum(d**3)
    d50_mass = d[np.searchsorted(cum_mass, 0.5)]
    assert d50_mass == pytest.approx(0.0143, rel=0.02)
    assert np.median(d) < d50_mass  # number median below the mass median


def test_tube_simulation_geometry():
    case = tube_case("wood_12", 0.106)
    setup = tube_simulation(case, fill_height_m=0.1)
    sim = setup.simulation
    x = sim.array("x")
    r = sim.array("radius")
    assert len(x) > 300
    assert np.all(np.hypot(x[:, 0], x[:, 1]) + r < 0.15)
    d2 = np.sum((x[:, None, :] - x[None, :, :]) ** 2, axis=-1)
    np.fill_diagonal(d2, 1.0)
    assert math.sqrt(d2.min()) > 0.012
    laws = [contact_law(case.material.contact_pp), contact_law(case.material.contact_pw)]
    num = dc.Numerics(steps_per_collision=TUBE_STEPS_PER_COLLISION)
    assert sim.dt == pytest.approx(dc.time_step(laws, num))
    assert setup.gate_index == 2 and sim.array("wall_active")[2] == 1
    with pytest.raises(CaseError, match="no DEM contact parameters"):
        tube_simulation(tube_case("wood_15", 0.09), fill_height_m=0.1)
    with pytest.raises(CaseError, match="no particle density"):
        tube_simulation(
            tube_case("wood_15", 0.09), fill_height_m=0.1, contact_from=builtin_material("wood_12")
        )


def _discharge_with_startup(t_ramp, q_ss, noise, q0=0.8, seed=0):
    """A sampled discharge (0.05 s samples over 2 s) whose rate rises linearly from q0 q_ss
    to q_ss during ``t_ramp`` [s] and stays there, with relative noise on each interval."""
    t = np.arange(41) * 0.05
    mid = 0.5 * (t[1:] + t[:-1])
    q = q_ss * np.where(mid < t_ramp, q0 + (1.0 - q0) * mid / t_ramp, 1.0)
    q *= 1.0 + noise * np.random.default_rng(seed).standard_normal(q.size)
    return MassFlow(t, np.concatenate([[0.0], np.cumsum(q * 0.05)]))


def test_fit_starts_after_the_startup_transient_not_before_the_minimum():
    flow = _discharge_with_startup(1.2, 2.0, 0.01)
    t_from, t_steady = fit_start_s(flow, 0.5)
    assert 1.1 <= t_steady <= 1.5  # the end of the ramp, within a window's resolution
    assert t_from == t_steady and t_from in flow.time_s
    assert flow.rate_kg_s(t_from) == pytest.approx(2.0, rel=0.01)
    assert flow.rate_kg_s(0.5) < 0.98 * 2.0  # the fixed start reads the transient in
    # steady from the start: the minimum transient is kept, as before
    t_from, t_steady = fit_start_s(_discharge_with_startup(0.05, 2.0, 0.01), 0.5)
    assert t_from == 0.5 and t_steady <= 0.5
    # never steady (a ramp over the whole run): fall back to the minimum, report None
    assert fit_start_s(_discharge_with_startup(5.0, 2.0, 0.0, q0=0.2), 0.5) == (0.5, None)
    with pytest.raises(ValueError, match="at least one sample interval"):
        fit_start_s(flow, 0.5, window_s=0.01)


@pytest.mark.slow
def test_tube_discharge_wood_12_matches_measurement():
    """tube_discharge.csv D12.3: wood_12, 106 mm orifice, no gas: 1.49 kg/s (issue: 15 %)."""
    res = tube_discharge(tube_case("wood_12", 0.106))
    assert res.mass_flow_kg_s == pytest.approx(1.49, rel=0.15)
    assert res.averaged_over_s > 1.0
    assert res.averaged_from_s >= 0.5
    assert res.steady_from_s is None or res.averaged_from_s >= res.steady_from_s


def test_settle_protocol_is_the_runs_description_in_steps():
    setup = tube_simulation(tube_case(), fill_height_m=0.05)
    sim = setup.simulation
    p = tube_settle_protocol(sim, 0.012)
    mass = sim.array("mass")
    assert p.kinetic_energy_per_particle_J == pytest.approx(1e-4 * np.mean(mass) * 9.81 * 0.012)
    assert p.collapse_steps == round(0.3 / sim.dt) and p.check_steps == round(0.05 / sim.dt)
    assert p.max_steps == round(3.0 / sim.dt)
    assert p.max_checks == math.ceil(p.max_steps / p.check_steps)
    # the runner: the collapse, then whole checks until at rest or max_checks of them
    short = SettleProtocol(0.0, collapse_steps=7, check_steps=5, max_steps=12)
    assert short.max_checks == 3
    step0 = sim.step
    assert settle(sim, short) is False  # a limit of 0 J is never reached
    assert sim.step - step0 == 7 + 3 * 5
    loose = SettleProtocol(math.inf, collapse_steps=3, check_steps=4, max_steps=40)
    step0 = sim.step
    assert settle(sim, loose) is True and sim.step - step0 == 3 + 4


def test_rolling_unit_is_explicit_and_a_length_is_divided_by_the_reduced_radius():
    c = builtin_material("dr_pellet").contact_pw
    coef = contact_law(c)
    length = contact_law(c, rolling_unit="length", reduced_radius_m=0.5 * 0.0143)
    assert coef.rolling_friction == c.rolling_resistance
    assert length.rolling_friction == pytest.approx(4e-4 / 7.15e-3)
    assert coef.rolling_model == length.rolling_model == "epsd"  # the LAMMPS backend's law
    with pytest.raises(CaseError, match="reduced radius"):
        contact_law(c, rolling_unit="length")
    with pytest.raises(CaseError, match="is not one of"):
        contact_law(c, rolling_unit="metre")


_R_SMALL_TUBE = 0.035


def _small_bed(mu=0.5, seed=0):
    """600 spheres of about 10 mm poured into a 70 mm tube: a bed to pack in seconds."""
    rng = np.random.default_rng(seed)
    r_tube = _R_SMALL_TUBE
    pts = []
    for z in np.arange(0.006, 1.0, 0.0115):
        for x in np.arange(-0.03, 0.031, 0.0115):
            for y in np.arange(-0.03, 0.031, 0.0115):
                if math.hypot(x, y) < r_tube - 0.006:
                    pts.append((x, y, z))
    n = 600
    x = np.array(pts[:n]) + rng.uniform(-5e-4, 5e-4, (n, 3))
    law = dc.ContactParameters(
        friction=mu, collision_time_s=1e-3, restitution=0.5, rolling_friction=0.1
    )
    walls = [
        dc.RevolvedSegment(s0_m=0.0, rho0_m=r_tube, s1_m=1.2, rho1_m=r_tube),
        dc.Plane(point_m=(0, 0, 0), normal=(0, 0, 1)),
    ]
    return dc.Simulation(
        radius_m=rng.uniform(0.0045, 0.0055, n),
        density_kg_m3=1000.0,
        positions_m=x,
        velocities_m_s=rng.uniform(-0.1, 0.1, x.shape),
        contact_pp=law,
        contact_pw=law,
        walls=walls,
        numerics=dc.Numerics(steps_per_collision=20),
    )


def test_packing_protocol_reaches_a_target_between_loose_and_frictionless_beds():
    """Fill loose, lower the friction stage by stage, restore it: the porosity ends within the
    tolerance of a target the plain settle misses, and the measured friction is back."""
    from rom.engines.dem_tube import bed_porosity
    from rom.engines.settle import PackingError, PackingProtocol, pack

    def porosity(sim):
        return bed_porosity(sim, _R_SMALL_TUBE, 0.01)

    def protocol(sim):
        return SettleProtocol.for_bed(sim.array("mass"), 0.01, sim.dt, max_s=1.0)

    plain = _small_bed()
    settle(plain, protocol(plain))
    loose = porosity(plain)
    target = loose - 0.03
    sim, res = pack(_small_bed, protocol, porosity, PackingProtocol(target, tolerance=0.005))
    assert res.reached and abs(res.porosity - target) <= 0.01
    assert res.compaction_scale < 1.0 and res.history[0] == (1.0, pytest.approx(loose))
    np.testing.assert_array_equal(sim.array("pp_law"), _small_bed().array("pp_law"))
    # a target looser than the loosest fill cannot be reached: a typed error says why
    with pytest.raises(PackingError, match="loosest fill"):
        pack(_small_bed, protocol, porosity, PackingProtocol(0.9, fill_scales=(1.0,), strict=True))
    # not strict: a warning, and the bed reached, marked as missing the target
    with pytest.warns(UserWarning, match="packing target missed"):
        _, missed = pack(_small_bed, protocol, porosity, PackingProtocol(0.9, fill_scales=(1.0,)))
    assert not missed.reached and missed.as_dict()["reached"] is False


def test_packing_protocol_refills_looser_where_the_measured_friction_packs_too_dense():
    """A target looser than the plain settle: the bed is refilled with more friction and its
    porosity, taken after the measured friction is restored, is looser than the plain one."""
    from rom.engines.dem_tube import bed_porosity
    from rom.engines.settle import PackingProtocol, pack

    def porosity(sim):
        return bed_porosity(sim, _R_SMALL_TUBE, 0.01)

    def protocol(sim):
        return SettleProtocol.for_bed(sim.array("mass"), 0.01, sim.dt, max_s=1.0)

    plain = _small_bed()
    settle(plain, protocol(plain))
    loose = porosity(plain)
    proto = PackingProtocol(loose + 0.02, fill_scales=(1.0, 4.0), max_bisections=1)
    sim, res = pack(_small_bed, protocol, porosity, proto)
    assert res.fill_scale > 1.0 and res.compaction_scale == 1.0
    assert res.porosity > loose + 0.005
    np.testing.assert_array_equal(sim.array("pp_law"), _small_bed().array("pp_law"))
