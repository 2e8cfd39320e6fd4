"""Benchmark: integrated restitution of two-sphere impacts against the asked e (clipped/unclipped).

For each restitution, normal-force mode and steps per collision, two equal spheres collide
head-on with the contact onset at several phases within a time step; prints the rebound over e
(minimum, maximum, mean over the phases) as JSON lines.

Usage: ``python benchmarks/bench_dem_restitution.py [--phases N]``
"""

from __future__ import annotations

import argparse
import json

import numpy as np

import dem_core as dc

RHO = 2500.0
R = 0.003
V0 = 0.5


def rebound(law: dc.ContactParameters, steps: int, phase: float) -> float:
    """Restitution of one head-on impact with onset ``phase`` (0-1) into a step."""
    num = dc.Numerics(steps_per_collision=steps)
    dt = dc.time_step([law], num)
    sim = dc.Simulation(
        radius_m=[R, R],
        density_kg_m3=RHO,
        contact_pp=law,
        contact_pw=law,
        positions_m=[[0.0, 0.0, 0.0], [2 * R + 2 * V0 * dt * (1.0 + phase), 0.0, 0.0]],
        velocities_m_s=[[V0, 0.0, 0.0], [-V0, 0.0, 0.0]],
        gravity_m_s2=(0.0, 0.0, 0.0),
        numerics=num,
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
    return float((v[1, 0] - v[0, 0]) / (2 * V0))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--phases", type=int, default=5)
    args = ap.parse_args()
    phases = (np.arange(args.phases) + 0.5) / args.phases
    for e in (0.1, 0.2, 0.3, 0.5):
        for clip in (False, True):
            law = dc.ContactParameters(
                friction=0.5, collision_time_s=1e-3, restitution=e, clip_normal_force=clip
            )
            for steps in (20, 50):
                r = np.array([rebound(law, steps, p) for p in phases]) / e
                row = {"e": e, "clipped": clip, "steps_per_collision": steps,
                       "dt_over_tc": dc.time_step([law], dc.Numerics(steps_per_collision=steps))
                       / law.collision_time_s,
                       "min": float(r.min()), "max": float(r.max()), "mean": float(r.mean())}  # fmt: skip
                print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
