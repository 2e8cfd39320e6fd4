"""Solvers a dataset job can run, behind one small interface.

A solver turns a :class:`rom.case.Case` (plus solver numerics, plus a seed) into named output
arrays on fixed grids. It declares its outputs up front so that a dataset file can be laid out
before the first sample finishes. Solvers must be importable by name in worker processes, so
they are module-level singletons registered in :data:`SOLVERS`.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from rom.case import Case, CaseError, ShaftGeometry
from rom.physics.correlations import (
    BEVERLOO_C,
    BEVERLOO_K,
    BEVERLOO_SLOT_C,
    bed_reynolds_bfi,
    beverloo_circular,
    beverloo_slot,
    ergun_pressure_gradient,
)

#: Solver numerics as read from a sweep spec: key -> int, float or str (checked per solver).
Numerics = dict[str, Any]


@dataclass(frozen=True)
class OutputSpec:
    """One output of a solver: name, per-sample shape, SI unit and meaning."""

    name: str
    shape: tuple[int, ...]
    unit: str
    description: str


@dataclass(frozen=True)
class SolveOutput:
    """What one solve returns: arrays by output name, and provenance strings."""

    values: dict[str, np.ndarray]
    provenance: dict[str, str] = field(default_factory=dict)


class Solver(Protocol):
    """The interface of a dataset solver (see the module docstring)."""

    name: str

    def check_numerics(self, numerics: Numerics) -> None:
        """Raise ValueError naming the key when the numerics are not valid for this solver."""

    def outputs(self, case: Case, numerics: Numerics) -> tuple[OutputSpec, ...]:
        """The outputs every sample of this case family produces."""

    def grids(self, case: Case, numerics: Numerics) -> dict[str, np.ndarray]:
        """Fixed grids the outputs live on (e.g. the profile x grid), by name."""

    def solve(self, case: Case, numerics: Numerics, seed: int) -> SolveOutput:
        """Solve one sample."""


def _check_keys(name: str, numerics: Numerics, allowed: dict[str, type]) -> None:
    for k, v in numerics.items():
        if k not in allowed:
            raise ValueError(
                f"{name}: unknown numerics key {k!r}; "
                f"allowed: {', '.join(sorted(allowed)) or 'none'}"
            )
        if isinstance(v, bool) or not isinstance(v, allowed[k]):
            raise ValueError(f"{name}: numerics.{k} = {v!r} must be {allowed[k].__name__}")


class ClosedFormSolver:
    """Closed-form discharge (Beverloo) and packed-bed pressure drop (Ergun) of a case.

    For the tube the orifice is circular; for the shaft the outlet is a slot of the slide-opening
    width over the shaft depth. An imposed discharge rate of the operating point is reported
    as given. The superficial gas velocity is the gas flow over the cross-section.
    """

    name = "closed_form"
    _allowed: dict[str, type] = {"beverloo_c": float, "beverloo_k": float}

    def check_numerics(self, numerics: Numerics) -> None:
        _check_keys(self.name, numerics, self._allowed)

    def outputs(self, case: Case, numerics: Numerics) -> tuple[OutputSpec, ...]:
        return (
            OutputSpec("discharge_m3_s", (), "m3/s", "bulk volume discharge"),
            OutputSpec("dp_per_m_Pa_m", (), "Pa/m", "Ergun pressure drop per metre of bed"),
            OutputSpec("bed_reynolds", (), "-", "BFI bed Reynolds number"),
        )

    def grids(self, case: Case, numerics: Numerics) -> dict[str, np.ndarray]:
        return {}

    def solve(self, case: Case, numerics: Numerics, seed: int) -> SolveOutput:
        m, op, g = case.material, case.operating, case.geometry
        k = float(numerics.get("beverloo_k", BEVERLOO_K))
        if isinstance(g, ShaftGeometry):
            area = g.width_m * g.depth_m
            c = float(numerics.get("beverloo_c", BEVERLOO_SLOT_C))
            bev = float(beverloo_slot(op.slide_opening_m, g.depth_m, m.d50_m, 1.0, c=c, k=k))
        else:
            area = g.cross_section_m2
            c = float(numerics.get("beverloo_c", BEVERLOO_C))
            bev = float(beverloo_circular(op.slide_opening_m, m.d50_m, 1.0, c=c, k=k))
        q = op.discharge_rate_m3_s if op.discharge_rate_m3_s is not None else bev
        if m.bulk_porosity is None:
            raise CaseError(f"material {m.name}: bulk porosity not known; Ergun needs it")
        u0 = op.gas_flow_m3_s / area
        rho, mu = op.gas_density_kg_m3, op.gas_viscosity_Pa_s
        dp = float(ergun_pressure_gradient(u0, m.effective_diameter_m, m.bulk_porosity, rho, mu))
        re = float(bed_reynolds_bfi(u0, m.sauter_diameter_m, m.bulk_porosity, rho, mu))
        vals = {"discharge_m3_s": q, "dp_per_m_Pa_m": dp, "bed_reynolds": re}
        if not all(math.isfinite(v) for v in vals.values()):
            raise ArithmeticError(f"non-finite closed-form output {vals}")
        return SolveOutput({k: np.asarray(v, dtype=float) for k, v in vals.items()})


class KinematicSolver:
    """Kinematic-model descent profiles on the evaluation levels (:mod:`rom.physics.kinematic`).

    Shaft cases with an imposed discharge only. Numerics: ``b_over_d`` (kinematic constant in
    particle diameters) and ``nx`` (points of the folded profile grid from the axis to the wall).
    """

    name = "kinematic"
    _allowed: dict[str, type] = {"b_over_d": float, "nx": int}

    def check_numerics(self, numerics: Numerics) -> None:
        _check_keys(self.name, numerics, self._allowed)
        nx = numerics.get("nx", 25)
        if isinstance(nx, int) and nx < 3:
            raise ValueError(f"kinematic: numerics.nx = {nx} must be >= 3")

    def _x(self, case: Case, numerics: Numerics) -> np.ndarray:
        if not isinstance(case.geometry, ShaftGeometry):
            raise CaseError("the kinematic solver needs a shaft case")
        return np.linspace(0.0, 0.5 * case.geometry.width_m, int(numerics.get("nx", 25)))

    def outputs(self, case: Case, numerics: Numerics) -> tuple[OutputSpec, ...]:
        n_levels = len(case.geometry.evaluation_levels)  # type: ignore[union-attr]
        nx = len(self._x(case, numerics))
        return (
            OutputSpec(
                "profiles_m_s",
                (n_levels, nx),
                "m/s",
                "downward velocity per evaluation level on grid x_m (folded); NaN outside",
            ),
            OutputSpec("discharge_m3_s", (), "m3/s", "bulk volume discharge (imposed)"),
        )

    def grids(self, case: Case, numerics: Numerics) -> dict[str, np.ndarray]:
        g = case.geometry
        return {
            "x_m": self._x(case, numerics),
            "level_z_m": np.array([lv.z_m for lv in g.evaluation_levels]),  # type: ignore[union-attr]
        }

    def solve(self, case: Case, numerics: Numerics, seed: int) -> SolveOutput:
        from rom.physics.kinematic import DEFAULT_B_OVER_D, shaft_profiles

        b = float(numerics.get("b_over_d", DEFAULT_B_OVER_D))
        prof, _ = shaft_profiles(case, self._x(case, numerics), b_over_d=b)
        q = case.operating.discharge_rate_m3_s
        return SolveOutput(
            {"profiles_m_s": prof, "discharge_m3_s": np.asarray(q, dtype=float)},
            {"b_over_d": str(b)},
        )


def shaft_profile_grid(solver: str, case: Case) -> np.ndarray:
    """The folded profile grid of a shaft case (:func:`rom.engines.fem_run.profile_grid`), shared
    by the FEM and the DEM solvers so that their profiles compare point by point."""
    from rom.engines.fem_run import profile_grid

    if not isinstance(case.geometry, ShaftGeometry):
        raise CaseError(f"the {solver} solver needs a shaft case")
    return profile_grid(0.5 * case.geometry.width_m)


def shaft_grids(solver: str, case: Case) -> dict[str, np.ndarray]:
    """``x_m`` (the folded profile grid) and ``level_z_m`` of a shaft case."""
    levels = case.geometry.evaluation_levels  # type: ignore[union-attr]
    return {
        "x_m": shaft_profile_grid(solver, case),
        "level_z_m": np.array([lv.z_m for lv in levels]),
    }


def _rtd_quantile_specs() -> tuple[OutputSpec, ...]:
    """The flux-weighted residence-time quantiles that the FEM and the DEM solvers share."""
    return tuple(
        OutputSpec(f"rtd_p{p}_s", (), "s", f"flux-weighted {p} % quantile of the residence time")
        for p in (10, 50, 90)
    )


def _profiles_spec(n_levels: int, nx: int) -> OutputSpec:
    """The descent-profile output that the FEM and the DEM solvers share."""
    return OutputSpec(
        "profiles_m_s",
        (n_levels, nx),
        "m/s",
        "downward velocity per evaluation level on grid x_m (folded); NaN inside internals",
    )


class FemSolver:
    """The scikit-fem continuum solver (:mod:`rom.engines.fem_run`) as a dataset solver.

    Outputs: descent profiles on the evaluation levels (fixed folded x grid), discharge,
    residence-time mean and CV, continuity error, stagnant fraction, and the gas pressure at the
    axis of every level against the bed surface (zero without gas flow) with its maximum
    ``dp_total_Pa``. Numerics: ``mesh_size_m``, ``yield_pressure`` (``"solved"``, the default,
    or ``"lithostatic"``, :func:`rom.engines.fem_run.run_fem`) and ``adapt_cycles``
    (solution-adaptive
    remeshings of the solid solve from the ``mesh_size_m`` mesh, :mod:`fem_core.adapt`; 0, the
    default, keeps the fixed mesh) and ``max_dofs`` (cap on the unknowns, default 100 000; a
    ``mesh_size_m`` over it is refused when the spec is read). A run that does not converge
    fails the sample with the solver's message (the sweep goes on).
    """

    name = "fem"
    _allowed: dict[str, type] = {
        "mesh_size_m": float,
        "yield_pressure": str,
        "adapt_cycles": int,
        "max_dofs": int,
    }

    def check_numerics(self, numerics: Numerics) -> None:
        from rom.engines.fem_run import YIELD_PRESSURES

        _check_keys(self.name, numerics, self._allowed)
        yp = numerics.get("yield_pressure", "solved")
        if yp not in YIELD_PRESSURES:
            raise ValueError(f"fem: numerics.yield_pressure = {yp!r}, allowed {YIELD_PRESSURES}")
        cycles = numerics.get("adapt_cycles", 0)
        if isinstance(cycles, int) and not 0 <= cycles <= 6:
            raise ValueError(f"fem: numerics.adapt_cycles = {cycles} outside [0, 6]")
        size = numerics.get("mesh_size_m")
        if isinstance(size, float) and not 0.005 <= size <= 0.5:
            raise ValueError(f"fem: numerics.mesh_size_m = {size} m outside [0.005, 0.5] m")
        cap = numerics.get("max_dofs")
        if isinstance(cap, int) and not 1000 <= cap <= 10_000_000:
            raise ValueError(f"fem: numerics.max_dofs = {cap} outside [1000, 1e7]")
        if isinstance(size, float):
            from rom.engines.fem_run import DEFAULT_MAX_DOFS, check_problem_size

            # checked at parse time on the demonstrator's bed area (about 2.6 m2)
            check_problem_size(2.6, size, int(cap) if isinstance(cap, int) else DEFAULT_MAX_DOFS)

    def _grid(self, case: Case) -> np.ndarray:
        return shaft_profile_grid(self.name, case)

    def outputs(self, case: Case, numerics: Numerics) -> tuple[OutputSpec, ...]:
        n_levels = len(case.geometry.evaluation_levels)  # type: ignore[union-attr]
        nx = len(self._grid(case))
        return (
            _profiles_spec(n_levels, nx),
            OutputSpec("discharge_m3_s", (), "m3/s", "bulk volume discharge (imposed)"),
            OutputSpec(
                "rtd_mean_s", (), "s", "flux-weighted mean residence time, surface to outlet"
            ),
            OutputSpec("rtd_cv", (), "-", "flux-weighted coefficient of variation of it"),
            *_rtd_quantile_specs(),
            OutputSpec("continuity_error", (), "-", "largest relative level-flux error"),
            OutputSpec("stagnant_fraction", (), "-", "area fraction slower than 1 % of descent"),
            OutputSpec(
                "tap_pressure_Pa",
                (n_levels,),
                "Pa",
                "gas pressure on the axis at each level against the bed surface",
            ),
            OutputSpec("dp_total_Pa", (), "Pa", "largest tap pressure: gas pressure drop"),
        )

    def grids(self, case: Case, numerics: Numerics) -> dict[str, np.ndarray]:
        return shaft_grids(self.name, case)

    def solve(self, case: Case, numerics: Numerics, seed: int) -> SolveOutput:
        from rom.engines.fem_run import RTD_MAX_TIME_HOLDUP, RTD_PATHS, run_fem

        size = numerics.get("mesh_size_m")
        cycles = int(numerics.get("adapt_cycles", 0))
        adapt = None
        if cycles:
            from fem_core.adapt import AdaptSettings

            adapt = AdaptSettings(cycles=cycles)
        yp = str(numerics.get("yield_pressure", "solved"))
        from rom.engines.fem_run import DEFAULT_MAX_DOFS

        run = run_fem(
            case,
            mesh_size_m=None if size is None else float(size),
            yield_pressure=yp,
            adapt=adapt,
            max_dofs=int(numerics.get("max_dofs", DEFAULT_MAX_DOFS)),
        )
        taps = np.array([run.tap_pressure_Pa.get(name, 0.0) for name, _ in run.levels])
        vals = {
            "profiles_m_s": run.profiles_m_s,
            "discharge_m3_s": np.asarray(run.discharge_m3_s),
            "rtd_mean_s": np.asarray(run.rtd_mean_s),
            "rtd_cv": np.asarray(run.rtd_cv),
            "rtd_p10_s": np.asarray(run.rtd_p10_s),
            "rtd_p50_s": np.asarray(run.rtd_p50_s),
            "rtd_p90_s": np.asarray(run.rtd_p90_s),
            "continuity_error": np.asarray(run.continuity_error),
            "stagnant_fraction": np.asarray(run.stagnant_fraction),
            "tap_pressure_Pa": taps,
            "dp_total_Pa": np.asarray(float(np.max(taps))),
        }
        solid = run.solid
        prov = {
            "dofs": str(getattr(solid, "dofs", "")),
            "iterations": str(getattr(solid, "iterations", "")),
            "discharge_source": run.discharge_source,
            "yield_pressure": run.yield_pressure,
            "adaptation": json.dumps(run.adaptation, default=float) if run.adaptation else "",
            "mesh_hash": _mesh_hash(solid),
            "solid_numerics": repr(getattr(solid, "numerics", "")),
            "rtd": f"paths={RTD_PATHS} refined, wall_margin_m={run.rtd_wall_margin_m}, "
            f"max_time={RTD_MAX_TIME_HOLDUP} x hold-up, stagnant below 1 % of the descent, "
            f"arrived_fraction={run.rtd_arrived_fraction}",
        }
        return SolveOutput(vals, prov)


class DemTubeSolver:
    """The DEM discharge of the 300 mm tube rig (:func:`rom.engines.dem_tube.tube_discharge`).

    Tube cases; the orifice is the slide opening. Outputs: mass flow and the simulated time it
    was averaged over. Numerics: ``fill_height_m`` (lattice height), ``transient_s`` and
    ``measure_s`` (start-up skipped and averaging window after opening the gate). The sample
    seed sets sizes, jitter and initial velocities. A high-fidelity, slow solver: the small
    spec ``datasets/specs/dem_tube_small.toml`` is its multi-fidelity companion of the
    closed-form Beverloo sweep.
    """

    name = "dem_tube"
    _allowed: dict[str, type] = {"fill_height_m": float, "transient_s": float, "measure_s": float}

    def check_numerics(self, numerics: Numerics) -> None:
        _check_keys(self.name, numerics, self._allowed)
        for k, v in numerics.items():
            if isinstance(v, float) and not v > 0.0:
                raise ValueError(f"dem_tube: numerics.{k} = {v} must be > 0")

    def outputs(self, case: Case, numerics: Numerics) -> tuple[OutputSpec, ...]:
        if isinstance(case.geometry, ShaftGeometry):
            raise CaseError("the dem_tube solver needs a tube case")
        return (
            OutputSpec("mass_flow_kg_s", (), "kg/s", "DEM discharge through the orifice"),
            OutputSpec("averaged_over_s", (), "s", "simulated time of the mass-flow fit"),
        )

    def grids(self, case: Case, numerics: Numerics) -> dict[str, np.ndarray]:
        return {}

    def solve(self, case: Case, numerics: Numerics, seed: int) -> SolveOutput:
        from rom.engines.dem_tube import tube_discharge

        kw = {k: float(v) for k, v in numerics.items()}
        res = tube_discharge(case, seed=seed % 2**31, **kw)
        return SolveOutput(
            {
                "mass_flow_kg_s": np.asarray(res.mass_flow_kg_s),
                "averaged_over_s": np.asarray(res.averaged_over_s),
            },
            {
                "n_particles": str(res.n_particles),
                "bed_height_m": str(res.bed_height_m),
                "settle_time_s": str(res.settle_time_s),
            },
        )


class DemShaftSolver:
    """The DEM shaft demonstrator (:func:`rom.engines.dem_shaft.run_shaft`) as a dataset solver.

    Shaft cases. Outputs named as the ``fem`` solver's where they mean the same (descent profiles
    on the evaluation levels on the folded FEM grid ``x_m``, bulk discharge at the case depth,
    residence-time mean and CV of the surface layer, continuity error), plus the DEM's own:
    mass discharge, arrived tracer fraction, simulated time to a steady state (NaN if none),
    particle count and wall time per simulated second. Numerics: the reduction (``depth_d``,
    ``coarse``, ``front_back``, ``refill``), ``sim_time_s``, ``threads``,
    ``steps_per_collision``, and the steady-state criterion (``window_s``, ``windows``,
    ``tolerance``). The sample seed sets sizes, jitter and initial velocities. This is the
    high-fidelity level of the FEM -> DEM multi-fidelity surrogate.
    """

    name = "dem_shaft"
    _allowed: dict[str, type] = {
        "depth_d": float,
        "coarse": float,
        "front_back": str,
        "refill": str,
        "sim_time_s": float,
        "threads": int,
        "steps_per_collision": int,
        "window_s": float,
        "windows": int,
        "tolerance": float,
    }

    def check_numerics(self, numerics: Numerics) -> None:
        from rom.engines.dem_shaft import ShaftReduction, SteadyCriterion

        _check_keys(self.name, numerics, self._allowed)
        red = {
            k: numerics[k] for k in ("depth_d", "coarse", "front_back", "refill") if k in numerics
        }
        try:
            ShaftReduction(**red)
            SteadyCriterion(
                **{k: numerics[k] for k in ("window_s", "windows", "tolerance") if k in numerics}
            )
        except ValueError as exc:
            raise ValueError(f"dem_shaft: {exc}") from exc
        t = numerics.get("sim_time_s", 6.0)
        if isinstance(t, float) and not 0.0 < t <= 600.0:
            raise ValueError(f"dem_shaft: numerics.sim_time_s = {t} s outside (0, 600] s")
        for k, lo in (("threads", 1), ("steps_per_collision", 20)):
            v = numerics.get(k, lo)
            if isinstance(v, int) and v < lo:
                raise ValueError(f"dem_shaft: numerics.{k} = {v} must be >= {lo}")

    def _grid(self, case: Case) -> np.ndarray:
        return shaft_profile_grid(self.name, case)

    def outputs(self, case: Case, numerics: Numerics) -> tuple[OutputSpec, ...]:
        nx = len(self._grid(case))
        n_levels = len(case.geometry.evaluation_levels)  # type: ignore[union-attr]
        return (
            _profiles_spec(n_levels, nx),
            OutputSpec("discharge_m3_s", (), "m3/s", "bulk volume discharge at the case depth"),
            OutputSpec("discharge_kg_s", (), "kg/s", "mass discharge at the case depth"),
            OutputSpec(
                "rtd_mean_s",
                (),
                "s",
                "flux-weighted mean residence time, fill height to outlet (as the FEM)",
            ),
            OutputSpec("rtd_cv", (), "-", "flux-weighted coefficient of variation of it"),
            *_rtd_quantile_specs(),
            OutputSpec(
                "rtd_arrived_fraction",
                (),
                "-",
                "flux fraction of the surface tracers that left in the run",
            ),
            OutputSpec("continuity_error", (), "-", "largest relative level-flux error"),
            OutputSpec("steady_time_s", (), "s", "simulated time from opening to steady flow"),
            OutputSpec("n_particles", (), "-", "particles simulated"),
            OutputSpec("wall_s_per_simulated_s", (), "s/s", "cost of one simulated second"),
            OutputSpec(
                "level_pressure_Pa",
                (n_levels,),
                "Pa",
                "coupled gas pressure at each level against the bed surface (row mean; "
                "zero without gas)",
            ),
            OutputSpec("dp_total_Pa", (), "Pa", "largest level pressure: gas pressure drop"),
        )

    def grids(self, case: Case, numerics: Numerics) -> dict[str, np.ndarray]:
        return shaft_grids(self.name, case)

    def solve(self, case: Case, numerics: Numerics, seed: int) -> SolveOutput:
        import dem_core as dc
        from rom.engines.dem_shaft import ShaftReduction, SteadyCriterion, run_shaft

        nm = dict(numerics)
        red = ShaftReduction(
            **{k: nm.pop(k) for k in ("depth_d", "coarse", "front_back", "refill") if k in nm}
        )
        crit = SteadyCriterion(
            **{k: nm.pop(k) for k in ("window_s", "windows", "tolerance") if k in nm}
        )
        spc = int(nm.pop("steps_per_collision", 20))
        r = run_shaft(
            case,
            red,
            sim_time_s=float(nm.pop("sim_time_s", 6.0)),
            steady=crit,
            numerics=dc.Numerics(steps_per_collision=spc),
            threads=int(nm.pop("threads", 1)),
            seed=seed % 2**31,
        )
        vals = {
            "profiles_m_s": r.profiles_m_s,
            "discharge_m3_s": r.discharge_m3_s,
            "discharge_kg_s": r.discharge_kg_s,
            "rtd_mean_s": r.rtd_mean_s,
            "rtd_cv": r.rtd_cv,
            "rtd_arrived_fraction": r.rtd_arrived_fraction,
            "rtd_p10_s": r.rtd_p10_s,
            "rtd_p50_s": r.rtd_p50_s,
            "rtd_p90_s": r.rtd_p90_s,
            "continuity_error": r.continuity_error,
            "steady_time_s": r.steady_time_s,
            "n_particles": float(r.n_particles),
            "wall_s_per_simulated_s": r.wall_s_per_simulated_s,
            "level_pressure_Pa": r.level_pressure_Pa,
            "dp_total_Pa": float(np.max(r.level_pressure_Pa)) if r.level_pressure_Pa.size else 0.0,
        }
        prov = {
            "reduction": repr(red),
            "steady_criterion": repr(crit),
            "dt_s": str(r.provenance["inputs"]["dt_s"]),
            "steady": str(r.steady),  # type: ignore[index]
            "jammed": str(r.jammed),
            "settle_time_s": str(r.settle_time_s),
            "bulk_density_kg_m3": str(r.bulk_density_kg_m3),
            "beverloo_size_factor": str(r.beverloo_size_factor),
        }
        return SolveOutput({k: np.asarray(v, dtype=float) for k, v in vals.items()}, prov)


def _mesh_hash(solid: object) -> str:
    """SHA-256 of the mesh points and triangles actually used."""
    import hashlib

    mesh = getattr(solid, "mesh", None)
    if mesh is None:
        return ""
    h = hashlib.sha256(np.ascontiguousarray(mesh.p).tobytes())
    h.update(np.ascontiguousarray(mesh.t).tobytes())
    return h.hexdigest()


#: Registered solvers by name.
SOLVERS: dict[str, Solver] = {
    "closed_form": ClosedFormSolver(),
    "kinematic": KinematicSolver(),
    "fem": FemSolver(),
    "dem_tube": DemTubeSolver(),
    "dem_shaft": DemShaftSolver(),
}


def get_solver(name: str) -> Solver:
    """The registered solver ``name`` (ValueError listing the registered ones otherwise)."""
    if name not in SOLVERS:
        raise ValueError(f"solver {name!r} is not one of {', '.join(SOLVERS)}")
    return SOLVERS[name]
