"""dem_core against its LAMMPS backend (rom.engines.lammps): the tube rig and the shaft.

Stage ``tube`` (the rig at a small fill): both codes get the same bed
(``rom.engines.dem_tube.tube_simulation``, same seed), law, time step and skin, the same protocol
(0.3 s collapse, settle to the kinetic-energy criterion, open the gate, fit the mass flow after
a transient) and report the same ``TubeDischarge``. dem_core runs with ``constant`` rolling
(the project default before issue 17) and with ``epsd``, the law LAMMPS gets (``rolling sds``)
and now the default; LAMMPS runs once per seed (both models export to the same deck).

Stage ``shaft`` (the tiny test shaft of tests/rom/engines/test_dem_shaft.py: 0.5 m wide, both
cylinders and the Christmas tree, 0.3 m slot, coarse 3, 4 d periodic slab, refill at the top,
about 780 spheres): ``rom.engines.dem_shaft.run_shaft`` with ``backend="dem_core"`` (rolling
``constant`` and ``epsd``) and ``backend="lammps"``, the same ``DemShaftRun`` from the same
post-processing: profiles, discharge, residence times, steady state; mean and standard
deviation over seeds and the LAMMPS - dem_core(epsd) differences against that spread.

    PYTHONPATH=benchmarks/_work/lammps-venv/lib/python3.11/site-packages \\
        .venv/bin/python benchmarks/bench_dem_lammps_backend.py --fill 0.12 --seeds 0 1 2
    PYTHONPATH=... .venv/bin/python benchmarks/bench_dem_lammps_backend.py --stage shaft \\
        --seeds 0 1 2

CPU seconds are the process's (LAMMPS runs in a thread of it). Prints one line per run and a
summary; writes benchmarks/_work/lammps_backend.json (tube) or lammps_shaft_backend.json.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE.parent / "tests" / "rom"))
import rom.engines.lammps as dl  # noqa: E402
from dem_core.observables import run_discharge  # noqa: E402
from rom.case.defaults import tube_case  # noqa: E402
from rom.engines.dem_tube import settle_bed, tube_discharge, tube_simulation  # noqa: E402

WORK = HERE / "_work"


def dem_core_epsd(case, fill: float, transient: float, measure: float, seed: int) -> dict:
    """rom.engines.dem_tube.tube_discharge's protocol on the bed with every law's rolling model 'epsd'."""
    setup = tube_simulation(case, fill_height_m=fill, seed=seed)
    sim = dl.with_rolling_model(setup.simulation, "epsd")
    settle_bed(sim, case.material.d50_m)
    t_open = sim.time_s
    sim.set_wall_window(setup.gate_index, 0.0, t_open)
    bed = float(np.percentile(sim.array("x")[:, 2], 99.0))
    steps = max(1, round((transient + measure) / 40 / sim.dt))
    flow = run_discharge(sim, 40, steps, outlet_z_m=0.0)
    return {"rate": flow.rate_kg_s(t_open + transient), "bed": bed, "settle": t_open,
            "n": sim.n_particles + sim.n_removed}  # fmt: skip


def tube_stage(args) -> None:  # type: ignore[no-untyped-def]
    case = tube_case(args.material, args.orifice)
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


#: Scalars of the shaft comparison (DemShaftRun attributes).
SHAFT_SCALARS = ("mass_flow_kg_s", "discharge_m3_s", "rtd_mean_s", "rtd_cv",
                 "rtd_arrived_fraction", "steady_time_s", "continuity_error",
                 "bulk_density_kg_m3", "bed_height_m", "settle_time_s")  # fmt: skip
SHAFT_CODES = {"dem_core": ("dem_core", None), "dem_core_epsd": ("dem_core", "epsd"),
               "lammps": ("lammps", None)}  # fmt: skip


def _stats(vals: list[float]) -> tuple[float, float]:
    a = np.array([np.nan if v is None else v for v in vals], dtype=float)
    return float(np.mean(a)), float(np.std(a, ddof=1)) if len(a) > 1 else math.nan


def shaft_stage(args) -> None:  # type: ignore[no-untyped-def]
    from test_dem_shaft import TINY, tiny_case

    from rom.engines.dem_shaft import SteadyCriterion, run_shaft

    case = tiny_case(args.opening)
    if args.rolling_friction is not None:  # the same law in both codes without rolling models
        from dataclasses import replace

        mat = case.material
        law = {k: replace(getattr(mat, k), rolling_resistance=args.rolling_friction)
               for k in ("contact_pp", "contact_pw")}  # fmt: skip
        case = case.with_(material=replace(mat, **law))
    crit = SteadyCriterion(window_s=args.window, windows=args.windows, tolerance=args.tolerance)
    run_shaft(case, TINY, sim_time_s=0.02, sample_s=0.02)  # compile outside the timings
    run_shaft(case, TINY, sim_time_s=0.02, sample_s=0.02, rolling_model="epsd")
    rows, prof = [], {}
    for seed in args.seeds:
        for code in args.codes:
            backend, rolling = SHAFT_CODES[code]
            load0 = os.getloadavg()[0]
            t0, c0 = time.perf_counter(), time.process_time()
            lmp_dir = WORK / f"lammps_shaft_{Path(args.out).stem}_s{seed}"
            extra = {"lammps_dir": lmp_dir, "ranks": args.ranks} if (
                backend == "lammps") else {}  # fmt: skip
            r = run_shaft(case, TINY, sim_time_s=args.sim_time, steady=crit, seed=seed,
                          backend=backend, rolling_model=rolling, **extra)  # fmt: skip
            res = {k: getattr(r, k) for k in SHAFT_SCALARS}
            res = {k: (None if not math.isfinite(v) else v) for k, v in res.items()}
            res.update(code=code, seed=seed, n=r.n_particles, steady=r.steady, jammed=r.jammed,
                       settled=r.provenance["inputs"]["settled"],
                       windows=r.window_mass_flow_kg_s.tolist(),
                       level1=r.window_level1_m_s.tolist(), wall_s=time.perf_counter() - t0,
                       cpu_s=time.process_time() - c0,
                       wall_per_sim_s=r.wall_s_per_simulated_s,
                       load=(load0, os.getloadavg()[0]))  # fmt: skip
            prof[(code, seed)] = r.profiles_m_s
            rows.append(res)
            print(f"{code:14s} seed {seed}: N {r.n_particles}, open {r.settle_time_s:.3f} s, "
                  f"flow {r.mass_flow_kg_s:.2f} kg/s, RTD {r.rtd_mean_s:.3f} s cv {r.rtd_cv:.3f}"
                  f" ({r.rtd_arrived_fraction:.2f}), steady {r.steady_time_s:.2f} s, cont "
                  f"{r.continuity_error:.3f}, level means "
                  f"{np.round(np.nanmean(r.profiles_m_s, axis=1), 4).tolist()} m/s, "
                  f"wall {res['wall_s']:.1f} s, cpu {res['cpu_s']:.1f} s, load {load0:.1f}",
                  flush=True)  # fmt: skip
    x = r.x_m
    summary: dict = {}
    for code in args.codes:
        sel = [row for row in rows if row["code"] == code]
        p = np.array([prof[(code, row["seed"])] for row in sel])  # (seeds, levels, x)
        mean_p = np.nanmean(p, axis=0)
        # seed-to-seed spread of the profile: RMS over x of each seed's deviation from the mean
        spread = [
            float(np.sqrt(np.nanmean((p[:, li] - mean_p[li]) ** 2))) for li in range(p.shape[1])
        ]
        summary[code] = {k: _stats([row[k] for row in sel]) for k in
                         (*SHAFT_SCALARS, "wall_s", "cpu_s", "wall_per_sim_s")}  # fmt: skip
        summary[code]["jammed"] = int(sum(row["jammed"] for row in sel))
        summary[code]["seeds"] = len(sel)
        summary[code]["profile_mean_m_s"] = mean_p.tolist()
        summary[code]["profile_seed_rms_m_s"] = spread
    for code, s in summary.items():
        print(f"{code:14s} jammed {s['jammed']} of {s['seeds']}, " + ", ".join(f"{k} {s[k][0]:.4g} +- {s[k][1]:.2g}"
                                          for k in SHAFT_SCALARS[:6]))  # fmt: skip
    comp = {}
    if "lammps" in summary:
        for ref in [c for c in ("dem_core_epsd", "dem_core") if c in summary]:
            a, b = summary["lammps"], summary[ref]
            d = {k: (a[k][0] - b[k][0], b[k][1], a[k][1]) for k in SHAFT_SCALARS}
            rms = [float(np.sqrt(np.nanmean((np.array(a["profile_mean_m_s"][li])
                                             - np.array(b["profile_mean_m_s"][li])) ** 2)))
                   for li in range(len(a["profile_mean_m_s"]))]  # fmt: skip
            comp[ref] = {"scalars": d, "profile_rms_diff_m_s": rms}
            print(f"lammps - {ref}: " + ", ".join(
                f"{k} {v[0]:+.4g} (sd {v[1]:.2g} / {v[2]:.2g})" for k, v in d.items()))  # fmt: skip
            print(f"   profile RMS difference per level {np.round(rms, 4).tolist()} m/s; "
                  f"seed RMS {ref} {np.round(b['profile_seed_rms_m_s'], 4).tolist()}, lammps "
                  f"{np.round(a['profile_seed_rms_m_s'], 4).tolist()}")  # fmt: skip
    out = {"args": vars(args), "rows": rows, "summary": summary, "comparison": comp,
           "x_m": x.tolist(), "host": platform.node(), "cpus": os.cpu_count(),
           "profiles": {f"{c}_s{s}": v.tolist() for (c, s), v in prof.items()}}  # fmt: skip
    WORK.mkdir(exist_ok=True)
    (WORK / args.out).write_text(json.dumps(out, indent=1, default=str))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--stage", choices=["tube", "shaft"], default="tube")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--ranks", type=int, default=1)
    t = ap.add_argument_group("tube stage")
    t.add_argument("--material", default="wood_12")
    t.add_argument("--orifice", type=float, default=0.106, help="orifice diameter [m]")
    t.add_argument("--fill", type=float, default=0.12, help="lattice fill height [m]")
    t.add_argument("--transient", type=float, default=0.3, help="[s] after opening")
    t.add_argument("--measure", type=float, default=0.6, help="[s] fitted")
    s = ap.add_argument_group("shaft stage")
    s.add_argument("--opening", type=float, default=0.30, help="slot opening [m]")
    s.add_argument("--sim-time", type=float, default=3.0, help="[s] of discharge")
    s.add_argument("--window", type=float, default=0.5, help="steady-state window [s]")
    s.add_argument("--windows", type=int, default=3)
    s.add_argument("--tolerance", type=float, default=0.15)
    s.add_argument("--codes", nargs="+", default=list(SHAFT_CODES), choices=list(SHAFT_CODES))
    s.add_argument(
        "--rolling-friction",
        type=float,
        default=None,
        help="override the material's rolling-friction coefficient mu_r (pair and "
        "wall laws; 0: no rolling resistance, the law is then identical)",
    )
    s.add_argument("--out", default="lammps_shaft_backend.json", help="file in benchmarks/_work")
    args = ap.parse_args()
    dl.import_lammps()  # fail early with the install command
    (tube_stage if args.stage == "tube" else shaft_stage)(args)


if __name__ == "__main__":
    main()
