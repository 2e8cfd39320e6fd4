"""DEM shaft demonstrator benchmark: the default reduced case and what each reduction changes.

Stage ``default``: the demonstrator (DR pellets, 2.3 m fill) on the default reduction (coarse 2,
4 d periodic slab, refill at the top) at the default reduced opening (slide gates open, 200 mm):
particles, wall time per simulated second, steps/s, steady-state time, discharge, continuity.
Stage ``reductions``: the same case with one reduction changed at a time (frictional plates
instead of periodic front/back; a 6 d slab; coarse 1.6 or 2.5), shorter runs; discharge and the level-1
profile difference against the default.

    .venv/bin/python benchmarks/bench_dem_shaft.py --stage default --sim-time 5 --json out.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
import numpy as np  # noqa: E402

from rom.defaults import demonstrator_case  # noqa: E402
from rom.dem_shaft import ShaftReduction, default_reduced_case, run_shaft  # noqa: E402

VARIANTS = {
    "default": ShaftReduction(),
    "plates": ShaftReduction(front_back="plates"),
    "depth_6d": ShaftReduction(depth_d=6.0),
    "coarse_1.6": ShaftReduction(coarse=1.6),
    "coarse_2.5": ShaftReduction(coarse=2.5),
}


def one(name: str, sim_time_s: float, threads: int) -> dict:
    """Run one variant; its figures as a dictionary."""
    case = default_reduced_case(demonstrator_case())
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    r = run_shaft(case, VARIANTS[name], sim_time_s=sim_time_s, threads=threads)
    out = {
        "variant": name, "reduction": VARIANTS[name].__dict__, "wall_s": time.perf_counter() - t0,
        "load_before": load0, "load_after": os.getloadavg(), "n_particles": r.n_particles,
        "wall_s_per_simulated_s": r.wall_s_per_simulated_s, "steps_per_s": r.steps_per_s,
        "cpu_s_per_simulated_s": r.cpu_s_per_simulated_s,
        "particle_steps_per_s": r.steps_per_s * r.n_particles, "dt_s": r.provenance["inputs"]["dt_s"],
        "settle_time_s": r.settle_time_s, "steady": r.steady, "jammed": r.jammed,
        "steady_time_s": r.steady_time_s, "mass_flow_kg_s": r.mass_flow_kg_s,
        "discharge_kg_s": r.discharge_kg_s, "discharge_m3_s": r.discharge_m3_s,
        "bulk_density_kg_m3": r.bulk_density_kg_m3, "continuity_error": r.continuity_error,
        "level_flux_kg_s": r.level_flux_kg_s.tolist(), "bed_height_m": r.bed_height_m,
        "beverloo_size_factor": r.beverloo_size_factor,
        "window_mass_flow_kg_s": r.window_mass_flow_kg_s.tolist(),
        "window_level1_m_s": r.window_level1_m_s.tolist(),
        "x_m": r.x_m.tolist(),
        "profiles_m_s": np.where(np.isfinite(r.profiles_m_s), r.profiles_m_s, -1.0).tolist(),
    }  # fmt: skip
    return out


def main() -> None:
    """Command line: see the module docstring."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stage", choices=["default", "reductions"], default="default")
    ap.add_argument("--variants", nargs="*", default=None, help="variants of stage reductions")
    ap.add_argument("--sim-time", type=float, default=5.0, help="simulated s after opening")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", type=Path, required=True)
    a = ap.parse_args()
    names = ["default"] if a.stage == "default" else (a.variants or ["plates", "depth_6d"])
    res = {"host": platform.node(), "cores": os.cpu_count(),
           "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "runs": []}  # fmt: skip
    for n in names:
        res["runs"].append(one(n, a.sim_time, a.threads))
        a.json.write_text(json.dumps(res, indent=1), encoding="utf-8")
        r = res["runs"][-1]
        print(f"{n}: N={r['n_particles']} {r['wall_s_per_simulated_s']:.1f} wall s/sim-s "
              f"{r['cpu_s_per_simulated_s']:.1f} cpu s/sim-s "
              f"{r['particle_steps_per_s'] / 1e6:.2f} M p-steps/s Q={r['discharge_kg_s']:.3f} "
              f"kg/s steady={r['steady']} t_ss={r['steady_time_s']} cont={r['continuity_error']:.3f}",
              flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
