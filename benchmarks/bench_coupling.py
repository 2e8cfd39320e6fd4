"""Gas-solid coupling benchmark: tube-rig pressure drop, discharge with air, cost.

1. Coupled pressure drop per metre of a settled DEM packing in the 300 mm tube for every
   material with rows in datasets/measured/tube_pressure_drop.csv, against the measurement and
   closed-form Ergun on the packing's own mean porosity (1 ring; wood_12 also with 6 rings, the
   near-wall channelling resolved).
2. Tube discharge of wood_12 with and without counter-flowing air (tube_discharge.csv D12.1-4).
3. Cost of the coupling: DEM steps per second with and without coupling (interval 50 steps)
   on the same settled bed, and the wall time of one coupling update.

Writes JSON to benchmarks/_work/coupling.json and prints a Markdown summary.

    .venv/bin/python benchmarks/bench_coupling.py            # everything (about 10-15 min)
    .venv/bin/python benchmarks/bench_coupling.py --quick    # 106 mm discharge pair only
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

from rom.case.defaults import tube_case  # noqa: E402
from rom.engines.coupling import (  # noqa: E402
    CouplingSettings,
    GasCoupling,
    GasInflow,
    GasState,
    settle_bed,
    tube_discharge_coupled,
    tube_grid,
    tube_pressure_drop,
)
from rom.engines.dem_tube import tube_simulation  # noqa: E402
from rom.measured import builtin_material, load_measured  # noqa: E402
from rom.provenance import REPO_ROOT, git_commit  # noqa: E402

WORK = HERE / "_work"
#: wood_15 has no measured particle density or DEM parameters: the wood_12 ones (assumed)
WOOD15 = {"density_kg_m3": 750.0, "contact_from": "wood_12"}


def pressure_drops(threads: int, materials: list[str] | None, drags: list[str]) -> list[dict]:
    data = load_measured(REPO_ROOT / "datasets" / "measured")
    mats = materials or sorted({p.material for p in data.pressure_drop})
    out = []
    for mat, drag in [(m, g) for g in drags for m in mats]:
        extra = {}
        if mat == "wood_15":
            extra = {"density_kg_m3": WOOD15["density_kg_m3"],
                     "contact_from": builtin_material(WOOD15["contact_from"])}  # fmt: skip
        for n_radial in (1, 6) if mat == "wood_12" and drag == "ergun" else (1,):
            t0 = time.perf_counter()
            res = tube_pressure_drop(tube_case(mat), n_radial=n_radial, threads=threads,
                                     measured=data, settings=CouplingSettings(drag=drag),
                                     **extra)  # fmt: skip
            row = res.as_dict()
            row.update(wall_s=time.perf_counter() - t0, n_radial=n_radial, drag=drag)
            out.append(row)
            for p in res.points:
                print(f"# {mat} {drag} rings {n_radial} {p.case_id}: coupled {p.dp_per_m_Pa_m:.0f} Pa/m, "
                      f"Ergun {p.ergun_Pa_m:.0f}, measured {p.measured_Pa_m:.0f}, eps "
                      f"{p.mean_porosity:.3f}", flush=True)  # fmt: skip
    return out


def discharges(threads: int, orifices_mm: list[float] | None) -> list[dict]:
    data = load_measured(REPO_ROOT / "datasets" / "measured")
    rows = [p for p in data.discharge if p.material == "wood_12"]
    if orifices_mm:
        rows = [p for p in rows if any(abs(p.orifice_diameter_m - o * 1e-3) < 1e-6
                                       for o in orifices_mm)]  # fmt: skip
    out = []
    for p in rows:
        t0 = time.perf_counter()
        res = tube_discharge_coupled(tube_case("wood_12", p.orifice_diameter_m),
                                     p.gas_flow_m3_s, threads=threads)  # fmt: skip
        row = dict(res.__dict__)
        row.update(case_id=p.case_id, orifice_m=p.orifice_diameter_m,
                   measured_kg_s=p.mass_flow_kg_s, wall_s=time.perf_counter() - t0)  # fmt: skip
        out.append(row)
        print(f"# {p.case_id} orifice {p.orifice_diameter_m * 1e3:.0f} mm air "
              f"{p.gas_flow_m3_s * 3600:.0f} m3/h: DEM {res.mass_flow_kg_s:.3f} kg/s, measured "
              f"{p.mass_flow_kg_s:.2f}", flush=True)  # fmt: skip
    return out


def cost(threads: int, steps: int = 2000) -> dict:
    """Plain vs coupled DEM steps on one settled wood_12 bed (0.3 m lattice)."""
    case = tube_case("wood_12")
    sim = tube_simulation(case, fill_height_m=0.3, threads=threads).simulation
    settle_bed(sim, case.material.d50_m)
    WORK.mkdir(parents=True, exist_ok=True)
    path = WORK / "coupling_cost_bed.h5"
    sim.save(path)
    from dem_core import Simulation

    gas = GasState(case.operating.gas_density_kg_m3, case.operating.gas_viscosity_Pa_s)
    top = float(sim.array("x")[:, 2].max()) + 0.024
    res: dict = {"n_particles": sim.n_particles, "steps": steps}
    for n_radial in (1, 6):
        plain = Simulation.load(path, threads=threads)
        plain.run(2)
        t0 = time.perf_counter()
        plain.run(steps)
        t_plain = time.perf_counter() - t0
        cpl = Simulation.load(path, threads=threads)
        grid = tube_grid(0.15, 0.0, top, 0.012, n_radial)
        c = GasCoupling(grid, gas, [GasInflow(200.0 / 3600.0)], CouplingSettings())
        c.update(cpl)
        t0 = time.perf_counter()
        c.run(cpl, steps)
        t_cpl = time.perf_counter() - t0
        t0 = time.perf_counter()
        for _ in range(5):
            c.state(cpl)
        t_upd = (time.perf_counter() - t0) / 5
        res[f"rings_{n_radial}"] = {
            "plain_s": t_plain, "coupled_s": t_cpl, "ratio": t_cpl / t_plain,
            "update_s": t_upd, "updates": steps // c.settings.interval_steps,
        }  # fmt: skip
        print(f"# cost rings {n_radial}: plain {t_plain:.2f} s, coupled {t_cpl:.2f} s "
              f"({t_cpl / t_plain:.2f}x), one update {t_upd * 1e3:.1f} ms", flush=True)  # fmt: skip
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--quick", action="store_true", help="only the 106 mm discharge pair")
    ap.add_argument("--orifices-mm", nargs="*", type=float, default=None,
                    help="discharge rows of these orifices only")  # fmt: skip
    ap.add_argument("--skip", nargs="*", default=(), choices=("dp", "discharge", "cost"))
    ap.add_argument("--materials", nargs="*", default=None, help="default: all with rows")
    ap.add_argument("--drags", nargs="*", default=["ergun"], choices=("ergun", "di_felice"))
    ap.add_argument("--out", default="coupling.json", help="JSON file name under _work/")
    args = ap.parse_args()
    t0 = time.perf_counter()
    out: dict = {
        "host": platform.node(), "cores": os.cpu_count(), "commit": git_commit(),
        "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "load_before": os.getloadavg(), "threads": args.threads,
    }  # fmt: skip
    if "cost" not in args.skip:
        out["cost"] = cost(args.threads)
    if "dp" not in args.skip:
        out["pressure_drop"] = pressure_drops(args.threads, args.materials, args.drags)
    if "discharge" not in args.skip:
        out["discharge"] = discharges(args.threads, [106.0] if args.quick else args.orifices_mm)
    out["load_after"] = os.getloadavg()
    out["wall_s"] = time.perf_counter() - t0
    WORK.mkdir(parents=True, exist_ok=True)
    (WORK / args.out).write_text(json.dumps(out, indent=2, default=float) + "\n")
    print(f"# total {out['wall_s']:.0f} s, load {out['load_before']} -> {out['load_after']}")
    for row in out.get("pressure_drop", []):
        for p in row["points"]:
            print(f"| {row['material']} | {row['drag']} | {row['n_radial']} | {p['case_id']} | "
                  f"{p['gas_flow_m3_s'] * 3600:.0f} | {p['mean_porosity']:.3f} | "
                  f"{p['dp_per_m_Pa_m']:.0f} | {p['ergun_Pa_m']:.0f} | {p['measured_Pa_m']:.0f} | "
                  f"{p['ratio_to_ergun']:.3f} | {p['ratio_to_measured']:.3f} |")  # fmt: skip
    for row in out.get("discharge", []):
        print(f"| {row['case_id']} | {row['orifice_m'] * 1e3:.0f} | "
              f"{row['gas_flow_m3_s'] * 3600:.0f} | {row['mass_flow_kg_s']:.3f} | "
              f"{row['measured_kg_s']:.2f} | {row['dp_per_m_Pa_m']:.0f} |")  # fmt: skip


if __name__ == "__main__":
    main()
