"""rom/dem_bridge.py: case -> dem_core inputs, and the tube-rig discharge."""

from __future__ import annotations

import math

import numpy as np
import pytest

import dem_core as dc
from rom.case import CaseError, QuantilePSD
from rom.defaults import tube_case
from rom.dem_bridge import contact_law, sample_diameters, tube_discharge, tube_simulation
from rom.measured import builtin_material


def test_contact_law_maps_fields_and_reads_rolling_value_as_coefficient():
    c = builtin_material("wood_12").contact_pp
    law = contact_law(c)
    assert isinstance(law, dc.ContactParameters)
    assert (law.friction, law.collision_time_s, law.restitution, law.stiffness_ratio) == (
        c.friction, c.collision_time_s, c.restitution, c.stiffness_ratio,
    )  # fmt: skip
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
    assert sim.dt == pytest.approx(dc.time_step(laws, dc.Numerics()))
    assert setup.gate_index == 2 and sim.array("wall_active")[2] == 1
    with pytest.raises(CaseError, match="no DEM contact parameters"):
        tube_simulation(tube_case("wood_15", 0.09), fill_height_m=0.1)
    with pytest.raises(CaseError, match="no particle density"):
        tube_simulation(tube_case("wood_15", 0.09), fill_height_m=0.1,
                        contact_from=builtin_material("wood_12"))  # fmt: skip


@pytest.mark.slow
def test_tube_discharge_wood_12_matches_measurement():
    """tube_discharge.csv D12.3: wood_12, 106 mm orifice, no gas: 1.49 kg/s (issue: 15 %)."""
    res = tube_discharge(tube_case("wood_12", 0.106))
    assert res.mass_flow_kg_s == pytest.approx(1.49, rel=0.15)
    assert res.averaged_over_s > 1.0
