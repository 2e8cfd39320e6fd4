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
#: Step limit of a traced path (200 steps per bed height at most, so 10 heights): paths that
#: need more crawl along a sliding wall into a corner and never arrive. On the wood case at
#: 0.12 m the limit 1 500 gives the same arrived fraction, mean, CV and p90 as 20 000 with
#: a tenth of the tracing time (61 s -> 14 s on a loaded machine).
RTD_MAX_STEPS = 2000
#: Largest fluidised area fraction a run accepts (flagged in ``fluidised_fraction``): local
#: spots at the gas inlets (0.01 % of the DR bed, 0.3 % of the wood bed at 1 200 m3/h, where
#: the drag reaches 1.2-6 x the weight next to the slots) are inlet raceways; beyond 1 % of the
#: bed the solid model does not describe the flow (clay at 1 200 m3/h: 61 %).
MAX_FLUIDISED_FRACTION = 0.01
#: Median Picard change at which the last continuation stage may end on a plateau
#: (``fem_core.SolidNumerics.plateau_tolerance``): with Coulomb walls and plate friction the
#: iteration can fluctuate at 2e-4 to 4e-4 instead of reaching the 1e-4 tolerance.
PICARD_PLATEAU = 5e-4
#: Regularisation speed of the plate friction as a fraction of the mean descent
#: (``fem_core.SolidNumerics.friction_velocity_floor``, 0.05 there): with 0.05 the Picard
#: iteration stalls at changes of 5e-3 on coarse demonstrator meshes (0.12 m, 131 mm opening);
#: 0.15 converges there and moves the DR front-plate peaks by -3 % (12.96 -> 12.53 mm/s on
#: level 3 at 0.07 m).
PLATE_FRICTION_FLOOR = 0.15
#: Default cap on the unknowns of one solve: the 87 k-unknown mesh takes 5-10 minutes on 2 cores
#: (docs/design-notes.md), and the cost grows faster than linearly.
DEFAULT_MAX_DOFS = 100_000


def estimated_dofs(area_m2: float, size_m: float) -> int:
    """Unknowns of a Taylor-Hood P2/P1 solve on a uniform mesh of element size ``size_m``.

    ``area / (sqrt(3)/4 h^2)`` triangles, with about half as many vertices and 1.5 times as
    many edges: ``2 (V + E) + V`` unknowns, 4.5 per triangle. Boundary refinement adds more,
    so this is a lower bound, good enough to refuse a mesh before it is built.
    """
    triangles = area_m2 / (0.25 * np.sqrt(3.0) * size_m * size_m)
    return int(4.5 * triangles)


def check_problem_size(area_m2: float, size_m: float, max_dofs: int) -> int:
    """Refuse a mesh whose estimated unknowns exceed ``max_dofs``; return the estimate.

    Raises
    ------
    fem_core.errors.ProblemSizeError
        With the estimate, the cap and how to lift it.
    """
    from fem_core.errors import ProblemSizeError

    n = estimated_dofs(area_m2, size_m)
    if n > max_dofs:
        raise ProblemSizeError(
            f"element size {size_m:g} m gives about {n:,} unknowns, above the cap of "
            f"{max_dofs:,} (--max-dofs / numerics.max_dofs); raise the cap to lift it (the "
            f"solve time grows faster than the unknowns) or use a larger element size"
        )
    return n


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
    profiles_front_plate_m_s : ndarray
        Descent (levels, x) of the layer at the front plate, the velocity a camera filming
        through the plate sees (:func:`fem_core.post.front_plate_factor`); equal to
        ``profiles_m_s`` without plate friction.
    tensile_fraction : float
        Area fraction where the solved mean pressure is tensile (< 0); the yield stress clips
        it to zero there.
    min_mean_stress_Pa : float
        Lowest solved mean pressure (Pa); negative values are tension.
    fluidised_fraction, max_drag_to_weight : float
        With gas: the area fraction where the upward drag reaches the bed weight, and the
        largest ratio (NaN without gas).
    walls : str
        The wall law and where its friction came from.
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
    profiles_front_plate_m_s: np.ndarray = field(default_factory=lambda: np.empty((0, 0)))
    tensile_fraction: float = 0.0
    min_mean_stress_Pa: float = 0.0
    fluidised_fraction: float = float("nan")
    max_drag_to_weight: float = float("nan")
    walls: str = ""


#: Yield-pressure models of :func:`run_fem`: the lithostatic estimate or the solved pressure.
YIELD_PRESSURES = ("lithostatic", "solved")


def run_fem(
    case: Case,
    mesh_size_m: float | None = None,
    cache_dir: str | None = None,
    yield_pressure: str = "solved",
    adapt: AdaptSettings | None = None,
    max_dofs: int = DEFAULT_MAX_DOFS,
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
        solve keeps the fixed mesh. Default None: the fixed mesh. Not with gas (the gas drag
        lives on the fixed mesh).
    max_dofs : int
        Cap on the unknowns, checked on an estimate before meshing.

    Gas: when gas flows, the gas is solved first on the solid's mesh and its pressure gradient
    acts on the solid as a body force (``fem_core.solve_solid(gas=...)``); where the upward drag
    reaches the bed weight over more than :data:`MAX_FLUIDISED_FRACTION` of the bed the run stops
    with :class:`fem_core.errors.FluidisationError`; smaller fluidised spots are reported in
    ``fluidised_fraction``.

    Raises
    ------
    ValueError
        When the case cannot be translated (e.g. unknown bulk density), gas flows through a
        material without a known porosity, ``yield_pressure`` is unknown, or adaptation is
        asked with gas.
    fem_core.errors.FluidisationError
        When the gas fluidises more than 1 % of the bed.
    fem_core.errors.ProblemSizeError
        When the mesh would exceed ``max_dofs`` unknowns.
    fem_core.ConvergenceError
        When the solver does not converge (with the residual history).
    """
    from fem_core import GasNumerics, MeshOptions, SolidNumerics, solve_gas, solve_solid
    from fem_core.drag import fluidised_fraction
    from fem_core.errors import FluidisationError
    from fem_core.post import (
        VelocityEvaluator,
        descent_profile,
        front_plate_factor,
        level_flux,
        residence_times,
        stagnant_fraction,
    )
    from rom.engines.fem_bridge import fem_inputs

    if yield_pressure not in YIELD_PRESSURES:
        raise ValueError(f"yield_pressure must be one of {YIELD_PRESSURES}, got {yield_pressure!r}")
    t0 = time.perf_counter()
    inputs = fem_inputs(case)
    numerics = SolidNumerics(
        cache_dir=cache_dir,
        pressure_feedback=yield_pressure == "solved",
        plateau_tolerance=PICARD_PLATEAU,
        friction_velocity_floor=PLATE_FRICTION_FLOOR,
    )
    if mesh_size_m is not None:
        numerics = replace(numerics, mesh=MeshOptions(mesh_size_m))
    check_problem_size(inputs.domain.area_m2, numerics.mesh.size_m, max_dofs)
    gas = None
    fluid, drag_ratio = float("nan"), float("nan")
    if case.operating.gas_flow_m3_s > 0.0:
        if inputs.bed is None:
            raise ValueError(f"material {case.material.name!r} has no porosity: no gas solve")
        if adapt is not None:
            raise ValueError("adaptive meshing with gas is not supported (the drag is on one mesh)")
        gas = solve_gas(
            inputs.domain,
            inputs.bed,
            inputs.gas,
            inputs.gas_inflow_m2_s,
            GasNumerics(mesh=numerics.mesh, cache_dir=cache_dir),
        )
        fluid, drag_ratio = fluidised_fraction(gas, inputs.solid.bulk_density_kg_m3)
        if fluid > MAX_FLUIDISED_FRACTION:
            raise FluidisationError(
                f"the gas fluidises {fluid:.1%} of the bed of {case.material.name} at "
                f"{case.operating.gas_flow_m3_s * 3600.0:g} m3/h (more than "
                f"{MAX_FLUIDISED_FRACTION:.0%}): the upward drag reaches {drag_ratio:.2f} x the "
                f"bed weight (fluidisation at 1); the solid model does not apply (lower the "
                f"gas flow)",
                fluid,
                drag_ratio,
            )
    adaptation = None
    if adapt is None:
        solid = solve_solid(
            inputs.domain,
            inputs.solid,
            numerics,
            mesh=None if gas is None else gas.mesh,
            gas=gas,
        )
    else:
        from fem_core.adapt import solve_solid_adaptive

        adaptive = solve_solid_adaptive(inputs.domain, inputs.solid, numerics, adapt)
        solid, adaptation = adaptive.result, adaptive.summary()
    ev = VelocityEvaluator(solid)
    hw, q2d = inputs.half_width_m, inputs.solid.outlet_flux_m2_s
    x_grid = profile_grid(hw)
    profiles = np.full((len(inputs.levels), len(x_grid)), np.nan)
    front = profiles.copy()
    plates = inputs.solid.plate_friction
    fluxes = {}
    for i, (name, z) in enumerate(inputs.levels):
        profiles[i] = descent_profile(ev, name, z, x_grid).v_m_s
        fluxes[name] = level_flux(ev, z, -hw, hw) * inputs.depth_m
        front[i] = profiles[i]
        if plates is not None and plates.coefficient > 0.0:
            # Folded as the profile: the factor at +x and -x, averaged.
            both = np.concatenate([x_grid, -x_grid])
            pts = np.vstack([both, np.full_like(both, z)])
            factor = front_plate_factor(
                _pressure_at(solid, pts),
                np.abs(ev(pts)[1]),
                inputs.solid.rheology,
                plates.coefficient,
                plates.gap_m,
            )
            front[i] = profiles[i] * 0.5 * (factor[: x_grid.size] + factor[x_grid.size :])
    tensile, min_stress = _tension(solid)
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
        max_steps=RTD_MAX_STEPS,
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
        profiles_front_plate_m_s=front,
        tensile_fraction=tensile,
        min_mean_stress_Pa=min_stress,
        fluidised_fraction=fluid,
        max_drag_to_weight=drag_ratio,
        walls=_wall_law(inputs),
    )
    if gas is not None:
        # taps on the axis at the evaluation levels; the bed surface is the 0 Pa reference
        run.tap_pressure_Pa = gas.taps({name: (0.0, z) for name, z in inputs.levels})
        run.gas = gas
    run.wall_s = time.perf_counter() - t0
    return run


def _pressure_at(solid, points: np.ndarray) -> np.ndarray:
    """Solved mean pressure (Pa) at points (2, n); NaN outside the mesh."""
    from matplotlib.tri import LinearTriInterpolator, Triangulation

    mesh = solid.mesh
    tri = Triangulation(mesh.p[0], mesh.p[1], mesh.t.T)
    return np.ma.filled(LinearTriInterpolator(tri, solid.pressure)(points[0], points[1]), np.nan)


def _tension(solid) -> tuple[float, float]:
    """Area fraction with a tensile (negative) solved mean pressure, and the lowest pressure."""
    pb = solid.system.pb
    p = np.asarray(pb.interpolate(solid.pressure))
    dx = np.asarray(pb.dx)
    return float(np.sum(dx * (p < 0.0)) / np.sum(dx)), float(np.min(solid.pressure))


def _wall_law(inputs) -> str:
    """One line on the wall law of a run: Coulomb angles per kind or Navier slip."""
    walls = inputs.walls
    if walls is None:
        return f"Navier slip, slip length {inputs.solid.slip_length_m:g} m ({inputs.walls_source})"
    angles = ", ".join(
        f"{k} {np.degrees(getattr(walls, f'{k}_rad')):.1f} deg"
        for k in ("side_wall", "hopper", "internal", "slide", "plates")
    )
    plates = "on" if walls.plate_friction else "off"
    return (
        f"Coulomb walls ({angles}; plate friction {plates}), regularisation length "
        f"{inputs.solid.slip_length_m:g} m, from {inputs.walls_source}"
    )
