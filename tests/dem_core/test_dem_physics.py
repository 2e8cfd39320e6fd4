"""Physics validation of dem_core against closed-form theory (small systems, fast)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import dem_core as dc

RHO = 2500.0
G = 9.81


def _mass(r):
    return RHO * 4.0 / 3.0 * math.pi * r**3


def test_mass_related_parameters_match_slab_silo_spec():
    """SPEC slab_silo section 4: k_n, gamma_n (pair, wall), k_t from t_c = 2e-4 s, e = 0.5."""
    m = RHO * math.pi * 0.006**3 / 6.0
    pp = dc.ContactParameters(friction=0.5, collision_time_s=2e-4, restitution=0.5)
    pw = dc.ContactParameters(friction=0.5, collision_time_s=math.sqrt(2) * 2e-4, restitution=0.5)
    assert pp.normal_stiffness(m / 2) == pytest.approx(36580.122381622845, rel=1e-12)
    assert pw.normal_stiffness(m) == pytest.approx(36580.122381622845, rel=1e-12)
    assert pp.damping_rate() == pytest.approx(6931.471805599453, rel=1e-12)
    assert pw.damping_rate() == pytest.approx(4901.290717342737, rel=1e-12)
    assert pp.stiffness_ratio * pp.normal_stiffness(m / 2) == pytest.approx(10451.463537606527)


def test_time_step_is_derived_and_a_larger_forced_step_is_refused():
    law = dc.ContactParameters(friction=0.5, collision_time_s=2e-4, restitution=0.5)
    assert dc.time_step([law], dc.Numerics()) == pytest.approx(2e-4 / 50)
    assert dc.time_step([law], dc.Numerics(time_step_s=1e-5)) == 1e-5
    with pytest.raises(dc.TimeStepError, match=r"exceeds the limit 1e-05 s"):
        dc.time_step([law], dc.Numerics(time_step_s=1.1e-5))
    with pytest.raises(dc.TimeStepError, match="below the minimum 20"):
        dc.Numerics(steps_per_collision=19)
    # a stiff tangential spring (kappa > 2/7) shortens the admissible step
    stiff = dc.ContactParameters(
        friction=0.5, collision_time_s=2e-4, restitution=0.5, stiffness_ratio=1.0
    )
    assert dc.time_step([law, stiff], dc.Numerics()) == pytest.approx(2e-4 / math.sqrt(3.5) / 50)


def _collide(sim, n_steps, gap):
    """Steps with overlap > 0 (gap(sim) < 0) and the velocities before/after."""
    in_contact = 0
    touched = False
    for _ in range(n_steps):
        sim.run(1)
        if gap(sim) < 0.0:
            in_contact += 1
            touched = True
        elif touched:
            break
    return in_contact


@pytest.mark.parametrize(("r1", "r2"), [(0.003, 0.003), (0.003, 0.005)])
@pytest.mark.parametrize("e", [0.5, 0.9])
def test_binary_collision_particle_particle(r1, r2, e):
    t_c = 2e-4
    law = dc.ContactParameters(friction=0.5, collision_time_s=t_c, restitution=e)
    steps = 200
    v0 = 0.5
    sim = dc.Simulation(
        radius_m=[r1, r2],
        density_kg_m3=RHO,
        contact_pp=law,
        contact_pw=law,
        positions_m=[[0.0, 0.0, 0.0], [r1 + r2 + 1.3e-6, 0.0, 0.0]],
        velocities_m_s=[[v0, 0.0, 0.0], [-v0, 0.0, 0.0]],
        gravity_m_s2=(0.0, 0.0, 0.0),
        numerics=dc.Numerics(steps_per_collision=steps),
    )

    def gap(s):
        x = s.array("x")
        return float(np.linalg.norm(x[1] - x[0])) - (r1 + r2)

    n_in = _collide(sim, 5 * steps, gap)
    sim.run(2)
    v = sim.array("v")
    ratio = (v[1, 0] - v[0, 0]) / (2 * v0)
    assert ratio == pytest.approx(e, rel=0.01)
    assert n_in * sim.dt == pytest.approx(t_c, rel=0.02)
    # momentum is conserved to round-off
    p = _mass(r1) * v[0] + _mass(r2) * v[1]
    p0 = np.array([(_mass(r1) - _mass(r2)) * v0, 0.0, 0.0])
    assert np.abs(p - p0).max() < 1e-12 * _mass(r2) * v0


def _wall_cases(r):
    return {
        "plane": (dc.Plane(point_m=(0, 0, 0), normal=(0, 0, 1)), (0.0, 0.0, r + 1e-6), (0, 0, -1)),
        "rectangle": (
            dc.rectangle((0, 0, 0), (1, 0, 0), (0, 1, 0), 0.05, 0.05),
            (0.0, 0.0, r + 1e-6),
            (0, 0, -1),
        ),
        "box_edge": (
            dc.Box(lo_m=(-0.1, -0.1, -0.1), hi_m=(0.0, 0.1, 0.0)),
            (r / math.sqrt(2) + 1e-6, 0.0, r / math.sqrt(2) + 1e-6),
            (-1, 0, -1),
        ),
        "tube_inside": (
            dc.cylinder((0, 0, -0.1), (0, 0, 1), 0.05, 0.2)[0],
            (0.05 - r - 1e-6, 0.0, 0.0),
            (1, 0, 0),
        ),
        "cone_outside": (
            dc.cone((0, 0, 0.05), (0, 0, -1), 0.05, 0.05),
            (0.0, 0.0, 0.0),
            None,
        ),
    }


@pytest.mark.parametrize("case", ["plane", "rectangle", "box_edge", "tube_inside", "cone_outside"])
def test_binary_collision_particle_wall(case):
    r = 0.003
    t_c = 3e-4
    e = 0.5
    law = dc.ContactParameters(friction=0.5, collision_time_s=t_c, restitution=e)
    wall, x0, direction = _wall_cases(r)[case]
    x0 = np.array(x0, dtype=float)
    if direction is None:
        # cone with apex up, 45 degrees: approach along the outward surface normal
        n_out = np.array([1.0, 0.0, 1.0]) / math.sqrt(2)
        foot = np.array([0.02, 0.0, 0.03])  # on the cone surface (rho = 0.05 - z)
        x0 = foot + (r + 1e-6) * n_out
        direction = -n_out
    d = np.asarray(direction, dtype=float)
    d /= np.linalg.norm(d)
    v0 = 0.5
    sim = dc.Simulation(
        radius_m=[r],
        density_kg_m3=RHO,
        positions_m=[x0],
        velocities_m_s=[v0 * d],
        contact_pp=law,
        contact_pw=law,
        walls=[wall],
        gravity_m_s2=(0.0, 0.0, 0.0),
        numerics=dc.Numerics(steps_per_collision=200),
    )
    n_in = _collide(sim, 2000, lambda s: -s.contacts().walls + 0.5)
    sim.run(2)
    v = sim.array("v")[0]
    assert float(-(v @ d)) / v0 == pytest.approx(e, rel=0.01)
    assert n_in * sim.dt == pytest.approx(t_c, rel=0.02)
    # a normal impact leaves no tangential velocity or spin
    assert np.linalg.norm(v - (v @ d) * d) < 1e-9
    assert np.linalg.norm(sim.array("w")[0]) < 1e-6


def _incline(tan_theta, mu, lock_rotation, t1=0.05, t2=0.1):
    """Sphere on a plane with gravity tilted by theta; state at t1 and t2 [s].

    Rates are taken between t1 and t2: at t = 0 gravity is switched on suddenly, and the
    undamped tangential spring first stretches (about 0.1 ms of nearly free motion)."""
    r = 0.003
    th = math.atan(tan_theta)
    law = dc.ContactParameters(friction=mu, collision_time_s=2e-4, restitution=0.5)
    # start at the static overlap, so that the sphere does not bounce first
    z0 = r - _mass(r) * G * math.cos(th) / law.normal_stiffness(_mass(r))
    sim = dc.Simulation(
        radius_m=[r],
        density_kg_m3=RHO,
        positions_m=[[0.0, 0.0, z0]],
        contact_pp=law,
        contact_pw=law,
        walls=[dc.Plane(point_m=(0, 0, 0), normal=(0, 0, 1))],
        gravity_m_s2=(G * math.sin(th), 0.0, -G * math.cos(th)),
        numerics=dc.Numerics(),
    )
    if lock_rotation:
        sim._s["inv_inertia"][:] = 0.0  # a sphere that cannot turn: a sliding block
    out = []
    for t in (t1, t2):
        sim.run(round(t / sim.dt) - sim.step)
        out.append((sim.time_s, sim.array("x")[0, 0], sim.array("v")[0, 0], sim.array("w")[0, 1]))
    return th, out


@pytest.mark.parametrize(("tan_theta", "slides"), [(0.45, False), (0.55, True)])
def test_incline_non_rotating_sphere_slides_at_tan_theta_equal_mu(tan_theta, slides):
    mu = 0.5
    th, ((t1, x1, v1, _), (t2, x2, v2, _)) = _incline(tan_theta, mu, lock_rotation=True)
    if slides:
        a = G * (math.sin(th) - mu * math.cos(th))
        assert (v2 - v1) / (t2 - t1) == pytest.approx(a, rel=0.005)
    else:
        assert abs(x2 - x1) < 1e-7  # held by the tangential spring (elastic jitter only)
        assert abs(v2) < 1e-3


@pytest.mark.parametrize(("tan_theta", "slides"), [(1.6, False), (1.9, True)])
def test_incline_free_sphere_rolls_below_and_slides_above_tan_theta_7_2_mu(tan_theta, slides):
    """A free solid sphere needs friction 2/7 m g sin(theta) to roll without slip, so it slides
    once tan(theta) > 7/2 mu (here 1.75)."""
    mu = 0.5
    r = 0.003
    th, ((t1, _, v1, w1), (t2, _, v2, w2)) = _incline(tan_theta, mu, lock_rotation=False)
    a = (v2 - v1) / (t2 - t1)
    slip_rate = a - r * (w2 - w1) / (t2 - t1)
    if slides:
        assert a == pytest.approx(G * (math.sin(th) - mu * math.cos(th)), rel=0.005)
        # friction mu m g cos spins the sphere up at 5/2 mu g cos / r; the rest is slip
        assert slip_rate == pytest.approx(G * (math.sin(th) - 3.5 * mu * math.cos(th)), rel=0.01)
    else:
        assert a == pytest.approx(5.0 / 7.0 * G * math.sin(th), rel=0.005)
        assert abs(slip_rate) < 1e-3 * a


def test_rolling_resistance_stops_sphere_at_predicted_distance():
    """Constant rolling torque mu_r r m g on a rolling sphere: a = -mu_r g / 1.4 (I = 0.4 m r^2),
    stop distance s = v0^2 / (2 |a|) = 0.7 v0^2 / (mu_r g)."""
    r = 0.003
    mu_r = 0.05
    v0 = 0.1
    law = dc.ContactParameters(
        friction=0.5, collision_time_s=5e-4, restitution=0.5, rolling_friction=mu_r
    )
    sim = dc.Simulation(
        radius_m=[r],
        density_kg_m3=RHO,
        positions_m=[[0.0, 0.0, r - _mass(r) * G / law.normal_stiffness(_mass(r))]],
        velocities_m_s=[[v0, 0.0, 0.0]],
        angular_velocities_rad_s=[[0.0, v0 / r, 0.0]],
        contact_pp=law,
        contact_pw=law,
        walls=[dc.Plane(point_m=(0, 0, 0), normal=(0, 0, 1))],
        numerics=dc.Numerics(steps_per_collision=20),
    )
    s_pred = 0.7 * v0**2 / (mu_r * G)
    t_pred = v0 / (mu_r * G / 1.4)
    chunk = 50
    x_stop = None
    for _ in range(round(1.5 * t_pred / sim.dt / chunk)):
        sim.run(chunk)
        if x_stop is None and sim.array("v")[0, 0] <= 0.0:
            x_stop = sim.array("x")[0, 0]
            t_stop = sim.time_s
    assert x_stop is not None
    assert x_stop == pytest.approx(s_pred, rel=0.01)
    assert t_stop == pytest.approx(t_pred, rel=0.01)
    # and it stays there (the torque chatters about w = 0 but does not drive it)
    assert abs(sim.array("x")[0, 0] - x_stop) < 0.005 * s_pred


def _energy(sim, law_pp, law_pw, walls_z):
    x = sim.array("x")
    r = sim.array("radius")
    m = sim.array("mass")
    et, er = sim.kinetic_energy()
    e_el = 0.0
    n = len(x)
    for i in range(n):
        d = np.linalg.norm(x[i + 1 :] - x[i], axis=1)
        rs = r[i + 1 :] + r[i]
        ov = np.clip(rs - d, 0.0, None)
        mstar = m[i] * m[i + 1 :] / (m[i] + m[i + 1 :])
        e_el += float(np.sum(0.5 * law_pp.normal_stiffness(1.0) * mstar * ov**2))
    lo, hi = walls_z
    for a in range(3):
        for ov in (r - (x[:, a] - lo), r - (hi - x[:, a])):
            ovp = np.clip(ov, 0.0, None)
            e_el += float(np.sum(0.5 * law_pw.normal_stiffness(1.0) * m * ovp**2))
    return et + er + e_el


def test_energy_conserved_elastic_frictionless():
    rng = np.random.default_rng(7)
    n = 40
    r = rng.uniform(0.003, 0.0045, n)
    side = 0.05
    x = np.stack(np.meshgrid(*[np.linspace(0.006, side - 0.006, 4)] * 3), -1).reshape(-1, 3)[:n]
    law = dc.ContactParameters(friction=0.0, collision_time_s=2e-4, restitution=1.0)
    walls = []
    for a in range(3):
        nrm = np.zeros(3)
        nrm[a] = 1.0
        walls.append(dc.Plane(point_m=(0, 0, 0), normal=tuple(nrm)))
        p = np.zeros(3)
        p[a] = side
        walls.append(dc.Plane(point_m=tuple(p), normal=tuple(-nrm)))
    sim = dc.Simulation(
        radius_m=r,
        density_kg_m3=RHO,
        positions_m=x,
        velocities_m_s=rng.normal(0, 1.0, (n, 3)),
        angular_velocities_rad_s=rng.normal(0, 100.0, (n, 3)),
        contact_pp=law,
        contact_pw=law,
        walls=walls,
        gravity_m_s2=(0.0, 0.0, 0.0),
        numerics=dc.Numerics(),
    )
    e0 = _energy(sim, law, law, (0.0, side))
    worst = 0.0
    for _ in range(20):
        sim.run(500)
        worst = max(worst, abs(_energy(sim, law, law, (0.0, side)) / e0 - 1.0))
    assert sim.step == 10000
    assert sim.n_rebuilds > 10  # particles really moved and collided
    assert worst < 1e-3


def test_checkpoint_restart_is_bitwise(tmp_path):
    rng = np.random.default_rng(8)
    n = 150
    x = np.stack(np.meshgrid(*[np.arange(0.004, 0.05, 0.0075)] * 3), -1).reshape(-1, 3)[:n]
    x += rng.uniform(-5e-4, 5e-4, x.shape)
    pp = dc.ContactParameters(
        friction=0.5, collision_time_s=2e-4, restitution=0.5, rolling_friction=0.05
    )
    walls = [
        dc.Plane(point_m=(0, 0, 0), normal=(1, 0, 0)),
        dc.Plane(point_m=(0.05, 0, 0), normal=(-1, 0, 0)),
        dc.Plane(point_m=(0, 0, 0), normal=(0, 1, 0)),
        dc.Plane(point_m=(0, 0.05, 0), normal=(0, -1, 0)),
        dc.slide_gate(dc.Plane(point_m=(0, 0, 0), normal=(0, 0, 1)), 0.0025),
        dc.rectangle((0.01, 0.025, -0.003), (1, 0, 0), (0, 1, 0), 0.01, 0.025),
    ]
    kw = {
        "radius_m": np.full(n, 0.003),
        "density_kg_m3": RHO,
        "positions_m": x,
        "velocities_m_s": rng.normal(0, 0.3, (n, 3)),
        "contact_pp": pp,
        "contact_pw": pp,
        "walls": walls,
        "numerics": dc.Numerics(steps_per_collision=20, sort_every_steps=100),
        "removal_box_m": ((-1, -1, -0.01), (1, 1, 1)),
    }
    # reordered for locality every 100 steps, the checkpoint taken between two reorderings
    full = dc.Simulation(**kw)
    full.run(600)
    part = dc.Simulation(**kw)
    part.run(250)
    path = tmp_path / "ck.h5"
    part.save(path, provenance={"test": "restart"})
    back = dc.Simulation.load(path)
    del part
    back.run(350)
    assert full.n_rebuilds > 3 and full.contacts().pairs > 5
    assert np.any(full.array("whist")) and np.any(full.array("hist"))
    assert full.step == back.step
    for name in ("x", "v", "w", "force", "torque", "hist", "whist", "row", "nbr", "alive"):
        assert np.array_equal(full.array(name), back.array(name)), name


def _rolling_sphere(law, v0, tan_theta=0.0):
    r = 0.003
    th = math.atan(tan_theta)
    z0 = r - _mass(r) * G * math.cos(th) / law.normal_stiffness(_mass(r))
    return dc.Simulation(
        radius_m=[r],
        density_kg_m3=RHO,
        positions_m=[[0.0, 0.0, z0]],
        velocities_m_s=[[v0, 0.0, 0.0]],
        angular_velocities_rad_s=[[0.0, v0 / r, 0.0]],
        contact_pp=law,
        contact_pw=law,
        walls=[dc.Plane(point_m=(0, 0, 0), normal=(0, 0, 1))],
        gravity_m_s2=(G * math.sin(th), 0.0, -G * math.cos(th)),
        numerics=dc.Numerics(steps_per_collision=20),
    )


def test_epsd_rolling_resistance_stops_sphere_and_holds_it_still():
    """EPSD (Ai et al. 2011 model C): fully mobilised while rolling, so the stop distance is the
    constant-torque one, 0.7 v0^2 / (mu_r g); at rest the spring holds the sphere (no chatter)."""
    mu_r = 0.05
    v0 = 0.1
    law = dc.ContactParameters(
        friction=0.5,
        collision_time_s=5e-4,
        restitution=0.5,
        rolling_friction=mu_r,
        rolling_model="epsd",
    )
    sim = _rolling_sphere(law, v0)
    s_pred = 0.7 * v0**2 / (mu_r * G)
    t_pred = v0 / (mu_r * G / 1.4)
    sim.run(round(1.2 * t_pred / sim.dt))
    x_end = sim.array("x")[0, 0]
    assert x_end == pytest.approx(s_pred, rel=0.01)
    sim.run(round(0.1 / sim.dt))
    assert abs(sim.array("x")[0, 0] - x_end) < 1e-6
    assert np.abs(sim.array("w")[0]).max() < 1e-3


@pytest.mark.parametrize(("tan_theta", "rolls"), [(0.1, False), (0.4, True)])
def test_epsd_sphere_on_incline_held_below_tan_theta_mu_r(tan_theta, rolls):
    """With rolling friction mu_r = 0.2 a sphere rests on slopes tan(theta) < mu_r and rolls
    down steeper ones at a = g (sin(theta) - mu_r cos(theta)) / 1.4."""
    mu_r = 0.2
    law = dc.ContactParameters(
        friction=0.8,
        collision_time_s=5e-4,
        restitution=0.5,
        rolling_friction=mu_r,
        rolling_model="epsd",
    )
    sim = _rolling_sphere(law, 0.0, tan_theta)
    sim.run(round(0.05 / sim.dt))
    t1, x1, v1 = sim.time_s, sim.array("x")[0, 0], sim.array("v")[0, 0]
    sim.run(round(0.05 / sim.dt))
    t2, x2, v2 = sim.time_s, sim.array("x")[0, 0], sim.array("v")[0, 0]
    th = math.atan(tan_theta)
    if rolls:
        a = G * (math.sin(th) - mu_r * math.cos(th)) / 1.4
        assert (v2 - v1) / (t2 - t1) == pytest.approx(a, rel=0.01)
    else:
        assert abs(x2 - x1) < 1e-7


def _soft_rolling_sphere(model, v0, eta):
    """A 12 mm wood sphere (750 kg/m^3) launched rolling on a plane with a soft contact
    (t_c = 4 ms, kappa 0.3, mu_r 0.2): the case of the LAMMPS comparison."""
    r = 0.006
    law = dc.ContactParameters(
        friction=0.6,
        collision_time_s=4e-3,
        restitution=0.45,
        stiffness_ratio=0.3,
        rolling_friction=0.2,
        rolling_model=model,
        rolling_damping_ratio=eta,
    )
    sim = dc.Simulation(
        radius_m=[r],
        density_kg_m3=750.0,
        positions_m=[[0.0, 0.0, r - G / law.stiffness_per_mass()]],
        velocities_m_s=[[v0, 0.0, 0.0]],
        angular_velocities_rad_s=[[0.0, v0 / r, 0.0]],
        contact_pp=law,
        contact_pw=law,
        walls=[dc.Plane()],
        numerics=dc.Numerics(steps_per_collision=50),
    )
    return sim, law, r


def _fit_rolling_with_beat(sim, law, t_end, every=5):
    """Run to ``t_end`` and fit ``v_x = v_c - a t + A sin(w t) + B cos(w t)``: the undamped
    tangential spring makes the speed beat at ``w = sqrt(kappa k_n / (2/7 m))`` (solid sphere on
    a wall), which a straight line over a non-integer number of beats misreads by +-20 %."""
    t = [0.0]
    v = [sim.array("v")[0, 0]]
    while sim.time_s < t_end:
        sim.run(every)
        t.append(sim.time_s)
        v.append(sim.array("v")[0, 0])
    t = np.array(t)
    om = math.sqrt(3.5 * law.stiffness_ratio * law.stiffness_per_mass())
    basis = np.stack([np.ones_like(t), -t, np.sin(om * t), np.cos(om * t)], axis=1)
    keep = t > 0.003  # after the rolling spring has mobilised
    (v_c, a, s, c), *_ = np.linalg.lstsq(basis[keep], np.array(v)[keep], rcond=None)
    return v_c, a, math.hypot(s, c)


def test_epsd_steady_rolling_deceleration_is_the_constant_torque_one():
    """Issue #4: fully mobilised EPSD (model C) rolls at a = -mu_r g / 1.4 like the constant
    torque (no dashpot at the cap); the dashpot only acts while the spring mobilises, an extra
    angular impulse C_r M_m / k_r (less the ramp-up of the spring, M_m^2 / (2 k_r w0)) that
    lowers the rolling speed once: a fit with that offset in it reads a few per cent too much
    deceleration. After the stop the spring holds the sphere still."""
    v0 = 0.1
    mu_r = 0.2
    fits = {}
    for model in ("constant", "epsd"):
        sim, law, r = _soft_rolling_sphere(model, v0, eta=0.3)
        fits[model] = _fit_rolling_with_beat(sim, law, 0.04)
        assert fits[model][1] == pytest.approx(mu_r * G / 1.4, rel=0.01), model
        assert fits[model][2] > 1e-3  # the beat [m/s] is there: the plain line fit would misread
    m = sim.array("mass")[0]
    i_roll = 1.4 * m * r * r
    k_r = 2.25 * law.normal_stiffness(m) * mu_r**2 * r**2
    m_max = mu_r * r * m * G
    c_r = law.rolling_damping_ratio * 2.0 * math.sqrt(i_roll * k_r)
    dv = (c_r * m_max / k_r - m_max**2 / (2.0 * k_r * v0 / r)) / (1.4 * m * r)
    assert fits["constant"][0] == pytest.approx(v0, rel=1e-3)
    assert fits["constant"][0] - fits["epsd"][0] == pytest.approx(dv, rel=0.03)
    # and it stops for good: the EPSD spring holds it at rest
    sim.run(round((0.3 - sim.time_s) / sim.dt))
    x1 = sim.array("x")[0, 0]
    sim.run(round(0.05 / sim.dt))
    assert abs(sim.array("x")[0, 0] - x1) < 1e-8
    assert np.abs(sim.array("v")[0]).max() < 1e-6


def test_collision_across_a_periodic_boundary():
    """Two spheres approaching through the periodic boundary x = 0 = L rebound with e."""
    e = 0.7
    law = dc.ContactParameters(friction=0.5, collision_time_s=2e-4, restitution=e)
    r = 0.003
    sim = dc.Simulation(
        radius_m=[r, r],
        density_kg_m3=RHO,
        contact_pp=law,
        contact_pw=law,
        positions_m=[[0.0035, 0.01, 0.01], [0.0465, 0.01, 0.01]],
        velocities_m_s=[[-0.5, 0.0, 0.0], [0.5, 0.0, 0.0]],
        gravity_m_s2=(0.0, 0.0, 0.0),
        numerics=dc.Numerics(steps_per_collision=200),
        periodic_m=((0.0, 0.05), None, None),
    )
    sim.run(round(0.004 / sim.dt))
    v = sim.array("v")
    assert v[0, 0] == pytest.approx(0.5 * e, rel=0.01)
    assert v[1, 0] == pytest.approx(-0.5 * e, rel=0.01)
    x = sim.array("x")
    assert np.all((x[:, 0] >= -0.002) & (x[:, 0] < 0.052))  # wrapped (within half a skin)
    with pytest.raises(ValueError, match="shorter than 3 list cutoffs"):
        dc.Simulation(
            radius_m=[r],
            density_kg_m3=RHO,
            contact_pp=law,
            contact_pw=law,
            positions_m=[[0, 0, 0]],
            periodic_m=((0.0, 0.02), None, None),
        )


def test_reordering_for_locality_keeps_the_physics_and_the_numbering():
    """Particles given in random order are sorted by cell every 40 steps; the pair list is
    renumbered (histories negated where a pair's owner swaps). Against the same system never
    reordered: the same trajectory to round-off, in the user's numbering, with a per-particle
    external force and an insertion addressed by user index after the reorderings."""
    rng = np.random.default_rng(5)
    g = np.arange(0.004, 0.05, 0.0056)
    x = np.stack(np.meshgrid(g, g, g[:5]), -1).reshape(-1, 3)
    x += rng.uniform(-1e-4, 1e-4, x.shape)
    n = len(x)
    x = x[rng.permutation(n)]  # a user numbering with no spatial locality
    pp = dc.ContactParameters(
        friction=0.5, collision_time_s=2e-4, restitution=0.5, rolling_friction=0.05
    )
    walls = [
        dc.Plane(point_m=(0, 0, 0), normal=(0, 0, 1)),
        dc.Plane(point_m=(0, 0, 0), normal=(1, 0, 0)),
        dc.Plane(point_m=(0.05, 0, 0), normal=(-1, 0, 0)),
    ]
    pending = np.zeros(n, dtype=bool)
    pending[[3, 17]] = True
    kw = {
        "radius_m": rng.uniform(0.0026, 0.0029, n),
        "density_kg_m3": RHO,
        "positions_m": x,
        "velocities_m_s": rng.normal(0, 0.2, (n, 3)),
        "contact_pp": pp,
        "contact_pw": pp,
        "walls": walls,
        "periodic_m": (None, (0.0, 0.05), None),
        "pending": pending,
    }
    sims = [
        dc.Simulation(**kw, numerics=dc.Numerics(steps_per_collision=20, sort_every_steps=k))
        for k in (0, 40)
    ]
    fext = rng.normal(0.0, 1e-3, (n, 3))
    for sim in sims:
        sim.run(120)
        sim.set_external_force(fext)
        sim.insert([17], [[0.025, 0.025, 0.06]])
        sim.run(130)
    plain, reordered = sims
    assert reordered._slot is not None  # the internal order really differs from the user's
    assert plain._slot is None and plain.contacts().pairs > 50
    assert list(plain.pending_indices()) == [3] == list(reordered.pending_indices())
    assert np.array_equal(plain.mobile_mask(), reordered.mobile_mask())
    for name, tol in (("x", 1e-9), ("v", 1e-6), ("w", 1e-3), ("whist", 1e-10)):
        np.testing.assert_allclose(reordered.array(name), plain.array(name), rtol=0, atol=tol)
    assert np.any(plain.array("whist"))
