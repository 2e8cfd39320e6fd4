"""The DEM demonstrator with cold air through the side inlets against the same run without gas.

Default reduced case (``rom.engines.dem_shaft.default_reduced_case``: slide gates fully open, coarse 2,
4 d periodic slab), same seed, with and without the gas flow; prints and writes to
``benchmarks/results/dem-shaft-gas.md``: the gas pressure at the evaluation levels and between
sections, Ergun on the material's porosity for comparison, the discharge and the level profiles
with their difference, and the cost of the coupling.

    .venv/bin/python benchmarks/bench_dem_shaft_gas.py [--gas-m3-h 1200] [--sim-time 3]
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as dt
import os
import platform
from pathlib import Path

import numpy as np

from rom.case.defaults import demonstrator_case
from rom.engines.dem_shaft import ShaftReduction, default_reduced_case, run_shaft
from rom.physics.correlations import ergun_pressure_gradient
from rom.provenance import git_commit

OUT = Path(__file__).resolve().parent / "results" / "dem-shaft-gas.md"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--gas-m3-h", type=float, default=1200.0)
    ap.add_argument("--sim-time", type=float, default=3.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    base = default_reduced_case(demonstrator_case())
    wet = base.with_(
        operating=dataclasses.replace(base.operating, gas_flow_m3_s=args.gas_m3_h / 3600.0)
    )
    red = ShaftReduction()
    runs = {}
    for name, case in (("no gas", base), ("gas", wet)):
        runs[name] = run_shaft(case, red, sim_time_s=args.sim_time, seed=args.seed)
        r = runs[name]
        print(
            f"{name}: {r.discharge_kg_s:.2f} kg/s, CPU {r.cpu_s_per_simulated_s:.1f} s per "
            f"simulated s, gas updates {r.gas_updates}",
            flush=True,
        )
    dry, gas = runs["no gas"], runs["gas"]
    geo, mat, op = wet.geometry, wet.material, wet.operating
    u0 = op.gas_flow_m3_s / (geo.width_m * geo.depth_m)
    ergun = float(
        ergun_pressure_gradient(
            u0,
            mat.effective_diameter_m,
            mat.bulk_porosity,
            op.gas_density_kg_m3,
            op.gas_viscosity_Pa_s,
        )
    )
    names = [n for n, _ in gas.levels]
    z = np.array([z for _, z in gas.levels])
    p = gas.level_pressure_Pa
    lines = [
        "# DEM demonstrator with cold air through the side inlets",
        "",
        f"{dt.datetime.now(dt.UTC).isoformat(timespec='seconds')}, {platform.node()}, "
        f"{os.cpu_count()} cores, git {git_commit()[:12]}, load {os.getloadavg()[0]:.1f}; "
        f"`.venv/bin/python benchmarks/bench_dem_shaft_gas.py --gas-m3-h {args.gas_m3_h:g} "
        f"--sim-time {args.sim_time:g} --seed {args.seed}`",
        "",
        f"Default reduced case ({red}), {dry.n_particles} particles, air "
        f"{args.gas_m3_h:g} m3/h at the 0.3 m case depth (superficial {u0:.3f} m/s in the "
        f"upper shaft), Ergun on the material (porosity {mat.bulk_porosity}, d_eff "
        f"{mat.effective_diameter_m * 1e3:.1f} mm): {ergun:.0f} Pa/m.",
        "",
        "| level | z [m] | gas pressure [Pa] | v mean no gas [mm/s] | v mean gas [mm/s] | rel. L2 of the profile change |",
        "|---|---|---|---|---|---|",
    ]
    for i, n in enumerate(names):
        a, b = dry.profiles_m_s[i], gas.profiles_m_s[i]
        ok = np.isfinite(a) & np.isfinite(b)
        rel = float(np.linalg.norm(b[ok] - a[ok]) / np.linalg.norm(a[ok]))
        lines.append(
            f"| {n} | {z[i]:.3f} | {p[i]:.0f} | {1e3 * np.mean(a[ok]):.1f} | "
            f"{1e3 * np.mean(b[ok]):.1f} | {rel:.3f} |"
        )
    if len(z) > 1:
        grad = (p[1] - p[0]) / (z[0] - z[1])
        lines += [
            "",
            f"Pressure drop between level 1 and level 2 (above the inlets): "
            f"{p[1] - p[0]:.0f} Pa, {grad:.0f} Pa/m = {grad / ergun:.2f} x Ergun.",
        ]
    lines += [
        "",
        f"Discharge at the case depth: {dry.discharge_kg_s:.2f} kg/s without gas, "
        f"{gas.discharge_kg_s:.2f} kg/s with gas ({gas.discharge_kg_s / dry.discharge_kg_s - 1:+.1%}); "
        f"steady: {dry.steady} / {gas.steady}. CPU per simulated second: "
        f"{dry.cpu_s_per_simulated_s:.1f} s without, {gas.cpu_s_per_simulated_s:.1f} s with the "
        f"coupling ({gas.gas_updates} updates).",
    ]
    OUT.parent.mkdir(exist_ok=True)
    OUT.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
