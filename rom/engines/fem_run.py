"""One FEM run of a shaft case: solid descent, post-processing, and the gas solve when gas flows.

The single place where a case becomes FEM results (profiles on the evaluation levels on the
fixed x grid, discharge, continuity, residence times, stagnant fraction, tap pressures). The
``shaftrom fem solve`` command and the dataset solver ``fem`` both call :func:`run_fem`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from rom.case import Case

if TYPE_CHECKING:
    from fem_core.adapt import AdaptSettings

#: Spacing of the fixed x grid of the descent profiles [m], from the axis towards the wall.
PROFILE_SPACING_M = 0.025
#: Speed below which material counts as stagnant, as a fraction of the mean surface descent.
STAGNANT_FRACTION_OF_DESCENT = 0.01
#: Equal-flux cells of the residence-time tracing (before the adaptive refinement).
RTD_PATHS = 201
#: Paths slower than this multiple of the hold-up time (bed area / discharge) count as stagnant.
RTD_MAX_TIME_HOLDUP = 20.0


def profile_grid(half_width_m: float) -> np.ndarray:
    """The fixed, folded x grid [m]: 0, 0.025, ... below the half width."""
    return np.round(np.arange(0.0, half_width_m, PROFILE_SPACING_M), 9)


@dataclass
class FemRun:
    """Results of :func:`run_fem` (SI units; per-unit-depth flows converted to the rig depth).

    Attributes
    ----------
    yield_pressure : str
        The yield-pressure model of the solve (``"solved"`` or ``"lithostatic"``).
    levels : tuple of (name, z_m)
        Evaluation levels.
    x_m : ndarray
        Profile grid (folded distance from the axis).
    profiles_m_s : ndarray
        Downward velocity (levels, x), folded as the measurement (median of both halves);
        NaN inside internals.
    discharge_m3_s, discharge_source : float, str
        Imposed bulk discharge and where it came from.
    level_flux_m3_s : dict
        Volume flux through each level (continuity check).
    continuity_error : float
        Largest relative deviation of a level flux from the discharge.
    rtd_mean_s, rtd_cv, rtd_arrived_fraction : float
        Residence-time statistics of material points traced from the surface, flux-weighted
        (``fem_core.post.residence_times``): tracers of the median particle size, whose centres
        start at least half a diameter from the walls.
    rtd_p10_s, rtd_p50_s, rtd_p90_s : float
        Flux-weighted 10 %, 50 % and 90 % quantiles of the residence time (s).
    rtd_wall_margin_m : float
        Closest start of a tracer centre to a wall (m): half the median particle diameter.
    stagnant_fraction : float
        Area fraction moving slower than 1 % of the mean surface descent.
    tap_pressure_Pa : dict
        Gas pressure on the axis at each level against the bed surface (empty without gas).
    solid, gas
        The engine results (``fem_core.SolidResult``, ``fem_core.GasResult`` or None).
    adaptation : dict or None
        With ``adapt``: the settings and the per-cycle elements, DOFs, iterations and seconds
        (``fem_core.adapt.AdaptiveSolid.summary``); None on the fixed mesh.
    """

    levels: tuple[tuple[str, float], ...]
    x_m: np.ndarray
    profiles_m_s: np.ndarray
    discharge_m3_s: float
    discharge_source: str
    level_flux_m3_s: dict[str, float]
    continuity_error: float
    rtd_mean_s: float
    rtd_cv: float
    rtd_arrived_fraction: float
    stagnant_fraction: float
    rtd_p10_s: float = float("nan")
    rtd_p50_s: float = float("nan")
    rtd_p90_s: float = float("nan")
    rtd_wall_margin_m: float = 0.0
    rtd_times_s: np.ndarray = field(default_factory=lambda: np.empty(0))
    rtd_weights: np.ndarray = field(default_factory=lambda: np.empty(0))
    tap_pressure_Pa: dict[str, float] = field(default_factory=dict)
    solid: object = None
    gas: object = None
    wall_s: float = 0.0
    adaptation: dict[str, object] | None = None
    yield_pressure: str = "solved"


#: Yield-pressure models of :func:`run_fem`: the lithostatic estimate or the solved pressure.
YIELD_PRESSURES = ("lithostatic", "solved")


def run_fem(
    case: Case,
    mesh_size_m: float | None = None,
    cache_dir: str | None = None,
    yield_pressure: str = "solved",
    adapt: AdaptSettings | None = None,
) -> FemRun:
    """Solve a shaft case with ``fem_core`` and post-process it.

    Parameters
    ----------
    case : Case
        A shaft case (the tube rig is a gas-only problem).
    mesh_size_m : float, optional
        Element size [m] (default: the solver's 0.07 m).
    cache_dir : str, optional
        Mesh cache folder.
    yield_pressure : {"lithostatic", "solved"}
        Pressure in the yield stress ``tau_y = p sin(phi)``: the solved mean pressure, clipped
        at zero and filtered (default, ``fem_core.SolidNumerics.pressure_feedback``), or the
        lithostatic ``rho_b g`` depth (about 2.3x cheaper).
    adapt : fem_core.adapt.AdaptSettings, optional
        Solution-adaptive meshing of the solid solve (:func:`fem_core.adapt.solve_solid_adaptive`,
        starting from the ``mesh_size_m`` mesh); the outputs come from the last mesh. The gas
        solve keeps the fixed mesh. Default None: the fixed mesh.

    Raises
    ------
    ValueError
        When the case cannot be translated (e.g. unknown bulk density), gas flows through a
        material without a known porosity, or ``yield_pressure`` is unknown.
    fem_core.ConvergenceError
        When the solver does not converge (with the residual history).
    """
    from fem_core import GasNumerics, MeshOptions, SolidNumerics, solve_gas, solve_solid
    from fem_core.post import (
        VelocityEvaluator,
        descent_profile,
        level_flux,
        residence_times,
        stagnant_fraction,
    )
    from rom.engines.fem_bridge import fem_inputs

    if yield_pressure not in YIELD_PRESSURES:
        raise ValueError(f"yield_pressure must be one of {YIELD_PRESSURES}, got {yield_pressure!r}")
    t0 = time.perf_counter()
    inputs = fem_inputs(case)
    numerics = SolidNumerics(cache_dir=cache_dir, pressure_feedback=yield_pressure == "solved")
    if mesh_size_m is not None:
        numerics = replace(numerics, mesh=MeshOptions(mesh_size_m))
    adaptation = None
    if adapt is None:
        solid = solve_solid(inputs.domain, inputs.solid, numerics)
    else:
        from fem_core.adapt import solve_solid_adaptive

        adaptive = solve_solid_adaptive(inputs.domain, inputs.solid, numerics, adapt)
        solid, adaptation = adaptive.result, adaptive.summary()
    ev = VelocityEvaluator(solid)
    hw, q2d = inputs.half_width_m, inputs.solid.outlet_flux_m2_s
    x_grid = profile_grid(hw)
    profiles = np.full((len(inputs.levels), len(x_grid)), np.nan)
    fluxes = {}
    for i, (name, z) in enumerate(inputs.levels):
        profiles[i] = descent_profile(ev, name, z, x_grid).v_m_s
        fluxes[name] = level_flux(ev, z, -hw, hw) * inputs.depth_m
    q = q2d * inputs.depth_m
    continuity = max(abs(f / q - 1.0) for f in fluxes.values()) if fluxes else 0.0
    # Tracers of the median particle size start with their centres half a diameter from the
    # walls: closer in, the time diverges as a power of the distance (fem_core.post) and the
    # variance would depend on the sampling instead of the flow.
    holdup_s = inputs.domain.area_m2 / q2d
    descent = q2d / (2.0 * hw)
    rtd = residence_times(
        solid,
        inputs.fill_height_m,
        -hw,
        hw,
        n_paths=RTD_PATHS,
        max_time_s=RTD_MAX_TIME_HOLDUP * holdup_s,
        wall_margin_m=0.5 * case.material.d50_m,
        stagnant_speed_m_s=STAGNANT_FRACTION_OF_DESCENT * descent,
    )
    run = FemRun(
        levels=inputs.levels,
        x_m=x_grid,
        profiles_m_s=profiles,
        discharge_m3_s=inputs.discharge_m3_s,
        discharge_source=inputs.discharge_source,
        level_flux_m3_s=fluxes,
        continuity_error=continuity,
        rtd_mean_s=rtd.mean_s,
        rtd_cv=rtd.cv,
        rtd_arrived_fraction=rtd.arrived_fraction,
        rtd_p10_s=rtd.p10_s,
        rtd_p50_s=rtd.p50_s,
        rtd_p90_s=rtd.p90_s,
        rtd_wall_margin_m=rtd.wall_margin_m,
        rtd_times_s=np.asarray(rtd.times_s),
        rtd_weights=np.asarray(rtd.weights),
        stagnant_fraction=stagnant_fraction(solid, STAGNANT_FRACTION_OF_DESCENT * descent),
        solid=solid,
        adaptation=adaptation,
        yield_pressure=yield_pressure,
    )
    if case.operating.gas_flow_m3_s > 0.0:
        if inputs.bed is None:
            raise ValueError(f"material {case.material.name!r} has no porosity: no gas solve")
        gas = solve_gas(
            inputs.domain,
            inputs.bed,
            inputs.gas,
            inputs.gas_inflow_m2_s,
            GasNumerics(mesh=numerics.mesh, cache_dir=cache_dir),
        )
        # taps on the axis at the evaluation levels; the bed surface is the 0 Pa reference
        run.tap_pressure_Pa = gas.taps({name: (0.0, z) for name, z in inputs.levels})
        run.gas = gas
    run.wall_s = time.perf_counter() - t0
    return run
