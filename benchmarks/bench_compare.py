"""FEM against DEM on the default reduced demonstrator, and the FEM calibrated to the DEM.

The same steps as ``shaftrom compare --calibrate --holdout-opening-mm ...``, with the DEM runs
cached as JSON under ``benchmarks/_work/compare/`` (a DEM run costs minutes; the calibration
can then be re-run alone). Writes ``benchmarks/results/compare.md`` and ``compare.json``.

    .venv/bin/python benchmarks/bench_compare.py [--openings-mm 200 180] [--sim-time 5]
        [--coarse 2] [--max-solves 30] [--parameters papanastasiou,wall_slip]

The first opening is the calibration opening, the second the held-out one.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as dt
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from rom.case.defaults import demonstrator_case
from rom.engines.dem_shaft import ShaftReduction, default_reduced_case
from rom.provenance import git_commit
from rom.validation.compare import (
    ProfileSet,
    calibrate_fem,
    compare,
    default_wall_band_m,
    dem_profiles,
    fem_profiles,
    profile_rel_l2,
    with_discharge,
    write_comparison,
)

ROOT = Path(__file__).resolve().parent
WORK = ROOT / "_work" / "compare"


def _save(p: ProfileSet, path: Path) -> None:
    d = dataclasses.asdict(p)
    d["level_z_m"] = p.level_z_m.tolist()
    d["x_m"] = p.x_m.tolist()
    d["profiles_m_s"] = np.where(np.isfinite(p.profiles_m_s), p.profiles_m_s, np.nan).tolist()
    path.write_text(json.dumps(d, default=str))


def _load(path: Path) -> ProfileSet:
    d = json.loads(path.read_text())
    return ProfileSet(
        solver=d["solver"],
        level_names=tuple(d["level_names"]),
        level_z_m=np.array(d["level_z_m"]),
        x_m=np.array(d["x_m"]),
        profiles_m_s=np.array(d["profiles_m_s"], dtype=float),
        discharge_m3_s=d["discharge_m3_s"],
        rtd_mean_s=d["rtd_mean_s"],
        rtd_cv=d["rtd_cv"],
        half_width_m=d["half_width_m"],
        provenance=d["provenance"],
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--openings-mm", type=float, nargs=2, default=(200.0, 180.0))
    ap.add_argument("--sim-time", type=float, default=5.0)
    ap.add_argument("--coarse", type=float, default=2.0)
    ap.add_argument("--depth-d", type=float, default=4.0)
    ap.add_argument("--max-solves", type=int, default=30)
    ap.add_argument("--parameters", default="papanastasiou,wall_slip")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    WORK.mkdir(parents=True, exist_ok=True)
    base = default_reduced_case(demonstrator_case())
    red = ShaftReduction(depth_d=args.depth_d, coarse=args.coarse)
    cases, dems = [], []
    for mm in args.openings_mm:
        case = base.with_(operating=dataclasses.replace(base.operating, slide_opening_m=1e-3 * mm))
        tag = f"dem_{mm:.0f}mm_c{args.coarse:g}_d{args.depth_d:g}_t{args.sim_time:g}_s{args.seed}"
        path = WORK / f"{tag}.json"
        if path.exists():
            dem = _load(path)
        else:
            t0 = time.perf_counter()
            dem = dem_profiles(
                case, red, sim_time_s=args.sim_time, seed=args.seed, progress=lambda d, t: None
            )
            _save(dem, path)
            print(f"DEM {mm:.0f} mm: {time.perf_counter() - t0:.0f} s wall", flush=True)
        cases.append(case)
        dems.append(dem)
    band = default_wall_band_m(base)
    fem_own = fem_profiles(cases[0])
    fem = fem_profiles(with_discharge(cases[0], dems[0].discharge_m3_s))
    cmp = compare(dems[0], fem, wall_band_m=band, discharge_model_m3_s=fem_own.discharge_m3_s)
    write_comparison(WORK / "out", cmp)
    params = tuple(args.parameters.split(","))
    cal = calibrate_fem(
        cases[0],
        dems[0],
        parameters=params,
        max_solves=args.max_solves,
        progress=lambda n, e: print(f"  solve {n}: {e:.4f}", flush=True),
    )
    before = fem_profiles(with_discharge(cases[1], dems[1].discharge_m3_s))
    after = fem_profiles(with_discharge(cal.calibrated_case(cases[1]), dems[1].discharge_m3_s))
    hold_before, hold_after = profile_rel_l2(before, dems[1]), profile_rel_l2(after, dems[1])
    cmp_after = compare(dems[1], after, wall_band_m=band)
    cmp_before = compare(dems[1], before, wall_band_m=band)
    write_comparison(WORK / "holdout_after", cmp_after)
    result = {
        "date_utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "host": platform.node(),
        "cores": os.cpu_count(),
        "git_commit": git_commit(),
        "load_avg": os.getloadavg(),
        "args": vars(args),
        "reduction": dataclasses.asdict(red),
        "dem": [
            {
                "opening_m": c.operating.slide_opening_m,
                "discharge_m3_s": d.discharge_m3_s,
                "rtd_mean_s": d.rtd_mean_s,
                "rtd_cv": d.rtd_cv,
                "n_particles": d.provenance.get("n_particles"),
                "wall_s": d.provenance.get("wall_s"),
                "steady": d.provenance.get("steady"),
                "steady_time_s": d.provenance.get("steady_time_s"),
            }
            for c, d in zip(cases, dems, strict=True)
        ],
        "fem_own_discharge_m3_s": fem_own.discharge_m3_s,
        "compare": cmp.summary() | {"provenance": None},
        "calibration": cal.summary(),
        "holdout": {
            "opening_m": cases[1].operating.slide_opening_m,
            "error_before": hold_before,
            "error_after": hold_after,
            "bands_before": cmp_before.table(),
            "bands_after": cmp_after.table(),
        },
    }
    out = ROOT / "results"
    out.mkdir(exist_ok=True)
    (out / "compare.json").write_text(json.dumps(result, indent=2, default=float) + "\n")
    lines = [
        "# FEM against DEM, and the FEM calibrated to the DEM",
        "",
        f"{result['date_utc']}, {platform.node()}, {os.cpu_count()} cores, git "
        f"{result['git_commit'][:12]}, load average {os.getloadavg()[0]:.1f}; command: "
        "`.venv/bin/python benchmarks/bench_compare.py "
        + " ".join(
            f"--{k.replace('_', '-')} {v if not isinstance(v, (list, tuple)) else ' '.join(map(str, v))}"
            for k, v in vars(args).items()
        )
        + "`",
        "",
        f"Reduction: {red}. Wall band {band * 1e3:.0f} mm.",
        "",
        "| opening | DEM discharge [dm3/s] | particles | DEM wall [s] | steady from [s] |",
        "|---|---|---|---|---|",
    ]
    for d in result["dem"]:
        lines.append(
            f"| {d['opening_m'] * 1e3:.0f} mm | {d['discharge_m3_s'] * 1e3:.3f} | "
            f"{d['n_particles']} | {d['wall_s']:.0f} | {d['steady_time_s']} |"
        )
    lines += [
        "",
        f"FEM discharge of the case (operating point / Beverloo): "
        f"{fem_own.discharge_m3_s * 1e3:.3f} dm3/s. FEM at the DEM discharge against the "
        f"DEM, opening {args.openings_mm[0]:.0f} mm: profile rel. L2 {cmp.rel_l2:.3f}.",
        "",
        "| level | band | rms [mm/s] | max [mm/s] | rel rms |",
        "|---|---|---|---|---|",
    ]
    for b in cmp.bands:
        lines.append(
            f"| {b.level} | {b.band} | {1e3 * b.rms_m_s:.2f} | "
            f"{1e3 * b.max_abs_m_s:.2f} | {b.rel_rms:.3f} |"
        )
    lines += [
        "",
        f"Calibration of {', '.join(params)} at {args.openings_mm[0]:.0f} mm "
        f"({cal.n_solves} FEM solves, {cal.wall_s:.0f} s): rel. L2 "
        f"{cal.error_before:.4f} -> {cal.error_after:.4f}; parameters {cal.parameters}; "
        f"not identifiable: {list(cal.not_identifiable) or 'none'}.",
        "",
        f"Held-out opening {args.openings_mm[1]:.0f} mm (not used by the fit): rel. L2 "
        f"{hold_before:.4f} (case rheology) -> {hold_after:.4f} (calibrated).",
        "",
    ]
    (out / "compare.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
