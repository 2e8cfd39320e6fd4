"""slab_silo DEM benchmark (../shared/bench/slab_silo/SPEC.md v2) with dem_core.

Builds the case with the engine, settles it once (phase A, cached as an HDF5 checkpoint under
benchmarks/_work/), then times phase B (5000 discharge steps) from that state, best of
``--repeat``, and prints particle-steps/s, contacts per particle at the start of B and the
discharged mass at its end.

    .venv/bin/python benchmarks/bench_dem_slab_silo.py --n 20000 --threads 1 2 --repeat 3
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
# run as a script, sys.path[0] is benchmarks/: make the repository's packages importable
sys.path.insert(0, str(HERE.parent))
import dem_core as dc  # noqa: E402

SPEC_DIR = HERE.parent.parent / "shared" / "bench" / "slab_silo"
WORK = HERE / "_work"

# SPEC section 2 and 4
D = 0.006
RADIUS = D / 2
RHO = 2500.0
T_C = 2.0e-4
E = 0.5
MU = 0.5
DT = 1.0e-5  # = t_c / 20, SPEC section 5
SKIN_FRACTION = 0.3
WIDTH, DEPTH = 0.30, 0.03
T_SWITCH = 0.3
TAU_V = 0.01


def _make_init():
    spec = importlib.util.spec_from_file_location("make_init", SPEC_DIR / "make_init.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def contact_laws():
    """Particle-particle and particle-wall laws of SPEC section 4.

    The spec uses one k_n for both; with m* = m for a wall the same k_n and gamma_n follow from
    the wall collision time sqrt(2) t_c.
    """
    pp = dc.ContactParameters(friction=MU, collision_time_s=T_C, restitution=E)
    pw = dc.ContactParameters(friction=MU, collision_time_s=math.sqrt(2.0) * T_C, restitution=E)
    return pp, pw


def walls(dt: float):
    """Side, front/back walls; floor plane until the switch; the two slot plates after it."""
    # the switch happens between step 30000 and 30001: put it half a step after 0.3 s
    t_open = T_SWITCH + 0.5 * dt
    return [
        dc.Plane(point_m=(0.0, 0.0, 0.0), normal=(1.0, 0.0, 0.0), name="x0"),
        dc.Plane(point_m=(WIDTH, 0.0, 0.0), normal=(-1.0, 0.0, 0.0), name="x1"),
        dc.Plane(point_m=(0.0, 0.0, 0.0), normal=(0.0, 1.0, 0.0), name="y0"),
        dc.Plane(point_m=(0.0, DEPTH, 0.0), normal=(0.0, -1.0, 0.0), name="y1"),
        dc.slide_gate(dc.Plane(point_m=(0.0, 0.0, 0.0), normal=(0.0, 0.0, 1.0), name="floor"),
                      t_open),
        dc.Box(lo_m=(-0.01, -0.01, -0.006), hi_m=(0.12, 0.04, 0.0), active_from_s=t_open,
               name="plate_L"),
        dc.Box(lo_m=(0.18, -0.01, -0.006), hi_m=(0.31, 0.04, 0.0), active_from_s=t_open,
               name="plate_R"),
    ]  # fmt: skip


def build(n: int, threads: int) -> dc.Simulation:
    """The initial state of SPEC section 3 as a simulation."""
    mi = _make_init()
    pp, pw = contact_laws()
    return dc.Simulation(
        radius_m=np.full(n, RADIUS),
        density_kg_m3=RHO,
        positions_m=np.array(mi.positions(n)),
        velocities_m_s=np.array(mi.velocities(n)),
        contact_pp=pp,
        contact_pw=pw,
        walls=walls(DT),
        numerics=dc.Numerics(
            steps_per_collision=20, skin_fraction=SKIN_FRACTION, threads=threads, time_step_s=DT
        ),
        removal_box_m=((-np.inf, -np.inf, -0.05), (np.inf, np.inf, np.inf)),
    )


def settled(n: int, threads: int) -> Path:
    """Path of the settled (end of phase A) checkpoint, computed on first use."""
    WORK.mkdir(parents=True, exist_ok=True)
    path = WORK / f"slab_silo_N{n}_settled.h5"
    if path.exists():
        return path
    sim = build(n, threads)
    n_a1 = 50000 if n >= 80000 else 20000
    t0 = time.perf_counter()
    sim.run(n_a1)
    sim.set_viscous_damping(TAU_V)
    sim.run(10000)
    sim.set_viscous_damping(None)
    wall = time.perf_counter() - t0
    et, er = sim.kinetic_energy()
    sim.save(path, provenance={"case": "slab_silo v2", "phase": "A", "wall_s": wall})
    print(f"# phase A: {wall:.1f} s wall, KE transl {et:.3g} J, rot {er:.3g} J", flush=True)
    return path


def discharged(sim: dc.Simulation) -> int:
    """Removed particles plus live ones at or below the floor level z = 0."""
    alive = sim.array("alive").astype(bool)
    return sim.n_removed + int(np.count_nonzero(sim.array("x")[alive, 2] <= 0.0))


def phase_b(path: Path, threads: int, steps: int) -> dict:
    """One timed phase B from the settled state."""
    sim = dc.Simulation.load(path, threads=threads)
    c = sim.contacts()
    # compile (or load from cache) and start the thread pool outside the timed region
    dc.Simulation.load(path, threads=threads).run(2)
    n0 = sim.n_particles
    rebuilds0 = sim.n_rebuilds
    t0 = time.perf_counter()
    sim.run(steps)
    wall = time.perf_counter() - t0
    n_dis = discharged(sim)
    m = RHO * math.pi * D**3 / 6.0
    return {
        "n_particles": n0,
        "steps": steps,
        "threads": threads,
        "wall_s": wall,
        "particle_steps_per_s": n0 * steps / wall,
        "mean_contacts": c.pair_contacts_per_particle,
        "wall_contacts_per_particle": c.wall_contacts_per_particle,
        "discharged_particles": n_dis,
        "discharged_kg": n_dis * m,
        "rebuilds": sim.n_rebuilds - rebuilds0,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    path = settled(a.n, max(a.threads))
    runs = []
    for r in range(a.repeat):  # interleave thread counts so host drift hits all alike
        for t in a.threads:
            res = phase_b(path, t, a.steps)
            runs.append(res)
            print(
                f"run {r} threads {t}: {res['particle_steps_per_s'] / 1e6:.3f} M particle-steps/s"
                f" ({res['wall_s']:.2f} s), Z_pp {res['mean_contacts']:.4f},"
                f" discharged {res['discharged_particles']} ({res['discharged_kg']:.5f} kg),"
                f" rebuilds {res['rebuilds']}",
                flush=True,
            )
    best = {t: max((x for x in runs if x["threads"] == t), key=lambda x: x["particle_steps_per_s"])
            for t in a.threads}  # fmt: skip
    for t, b in best.items():
        print(f"best threads {t}: particle_steps_per_s={b['particle_steps_per_s']:.6g}")
    if a.json:
        meta = {"machine": platform.machine(), "cpus": os.cpu_count(), "python": sys.version,
                "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}  # fmt: skip
        a.json.write_text(json.dumps({"meta": meta, "runs": runs, "best": best}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
