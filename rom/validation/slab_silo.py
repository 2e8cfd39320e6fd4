"""Benchmark case slab_silo (SPEC v2 of the shared DEM benchmark) built with dem_core.

Dense discharge of monodisperse 6 mm spheres through a floor slot of a quasi-2D slab silo:
lattice initial state (SPEC section 3), linear spring-dashpot with tangential history
(section 4), dt = t_c / 20 and skin 0.3 d (section 5), settle A1 + damped A2, then the timed
5000-step discharge B (section 6). A benchmark case, not a shaft model.
"""

from __future__ import annotations

import math
import random
import time
from dataclasses import dataclass

import numpy as np

from dem_core import Box, ContactParameters, Numerics, Plane, Simulation, slide_gate

D = 0.006  #: particle diameter [m]
RADIUS = D / 2
RHO = 2500.0  #: particle density [kg/m^3]
T_C = 2.0e-4  #: particle-particle collision time [s]
RESTITUTION = 0.5
FRICTION = 0.5
DT = 1.0e-5  #: SPEC time step, t_c / 20 [s]
SKIN_FRACTION = 0.3
WIDTH = 0.30  #: silo width, x [m]
DEPTH = 0.03  #: silo depth, y [m]
T_SWITCH = 0.3  #: end of phase A [s]
TAU_V = 0.01  #: viscous damping time of phase A2 [s]
Z_REMOVE = -0.05  #: particles below this height are removed [m]
SEED = 20250722
PARTICLE_MASS = RHO * math.pi * D**3 / 6.0


def positions(n: int, seed: int = SEED) -> np.ndarray:
    """Jittered staggered lattice of SPEC section 3, shape (n, 3) [m], in ID order."""
    c, gap, jit = 1.1, 0.05 * D, 0.025 * D
    sx = c * D
    ny = 4
    sy = (DEPTH - 2 * RADIUS - 2 * gap) / (ny - 1)
    sz = math.sqrt((c * D) ** 2 - (sx / 2) ** 2 - (sy / 2) ** 2)
    nx = int(math.floor((WIDTH - 2 * RADIUS - 2 * gap) / sx + 1e-9)) + 1
    out: list[tuple[float, float, float]] = []
    k = 0
    while len(out) < n:
        if k % 2 == 0:
            xs = [WIDTH / 2 + (i - (nx - 1) / 2) * sx for i in range(nx)]
            ys = [DEPTH / 2 + (j - (ny - 1) / 2) * sy for j in range(ny)]
        else:
            xs = [WIDTH / 2 + (i - (nx - 2) / 2) * sx for i in range(nx - 1)]
            ys = [DEPTH / 2 + (j - (ny - 2) / 2) * sy for j in range(ny - 1)]
        z = RADIUS + gap + k * sz
        out.extend((x, y, z) for x in xs for y in ys)
        k += 1
    rng = random.Random(seed)  # the spec's generator: Mersenne Twister, three calls per particle
    res = np.empty((n, 3))
    for i in range(n):
        res[i] = [out[i][a] + rng.uniform(-jit, jit) for a in range(3)]
    return res


def velocities(n: int, seed: int = SEED, v0: float = 0.5) -> np.ndarray:
    """Initial velocities, each component U(-v0, v0) [m/s], shape (n, 3)."""
    rng = random.Random(seed + 1)
    return np.array([[rng.uniform(-v0, v0) for _ in range(3)] for _ in range(n)])


def contact_laws() -> tuple[ContactParameters, ContactParameters]:
    """Particle-particle and particle-wall laws of SPEC section 4.

    The spec uses one k_n for both pair kinds; with m* = m for a wall the same k_n and
    gamma_n follow from the wall collision time sqrt(2) t_c.
    """
    pp = ContactParameters(friction=FRICTION, collision_time_s=T_C, restitution=RESTITUTION)
    pw = ContactParameters(
        friction=FRICTION, collision_time_s=math.sqrt(2.0) * T_C, restitution=RESTITUTION
    )
    return pp, pw


def walls(dt: float = DT) -> list:
    """Side and front/back planes; floor plane until the switch; the two slot plates after."""
    # the switch falls between steps 30000 and 30001: half a step after T_SWITCH
    t_open = T_SWITCH + 0.5 * dt
    floor = Plane(point_m=(0.0, 0.0, 0.0), normal=(0.0, 0.0, 1.0), name="floor")
    return [
        Plane(point_m=(0.0, 0.0, 0.0), normal=(1.0, 0.0, 0.0), name="x0"),
        Plane(point_m=(WIDTH, 0.0, 0.0), normal=(-1.0, 0.0, 0.0), name="x1"),
        Plane(point_m=(0.0, 0.0, 0.0), normal=(0.0, 1.0, 0.0), name="y0"),
        Plane(point_m=(0.0, DEPTH, 0.0), normal=(0.0, -1.0, 0.0), name="y1"),
        slide_gate(floor, t_open),
        Box(
            lo_m=(-0.01, -0.01, -0.006),
            hi_m=(0.12, 0.04, 0.0),
            active_from_s=t_open,
            name="plate_L",
        ),
        Box(
            lo_m=(0.18, -0.01, -0.006), hi_m=(0.31, 0.04, 0.0), active_from_s=t_open, name="plate_R"
        ),
    ]


def build(n: int, threads: int = 1, seed: int = SEED) -> Simulation:
    """The initial state of SPEC section 3 as a simulation."""
    pp, pw = contact_laws()
    return Simulation(
        radius_m=np.full(n, RADIUS),
        density_kg_m3=RHO,
        positions_m=positions(n, seed),
        velocities_m_s=velocities(n, seed),
        contact_pp=pp,
        contact_pw=pw,
        walls=walls(DT),
        numerics=Numerics(
            steps_per_collision=20, skin_fraction=SKIN_FRACTION, threads=threads, time_step_s=DT
        ),
        removal_box_m=((-np.inf, -np.inf, Z_REMOVE), (np.inf, np.inf, np.inf)),
    )


def settle(sim: Simulation, n: int) -> float:
    """Phase A: free settle (A1, 20000 steps; 50000 for N >= 80000), damped settle (A2).

    Returns the wall-clock time [s]."""
    t0 = time.perf_counter()
    sim.run(50000 if n >= 80000 else 20000)
    sim.set_viscous_damping(TAU_V)
    sim.run(10000)
    sim.set_viscous_damping(None)
    return time.perf_counter() - t0


def discharged(sim: Simulation) -> int:
    """SPEC section 7: removed particles plus live ones at or below z = 0."""
    alive = sim.array("alive").astype(bool)
    return sim.n_removed + int(np.count_nonzero(sim.array("x")[alive, 2] <= 0.0))


@dataclass(frozen=True)
class PhaseB:
    """Result of one timed discharge (SPEC section 7)."""

    n_particles: int
    steps: int
    threads: int
    wall_s: float
    mean_contacts: float
    wall_contacts_per_particle: float
    discharged_particles: int
    rebuilds: int

    @property
    def particle_steps_per_s(self) -> float:
        """N x steps / wall time (N_mean = N: nothing is removed in 5000 steps)."""
        return self.n_particles * self.steps / self.wall_s

    @property
    def discharged_kg(self) -> float:
        """Discharged mass [kg]."""
        return self.discharged_particles * PARTICLE_MASS

    def as_dict(self) -> dict:
        """Plain dictionary including the derived figures."""
        d = dict(self.__dict__)
        d["particle_steps_per_s"] = self.particle_steps_per_s
        d["discharged_kg"] = self.discharged_kg
        return d


def phase_b(sim: Simulation, steps: int = 5000) -> PhaseB:
    """Time ``steps`` discharge steps of a settled simulation (diagnostics outside the timing)."""
    c = sim.contacts()
    n0 = sim.n_particles
    r0 = sim.n_rebuilds
    t0 = time.perf_counter()
    sim.run(steps)
    wall = time.perf_counter() - t0
    return PhaseB(
        n_particles=n0,
        steps=steps,
        threads=sim.threads,
        wall_s=wall,
        mean_contacts=c.pair_contacts_per_particle,
        wall_contacts_per_particle=c.wall_contacts_per_particle,
        discharged_particles=discharged(sim),
        rebuilds=sim.n_rebuilds - r0,
    )
