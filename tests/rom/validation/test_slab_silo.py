"""The slab_silo benchmark case as built by rom.validation.slab_silo (SPEC.md v2)."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from rom.validation import slab_silo

SPEC_DIR = Path(__file__).resolve().parents[4] / "shared" / "bench" / "slab_silo"


def test_lattice_matches_spec_generator():
    gen = SPEC_DIR / "make_init.py"
    if not gen.exists():
        pytest.skip("shared/bench/slab_silo/make_init.py not available")
    spec = importlib.util.spec_from_file_location("make_init", gen)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    n = 700
    np.testing.assert_array_equal(slab_silo.positions(n), np.array(mod.positions(n)))
    np.testing.assert_array_equal(slab_silo.velocities(n), np.array(mod.velocities(n)))


def test_spec_constants_and_no_initial_overlap():
    assert slab_silo.PARTICLE_MASS == pytest.approx(2.8274333882308137e-4, rel=1e-15)
    x = slab_silo.positions(2000)
    d2 = np.sum((x[:, None, :] - x[None, :, :]) ** 2, axis=-1)
    np.fill_diagonal(d2, 1.0)
    assert math.sqrt(d2.min()) > slab_silo.D  # SPEC: >= 6.16 mm
    sim = slab_silo.build(10)
    assert sim.dt == slab_silo.DT
    assert sim.skin == pytest.approx(0.0018)


@pytest.mark.slow
def test_gate_switch_and_discharge_small():
    """A short run across the switch: floor off, plates on, particles leave through the slot."""
    sim = slab_silo.build(400)
    sim.run(29990)
    assert sim.contacts().walls > 0 and slab_silo.discharged(sim) == 0
    sim.run(20)  # past t = 0.3 s: floor gone, plates present
    assert list(sim.array("wall_active")) == [1, 1, 1, 1, 0, 1, 1]
    res = slab_silo.phase_b(sim, 3000)
    assert res.discharged_particles > 0
    # what stays on the plates does not fall through them
    x = sim.array("x")[sim.array("alive").astype(bool)]
    on_plate = (x[:, 0] < 0.12 - slab_silo.RADIUS) | (x[:, 0] > 0.18 + slab_silo.RADIUS)
    assert np.all(x[on_plate, 2] > 0.0)
