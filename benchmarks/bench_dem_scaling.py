"""Cost per particle-step and memory per particle of dem_core from 5 000 to 80 000 particles.

The same dense bed at every size: a 5 000-particle bed of 6 mm spheres with the slab_silo
contact law (SPEC section 4, dt = 1e-5 s, skin 0.3 d), periodic in x and y on a floor plane,
settled once (cached under benchmarks/_work/), then tiled 2 x 2 (20 000) and 4 x 4 (80 000)
periodic copies: identical local structure, so the cost per particle-step should be the same
but for memory and cache effects. Each size runs in its own process (fresh start, histories
grown in a warm-up), sizes interleaved, best of ``--repeat``; by default each run does the same
number of particle-steps (steps = 1e8 / N), so that every size is exposed to the host's load
for about as long. Memory: bytes per particle of
the state arrays (positions ... neighbour list, contact histories, per-thread force buffers)
and the growth of the process's peak RSS between sizes.

    .venv/bin/python benchmarks/bench_dem_scaling.py --sizes 5000 20000 80000 --repeat 3
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
import numpy as np  # noqa: E402

import dem_core as dc  # noqa: E402
from rom.validation import slab_silo  # noqa: E402

WORK = HERE / "_work"
BASE_N = 5000
SIDE = 22 * slab_silo.D  # periodic cell of the base bed [m]


def _numerics(threads: int) -> dc.Numerics:
    return dc.Numerics(steps_per_collision=20, skin_fraction=slab_silo.SKIN_FRACTION,
                       threads=threads, time_step_s=slab_silo.DT)  # fmt: skip


def _bed(x: np.ndarray, side: float, threads: int) -> dc.Simulation:
    pp, pw = slab_silo.contact_laws()
    return dc.Simulation(
        radius_m=np.full(len(x), slab_silo.RADIUS), density_kg_m3=slab_silo.RHO, positions_m=x,
        contact_pp=pp, contact_pw=pw, walls=[dc.Plane(point_m=(0, 0, 0), normal=(0, 0, 1))],
        numerics=_numerics(threads), periodic_m=[(0.0, side), (0.0, side), None],
    )  # fmt: skip


def base_bed() -> np.ndarray:
    """Centres of the settled 5 000-particle base bed (computed once, cached as .npy)."""
    path = WORK / "scaling_bed_5000.npy"
    if path.exists():
        return np.load(path)
    WORK.mkdir(parents=True, exist_ok=True)
    d = slab_silo.D
    rng = np.random.default_rng(20250722)
    g = (np.arange(20) + 0.5) * 1.1 * d
    layers = math.ceil(BASE_N / 400)
    zs = 0.55 * d + np.arange(layers) * 1.1 * d
    x = np.array(np.meshgrid(g, g, zs, indexing="ij")).reshape(3, -1).T
    x = x[np.argsort(x[:, 2], kind="stable")][:BASE_N]
    x += rng.uniform(-0.025 * d, 0.025 * d, x.shape)
    sim = _bed(x, SIDE, 1)
    sim._s["v"][:] = rng.uniform(-0.5, 0.5, (BASE_N, 3))  # as the spec: a random packing
    t0 = time.perf_counter()
    sim.run(20000)
    sim.set_viscous_damping(slab_silo.TAU_V)
    sim.run(10000)
    et, er = sim.kinetic_energy()
    print(
        f"# base bed settled in {time.perf_counter() - t0:.0f} s, KE/N {(et + er) / BASE_N:.2e} J"
    )
    np.save(path, sim.array("x"))
    return sim.array("x").copy()


def tiled(n: int) -> tuple[np.ndarray, float]:
    """The base bed tiled k x k periodic copies (n = 5000 k^2): centres and period [m]."""
    k = math.isqrt(n // BASE_N)
    if k * k * BASE_N != n:
        raise SystemExit(f"--sizes must be 5000 k^2 (5000, 20000, 45000, 80000, ...), got {n}")
    base = base_bed()
    shifts = np.array([(i * SIDE, j * SIDE, 0.0) for i in range(k) for j in range(k)])
    return (base[None] + shifts[:, None]).reshape(-1, 3), k * SIDE


def child(n: int, steps: int, warmup: int, threads: int) -> dict:
    """One timed run in this process (``--child``)."""
    x, side = tiled(n)
    sim = _bed(x, side, threads)
    sim.run(warmup)  # compile or load from cache; contact histories grow
    t0 = time.perf_counter()
    sim.run(steps)
    wall = time.perf_counter() - t0
    state = sum(a.nbytes for a in sim._s.values()) + sim._buf.nbytes
    nbr = sim._s["nbr"].nbytes + sim._s["hist"].nbytes
    return {
        "n": n, "steps": steps, "threads": threads, "wall_s": wall,
        "ns_per_particle_step": wall / (n * steps) * 1e9,
        "particle_steps_per_s": n * steps / wall,
        "state_bytes_per_particle": state / n, "list_bytes_per_particle": nbr / n,
        "max_rss_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
        "rebuilds": sim.n_rebuilds, "contacts_per_particle": sim.contacts().pair_contacts_per_particle,
    }  # fmt: skip


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[5000, 20000, 80000])
    ap.add_argument(
        "--steps",
        type=int,
        default=None,
        help="timed steps per run (default: --particle-steps / N)",
    )
    ap.add_argument(
        "--particle-steps",
        type=float,
        default=1e8,
        help="timed particle-steps per run: every size sees the host's load as long",
    )
    ap.add_argument("--warmup", type=int, default=500)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child is not None:
        print(json.dumps(child(a.child, a.steps, a.warmup, a.threads)))
        return 0
    base_bed()
    runs: dict[int, list[dict]] = {n: [] for n in a.sizes}
    for r in range(a.repeat):
        for n in a.sizes:
            steps = a.steps if a.steps else max(int(a.particle_steps / n), 200)
            cmd = [sys.executable, __file__, "--child", str(n), "--steps", str(steps),
                   "--warmup", str(a.warmup), "--threads", str(a.threads)]  # fmt: skip
            load0 = os.getloadavg()[0]
            out = subprocess.run(cmd, capture_output=True, text=True, check=True)
            res = json.loads(out.stdout.strip().splitlines()[-1])
            res["loadavg_1min"] = load0
            runs[n].append(res)
            print(f"run {r} N {n}: {res['ns_per_particle_step']:.1f} ns/particle-step, "
                  f"state {res['state_bytes_per_particle']:.0f} B/particle, "
                  f"RSS {res['max_rss_kb'] / 1024:.0f} MiB, load {load0:.1f}", flush=True)  # fmt: skip
    best = {n: min(v, key=lambda q: q["ns_per_particle_step"]) for n, v in runs.items()}
    lo = min(b["ns_per_particle_step"] for b in best.values())
    hi = max(b["ns_per_particle_step"] for b in best.values())
    ns = sorted(best)
    rss_slope = [
        (best[b]["max_rss_kb"] - best[a_]["max_rss_kb"]) * 1024 / (b - a_)
        for a_, b in zip(ns[:-1], ns[1:], strict=True)
    ]
    print(
        "best ns/particle-step: "
        + ", ".join(f"N {n}: {best[n]['ns_per_particle_step']:.1f}" for n in ns)
    )
    print(f"max/min cost per particle-step: {hi / lo:.3f} (target <= 1.3)")
    print("state bytes/particle: " + ", ".join(f"{best[n]['state_bytes_per_particle']:.0f}" for n in ns)
          + "; peak-RSS growth per added particle: " + ", ".join(f"{s:.0f} B" for s in rss_slope))  # fmt: skip
    if a.json:
        a.json.write_text(json.dumps({
            "machine": platform.node(), "cpu_count": os.cpu_count(), "threads": a.threads,
            "runs": runs, "cost_ratio_max_min": hi / lo, "rss_growth_bytes_per_particle": rss_slope,
        }, indent=1))  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
