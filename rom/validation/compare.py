"""Model versus full solver: FEM against DEM on the same case, and FEM calibration to a DEM run.

The continuum model is only worth its speed if its profiles follow the particle-scale truth, so
before trusting a continuum calibration a user runs both solvers on one case and looks at the
differences per evaluation level, with the centre and the near-wall band apart (the reports'
largest model errors sit near the walls).

Conventions:

* Both solvers write descent profiles on the same folded x grid
(:func:`rom.engines.fem_run.profile_grid`)
  and the case's evaluation levels; points inside internals are NaN in either and are left out.
* The FEM imposes the discharge, the DEM predicts it. By default the FEM of a comparison runs at
  the DEM's discharge (``match_discharge``), so that the profile differences are differences of
  shape and partition, and the discharge row compares the DEM with the case's own FEM discharge
  (the operating point's value or the Beverloo slot estimate).
* The near-wall band is :data:`WALL_BAND_DIAMETERS` particle diameters wide (PARDEM: the
  near-wall solid velocity is over-predicted in a layer of about 5 d).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rom.case import Case, CaseError, ShaftGeometry
from rom.provenance import provenance


class CompareError(ValueError):
    """A comparison cannot be made (e.g. the DEM outlet jammed); the message says why."""


#: Width of the near-wall band in particle diameters (d50 of the case material) [-].
WALL_BAND_DIAMETERS = 5.0


@dataclass(frozen=True)
class ProfileSet:
    """Descent profiles and bulk figures of one solver run on one case (SI).

    Attributes
    ----------
    solver : str
        ``"fem"``, ``"dem"`` or another label.
    level_names : tuple of str
    level_z_m : numpy.ndarray, shape (L,)
    x_m : numpy.ndarray, shape (nx,)
        Folded distance from the axis [m].
    profiles_m_s : numpy.ndarray, shape (L, nx)
        Downward velocity [m/s]; NaN where the solver has no material (internals).
    discharge_m3_s : float
        Bulk volume discharge at the rig depth [m^3/s].
    rtd_mean_s, rtd_cv : float
        Mean residence time [s] and its coefficient of variation [-].
    half_width_m : float
        Half width of the shaft [m].
    provenance : dict
    rtd_quantiles_s : tuple of float
        Flux-weighted 10 %, 50 % and 90 % quantiles of the residence time [s] (NaN: unknown).
    """

    solver: str
    level_names: tuple[str, ...]
    level_z_m: np.ndarray
    x_m: np.ndarray
    profiles_m_s: np.ndarray
    discharge_m3_s: float
    rtd_mean_s: float
    rtd_cv: float
    half_width_m: float
    provenance: dict = field(default_factory=dict)
    rtd_quantiles_s: tuple[float, float, float] = (math.nan, math.nan, math.nan)

    def __post_init__(self) -> None:
        p = np.asarray(self.profiles_m_s, dtype=float)
        if p.shape != (len(self.level_names), len(self.x_m)):
            raise ValueError(
                f"{self.solver}: profiles of shape {p.shape}, expected "
                f"({len(self.level_names)} levels, {len(self.x_m)} grid points)"
            )


def fem_profiles(
    case: Case, *, mesh_size_m: float | None = None, yield_pressure: str = "solved"
) -> ProfileSet:
    """Run the FEM on ``case`` and return its :class:`ProfileSet`.

    ``yield_pressure``: the mean stress in the yield stress, ``"solved"`` (the default) or
    ``"lithostatic"`` (:func:`rom.engines.fem_run.run_fem`).
    """
    from rom.engines.fem_run import run_fem

    run = run_fem(case, mesh_size_m=mesh_size_m, yield_pressure=yield_pressure)
    solid = run.solid
    return ProfileSet(
        solver="fem",
        level_names=tuple(n for n, _ in run.levels),
        level_z_m=np.array([z for _, z in run.levels]),
        x_m=np.asarray(run.x_m),
        profiles_m_s=np.asarray(run.profiles_m_s),
        discharge_m3_s=float(run.discharge_m3_s),
        rtd_mean_s=float(run.rtd_mean_s),
        rtd_cv=float(run.rtd_cv),
        rtd_quantiles_s=(float(run.rtd_p10_s), float(run.rtd_p50_s), float(run.rtd_p90_s)),
        half_width_m=0.5 * case.geometry.width_m,
        provenance={
            "case_hash": case.hash,
            "mesh_size_m": mesh_size_m,
            "yield_pressure": yield_pressure,
            "dofs": int(getattr(solid, "dofs", 0) or 0),
            "iterations": int(getattr(solid, "iterations", 0) or 0),
            "discharge_source": run.discharge_source,
            "wall_s": round(run.wall_s, 3),
            "rheology": dataclasses.asdict(case.material.rheology),
        },
    )


def dem_profiles(case: Case, reduction=None, **run_kwargs) -> ProfileSet:
    """Run the DEM shaft (:func:`rom.engines.dem_shaft.run_shaft`) and return its
    :class:`ProfileSet`.

    Raises CompareError when the outlet jammed or did not flow (the profiles would be empty).
    """
    from rom.engines.dem_shaft import run_shaft

    run = run_shaft(case, reduction, **run_kwargs)
    if run.jammed or not (math.isfinite(run.discharge_m3_s) and run.discharge_m3_s > 0.0):
        raise CompareError(
            f"the DEM outlet jammed or did not flow at {1e3 * case.operating.slide_opening_m:.0f} "
            "mm: use a larger opening or a smaller coarse factor"
        )
    return ProfileSet(
        solver="dem",
        level_names=tuple(n for n, _ in run.levels),
        level_z_m=np.array([z for _, z in run.levels]),
        x_m=np.asarray(run.x_m),
        profiles_m_s=np.asarray(run.profiles_m_s),
        discharge_m3_s=float(run.discharge_m3_s),
        rtd_mean_s=float(run.rtd_mean_s),
        rtd_cv=float(run.rtd_cv),
        rtd_quantiles_s=(float(run.rtd_p10_s), float(run.rtd_p50_s), float(run.rtd_p90_s)),
        half_width_m=0.5 * case.geometry.width_m,
        provenance={
            **run.provenance,
            "n_particles": run.n_particles,
            "wall_s": run.wall_s,
            "steady": run.steady,
            "steady_time_s": run.steady_time_s,
            "continuity_error": run.continuity_error,
        },
    )


def with_discharge(case: Case, discharge_m3_s: float) -> Case:
    """``case`` with the operating point's discharge set to ``discharge_m3_s`` [m^3/s]."""
    if not (math.isfinite(discharge_m3_s) and discharge_m3_s > 0.0):
        raise ValueError(f"discharge must be finite and positive, got {discharge_m3_s} m3/s")
    op = dataclasses.replace(
        case.operating, discharge_rate_m3_s=float(discharge_m3_s), discharge_model=None
    )
    return case.with_(operating=op)


def with_rheology(case: Case, **changes: float) -> Case:
    """``case`` with rheology fields replaced (names of :class:`rom.case.Rheology`); the
    pseudo-field :data:`WALL_FRICTION_FIELD` sets the angle of the steel walls instead."""
    changes = dict(changes)
    angle = changes.pop(WALL_FRICTION_FIELD, None)
    if angle is not None:
        walls = _walls(case)
        case = case.with_(
            walls=dataclasses.replace(walls, **{f"{k}_rad": float(angle) for k in STEEL_WALL_KINDS})
        )
    if not changes:
        return case
    rh = dataclasses.replace(case.material.rheology, **changes)
    return case.with_(material=dataclasses.replace(case.material, rheology=rh))


def _walls(case: Case):
    """The case's wall friction (its own or the built-in table of its material)."""
    from rom.engines.fem_bridge import case_walls

    walls, why = case_walls(case)
    if walls is None:
        raise CompareError(f"the wall friction cannot be calibrated: {why}")
    return walls


def _start_value(case: Case, field_name: str) -> float:
    if field_name == WALL_FRICTION_FIELD:
        return float(_walls(case).side_wall_rad)
    return float(getattr(case.material.rheology, field_name))


# ---------------------------------------------------------------------------------------------
# Differences
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BandError:
    """Profile difference ``model - reference`` on one level and band."""

    level: str
    z_m: float
    band: str
    n_points: int
    rms_m_s: float
    max_abs_m_s: float
    rel_rms: float
    mean_reference_m_s: float
    mean_model_m_s: float


@dataclass(frozen=True)
class Comparison:
    """Model against reference: per-level band errors, discharge and residence time."""

    reference: ProfileSet
    model: ProfileSet
    wall_band_m: float
    bands: tuple[BandError, ...]
    rel_l2: float
    discharge_reference_m3_s: float
    discharge_model_m3_s: float
    rtd: dict[str, float]

    def table(self) -> list[dict[str, object]]:
        """One row per level and band."""
        return [dataclasses.asdict(b) for b in self.bands]

    def summary(self) -> dict[str, object]:
        """JSON-ready summary (SI)."""
        q_ref, q_mod = self.discharge_reference_m3_s, self.discharge_model_m3_s
        return {
            "reference": self.reference.solver,
            "model": self.model.solver,
            "wall_band_m": self.wall_band_m,
            "profile_rel_l2": self.rel_l2,
            "bands": self.table(),
            "discharge": {
                f"{self.reference.solver}_m3_s": q_ref,
                f"{self.model.solver}_m3_s": q_mod,
                "rel_diff": (q_mod - q_ref) / q_ref if q_ref > 0 else math.nan,
            },
            "residence_time": self.rtd,
            "provenance": {
                self.reference.solver: self.reference.provenance,
                self.model.solver: self.model.provenance,
            },
        }


def _check_same_grid(a: ProfileSet, b: ProfileSet) -> None:
    if a.level_names != b.level_names:
        raise ValueError(f"levels differ: {a.level_names} ({a.solver}) vs {b.level_names}")
    if a.x_m.shape != b.x_m.shape or not np.allclose(a.x_m, b.x_m, atol=1e-9):
        raise ValueError(f"x grids differ between {a.solver} and {b.solver}")


def profile_rel_l2(model: ProfileSet, reference: ProfileSet) -> float:
    """``||v_model - v_ref|| / ||v_ref||`` over every point finite in both [-]."""
    _check_same_grid(model, reference)
    a, b = np.asarray(model.profiles_m_s), np.asarray(reference.profiles_m_s)
    ok = np.isfinite(a) & np.isfinite(b)
    if not ok.any():
        raise ValueError("no grid point is finite in both profile sets")
    return float(np.linalg.norm(a[ok] - b[ok]) / np.linalg.norm(b[ok]))


def compare(
    reference: ProfileSet,
    model: ProfileSet,
    *,
    wall_band_m: float,
    discharge_model_m3_s: float | None = None,
) -> Comparison:
    """Differences of ``model`` against ``reference`` per level, centre and near-wall bands.

    Parameters
    ----------
    reference, model : ProfileSet
        On the same levels and x grid.
    wall_band_m : float
        Width of the near-wall band [m] (points with ``x > W - wall_band_m``).
    discharge_model_m3_s : float, optional
        The model's own discharge when its profiles were run at the reference's (default: the
        model's ``discharge_m3_s``).
    """
    _check_same_grid(reference, model)
    if not 0.0 < wall_band_m < reference.half_width_m:
        raise ValueError(f"wall band {wall_band_m} m must lie in (0, {reference.half_width_m}) m")
    x = reference.x_m
    near = x > reference.half_width_m - wall_band_m
    bands = []
    for i, (name, z) in enumerate(zip(reference.level_names, reference.level_z_m, strict=True)):
        r, m = reference.profiles_m_s[i], model.profiles_m_s[i]
        for band, sel in (("all", np.ones_like(near)), ("centre", ~near), ("near_wall", near)):
            ok = sel & np.isfinite(r) & np.isfinite(m)
            if not ok.any():
                continue
            d = m[ok] - r[ok]
            rms = float(np.sqrt(np.mean(d * d)))
            mean_ref = float(np.mean(np.abs(r[ok])))
            bands.append(
                BandError(
                    level=name,
                    z_m=float(z),
                    band=band,
                    n_points=int(ok.sum()),
                    rms_m_s=rms,
                    max_abs_m_s=float(np.max(np.abs(d))),
                    rel_rms=rms / mean_ref if mean_ref > 0 else math.nan,
                    mean_reference_m_s=float(np.mean(r[ok])),
                    mean_model_m_s=float(np.mean(m[ok])),
                )
            )
    q_mod = model.discharge_m3_s if discharge_model_m3_s is None else discharge_model_m3_s
    rtd = {
        f"{reference.solver}_mean_s": reference.rtd_mean_s,
        f"{model.solver}_mean_s": model.rtd_mean_s,
        f"{reference.solver}_cv": reference.rtd_cv,
        f"{model.solver}_cv": model.rtd_cv,
    }
    for p, t_ref, t_mod in zip(
        (10, 50, 90), reference.rtd_quantiles_s, model.rtd_quantiles_s, strict=True
    ):
        rtd[f"{reference.solver}_p{p}_s"] = float(t_ref)
        rtd[f"{model.solver}_p{p}_s"] = float(t_mod)
    return Comparison(
        reference=reference,
        model=model,
        wall_band_m=float(wall_band_m),
        bands=tuple(bands),
        rel_l2=profile_rel_l2(model, reference),
        discharge_reference_m3_s=float(reference.discharge_m3_s),
        discharge_model_m3_s=float(q_mod),
        rtd=rtd,
    )


def default_wall_band_m(case: Case) -> float:
    """:data:`WALL_BAND_DIAMETERS` times the case material's d50 [m]."""
    return WALL_BAND_DIAMETERS * case.material.d50_m


# ---------------------------------------------------------------------------------------------
# Calibration of the continuum rheology to a reference run
# ---------------------------------------------------------------------------------------------

#: Pseudo-field of :data:`CALIBRATION_PARAMETERS` for the wall-friction angle of the steel walls.
WALL_FRICTION_FIELD = "walls.steel_rad"
#: Wall kinds whose angle the ``wall_friction`` parameter sets.
STEEL_WALL_KINDS = ("side_wall", "hopper", "internal", "slide")

#: Calibratable parameters: Rheology field (or the walls' pseudo-field), bounds and whether
#: fitted in log space.
CALIBRATION_PARAMETERS: dict[str, tuple[str, float, float, bool]] = {
    "friction_angle": (
        "internal_friction_angle_rad",
        math.radians(15.0),
        math.radians(55.0),
        False,
    ),
    "plastic_viscosity": ("plastic_viscosity_Pa_s", 0.1, 1.0e3, True),
    "papanastasiou": ("papanastasiou_m_s", 10.0, 1.0e4, True),
    "wall_slip": ("wall_slip_length_m", 1.0e-4, 1.0, True),
    # the Coulomb wall-friction angle of the steel walls (side walls, hopper, internals, slide
    # plates; the plates keep theirs): with Coulomb walls the slip length is only the
    # regularisation length and moves the profiles little, the wall friction is what acts
    "wall_friction": (WALL_FRICTION_FIELD, math.radians(5.0), math.radians(40.0), False),
}


#: Change of the relative profile misfit across a parameter's whole range below which the
#: parameter counts as not identifiable from the profiles [-].
IDENTIFIABLE_SENSITIVITY = 0.01
#: Ends (in the scaled range [0, 1]) at which each parameter is tried alone.
OAT_ENDS = (0.05, 0.95)
#: Step (in the scaled range) of the local sensitivity at the optimum.
LOCAL_STEP = 0.02


@dataclass(frozen=True)
class Calibration:
    """Result of :func:`calibrate_fem`."""

    parameters: dict[str, float]
    start: dict[str, float]
    error_before: float
    error_after: float
    n_solves: int
    failed_solves: int
    wall_s: float
    history: tuple[tuple[dict[str, float], float], ...]
    sensitivity: dict[str, float] = field(default_factory=dict)
    not_identifiable: tuple[str, ...] = ()

    def calibrated_case(self, case: Case) -> Case:
        """``case`` with the calibrated rheology."""
        fields = {CALIBRATION_PARAMETERS[k][0]: v for k, v in self.parameters.items()}
        return with_rheology(case, **fields)

    def summary(self) -> dict[str, object]:
        """The calibration block of ``compare.json`` (no history)."""
        return {
            "parameters": self.parameters,
            "start": self.start,
            "error_before": self.error_before,
            "error_after": self.error_after,
            "sensitivity": self.sensitivity,
            "not_identifiable": list(self.not_identifiable),
            "n_solves": self.n_solves,
            "failed_solves": self.failed_solves,
            "wall_s": self.wall_s,
        }


class _BudgetSpent(Exception):
    """The calibration used its ``max_solves``."""


def _check_names(names: Sequence[str]) -> None:
    bad = [n for n in names if n not in CALIBRATION_PARAMETERS]
    if bad or not names:
        raise ValueError(
            f"calibration parameters {list(names)}: each must be one of "
            f"{sorted(CALIBRATION_PARAMETERS)} and at least one is needed"
        )


def calibrate_fem(
    case: Case,
    target: ProfileSet,
    *,
    parameters: Sequence[str] = ("papanastasiou", "wall_friction"),
    mesh_size_m: float | None = None,
    max_solves: int = 40,
    progress: Callable[[int, float], None] | None = None,
    yield_pressure: str = "solved",
) -> Calibration:
    """Fit the FEM's rheology to the profiles of ``target`` (e.g. a DEM run of ``case``).

    The FEM runs at the target's discharge; the misfit is :func:`profile_rel_l2`, in the scaled
    parameter space (log for the viscosity, regularisation and slip length). Three stages share
    ``max_solves``: each parameter alone at both ends of its range from the case's rheology
    (its sensitivity, ``Calibration.sensitivity``), a scrambled Sobol design over the box, and
    bounded least squares (scipy ``least_squares``, trust region reflective) from the best point
    seen; the best evaluated point is returned. A FEM solve that does not converge counts as a
    large misfit (it is recorded in ``failed_solves``), so the fit steers away from it instead
    of stopping. ``yield_pressure`` as in :func:`fem_profiles`; with ``"lithostatic"`` and
    walls whose traction scales with sin(phi) (Navier slip-layer walls) the friction angle only
    scales the viscosity and is flagged as not identifiable; Coulomb walls make it identifiable.
    """
    from scipy.optimize import least_squares

    from fem_core.errors import ConvergenceError

    _check_names(parameters)
    if max_solves < 4 * len(parameters) + 3:
        raise ValueError(
            f"max_solves = {max_solves} is too small for {len(parameters)} parameters "
            f"(at least {4 * len(parameters) + 3})"
        )
    base = with_discharge(case, target.discharge_m3_s)
    specs = [CALIBRATION_PARAMETERS[n] for n in parameters]

    def to_u(values: Sequence[float]) -> np.ndarray:
        return np.array(
            [
                (math.log(v) - math.log(lo)) / (math.log(hi) - math.log(lo))
                if log
                else (v - lo) / (hi - lo)
                for v, (_, lo, hi, log) in zip(values, specs, strict=True)
            ]
        )

    def from_u(u: np.ndarray) -> dict[str, float]:
        out = {}
        for name, ui, (_, lo, hi, log) in zip(parameters, u, specs, strict=True):
            ui = float(np.clip(ui, 0.0, 1.0))
            out[name] = (
                math.exp(math.log(lo) + ui * (math.log(hi) - math.log(lo)))
                if log
                else lo + ui * (hi - lo)
            )
        return out

    start_vals = [float(np.clip(_start_value(case, f), lo, hi)) for f, lo, hi, _ in specs]
    ref = np.asarray(target.profiles_m_s)
    scale = float(np.linalg.norm(ref[np.isfinite(ref)]))
    history: list[tuple[dict[str, float], float]] = []
    vectors: list[np.ndarray] = []  # the residual of each entry of history
    failed = [0]
    t0 = time.perf_counter()

    def residual(u: np.ndarray) -> np.ndarray:
        vals = from_u(u)
        trial = with_rheology(base, **{CALIBRATION_PARAMETERS[k][0]: v for k, v in vals.items()})
        try:
            run = fem_profiles(trial, mesh_size_m=mesh_size_m, yield_pressure=yield_pressure)
        except ConvergenceError:
            failed[0] += 1
            history.append((vals, math.inf))
            vectors.append(np.full(ref.size, 1.0 / math.sqrt(ref.size)))
            return vectors[-1]
        d = np.asarray(run.profiles_m_s) - ref
        d = np.where(np.isfinite(d), d, 0.0).ravel() / scale
        err = float(np.linalg.norm(d))
        history.append((vals, err))
        vectors.append(d)
        if progress is not None:
            progress(len(history), err)
        return d

    def budgeted(u: np.ndarray) -> np.ndarray:
        if len(history) >= max_solves - k:
            raise _BudgetSpent
        return residual(u)

    u0 = to_u(start_vals)
    r0 = residual(u0)
    if failed[0]:
        raise ValueError("the FEM does not converge at the case's own rheology: cannot calibrate")
    k = len(parameters)
    # global stage 1: each parameter alone at both ends of its range (its sensitivity over the
    # whole range, where a local derivative can vanish: m_p deep in the plastic limit)
    span = {}
    for i, name in enumerate(parameters):
        errs = []
        for end in (OAT_ENDS[0], OAT_ENDS[1]):
            u = u0.copy()
            u[i] = end
            errs.append(float(np.linalg.norm(residual(u))))
        errs.append(float(np.linalg.norm(r0)))
        span[name] = max(errs) - min(errs)
    # global stage 2: a scrambled Sobol design over the box, then local least squares from the
    # best point seen; the best evaluated point is kept, not the optimiser's last iterate
    from scipy.stats import qmc

    n_sobol = min(2 ** math.ceil(math.log2(4 * k)), max(0, max_solves - 3 * k - 1 - 2 * (k + 1)))
    if n_sobol > 0:
        for u in qmc.Sobol(k, scramble=True, seed=0).random(n_sobol):
            residual(u)
    finite = [(v, e) for v, e in history if math.isfinite(e)]
    best_vals, _ = min(finite, key=lambda ve: ve[1])
    left = max_solves - len(history) - k  # k solves kept for the local sensitivity at the end
    if left >= k + 1:
        try:
            least_squares(
                budgeted,
                to_u(list(best_vals.values())),
                bounds=(0.0, 1.0),
                method="trf",
                diff_step=0.02,
            )
        except _BudgetSpent:
            pass
    i_best = int(np.argmin([e for _, e in history]))
    # local sensitivity at the best point: misfit change over a tenth of each range, linearised
    u_best = to_u(list(history[i_best][0].values()))
    r_best = vectors[i_best]
    sens = {}
    for i, name in enumerate(parameters):
        h = LOCAL_STEP if u_best[i] + LOCAL_STEP <= 1.0 else -LOCAL_STEP
        u = u_best.copy()
        u[i] += h
        local = float(np.linalg.norm(residual(u) - r_best)) / abs(h)
        # a parameter that moves the relative misfit by less than IDENTIFIABLE_SENSITIVITY over
        # its whole range from the start and over a tenth of it at the optimum cannot be
        # calibrated from these profiles (e.g. the friction angle when the yield stress scales
        # a lithostatic pressure: a uniform viscosity factor leaves a flux-driven Stokes flow
        # unchanged)
        sens[name] = max(span[name], 0.1 * local)
    finite = [(v, e) for v, e in history if math.isfinite(e)]
    best_vals, best_err = min(finite, key=lambda ve: ve[1])
    return Calibration(
        parameters=best_vals,
        start=from_u(u0),
        error_before=float(np.linalg.norm(r0)),
        error_after=float(best_err),
        n_solves=len(history),
        failed_solves=failed[0],
        wall_s=time.perf_counter() - t0,
        history=tuple(history),
        sensitivity=sens,
        not_identifiable=tuple(n for n, v in sens.items() if v < IDENTIFIABLE_SENSITIVITY),
    )


# ---------------------------------------------------------------------------------------------
# Output
# ---------------------------------------------------------------------------------------------


def write_comparison(out: Path, comparison: Comparison, *, extra: dict | None = None) -> dict:
    """``compare.csv`` (per level and band), ``compare.json`` and ``compare.png`` in ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = comparison.table()
    with (out / "compare.csv").open("w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    summary = comparison.summary()
    if extra:
        summary.update(extra)
    summary["provenance_run"] = provenance(kind="compare")
    (out / "compare.json").write_text(json.dumps(summary, indent=2, default=_json_default) + "\n")
    plot_comparison(out / "compare.png", comparison)
    return summary


def _json_default(o: object) -> object:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def plot_comparison(path: Path, comparison: Comparison) -> None:
    """Profiles of both solvers per level and their difference (mm/s)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ref, mod = comparison.reference, comparison.model
    n = len(ref.level_names)
    fig, axes = plt.subplots(2, n, figsize=(3.2 * n, 5.5), squeeze=False, sharex=True)
    x_mm = 1e3 * ref.x_m
    edge = 1e3 * (ref.half_width_m - comparison.wall_band_m)
    for i, name in enumerate(ref.level_names):
        top, bot = axes[0, i], axes[1, i]
        top.plot(x_mm, 1e3 * ref.profiles_m_s[i], "o-", ms=3, label=ref.solver)
        top.plot(x_mm, 1e3 * mod.profiles_m_s[i], "s--", ms=3, label=mod.solver)
        bot.plot(x_mm, 1e3 * (mod.profiles_m_s[i] - ref.profiles_m_s[i]), "k.-")
        for ax in (top, bot):
            ax.axvspan(edge, 1e3 * ref.half_width_m, color="0.9", zorder=0)
        top.set_title(f"{name} (z = {ref.level_z_m[i]:.2f} m)", fontsize=9)
        bot.axhline(0.0, color="0.5", lw=0.8)
        bot.set_xlabel("distance from axis [mm]")
    axes[0, 0].set_ylabel("descent velocity [mm/s]")
    axes[1, 0].set_ylabel(f"{mod.solver} - {ref.solver} [mm/s]")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(
        f"{mod.solver} against {ref.solver}: rel. L2 {comparison.rel_l2:.3f}; grey: near-wall band",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def require_shaft(case: Case) -> ShaftGeometry:
    """The case's shaft geometry, or a clear error."""
    if not isinstance(case.geometry, ShaftGeometry):
        raise CaseError("compare needs a shaft case (the tube rig has no descent profiles)")
    return case.geometry


__all__ = [
    "CALIBRATION_PARAMETERS",
    "WALL_BAND_DIAMETERS",
    "BandError",
    "Calibration",
    "CompareError",
    "Comparison",
    "ProfileSet",
    "calibrate_fem",
    "compare",
    "default_wall_band_m",
    "dem_profiles",
    "fem_profiles",
    "plot_comparison",
    "profile_rel_l2",
    "with_discharge",
    "with_rheology",
    "write_comparison",
]


def run_comparison(
    case: Case,
    reduction: object,
    out_dir: Path,
    *,
    sim_time_s: float,
    seed: int = 0,
    threads: int = 1,
    mesh_size_m: float | None = None,
    calibrate: Sequence[str] = (),
    max_solves: int = 30,
    holdout_opening_m: float | None = None,
    dem_progress: Callable[[str], tuple[Callable | None, Callable[[], None]]] | None = None,
    calibration_progress: Callable[[int, float], None] | None = None,
    log: Callable[[str], None] = lambda _msg: None,
) -> tuple[Comparison, dict]:
    """The ``shaftrom compare`` workflow: DEM and FEM on one case, optionally calibrated.

    Runs the DEM (``reduction``, a :class:`rom.engines.dem_shaft.ShaftReduction`), the FEM at
    the case's own discharge and at the DEM's, compares them and writes ``out_dir``. With
    ``calibrate`` (parameter names of :data:`CALIBRATION_PARAMETERS`) the FEM rheology is fitted
    to the DEM profiles; with ``holdout_opening_m`` the error before and after is reported on a
    second opening that the fit never saw (its DEM run is separate). ``dem_progress(label)``
    returns a progress callback and a closer for each DEM run; ``calibration_progress(n, error)``
    is called after each calibration solve; ``log`` receives the stage lines.
    Returns the comparison and the summary written to ``compare.json``.
    """

    def run_dem(c: Case, label: str) -> ProfileSet:
        prog, close = dem_progress(label) if dem_progress is not None else (None, lambda: None)
        try:
            return dem_profiles(
                c, reduction, sim_time_s=sim_time_s, seed=seed, threads=threads, progress=prog
            )
        finally:
            close()

    band = default_wall_band_m(case)
    dem = run_dem(case, f"DEM {1e3 * case.operating.slide_opening_m:.0f} mm")
    log(
        f"DEM: discharge {dem.discharge_m3_s * 1e3:.3f} dm3/s, "
        f"{dem.provenance['n_particles']} particles, "
        f"{dem.provenance['wall_s']:.0f} s wall"
    )
    fem_own = fem_profiles(case, mesh_size_m=mesh_size_m)
    fem = fem_profiles(with_discharge(case, dem.discharge_m3_s), mesh_size_m=mesh_size_m)
    cmp = compare(dem, fem, wall_band_m=band, discharge_model_m3_s=fem_own.discharge_m3_s)
    extra: dict[str, object] = {
        "case": case.name,
        "case_hash": case.hash,
        "reduction": dataclasses.asdict(reduction),
        "fem_discharge_source": fem_own.provenance.get("discharge_source"),
    }
    if calibrate:
        log(f"calibrating {', '.join(calibrate)} to the DEM profiles ...")
        cal = calibrate_fem(
            case,
            dem,
            parameters=tuple(calibrate),
            mesh_size_m=mesh_size_m,
            max_solves=max_solves,
            progress=calibration_progress,
        )
        block = cal.summary()
        if holdout_opening_m is not None:
            op2 = dataclasses.replace(case.operating, slide_opening_m=holdout_opening_m)
            case2 = case.with_(operating=op2)
            dem2 = run_dem(case2, f"DEM {1e3 * holdout_opening_m:.0f} mm (held out)")
            before = fem_profiles(
                with_discharge(case2, dem2.discharge_m3_s), mesh_size_m=mesh_size_m
            )
            after = fem_profiles(
                with_discharge(cal.calibrated_case(case2), dem2.discharge_m3_s),
                mesh_size_m=mesh_size_m,
            )
            block["holdout"] = {
                "slide_opening_m": op2.slide_opening_m,
                "error_before": profile_rel_l2(before, dem2),
                "error_after": profile_rel_l2(after, dem2),
                "dem_discharge_m3_s": dem2.discharge_m3_s,
            }
            write_comparison(out_dir / "holdout_before", compare(dem2, before, wall_band_m=band))
            write_comparison(out_dir / "holdout_after", compare(dem2, after, wall_band_m=band))
        extra["calibration"] = block
    summary = write_comparison(out_dir, cmp, extra=extra)
    return cmp, summary


def write_summary_json(path: Path, summary: dict) -> None:
    """Write a comparison summary (numpy values and paths converted) to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(summary, indent=2, default=_json_default) + "\n")
