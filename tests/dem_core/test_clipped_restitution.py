"""Normal-force clipping: the damping solved for the asked restitution, two-sphere collisions."""

from __future__ import annotations

import math

import numpy as np
import pytest

import dem_core as dc
from dem_core.params import clipped_restitution

RHO = 2500.0
R = 0.003


def _collide(law, phase, v_t=0.0, numerics=None):
    """Head-on (or oblique, tangential speed ``v_t``) collision of two equal spheres.

    ``phase`` in [0, 1) shifts the contact onset within a time step. Returns the normal
    restitution and the tangential and normal impulses on sphere 1 per unit mass [m/s].
    """
    v0 = 0.5
    numerics = numerics or dc.Numerics()
    dt = dc.time_step([law], numerics)
    sim = dc.Simulation(
        radius_m=[R, R],
        density_kg_m3=RHO,
        contact_pp=law,
        contact_pw=law,
        positions_m=[[0.0, 0.0, 0.0], [2 * R + 2 * v0 * dt * (1.0 + phase), 0.0, 0.0]],
        velocities_m_s=[[v0, v_t, 0.0], [-v0, -v_t, 0.0]],
        gravity_m_s2=(0.0, 0.0, 0.0),
        numerics=numerics,
    )
    touched = False
    for _ in range(int(10 * law.collision_time_s / sim.dt)):
        sim.run(1)
        x = sim.array("x")
        if np.linalg.norm(x[1] - x[0]) < 2 * R:
            touched = True
        elif touched:
            break
    v = sim.array("v")
    return (v[1, 0] - v[0, 0]) / (2 * v0), v[1, 1] + v_t, v[1, 0] + v0


def test_closed_form_clipped_restitution_is_continuous_and_decreasing():
    """Under-, critically and overdamped branches meet; e(zeta) falls towards 1 / (4 zeta^2)."""
    zs = np.concatenate([np.linspace(0.0, 0.999, 50), [1.0], np.linspace(1.001, 20.0, 50)])
    es = np.array([clipped_restitution(z)[0] for z in zs])
    assert es[0] == pytest.approx(1.0)
    assert np.all(np.diff(es) < 0.0)
    assert clipped_restitution(1.0 - 1e-7)[0] == pytest.approx(math.exp(-2.0), rel=1e-6)
    assert clipped_restitution(1.0 + 1e-7)[0] == pytest.approx(math.exp(-2.0), rel=1e-6)
    assert clipped_restitution(20.0)[0] == pytest.approx(1.0 / (4 * 20.0**2), rel=0.02)
    # without damping the force vanishes at delta = 0, after half a period
    assert clipped_restitution(0.0)[1] == pytest.approx(math.pi)


def test_clipping_defaults_on_below_e_0_3_and_solves_its_own_damping():
    low = dc.ContactParameters(friction=0.5, collision_time_s=1e-3, restitution=0.1)
    high = dc.ContactParameters(friction=0.5, collision_time_s=1e-3, restitution=0.5)
    assert low.clips and not high.clips
    unclipped = dc.ContactParameters(
        friction=0.5, collision_time_s=1e-3, restitution=0.1, clip_normal_force=False
    )
    # same stiffness, more damping (clipping removes the tensile tail that slowed the rebound)
    assert low.stiffness_per_mass() == unclipped.stiffness_per_mass()
    assert low.damping_rate() > 1.5 * unclipped.damping_rate()
    assert clipped_restitution(low.damping_ratio())[0] == pytest.approx(0.1, rel=1e-9)
    assert low.force_time_s() < 0.5 * low.collision_time_s


@pytest.mark.parametrize("steps", [dc.Numerics().steps_per_collision, 20])
@pytest.mark.parametrize("e", [0.1, 0.2])
def test_clipped_two_sphere_restitution_at_the_default_step(e, steps):
    """Default numerics and the shaft's 20 steps per collision: every contact-onset phase
    rebounds within 2 % of e."""
    law = dc.ContactParameters(friction=0.5, collision_time_s=1e-3, restitution=e)
    num = dc.Numerics(steps_per_collision=steps)
    es = [_collide(law, ph, numerics=num)[0] for ph in np.linspace(0.05, 0.95, 5)]
    assert np.abs(np.array(es) / e - 1.0).max() < 0.02


def test_unclipped_low_restitution_is_biased_low_at_the_same_step():
    """The reason for clipping by default: the unclipped law at e = 0.1 and t_c / 20 rebounds
    about 12 % low (the issue's 0.078-0.100)."""
    law = dc.ContactParameters(
        friction=0.5, collision_time_s=1e-3, restitution=0.1, clip_normal_force=False
    )
    num = dc.Numerics(steps_per_collision=20)
    e = np.mean([_collide(law, ph, numerics=num)[0] for ph in np.linspace(0.05, 0.95, 3)])
    assert e < 0.1 * 0.95


def _oblique_wall_impact(law, v_t):
    """A sphere hitting a plane at 0.5 m/s with tangential speed ``v_t``: velocity changes."""
    v0 = 0.5
    sim = dc.Simulation(
        radius_m=[R],
        density_kg_m3=RHO,
        contact_pp=law,
        contact_pw=law,
        positions_m=[[0.0, 0.0, R + 1.37e-6]],
        velocities_m_s=[[v_t, 0.0, -v0]],
        walls=[dc.Plane(point_m=(0.0, 0.0, 0.0), normal=(0.0, 0.0, 1.0))],
        gravity_m_s2=(0.0, 0.0, 0.0),
    )
    touched = False
    for _ in range(int(10 * law.collision_time_s / sim.dt)):
        sim.run(1)
        if sim.array("x")[0, 2] < R:
            touched = True
        elif touched:
            break
    v = sim.array("v")[0]
    return v[0] - v_t, v[2] + v0


@pytest.mark.parametrize("clip", [True, False])
def test_sliding_impact_tangential_impulse_is_bounded_by_mu_times_normal_impulse(clip):
    """Coulomb: |J_t| <= mu J_n when F_n >= 0 throughout (clipped); below it by the time the
    tangential spring takes to reach the cap (the overdamped dashpot presses from onset on,
    about a fifth of the impulse here). Unclipped, the attractive end of the contact still feeds
    |mu F_n| friction while J_n shrinks: J_t exceeds mu J_n (the issue: +28 % at e = 0.1)."""
    mu = 0.3
    law = dc.ContactParameters(
        friction=mu, collision_time_s=1e-3, restitution=0.1, clip_normal_force=clip
    )
    jt, jn = _oblique_wall_impact(law, 5.0)
    ratio = abs(jt) / (mu * abs(jn))
    if clip:
        assert 0.7 < ratio <= 1.0 + 1e-9
    else:
        assert ratio > 1.1
