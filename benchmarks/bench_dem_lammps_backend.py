"""dem_core against its LAMMPS backend (rom.dem_lammps) on the tube rig at a small fill.

Both codes get the same bed (``rom.dem_bridge.tube_simulation``, same seed), law, time step and
skin, the same protocol (0.3 s collapse, settle to the kinetic-energy criterion, open the gate,
fit the mass flow after a transient) and report the same ``TubeDischarge``. dem_core runs with
its own rolling model (``constant``, the project default) and with ``epsd``, the law LAMMPS
gets (``rolling sds``); LAMMPS runs once per seed (both models export to the same deck).

    PYTHONPATH=benchmarks/_work/lammps-venv/lib/python3.11/site-packages \\
        .venv/bin/python benchmarks/bench_dem_lammps_backend.py --fill 0.12 --seeds 0 1 2

CPU seconds are the process's (LAMMPS runs in a thread of it). Prints one line per run and a summary (mean, standard deviation over seeds, LAMMPS / dem_core
ratios); writes benchmarks/_work/lammps_backend.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
from dem_core.observables import run_discharge  # noqa: E402
from rom import dem_lammps as dl  # noqa: E402
from rom.defaults import tube_case  # noqa: E402
from rom.dem_bridge import SETTLED_KE_FRACTION, tube_discharge, tube_simulation  # noqa: E402

WORK = HERE / "_work"


def dem_core_epsd(case, fill: float, transient: float, measure: float, seed: int) -> dict:
    """dem_bridge.tube_discharge's protocol on the bed with every law's rolling model 'epsd'."""
    setup = tube_simulation(case, fill_height_m=fill, seed=seed)
    sim = dl.with_rolling_model(setup.simulation, "epsd")
    ke = SETTLED_KE_FRACTION * float(np.mean(sim.array("mass"))) * 9.81 * case.material.d50_m
    check = max(1, round(0.05 / sim.dt))
    sim.run(round(0.3 / sim.dt))
    sim.run_until_settled(ke, check, round(3.0 / sim.dt))
    t_open = sim.time_s
    sim.set_wall_window(setup.gate_index, 0.0, t_open)
    bed = float(np.percentile(sim.array("x")[:, 2], 99.0))
    steps = max(1, round((transient + measure) / 40 / sim.dt))
    flow = run_discharge(sim, 40, steps, outlet_z_m=0.0)
    return {"rate": flow.rate_kg_s(t_open + transient), "bed": bed, "settle": t_open,
            "n": sim.n_particles + sim.n_removed}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--material", default="wood_12")
    ap.add_argument("--orifice", type=float, default=0.106, help="orifice diameter [m]")
    ap.add_argument("--fill", type=float, default=0.12, help="lattice fill height [m]")
    ap.add_argument("--transient", type=float, default=0.3, help="[s] after opening")
    ap.add_argument("--measure", type=float, default=0.6, help="[s] fitted")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--ranks", type=int, default=1)
    args = ap.parse_args()
    case = tube_case(args.material, args.orifice)
    dl.import_lammps()  # fail early with the install command
    # compile the engine outside the timings
    tube_simulation(case, fill_height_m=0.03, seed=0).simulation.run(2)
    dl.with_rolling_model(tube_simulation(case, fill_height_m=0.03).simulation, "epsd").run(2)
    rows = []
    for seed in args.seeds:
        for code in ("dem_core", "dem_core_epsd", "lammps"):
            load0 = os.getloadavg()[0]
            t0, c0 = time.perf_counter(), time.process_time()
            if code == "dem_core":
                r = tube_discharge(case, fill_height_m=args.fill, transient_s=args.transient,
                                   measure_s=args.measure, seed=seed)  # fmt: skip
                res = {"rate": r.mass_flow_kg_s, "bed": r.bed_height_m, "settle": r.settle_time_s,
                       "n": r.n_particles}  # fmt: skip
            elif code == "dem_core_epsd":
                res = dem_core_epsd(case, args.fill, args.transient, args.measure, seed)
            else:
                r = dl.tube_discharge_lammps(
                    case, WORK / f"lammps_tube_s{seed}", fill_height_m=args.fill,
                    transient_s=args.transient, measure_s=args.measure, seed=seed,
                    ranks=args.ranks,
                )  # fmt: skip
                res = {"rate": r.mass_flow_kg_s, "bed": r.bed_height_m, "settle": r.settle_time_s,
                       "n": r.n_particles}  # fmt: skip
            res.update(code=code, seed=seed, wall_s=time.perf_counter() - t0,
                       cpu_s=time.process_time() - c0,
                       load=(load0, os.getloadavg()[0]))  # fmt: skip
            rows.append(res)
            print(f"{code:14s} seed {seed}: N {res['n']}, bed {res['bed'] * 1e3:.1f} mm, "
                  f"open at {res['settle']:.3f} s, rate {res['rate']:.4f} kg/s, "
                  f"wall {res['wall_s']:.1f} s, cpu {res['cpu_s']:.1f} s, load {load0:.1f}", flush=True)  # fmt: skip
    summary = {}
    for code in ("dem_core", "dem_core_epsd", "lammps"):
        sel = [r for r in rows if r["code"] == code]
        summary[code] = {k: (float(np.mean([r[k] for r in sel])),
                             float(np.std([r[k] for r in sel], ddof=1)) if len(sel) > 1 else 0.0)
                         for k in ("rate", "bed", "settle", "wall_s", "cpu_s")}  # fmt: skip
    for code, s in summary.items():
        print(f"{code:14s} rate {s['rate'][0]:.4f} +- {s['rate'][1]:.4f} kg/s, bed "
              f"{s['bed'][0] * 1e3:.1f} +- {s['bed'][1] * 1e3:.1f} mm, open {s['settle'][0]:.3f}"
              f" s, wall {s['wall_s'][0]:.1f} s, cpu {s['cpu_s'][0]:.1f} s")  # fmt: skip
    for ref in ("dem_core", "dem_core_epsd"):
        print(f"lammps / {ref}: rate {summary['lammps']['rate'][0] / summary[ref]['rate'][0]:.4f}, "
              f"bed {summary['lammps']['bed'][0] / summary[ref]['bed'][0]:.4f}, "
              f"wall {summary['lammps']['wall_s'][0] / summary[ref]['wall_s'][0]:.3f}, "
              f"cpu {summary['lammps']['cpu_s'][0] / summary[ref]['cpu_s'][0]:.3f}")  # fmt: skip
    out = {"args": vars(args), "rows": rows, "summary": summary, "host": platform.node(),
           "cpus": os.cpu_count()}  # fmt: skip
    WORK.mkdir(exist_ok=True)
    (WORK / "lammps_backend.json").write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
