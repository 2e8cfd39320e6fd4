"""Rough walls of fixed particles: immobile, infinite mass, retard sliding, carry the load."""

from __future__ import annotations

import math

import numpy as np
import pytest

import dem_core as dc
from dem_core.insertion import rough_wall_particles

RHO = 2500.0
G = 9.81
R = 0.003
LAW = dc.ContactParameters(friction=0.3, collision_time_s=1e-3, restitution=0.5)


def _sliding(rough: bool, t_end: float = 0.2):
    """A non-rotating sphere launched along x at 0.5 m/s on a flat floor or on a rough one."""
    floor = dc.Plane(point_m=(0, 0, 0), normal=(0, 0, 1))
    if rough:
        patch = dc.rectangle((0.05, 0.0, 0.0), (1, 0, 0), (0, 1, 0), 0.07, 0.015)
        fixed_x = rough_wall_particles(patch, 2 * R, np.random.default_rng(3))
        # start above a fixed sphere near the patch centre line, let it drop into a hollow
        start = fixed_x[np.argmin(np.hypot(fixed_x[:, 0] - 0.0, fixed_x[:, 1]))] + [0, 0, 2.2 * R]
    else:
        fixed_x = np.zeros((0, 3))
        start = np.array([0.0, 0.0, R])
    x = np.vstack([start, fixed_x])
    n = len(x)
    v = np.zeros((n, 3))
    v[0, 0] = 0.5
    fixed = np.arange(n) > 0
    sim = dc.Simulation(
        radius_m=np.full(n, R),
        density_kg_m3=RHO,
        positions_m=x,
        velocities_m_s=v,
        contact_pp=LAW,
        contact_pw=LAW,
        walls=[floor],
        fixed=fixed,
        removal_box_m=((-1, -1, 0.001), (1, 1, 1)),  # would remove the fixed ones if allowed
    )
    sim._s["inv_inertia"][0] = 0.0  # a sphere that cannot turn: a sliding block
    sim.run(round(t_end / sim.dt))
    return sim, x[1:]


def test_sliding_sphere_is_retarded_on_rough_wall_and_fixed_particles_never_move():
    flat, _ = _sliding(rough=False)
    rough, fixed_x0 = _sliding(rough=True)
    # flat floor: Coulomb deceleration mu g, stop distance v0^2 / (2 mu g) = 4.25 cm
    assert flat.array("x")[0, 0] == pytest.approx(0.5**2 / (2 * 0.3 * G), rel=0.02)
    travelled = rough.array("x")[0, 0]
    assert 0.0 < travelled < 0.6 * flat.array("x")[0, 0]
    fx = rough.fixed_mask()
    assert fx.sum() == len(fixed_x0) and rough.n_fixed == len(fixed_x0)
    assert np.array_equal(rough.array("x")[fx], fixed_x0)  # bitwise: never moved
    assert not np.any(rough.array("v")[fx]) and not np.any(rough.array("w")[fx])
    assert rough.n_particles == 1 and rough.n_removed == 0


def test_fixed_particles_carry_the_weight_of_a_resting_sphere():
    """A sphere settled in a hollow of three touching fixed spheres: the contact forces on the
    fixed ones sum to its weight; it touches three of them, counted as wall contacts."""
    s = 2 * R
    tri = np.array([[0.0, 0.0, 0.0], [s, 0.0, 0.0], [0.5 * s, 0.5 * math.sqrt(3) * s, 0.0]])
    centre = tri.mean(axis=0) + [0.0, 0.0, 2 * R * math.sqrt(2.0 / 3.0) + 1e-4]
    x = np.vstack([centre, tri])
    sim = dc.Simulation(
        radius_m=np.full(4, R),
        density_kg_m3=RHO,
        positions_m=x,
        contact_pp=LAW,
        contact_pw=LAW,
        fixed=[False, True, True, True],
        viscous_damping_time_s=0.005,
    )
    assert sim.run_until_settled(1e-14, 500, 50_000)
    m = sim.array("mass")[0]
    f = sim.array("force")[1:]
    assert f.sum(axis=0) == pytest.approx([0.0, 0.0, -m * G], abs=1e-6 * m * G)
    assert np.allclose(f[:, 2], -m * G / 3, rtol=1e-4)  # symmetric support
    c = sim.contacts()
    assert (c.pairs, c.walls) == (0, 3)
    assert sim.potential_energy() == pytest.approx(m * G * sim.array("x")[0, 2])


def test_overlapping_fixed_particles_do_not_interact():
    """Fixed spheres closer than a diameter exert nothing on each other (no nan, no motion)."""
    x = np.array([[0.0, 0.0, 0.0], [1.5 * R, 0.0, 0.0], [0.75 * R, 0.0, 3 * R]])
    sim = dc.Simulation(
        radius_m=np.full(3, R),
        density_kg_m3=RHO,
        positions_m=x,
        contact_pp=LAW,
        contact_pw=LAW,
        fixed=[True, True, False],
    )
    sim.run(2000)
    assert np.array_equal(sim.array("x")[:2], x[:2])
    assert np.all(np.isfinite(sim.array("x"))) and sim.array("x")[2, 2] > R
    assert sim.contacts().pairs == 0


def test_bad_fixed_input_is_refused():
    x = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 3 * R]])
    kw = dict(radius_m=[R, R], density_kg_m3=RHO, positions_m=x, contact_pp=LAW, contact_pw=LAW)
    with pytest.raises(ValueError, match="boolean mask of shape"):
        dc.Simulation(**kw, fixed=[True])
    with pytest.raises(ValueError, match="zero"):
        dc.Simulation(**kw, fixed=[True, False], velocities_m_s=[[1, 0, 0], [0, 0, 0]])
    with pytest.raises(ValueError, match="ConvexPolygon or RevolvedSegment"):
        rough_wall_particles(dc.Plane(), 2 * R, np.random.default_rng(0))
    with pytest.raises(ValueError, match="spacing_m"):
        rough_wall_particles(
            dc.rectangle((0, 0, 0), (1, 0, 0), (0, 1, 0), 1, 1), 0.0, np.random.default_rng(0)
        )


def test_rough_lining_geometry():
    """Triangular lattice at the requested spacing and offset, inside the wall's extent."""
    rng = np.random.default_rng(1)
    patch = dc.rectangle((0, 0, 0), (1, 0, 0), (0, 1, 0), 0.05, 0.02)
    p = rough_wall_particles(patch, 0.006, rng, offset_m=0.001, side=-1)
    assert np.allclose(p[:, 2], -0.001)
    assert np.all(np.abs(p[:, 0]) <= 0.05) and np.all(np.abs(p[:, 1]) <= 0.02)
    d = np.linalg.norm(p[:, None] - p[None], axis=2) + np.eye(len(p))
    assert d.min() == pytest.approx(0.006)
    # areal density of a triangular lattice 2 / (sqrt(3) s^2), within the edge loss
    assert len(p) == pytest.approx(0.1 * 0.04 * 2 / (math.sqrt(3) * 0.006**2), rel=0.12)
    tube = dc.cylinder((0, 0, 0), (0, 0, 1), 0.15, 0.1)[0]
    q = rough_wall_particles(tube, 0.006, rng, offset_m=0.003, side=-1)
    assert np.allclose(np.hypot(q[:, 0], q[:, 1]), 0.147)
    assert q[:, 2].min() >= 0.0 and q[:, 2].max() <= 0.1
    dq = np.linalg.norm(q[:, None] - q[None], axis=2) + np.eye(len(q))
    assert dq.min() > 0.0059
