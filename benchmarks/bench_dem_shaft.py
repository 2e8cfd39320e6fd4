"""DEM shaft demonstrator benchmark: the default reduced case and what each reduction changes.

Stage ``default``: the demonstrator (DR pellets, 2.3 m fill) on the default reduction (coarse 2,
4 d periodic slab, refill at the top) at the default reduced opening (slide gates open, 200 mm):
particles, wall time per simulated second, steps/s, steady-state time, discharge, continuity.
Stage ``reductions``: the same case with one reduction changed at a time (frictional plates
instead of periodic front/back; a 6 d slab; coarse 1.6 or 2.5), shorter runs; discharge and the level-1
profile difference against the default.
Stage ``rtd``: the default case run long (``--sim-time 40``) for the residence times of the
surface tracers, with particle snapshots every 0.5 s (``--snapshots``: the record of a run
stopped early). Stage ``rtd-fem``: that run's residence-time distribution against the FEM's at
the DEM's discharge (``--rtd-json``). Stage ``seeds``: the seed-to-seed spread of discharge and
profiles at ``--openings-mm`` for ``--seeds``, with DEM runs cached under ``_work/compare`` in
``bench_compare.py``'s format, and the FEM-vs-DEM relative L2 against every seed.

    .venv/bin/python benchmarks/bench_dem_shaft.py --stage default --sim-time 5 --json out.json
    .venv/bin/python benchmarks/bench_dem_shaft.py --stage rtd --sim-time 40 --json rtd.json \
        --snapshots rtd.h5
    .venv/bin/python benchmarks/bench_dem_shaft.py --stage rtd-fem --rtd-json rtd.json \
        --snapshots rtd.h5 --json rtd_fem.json
    .venv/bin/python benchmarks/bench_dem_shaft.py --stage seeds --openings-mm 200 180 \
        --seeds 0 1 2 --sim-time 5 --json seeds.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))
import numpy as np  # noqa: E402

from rom.case.defaults import demonstrator_case  # noqa: E402
from rom.engines.dem_shaft import ShaftReduction, default_reduced_case, run_shaft  # noqa: E402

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


def rtd(sim_time_s: float, threads: int, json_path: Path, snapshots: Path | None) -> dict:
    """The default reduced case run long enough for the surface tracers' residence times.

    Writes a progress line (simulated s, wall s, CPU s, estimated wall s to go) every 0.5 s
    simulated, particle snapshots every 0.5 s to ``snapshots`` (the partial record of a run
    that is stopped early), and the run's figures with every tracer's exit time to ``json_path``.
    """
    case = default_reduced_case(demonstrator_case())
    load0 = os.getloadavg()
    t0, c0 = time.perf_counter(), time.process_time()
    last = [-1.0]

    def progress(done_s: float, total_s: float) -> None:
        if done_s - last[0] < 0.5 - 1e-9 and done_s < total_s:
            return
        last[0] = done_s
        wall = time.perf_counter() - t0
        togo = wall / done_s * (total_s - done_s) if done_s > 0 else float("nan")
        print(f"{time.strftime('%H:%M:%S')} sim {done_s:6.2f}/{total_s:.1f} s wall {wall:7.0f} s "
              f"cpu {time.process_time() - c0:7.0f} s load {os.getloadavg()[0]:.1f} "
              f"to go ~{togo:.0f} s", flush=True)  # fmt: skip

    if snapshots is not None and snapshots.exists():
        snapshots.unlink()
    r = run_shaft(case, VARIANTS["default"], sim_time_s=sim_time_s, threads=threads,
                  snapshot_path=snapshots, snapshot_every_s=0.5, progress=progress)  # fmt: skip
    times = np.asarray(r.rtd_times_s)
    out = {
        "host": platform.node(), "cores": os.cpu_count(),
        "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
        "load_before": load0, "load_after": os.getloadavg(),
        "summary": r.summary(), "rtd_times_s": times.tolist(),
        "n_tracers": r.provenance["inputs"]["n_tracers"],
        "rtd_arrived_fraction": r.rtd_arrived_fraction,
    }  # fmt: skip
    json_path.write_text(json.dumps(out, indent=1, default=str), encoding="utf-8")
    print(f"rtd: N={r.n_particles} tracers={out['n_tracers']} arrived={r.rtd_arrived_fraction:.3f} "
          f"mean={r.rtd_mean_s:.2f} s cv={r.rtd_cv:.3f} Q={r.discharge_m3_s:.4f} m3/s "
          f"steady={r.steady} cont={r.continuity_error:.3f}", flush=True)  # fmt: skip
    return out


def _wquantile(t: np.ndarray, w: np.ndarray, q: float) -> float:
    """Weighted quantile ``q`` of ``t`` (weights ``w``), linear in the cumulative weight."""
    o = np.argsort(t)
    c = np.cumsum(w[o]) - 0.5 * w[o]
    return float(np.interp(q * w.sum(), c, t[o]))


def _rtd_stats(t: np.ndarray, w: np.ndarray | None = None) -> dict:
    """Mean, CV and the 10/50/90 % quantiles of residence times ``t`` (weights ``w``)."""
    t = np.asarray(t, dtype=float)
    w = np.ones_like(t) if w is None else np.asarray(w, dtype=float)
    ok = np.isfinite(t) & np.isfinite(w)
    t, w = t[ok], w[ok]
    if len(t) == 0 or w.sum() <= 0.0:
        return {"n": 0, "mean_s": None, "cv": None, "p10_s": None, "p50_s": None, "p90_s": None}
    m = float(np.sum(w * t) / np.sum(w))
    sd = float(np.sqrt(np.sum(w * (t - m) ** 2) / np.sum(w)))
    return {"n": int(len(t)), "mean_s": m, "cv": sd / m,
            **{f"p{int(100 * q)}_s": _wquantile(t, w, q) for q in (0.1, 0.5, 0.9)}}  # fmt: skip


#: Times [s] at which the arrived fractions of the DEM and FEM distributions are compared.
CDF_TIMES_S = (10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0)


def _cdf(t: np.ndarray, w: np.ndarray | None = None) -> dict:
    """Fraction of all tracers/paths (weights ``w``; ``t`` inf or NaN: not arrived) arrived by
    each of :data:`CDF_TIMES_S`."""
    t = np.asarray(t, dtype=float)
    w = np.ones_like(t) if w is None else np.asarray(w, dtype=float)
    t = np.where(np.isfinite(t), t, np.inf)
    return {f"{tc:g}": float(np.sum(w[t <= tc]) / np.sum(w)) for tc in CDF_TIMES_S}


def snapshot_rtd(path: Path, d_m: float, half_width_m: float, z_exit_m: float, z_from_m: float,
                 t_open_s: float, bed_height_m: float) -> dict:  # fmt: skip
    """Surface-tracer residence times read back from a run's particle snapshots.

    The record of a run stopped early, and the weights that :func:`rom.engines.dem_shaft.run_shaft`
    does not return. Tracers are chosen as the run does (top ``TRACER_LAYER_D`` diameters of
    columns two diameters wide), but on the first snapshot (0.5 s after opening, not at the
    opening), among the bed's particles (below the settled surface ``bed_height_m`` + 2 d and
    descending slower than 1 m/s: re-inserted particles still falling onto the bed are left
    out), and timed from that snapshot.
    A tracer has left at the first snapshot where it is removed, below ``z_exit_m``,
    or re-inserted at the top (its height jumped up by more than 1 m); its exit time is the
    middle of that snapshot interval. It passes ``z_from_m`` at the time linearly interpolated
    between the snapshots around the crossing. Flux weights: the mean descent speed of the
    tracers of its column between the first snapshot and 2.5 s later.
    """
    import h5py

    from rom.engines.dem_shaft import TRACER_LAYER_D

    with h5py.File(path, "r") as f:
        names = sorted(k for k in f if k.startswith("step_"))
        ts = np.array([f[k].attrs["time_s"] for k in names]) - t_open_s
        x0 = f[names[0]]["x"][...]
        v0 = f[names[0]]["v"][...]
        # the bed: below the settled surface + 2 d and slow (re-inserted particles fall above)
        bed = (x0[:, 2] < bed_height_m + 2.0 * d_m) & (np.abs(v0[:, 2]) < 1.0)
        cols = np.floor((x0[:, 0] + half_width_m) / (2.0 * d_m)).astype(int)
        top = np.full(cols.max() + 1, -np.inf)
        np.maximum.at(top, cols[bed], x0[bed, 2])
        tracer = np.flatnonzero(bed & (x0[:, 2] > top[cols] - TRACER_LAYER_D * d_m))
        n = len(tracer)
        exit_t, cross_t = np.full(n, np.nan), np.full(n, np.nan)
        z_prev = x0[tracer, 2]
        if np.any(z_prev < z_from_m):
            cross_t[z_prev < z_from_m] = ts[0]
        z_late = None
        gone = np.zeros(n, dtype=bool)
        for k, t in zip(names[1:], ts[1:], strict=True):
            g = f[k]
            z = g["x"][tracer, 2]
            out = (g["alive"][tracer] == 0) | (z < z_exit_m) | (z - z_prev > 1.0)
            new = out & ~gone
            exit_t[new] = t - 0.5 * (ts[1] - ts[0])
            cr = ~gone & ~out & np.isnan(cross_t) & (z < z_from_m)
            frac = (z_prev[cr] - z_from_m) / np.maximum(z_prev[cr] - z[cr], 1e-12)
            cross_t[cr] = (t - (ts[1] - ts[0])) + frac * (ts[1] - ts[0])
            gone |= out
            if z_late is None and t >= ts[0] + 2.5 - 1e-6:
                z_late = np.where(gone, np.nan, z)
                t_late = t
            z_prev = np.where(gone, z_prev, z)
    speed = (x0[tracer, 2] - z_late) / (t_late - ts[0]) if z_late is not None else np.ones(n)
    c = cols[tracer]
    col_speed = np.array([np.nanmean(speed[c == ci]) for ci in c])
    arrived = np.isfinite(exit_t)
    below = arrived & np.isfinite(cross_t)
    out = {"n_tracers": n, "snapshots": len(names), "last_snapshot_s": float(ts[-1]),
           "arrived_fraction": float(arrived.mean()),
           "tagged_at_s": float(ts[0]),
           "from_tagging": _rtd_stats(exit_t[arrived] - ts[0]),
           "from_tagging_flux_weighted": _rtd_stats(exit_t[arrived] - ts[0], col_speed[arrived]),
           "z_from_m": z_from_m,
           "below_z_from": _rtd_stats(exit_t[below] - cross_t[below]),
           "below_z_from_flux_weighted": _rtd_stats(exit_t[below] - cross_t[below],
                                                    col_speed[below]),
           "cdf_from_tagging": _cdf(exit_t - ts[0]),
           "cdf_below_z_from": _cdf(np.where(below, exit_t - cross_t, np.inf)),
           "cdf_below_z_from_flux_weighted": _cdf(np.where(below, exit_t - cross_t, np.inf),
                                                  np.nan_to_num(col_speed)),
           "surface_speed_m_s": {"mean": float(np.nanmean(speed)), "min": float(np.nanmin(speed)),
                                 "max": float(np.nanmax(speed))}}  # fmt: skip
    return out


def _fem_rtd(case, q_m3_s: float) -> dict:  # type: ignore[no-untyped-def]
    """The FEM's residence times at discharge ``q_m3_s``: as ``compare`` reports them (101
    paths) and on 401 paths, flux- and area-weighted, with the arrived fractions by time."""
    from fem_core.post import residence_times
    from rom.engines.fem_bridge import fem_inputs
    from rom.engines.fem_run import run_fem
    from rom.validation.compare import with_discharge

    fem_case = with_discharge(case, q_m3_s)
    t0 = time.perf_counter()
    fem = run_fem(fem_case)
    inputs = fem_inputs(fem_case)
    hw = inputs.half_width_m
    tw, ww = np.asarray(fem.rtd_times_s), np.asarray(fem.rtd_weights)
    ok = np.isfinite(tw)
    fine = residence_times(fem.solid, inputs.fill_height_m, -hw, hw, n_paths=401)
    okf = np.isfinite(fine.times_s)
    return {
        "wall_s": time.perf_counter() - t0, "discharge_m3_s": float(fem.discharge_m3_s),
        "discharge_source": fem.discharge_source, "fill_height_m": inputs.fill_height_m,
        "half_width_m": hw,
        "flux_weighted_101": {"arrived_fraction": float(fem.rtd_arrived_fraction),
                              **_rtd_stats(tw[ok], ww[ok])},
        "flux_weighted_401": {"arrived_fraction": float(fine.arrived_fraction),
                              **_rtd_stats(fine.times_s[okf], fine.weights[okf])},
        "area_weighted_401": {"arrived_fraction": float(okf.mean()),
                              **_rtd_stats(fine.times_s[okf])},
        "cdf_flux_weighted_401": _cdf(fine.times_s, fine.weights),
        "cdf_area_weighted_401": _cdf(fine.times_s),
        "rheology": dataclasses.asdict(case.material.rheology),
    }  # fmt: skip


def _calibrated(case):  # type: ignore[no-untyped-def]
    """``case`` with the rheology of ``results/compare.json``'s calibration (None if none)."""
    from rom.validation.compare import CALIBRATION_PARAMETERS, with_rheology

    path = HERE / "results" / "compare.json"
    if not path.exists():
        return None, {}
    cal = json.loads(path.read_text())["calibration"]["parameters"]
    fields = {CALIBRATION_PARAMETERS[k][0]: v for k, v in cal.items()}
    return with_rheology(case, **fields), cal


def rtd_fem(json_path: Path, snapshots: Path | None) -> dict:
    """The long DEM run's residence times against the FEM's at the DEM's discharge (the case
    rheology and the one calibrated to the DEM profiles in ``results/compare.json``)."""
    dem = json.loads(json_path.read_text(encoding="utf-8"))
    s = dem["summary"]
    case = default_reduced_case(demonstrator_case())
    q_dem = float(s["discharge_m3_s"])
    t_dem = np.asarray(dem["rtd_times_s"])
    inp = s["provenance"]["inputs"]
    fem = _fem_rtd(case, q_dem)
    cal_case, cal = _calibrated(case)
    res = {
        "dem_json": str(json_path), "discharge_dem_m3_s": q_dem,
        "dem_bed_height_m": s["bed_height_m"],
        "dem": {"n_tracers": dem["n_tracers"], "arrived_fraction": dem["rtd_arrived_fraction"],
                "simulated_s": s["simulated_s"], **_rtd_stats(t_dem),
                "max_s": float(t_dem.max()) if len(t_dem) else None},
        "dem_holdup_s": s["bed_mass_kg"] / s["mass_flow_kg_s"],
        "cdf_dem": _cdf(np.concatenate([t_dem, np.full(dem["n_tracers"] - len(t_dem), np.inf)])),
        "fem": fem, "calibration": cal,
        "fem_calibrated": _fem_rtd(cal_case, q_dem) if cal_case is not None else None,
    }  # fmt: skip
    hw = fem["half_width_m"]
    fill = fem["fill_height_m"]
    if snapshots is not None and snapshots.exists():
        res["dem_snapshots"] = snapshot_rtd(
            snapshots,
            inp["diameter_m"],
            hw,
            -inp["diameter_m"],
            fill,
            s["settle_time_s"],
            s["bed_height_m"],
        )
    return res


COMPARE_WORK = HERE / "_work" / "compare"


def _dem_seed(mm: float, seed: int, sim_time_s: float, threads: int):  # type: ignore[no-untyped-def]
    """The DEM :class:`rom.validation.compare.ProfileSet` of one opening and seed, cached as
    ``bench_compare.py`` caches it (same file names, so ``bench_compare.py --seed`` reuses it)."""
    from bench_compare import _load, _save

    from rom.validation.compare import dem_profiles

    path = COMPARE_WORK / f"dem_{mm:.0f}mm_c2_d4_t{sim_time_s:g}_s{seed}.json"
    if path.exists():
        return _load(path), path, None
    base = default_reduced_case(demonstrator_case())
    case = base.with_(operating=dataclasses.replace(base.operating, slide_opening_m=1e-3 * mm))
    t0, c0 = time.perf_counter(), time.process_time()
    last = [-1.0]

    def progress(done_s: float, total_s: float) -> None:
        if done_s - last[0] >= 1.0 - 1e-9 or done_s >= total_s:
            last[0] = done_s
            print(f"  {time.strftime('%H:%M:%S')} {mm:.0f} mm seed {seed}: {done_s:.1f}/"
                  f"{total_s:.0f} s, wall {time.perf_counter() - t0:.0f} s", flush=True)  # fmt: skip

    dem = dem_profiles(case, VARIANTS["default"], sim_time_s=sim_time_s, seed=seed,
                       threads=threads, progress=progress)  # fmt: skip
    COMPARE_WORK.mkdir(parents=True, exist_ok=True)
    _save(dem, path)
    cost = {"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
            "load_after": os.getloadavg()}  # fmt: skip
    return dem, path, cost


def _pair_diffs(a, b) -> dict:  # type: ignore[no-untyped-def]
    """Per-level RMS profile difference [m/s] and relative L2 of two DEM profile sets."""
    from rom.validation.compare import profile_rel_l2

    pa, pb = np.asarray(a.profiles_m_s), np.asarray(b.profiles_m_s)
    rms = []
    for i in range(pa.shape[0]):
        ok = np.isfinite(pa[i]) & np.isfinite(pb[i])
        rms.append(float(np.sqrt(np.mean((pa[i, ok] - pb[i, ok]) ** 2))))
    return {"level_rms_m_s": rms, "rel_l2": profile_rel_l2(a, b)}


def seeds(openings_mm: list[float], seed_list: list[int], sim_time_s: float, threads: int) -> dict:
    """Seed-to-seed spread of the DEM discharge and profiles, and of the FEM-vs-DEM errors.

    Per opening: discharge of every seed, its mean, sample standard deviation and range; the
    per-level RMS and relative L2 profile differences of every seed pair. Against each seed:
    the FEM at that seed's discharge (case rheology and, where ``benchmarks/results/compare.json``
    holds a calibration, the calibrated rheology): the relative L2 that compare reports.
    """
    import itertools

    from rom.validation.compare import fem_profiles, profile_rel_l2, with_discharge

    base = default_reduced_case(demonstrator_case())
    cal_case, cal = _calibrated(base)
    out: dict = {"sim_time_s": sim_time_s, "seeds": seed_list, "calibration": cal, "openings": {}}
    for mm in openings_mm:
        runs = {}
        for sd in seed_list:
            dem, path, cost = _dem_seed(mm, sd, sim_time_s, threads)
            runs[sd] = (dem, path, cost)
        q = np.array([runs[sd][0].discharge_m3_s for sd in seed_list])
        case = base.with_(operating=dataclasses.replace(base.operating, slide_opening_m=1e-3 * mm))
        fem_err, fem_cal_err = {}, {}
        for sd in seed_list:
            dem = runs[sd][0]
            fem = fem_profiles(with_discharge(case, dem.discharge_m3_s))
            fem_err[sd] = profile_rel_l2(fem, dem)
            if cal_case is not None:
                cal_mm = cal_case.with_(operating=case.operating)
                fc = fem_profiles(with_discharge(cal_mm, dem.discharge_m3_s))
                fem_cal_err[sd] = profile_rel_l2(fc, dem)
        pairs = {f"{i}-{j}": _pair_diffs(runs[i][0], runs[j][0])
                 for i, j in itertools.combinations(seed_list, 2)}  # fmt: skip
        out["openings"][f"{mm:g}"] = {
            "discharge_m3_s": q.tolist(), "discharge_mean_m3_s": float(q.mean()),
            "discharge_std_m3_s": float(q.std(ddof=1)) if len(q) > 1 else None,
            "discharge_range_m3_s": float(q.max() - q.min()),
            "runs": {str(sd): {"file": str(runs[sd][1]), "cost": runs[sd][2],
                               "git_commit": runs[sd][0].provenance.get("git_commit"),
                               "steady_time_s": runs[sd][0].provenance.get("steady_time_s"),
                               "continuity_error": runs[sd][0].provenance.get("continuity_error")}
                     for sd in seed_list},
            "pairs": pairs, "fem_rel_l2": fem_err, "fem_calibrated_rel_l2": fem_cal_err,
        }  # fmt: skip
    return out


def main() -> None:
    """Command line: see the module docstring."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--stage", choices=["default", "reductions", "rtd", "rtd-fem", "seeds"], default="default"
    )
    ap.add_argument("--variants", nargs="*", default=None, help="variants of stage reductions")
    ap.add_argument("--sim-time", type=float, default=5.0, help="simulated s after opening")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", type=Path, required=True)
    ap.add_argument("--snapshots", type=Path, default=None, help="HDF5 snapshots (stage rtd)")
    ap.add_argument("--openings-mm", type=float, nargs="+", default=[200.0], help="seeds")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="stage seeds")
    ap.add_argument("--rtd-json", type=Path, default=None, help="stage rtd's JSON (rtd-fem)")
    a = ap.parse_args()
    if a.stage == "rtd":
        rtd(a.sim_time, a.threads, a.json, a.snapshots)
        return
    if a.stage == "seeds":
        res = seeds(a.openings_mm, a.seeds, a.sim_time, a.threads)
        res.update(host=platform.node(), cores=os.cpu_count(), load=os.getloadavg(),
                   utc=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))  # fmt: skip
        a.json.write_text(json.dumps(res, indent=1, default=str), encoding="utf-8")
        print(json.dumps(res, indent=1, default=str))
        return
    if a.stage == "rtd-fem":
        res = rtd_fem(a.rtd_json, a.snapshots)
        a.json.write_text(json.dumps(res, indent=1, default=str), encoding="utf-8")
        print(json.dumps(res, indent=1, default=str))
        return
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
