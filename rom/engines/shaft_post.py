"""Post-processing of a shaft discharge: samples of any engine to one :class:`DemShaftRun`.

Profiles on the FEM's folded grid, outlet and level mass flows, continuity, the steady state,
residence times of surface tracers and the run's provenance, the same for every engine
(:class:`rom.engines.types.ShaftEngine`).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import asdict

import numpy as np

import dem_core as dc
from dem_core.layout import CLIP
from dem_core.observables import DescentProfile
from fem_core.post import weighted_quantile
from rom.case import Case, ShaftGeometry
from rom.engines.dem_tube import DEFAULT_ROLLING_MODEL, DEFAULT_ROLLING_UNIT
from rom.engines.fem_run import profile_grid
from rom.engines.shaft_setup import ShaftSetup, internals_clearance
from rom.engines.types import DemShaftRun, DischargePlan, ShaftEngine, SteadyCriterion
from rom.physics.correlations import BEVERLOO_K
from rom.provenance import provenance

#: Gaussian coarse-graining width of the profiles, in unscaled median diameters (the physical
#: resolution is then the same for every coarse factor).
PROFILE_WIDTH_D50 = 2.5
#: Thickness of the tagged surface layer for the residence times, in scaled diameters.
TRACER_LAYER_D = 2.0
#: Smallest arrived fraction of the tracers for which a mean and CV are reported (else NaN).
RTD_MIN_ARRIVED = 0.9


def beverloo_size_factor(opening_m: float, d_m: float, coarse: float) -> float:
    """Slot Beverloo ratio ``((b - k c d) / (b - k d))^(3/2)`` of scaled to real particles."""
    lo = opening_m - BEVERLOO_K * coarse * d_m
    hi = opening_m - BEVERLOO_K * d_m
    if lo <= 0.0 or hi <= 0.0:
        return float("nan")
    return (lo / hi) ** 1.5


def _first_steady(rates: np.ndarray, l1: np.ndarray, crit: SteadyCriterion) -> int | None:
    """Index of the first window that starts a steady run of ``crit.windows`` windows."""
    k = crit.windows
    for i in range(len(rates) - k + 1):
        r, p = rates[i : i + k], l1[i : i + k]
        if not (np.all(np.isfinite(p)) and np.mean(r) > 0.0 and np.mean(p) > 0.0):
            continue
        if np.max(np.abs(r / np.mean(r) - 1.0)) <= crit.tolerance and (
            np.max(np.abs(p / np.mean(p) - 1.0)) <= crit.tolerance
        ):
            return i
    return None


def run_provenance(
    case: Case,
    setup: ShaftSetup,
    plan: DischargePlan,
    *,
    seed: int,
    threads: int,
    numerics: dc.Numerics | None,
    backend: str,
    rolling_model: str | None = None,
    **extra: object,
) -> dict:
    """The provenance of a shaft run (case, reduction, seed, step, sampling, law, walls, engine)."""
    width = PROFILE_WIDTH_D50 * case.material.d50_m
    return provenance(
        case=case.name,
        case_hash=case.hash,
        reduction=asdict(setup.reduction),
        seed=seed,
        dt_s=plan.dt_s,
        threads=threads,
        sim_time_s=plan.sim_time_s,
        steady_criterion=asdict(plan.steady),
        sample_s=plan.sample_s,
        numerics=asdict(numerics or dc.Numerics(steps_per_collision=20)),
        profile_width_m=width,
        walls=list(setup.wall_names),
        backend=backend,
        rolling_model=rolling_model or DEFAULT_ROLLING_MODEL,
        rolling_unit=DEFAULT_ROLLING_UNIT,
        normal_force_clipped=bool(setup.simulation.array("pp_law")[CLIP]),
        **extra,
    )


def discharge_result(
    case: Case,
    setup: ShaftSetup,
    engine: ShaftEngine,
    plan: DischargePlan,
    prov: dict,
    *,
    t_wall0: float | None = None,
) -> DemShaftRun:
    """Open the gate with ``engine`` and reduce its discharge samples to a :class:`DemShaftRun`.

    The one post-processing of every engine: tracers in the settled surface layer, bulk
    density, per-window outlet mass flow (exits below ``setup.z_exit_m`` and wraps of the
    periodic height), kernel-weighted level fluxes, coarse-grained profiles per window, steady
    state (:class:`SteadyCriterion`), continuity, residence times, escaped particles, cost.
    ``t_wall0`` is the ``time.perf_counter()`` at which the run started (default: now).
    """
    t_wall0 = time.perf_counter() if t_wall0 is None else t_wall0
    crit = plan.steady
    red = setup.reduction
    geo: ShaftGeometry = case.geometry
    mat = case.material
    d = setup.diameter_m
    mass = setup.simulation.array("mass")
    first, settled = engine.open()
    t_open = first.time_s
    x = first.x
    hw = 0.5 * geo.width_m
    upper = x[:, 2] > geo.hopper_height_m
    bed = float(np.percentile(x[upper, 2], 99.0))
    # tracers: the settled surface layer, by columns of two diameters across the width
    cols = np.floor((x[:, 0] + hw) / (2.0 * d)).astype(int)
    top = np.full(cols.max() + 1, -np.inf)
    np.maximum.at(top, cols, x[:, 2])
    tracer = x[:, 2] > top[cols] - TRACER_LAYER_D * d
    # residence times count, as the FEM's, from the case's fill height (the DEM bed settles a
    # little above or below it): a tracer's clock starts when it first descends through it
    z_start = geo.fill_height_m
    start = np.full(len(mass), np.nan)
    start[tracer & (x[:, 2] <= z_start)] = 0.0
    levels = tuple((lv.name, lv.z_m) for lv in geo.evaluation_levels)
    level_z = np.array([z for _, z in levels])
    grid = profile_grid(hw)
    width = PROFILE_WIDTH_D50 * mat.d50_m
    # bulk density between level 1 and the surface, away from the side walls
    z_a = level_z.max() + 2.0 * width if len(level_z) else geo.hopper_height_m
    z_b = bed - 3.0 * d
    if z_b - z_a < 2.0 * d:
        z_a, z_b = geo.hopper_height_m, bed - 3.0 * d
    x_c = hw - 2.0 * d
    box = (np.abs(x[:, 0]) < x_c) & (x[:, 2] > z_a) & (x[:, 2] < z_b)
    bulk = float(np.sum(mass[box])) / (2.0 * x_c * setup.slab_depth_m * max(z_b - z_a, 1e-9))

    n_windows, per_window, steps = plan.n_windows, plan.per_window, plan.steps
    first_exit = np.full(len(mass), np.nan)
    z_prev = first.x[:, 2].copy()
    out_prev = ~first.alive | (z_prev < setup.z_exit_m)
    last = first
    half_period = 0.5 * (setup.z_period_m[1] - setup.z_period_m[0]) if setup.z_period_m else np.inf
    norm = 1.0 / (math.sqrt(2.0 * math.pi) * width)
    profiles: list[DescentProfile] = []
    flux = np.zeros((n_windows, len(level_z)))
    w_mass = np.zeros(n_windows)
    stopped_early = ""
    stream = iter(engine.samples())
    n_seen = 0
    for w in range(n_windows):
        prof = DescentProfile(level_z, grid, width, 0.0)
        for _ in range(per_window):
            s = next(stream, None)
            if s is None:
                raise RuntimeError(
                    f"the {engine.name} engine gave {n_seen} of {plan.n_samples} samples"
                )
            n_seen += 1
            last = s
            t_rel = s.time_s - t_open
            alive = s.alive
            z = s.x[:, 2]
            out_now = ~alive | (z < setup.z_exit_m)
            event = ~out_prev & (out_now | (z - z_prev > half_period))
            w_mass[w] += float(np.sum(mass[event]))
            new = event & np.isnan(first_exit)
            first_exit[new] = t_rel
            crossed = tracer & np.isnan(start) & (z <= z_start)
            start[crossed] = t_rel
            out_prev, z_prev = out_now, z.copy()
            vz = -s.v[alive, 2]
            za, ma = z[alive], mass[alive]
            prof.add_particles(s.x[alive], vz, ma)
            for li, zl in enumerate(level_z):
                near = np.abs(za - zl) < 4.0 * width
                wz = np.exp(-0.5 * ((za[near] - zl) / width) ** 2) * norm
                flux[w, li] += float(np.sum(ma[near] * vz[near] * wz))
        profiles.append(prof)
        flux[w] /= per_window
        if red.refill == "none" and len(level_z):
            live_z = last.x[last.alive, 2]
            surf = float(np.percentile(live_z, 99.0)) if len(live_z) else 0.0
            if surf < level_z.max() + 3.0 * width:
                stopped_early = (
                    f"bed surface {surf:.3f} m reached the highest level after window {w}"
                )
                break
    close = getattr(stream, "close", None)
    if close is not None:
        close()
    wall_run, cpu_run, n_steps = engine.cost()
    n_done = len(profiles)
    sim_run = n_steps * plan.dt_s
    rates = w_mass[:n_done] / (per_window * steps * plan.dt_s)
    vel = np.array([p.velocity_m_s() for p in profiles])  # (windows, levels, x)
    with warnings.catch_warnings():  # all-NaN slices (no particle near a point) stay NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        l1 = np.array([np.nanmean(v[0]) if len(level_z) else np.nan for v in vel])
        k0 = _first_steady(rates, l1, crit)
        is_steady = k0 is not None
        use = slice(k0, n_done) if is_steady else slice(n_done // 2, n_done)
        prof_mean = np.nanmean(vel[use], axis=0)
        prof_std = np.nanstd(vel[use], axis=0)
    gx = np.broadcast_to(grid, prof_mean.shape)
    gz = np.broadcast_to(level_z[:, None], prof_mean.shape)
    blocked = (internals_clearance(geo, gx, gz) < 0.0) | (gx > np.vectorize(geo.half_width_at)(gz))
    prof_mean = np.where(blocked, np.nan, prof_mean)
    prof_std = np.where(blocked, np.nan, prof_std)
    q_slab = float(np.mean(rates[use]))
    lflux = np.mean(flux[:n_done][use], axis=0)
    cont = float(np.max(np.abs(lflux / q_slab - 1.0))) if q_slab > 0 and len(lflux) else math.nan
    depth_scale = geo.depth_m / setup.slab_depth_m
    # number-weighted, from the opening (the DEM's own settled surface)
    arrived = first_exit[tracer]
    n_frac = float(np.mean(np.isfinite(arrived))) if tracer.any() else 0.0
    n_times = arrived[np.isfinite(arrived)]
    ok_n = n_frac >= RTD_MIN_ARRIVED
    rtd_n_mean = float(np.mean(n_times)) if ok_n else math.nan
    rtd_n_cv = float(np.std(n_times) / np.mean(n_times)) if ok_n else math.nan
    # flux-weighted, from the fill height, as the FEM's: each tracer weighted by the steady
    # descent at the highest level at its x (the FEM weights by the surface velocity)
    top_li = int(np.argmax(level_z)) if len(level_z) else -1
    v_top = np.nan_to_num(prof_mean[top_li], nan=0.0) if top_li >= 0 else np.ones_like(grid)
    wt = np.maximum(np.interp(np.abs(x[tracer, 0]), grid, v_top), 0.0)
    res = first_exit[tracer] - start[tracer]
    got = np.isfinite(res)
    w_all = float(np.sum(wt))
    frac = float(np.sum(wt[got]) / w_all) if w_all > 0.0 else 0.0
    order = np.argsort(res[got])
    times, weights = res[got][order], wt[got][order] / max(w_all, 1e-300)
    if frac >= RTD_MIN_ARRIVED:
        rtd_mean = float(np.sum(weights * times) / np.sum(weights))
        rtd_cv = float(
            np.sqrt(np.sum(weights * (times - rtd_mean) ** 2) / np.sum(weights)) / rtd_mean
        )
    else:
        rtd_mean = rtd_cv = math.nan
    rtd_q = [math.nan] * 3
    if frac >= RTD_MIN_ARRIVED:
        # the tracers still inside count as later than any that left
        w_all_q = np.append(weights, max(1.0 - frac, 0.0))
        rtd_q = weighted_quantile(
            np.append(times, np.inf), w_all_q, np.array([0.1, 0.5, 0.9])
        ).tolist()
    wall = time.perf_counter() - t_wall0
    alive = last.alive
    xa = last.x[alive]
    inside = xa[:, 2] >= setup.z_exit_m
    xe = xa[inside & (xa[:, 2] > 0.0) & (xa[:, 2] < geo.height_m)]
    hwz = np.vectorize(geo.half_width_at)(xe[:, 2])
    bad = (internals_clearance(geo, xe[:, 0], xe[:, 2]) < 0.0) | (np.abs(xe[:, 0]) > hwz)
    if red.front_back == "plates":
        bad |= (xe[:, 1] < 0.0) | (xe[:, 1] > setup.slab_depth_m)
    escaped = int(np.sum(bad))
    prov["inputs"].update(
        settled=settled,
        stopped_early=stopped_early,
        n_tracers=int(tracer.sum()),
        slab_depth_m=setup.slab_depth_m,
        window_s_used=plan.window_s,
        diameter_m=d,
        depth_scale=depth_scale,
        discharge_scaling="slab flow x case depth / slab depth",
    )
    gas_flow, p_sum, n_gas = engine.gas_outputs()
    return DemShaftRun(
        levels=levels,
        x_m=grid,
        profiles_m_s=prof_mean,
        profiles_std_m_s=prof_std,
        mass_flow_kg_s=q_slab,
        discharge_kg_s=q_slab * depth_scale,
        discharge_m3_s=q_slab * depth_scale / bulk,
        level_flux_kg_s=lflux,
        continuity_error=cont,
        bulk_density_kg_m3=bulk,
        beverloo_size_factor=beverloo_size_factor(
            case.operating.slide_opening_m, mat.d50_m, red.coarse
        ),
        rtd_mean_s=rtd_mean,
        rtd_cv=rtd_cv,
        rtd_arrived_fraction=frac,
        rtd_times_s=times,
        rtd_weights=weights,
        rtd_start_height_m=z_start,
        rtd_number_mean_s=rtd_n_mean,
        rtd_number_cv=rtd_n_cv,
        rtd_number_arrived_fraction=n_frac,
        rtd_p10_s=rtd_q[0],
        rtd_p50_s=rtd_q[1],
        rtd_p90_s=rtd_q[2],
        steady=is_steady,
        jammed=bool(rates[-1] == 0.0),
        steady_time_s=k0 * plan.window_s if is_steady else math.nan,
        window_time_s=np.arange(n_done) * plan.window_s,
        window_mass_flow_kg_s=rates,
        window_level1_m_s=l1,
        settle_time_s=t_open,
        simulated_s=sim_run,
        wall_s=wall,
        wall_s_per_simulated_s=wall_run / sim_run,
        cpu_s_per_simulated_s=cpu_run / sim_run,
        steps_per_s=n_steps / wall_run,
        n_particles=setup.n_inserted,
        bed_height_m=bed,
        inserted_mass_kg=setup.inserted_mass_kg,
        discharged_mass_kg=float(np.sum(w_mass[:n_done])),
        bed_mass_kg=float(np.sum(mass[alive][inside])),
        n_escaped=escaped,
        provenance=prov,
        gas_flow_m3_s=gas_flow,
        level_pressure_Pa=p_sum / n_gas if n_gas else np.zeros(len(level_z)),
        gas_updates=n_gas,
    )
