"""Sweep specifications: which parameters vary, how they are sampled, which solver runs.

A sweep spec is a TOML file (``datasets/specs/*.toml``)::

    name = "tube_closed_form"
    solver = "closed_form"          # a solver of rom.sweeps.solvers: "fem", "dem", "closed_form"
    case = "tube"                   # "demonstrator", "tube" or a case TOML (relative to the spec)
    material = "wood_12"            # optional: built-in base material
    samples = 32
    seed = 7
    sampler = "sobol"               # "sobol", "lhs" (scipy.stats.qmc) or "grid"

    [parameters.slide_opening_m]
    range = [0.08, 0.12]            # uniform; or log_range = [lo, hi]; or values = [...]
    [parameters.gas_flow_m3_s]
    range = [0.0, 0.12]

    [fixed]
    gas_temperature_K = 293.15

    [numerics]                      # passed to the solver, validated by it

    [limits]                        # optional: lift the caps on problem size
    samples = 100000                # most samples of one sweep (default :data:`DEFAULT_LIMITS`)
    profile_points = 10000          # most points of a solver's profile grid (numerics.nx)

Parameters are SI and named by :data:`PARAMETERS` (the keys say the unit). For ``grid``, each
ranged parameter needs ``points = n`` and the sample count is the product. The spec is checked
completely before anything runs: unknown keys, empty ranges, unknown materials, and every
sample's case is built (so an opening below the arching limit anywhere in the sweep is an
error that names the sample and the limit). Solver numerics with a physical meaning are
range-checked (:data:`NUMERICS_RANGES`), and problem sizes are capped (:data:`DEFAULT_LIMITS`,
lifted by the spec's ``[limits]`` table) before anything is built, so that a typo cannot
start a sweep of a billion samples.
"""

from __future__ import annotations

import math
import tomllib
import warnings
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.stats import qmc

from rom.case import Case, CaseError, ContactParameters, QuantilePSD
from rom.case.codec import CaseFormatError, content_hash

SAMPLERS = ("sobol", "lhs", "grid")
TOP_KEYS = {
    "name",
    "solver",
    "case",
    "material",
    "samples",
    "seed",
    "sampler",
    "parameters",
    "fixed",
    "numerics",
    "description",
    "limits",
}
RANGE_KEYS = {"range", "log_range", "values", "points"}
#: Caps on problem size (lifted by the spec's ``[limits]`` table): samples of one sweep, and
#: points of a profile grid (``numerics.nx``).
DEFAULT_LIMITS = {"samples": 100_000, "profile_points": 10_000}
#: Plausible ranges of solver numerics with a physical meaning: (solver, key) -> (low, high,
#: what). Beverloo's C is 0.55-0.65 and k 1-3 in the literature (Nedderman 1992, ch. 10); the
#: kinematic diffusion length B is 1-3 particle diameters (Nedderman & Tuzun 1979).
NUMERICS_RANGES: dict[tuple[str, str], tuple[float, float, str]] = {
    ("closed_form", "beverloo_c"): (0.1, 2.0, "Beverloo discharge coefficient C"),
    ("closed_form", "beverloo_k"): (0.0, 5.0, "Beverloo empty-annulus constant k"),
    ("kinematic", "b_over_d"): (0.05, 50.0, "kinematic diffusion length B / d"),
}


class SpecError(ValueError):
    """A sweep spec is invalid; the message names the key and what is allowed."""


# --------------------------------------------------------------------------------------------
# Parameters: name -> how it changes a case
# --------------------------------------------------------------------------------------------


def _set_material(case: Case, **changes: object) -> Case:
    return case.with_(material=replace(case.material, **changes))


def _set_rheology(field: str) -> Callable[[Case, float], Case]:
    def apply(case: Case, value: float) -> Case:
        rh = case.material.rheology
        sources = tuple((k, v) for k, v in rh.sources if k != field) + ((field, "sweep"),)
        return _set_material(case, rheology=replace(rh, **{field: value}, sources=sources))

    return apply


def _set_contact(pair: str, field: str) -> Callable[[Case, float], Case]:
    attr = "contact_pp" if pair == "pp" else "contact_pw"

    def apply(case: Case, value: float) -> Case:
        cp: ContactParameters | None = getattr(case.material, attr)
        if cp is None:
            raise CaseError(
                f"material {case.material.name} has no {attr}: cannot vary {pair}_{field}"
            )
        return _set_material(case, **{attr: replace(cp, **{field: value}, source="sweep")})

    return apply


def _set_operating(field: str) -> Callable[[Case, float], Case]:
    def apply(case: Case, value: float) -> Case:
        return case.with_(operating=replace(case.operating, **{field: value}))

    return apply


def _set_geometry(field: str) -> Callable[[Case, float], Case]:
    def apply(case: Case, value: float) -> Case:
        return case.with_(geometry=replace(case.geometry, **{field: value}))

    return apply


def _set_d50(case: Case, value: float) -> Case:
    mat = case.material
    psd = mat.size_distribution
    if isinstance(psd, QuantilePSD):
        s = value / psd.d50_m
        psd = QuantilePSD(
            d50_m=value,
            d10_m=None if psd.d10_m is None else psd.d10_m * s,
            d90_m=None if psd.d90_m is None else psd.d90_m * s,
            d32_m=None if psd.d32_m is None else psd.d32_m * s,
        )
    elif psd is not None:
        raise CaseError("d50_m cannot be varied for a tabulated size distribution")
    return _set_material(case, d50_m=value, size_distribution=psd)


def _set_psd_width(case: Case, sigma: float) -> Case:
    """Log-normal width sigma of ln d around the current d50 (0: monodisperse)."""
    d50 = case.material.d50_m
    if sigma == 0.0:
        return _set_material(case, size_distribution=None)
    z = QuantilePSD.Z90
    psd = QuantilePSD(d50_m=d50, d10_m=d50 * math.exp(-z * sigma), d90_m=d50 * math.exp(z * sigma))
    return _set_material(case, size_distribution=psd)


def _set_scalar_material(field: str) -> Callable[[Case, float], Case]:
    def apply(case: Case, value: float) -> Case:
        return _set_material(case, **{field: value})

    return apply


#: Every parameter a sweep may vary or fix: name (SI unit in the name) -> case update.
PARAMETERS: dict[str, Callable[[Case, float], Case]] = {
    "d50_m": _set_d50,
    "psd_log_sigma": _set_psd_width,
    "particle_density_kg_m3": _set_scalar_material("particle_density_kg_m3"),
    "bulk_porosity": _set_scalar_material("bulk_porosity"),
    "sphericity": _set_scalar_material("sphericity"),
    "internal_friction_angle_rad": _set_rheology("internal_friction_angle_rad"),
    "plastic_viscosity_Pa_s": _set_rheology("plastic_viscosity_Pa_s"),
    "papanastasiou_m_s": _set_rheology("papanastasiou_m_s"),
    "wall_slip_length_m": _set_rheology("wall_slip_length_m"),
    **{
        f"{pair}_{f}": _set_contact(pair, f)
        for pair in ("pp", "pw")
        for f in (
            "friction",
            "collision_time_s",
            "restitution",
            "stiffness_ratio",
            "rolling_resistance",
        )
    },
    "slide_opening_m": _set_operating("slide_opening_m"),
    "gas_flow_m3_s": _set_operating("gas_flow_m3_s"),
    "gas_temperature_K": _set_operating("gas_temperature_K"),
    "gas_pressure_Pa": _set_operating("gas_pressure_Pa"),
    "discharge_rate_m3_s": _set_operating("discharge_rate_m3_s"),
    "hopper_panel_angle_rad": _set_geometry("hopper_panel_angle_rad"),
    "fill_height_m": _set_geometry("fill_height_m"),
}
#: Order in which parameters are applied: d50 before the PSD width built around it.
_ORDER = {name: i for i, name in enumerate(PARAMETERS)}
#: The categorical parameter that swaps the base material for a built-in one.
MATERIAL_PARAMETER = "material"
#: The case entry of a spec written by :meth:`SweepSpec.to_toml`: the case is stored beside it.
EMBEDDED_CASE = "embedded"


@dataclass(frozen=True)
class Parameter:
    """One varied parameter: a uniform or log-uniform range, or a list of values."""

    name: str
    low: float | None = None
    high: float | None = None
    log: bool = False
    values: tuple[float | str, ...] = ()
    points: int | None = None

    @property
    def categorical(self) -> bool:
        """True when the parameter takes listed values."""
        return bool(self.values)

    def from_unit(self, u: np.ndarray) -> list[float | str]:
        """Map unit-cube coordinates in [0, 1) to parameter values."""
        if self.categorical:
            k = len(self.values)
            return [self.values[min(int(x * k), k - 1)] for x in u]
        assert self.low is not None and self.high is not None
        if self.log:
            lo, hi = math.log(self.low), math.log(self.high)
            return [float(math.exp(lo + x * (hi - lo))) for x in u]
        return [float(self.low + x * (self.high - self.low)) for x in u]

    def grid(self) -> list[float | str]:
        """Grid values: the listed values, or ``points`` evenly spaced (log-spaced if log)."""
        if self.categorical:
            return list(self.values)
        assert self.points is not None and self.low is not None and self.high is not None
        if self.log:
            return [float(v) for v in np.geomspace(self.low, self.high, self.points)]
        return [float(v) for v in np.linspace(self.low, self.high, self.points)]


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep specification."""

    name: str
    solver: str
    case: Case
    parameters: tuple[Parameter, ...]
    fixed: tuple[tuple[str, float], ...]
    samples: int
    seed: int
    sampler: str
    numerics: tuple[tuple[str, object], ...]
    source_text: str = ""
    description: str = ""
    limits: tuple[tuple[str, int], ...] = ()

    @property
    def hash(self) -> str:
        """Content hash of everything that determines the samples and the solver settings."""
        return content_hash(
            {
                "name": self.name,
                "solver": self.solver,
                "case": self.case.hash,
                "parameters": [p.__dict__ for p in self.parameters],
                "fixed": list(self.fixed),
                "samples": self.samples,
                "seed": self.seed,
                "sampler": self.sampler,
                "numerics": [[k, v] for k, v in self.numerics],
            }
        )

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """Names of the varied parameters, in column order."""
        return tuple(p.name for p in self.parameters)

    def design(self) -> list[dict[str, float | str]]:
        """The sample points, deterministic for the seed: one mapping per sample."""
        d = len(self.parameters)
        if self.sampler == "grid":
            grids = [p.grid() for p in self.parameters]
            mesh = np.array(np.meshgrid(*[np.arange(len(g)) for g in grids], indexing="ij"))
            idx = mesh.reshape(d, -1).T
            return [
                {
                    p.name: grids[j][i]
                    for j, p, i in zip(range(d), self.parameters, row, strict=True)
                }  # noqa: E501
                for row in idx
            ]
        if self.sampler == "sobol":
            eng = qmc.Sobol(d, scramble=True, seed=self.seed)
            m = int(math.log2(self.samples))
            if 2**m == self.samples:
                u = eng.random_base2(m)
            else:
                # a count that is not a power of 2 loses Sobol' balance; it is the user's choice
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", UserWarning)
                    u = eng.random(self.samples)
        else:
            u = qmc.LatinHypercube(d, seed=self.seed).random(self.samples)
        cols = [p.from_unit(u[:, j]) for j, p in enumerate(self.parameters)]
        return [
            {p.name: cols[j][i] for j, p in enumerate(self.parameters)} for i in range(self.samples)
        ]

    def to_toml(self) -> str:
        """The spec as TOML; the base case is referred to as embedded (stored beside it)."""
        import tomli_w

        params: dict[str, dict[str, object]] = {}
        for p in self.parameters:
            if p.categorical:
                params[p.name] = {"values": list(p.values)}
            else:
                params[p.name] = {"log_range" if p.log else "range": [p.low, p.high]}
                if p.points is not None:
                    params[p.name]["points"] = p.points
        doc: dict[str, object] = {
            "name": self.name,
            "description": self.description,
            "solver": self.solver,
            "case": EMBEDDED_CASE,
            "seed": self.seed,
            "sampler": self.sampler,
        }
        if self.sampler != "grid":
            doc["samples"] = self.samples
        doc["parameters"] = params
        if self.fixed:
            doc["fixed"] = dict(self.fixed)
        if self.numerics:
            doc["numerics"] = dict(self.numerics)
        lifted = {k: v for k, v in self.limits if DEFAULT_LIMITS.get(k) != v}
        if lifted:
            doc["limits"] = lifted
        return tomli_w.dumps(doc)

    def case_for(self, point: dict[str, float | str]) -> Case:
        """The case of one sample: base case, then fixed values, then the sample's values."""
        from rom.measured.reader import builtin_material

        case = self.case
        values: dict[str, float | str] = dict(self.fixed)
        values.update(point)
        if MATERIAL_PARAMETER in values:
            case = case.with_(material=builtin_material(str(values.pop(MATERIAL_PARAMETER))))
        for name in sorted(values, key=_ORDER.__getitem__):
            case = PARAMETERS[name](case, float(values[name]))
        return case

    def cases(self) -> list[Case]:
        """Every sample's case (raises SpecError naming the first invalid sample)."""
        out = []
        for i, point in enumerate(self.design()):
            try:
                out.append(self.case_for(point))
            except CaseError as exc:
                shown = ", ".join(
                    f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in point.items()
                )
                raise SpecError(
                    f"{self.name}: sample {i} ({shown}) is not a valid case: {exc}"
                ) from exc
        return out


def _param(name: str, entry: object, sampler: str, where: str) -> Parameter:
    if name != MATERIAL_PARAMETER and name not in PARAMETERS:
        raise SpecError(
            f"{where}.{name}: unknown parameter; allowed: material, {', '.join(PARAMETERS)}"
        )
    if not isinstance(entry, dict):
        raise SpecError(f"{where}.{name}: expected a table with range, log_range or values")
    unknown = set(entry) - RANGE_KEYS
    if unknown:
        raise SpecError(
            f"{where}.{name}: unknown key(s) {', '.join(sorted(unknown))}; "
            f"allowed: {', '.join(sorted(RANGE_KEYS))}"
        )
    given = [k for k in ("range", "log_range", "values") if k in entry]
    if len(given) != 1:
        raise SpecError(f"{where}.{name}: give exactly one of range, log_range, values")
    points = entry.get("points")
    if points is not None and (not isinstance(points, int) or points < 2):
        raise SpecError(f"{where}.{name}.points = {points!r}: an integer >= 2 is needed")
    if given[0] == "values":
        vals = entry["values"]
        if not isinstance(vals, list) or not vals:
            raise SpecError(f"{where}.{name}.values must be a non-empty list")
        if name == MATERIAL_PARAMETER:
            if not all(isinstance(v, str) for v in vals):
                raise SpecError(f"{where}.material.values must be material names")
        elif not all(isinstance(v, int | float) and not isinstance(v, bool) for v in vals):
            raise SpecError(f"{where}.{name}.values must be numbers")
        return Parameter(
            name, values=tuple(float(v) if not isinstance(v, str) else v for v in vals)
        )
    if name == MATERIAL_PARAMETER:
        raise SpecError(f"{where}.material: a material takes values = [...], not a range")
    rng = entry[given[0]]
    if (
        not isinstance(rng, list)
        or len(rng) != 2
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in rng)
    ):
        raise SpecError(f"{where}.{name}.{given[0]} must be [low, high]")
    lo, hi = float(rng[0]), float(rng[1])
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        raise SpecError(
            f"{where}.{name}.{given[0]} = [{lo:g}, {hi:g}] is empty: high must exceed low"
        )
    log = given[0] == "log_range"
    if log and lo <= 0.0:
        raise SpecError(f"{where}.{name}.log_range needs low > 0, got {lo:g}")
    if sampler == "grid" and points is None:
        raise SpecError(f"{where}.{name}: the grid sampler needs points = n for a range")
    return Parameter(name, low=lo, high=hi, log=log, points=points)


def _limits(raw: object, origin: str) -> dict[str, int]:
    """The caps of a spec: :data:`DEFAULT_LIMITS` updated by its ``[limits]`` table."""
    if not isinstance(raw, dict):
        raise SpecError(f"{origin}: limits = {raw!r}: [limits] must be a table")
    unknown = set(raw) - set(DEFAULT_LIMITS)
    if unknown:
        raise SpecError(
            f"{origin}: limits: unknown key(s) {', '.join(sorted(unknown))}; "
            f"allowed: {', '.join(DEFAULT_LIMITS)}"
        )
    out = dict(DEFAULT_LIMITS)
    for k, v in raw.items():
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise SpecError(f"{origin}: limits.{k} = {v!r}: a positive integer is needed")
        out[k] = v
    return out


def _check_numerics_ranges(
    solver: str, numerics: dict[str, object], limits: dict[str, int], origin: str
) -> None:
    """Finite numbers, physical ranges of :data:`NUMERICS_RANGES`, the profile-grid cap."""
    for k, v in numerics.items():
        if isinstance(v, float) and not math.isfinite(v):
            raise SpecError(f"{origin}: numerics.{k} = {v!r}: a finite number is needed")
        bounds = NUMERICS_RANGES.get((solver, k))
        if bounds is not None and isinstance(v, int | float) and not isinstance(v, bool):
            lo, hi, what = bounds
            if not lo <= v <= hi:
                raise SpecError(
                    f"{origin}: numerics.{k} = {v!r} ({what}) is outside [{lo:g}, {hi:g}]"
                )
    nx = numerics.get("nx")
    if isinstance(nx, int) and not isinstance(nx, bool) and nx > limits["profile_points"]:
        raise SpecError(
            f"{origin}: numerics.nx = {nx} is more than the cap of {limits['profile_points']} "
            f"profile points; lift it with [limits] profile_points = {nx} if that is meant"
        )


def parse_spec(
    text: str,
    *,
    origin: str = "<spec>",
    base_dir: Path | None = None,
    case_override: Case | None = None,
) -> SweepSpec:
    """Parse and validate a sweep spec (see the module docstring).

    ``case_override`` replaces the spec's base case (and base material): used to rebuild the
    spec of a dataset from the case stored in the file, wherever the spec file has gone.
    """
    from rom.case.defaults import demonstrator_case, tube_case
    from rom.measured.reader import builtin_material
    from rom.sweeps.solvers import SOLVERS

    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{origin}: not valid TOML: {exc}") from exc
    unknown = set(data) - TOP_KEYS
    if unknown:
        raise SpecError(
            f"{origin}: unknown key(s) {', '.join(sorted(unknown))}; "
            f"allowed: {', '.join(sorted(TOP_KEYS))}"
        )
    for key in ("name", "solver", "case"):
        if not isinstance(data.get(key), str):
            raise SpecError(f'{origin}: {key} = "..." (a string) is required')
    solver = data["solver"]
    if solver not in SOLVERS:
        raise SpecError(f"{origin}: solver = {solver!r} is not one of {', '.join(SOLVERS)}")
    sampler = data.get("sampler", "sobol")
    if sampler not in SAMPLERS:
        raise SpecError(f"{origin}: sampler = {sampler!r} is not one of {', '.join(SAMPLERS)}")
    seed = data.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise SpecError(f"{origin}: seed = {seed!r}: a non-negative integer is needed")
    try:
        if case_override is not None:
            case = case_override
        elif data["case"] == EMBEDDED_CASE:
            raise SpecError(
                f'{origin}: case = "embedded": this spec was written with its case stored '
                f"separately (a dataset's base_case_toml); rebuild it with spec_of_dataset"
            )
        elif data["case"] == "demonstrator":
            case = demonstrator_case()
        elif data["case"] == "tube":
            case = tube_case()
        else:
            path = Path(data["case"])
            if not path.is_absolute() and base_dir is not None:
                path = base_dir / path
            case = Case.load(path)
        if "material" in data and case_override is None:
            case = case.with_(material=builtin_material(str(data["material"])))
    except UnicodeDecodeError as exc:
        raise SpecError(f"{origin}: case {data['case']}: not UTF-8 text ({exc.reason})") from exc
    except (CaseError, CaseFormatError, OSError) as exc:
        raise SpecError(f"{origin}: case: {exc}") from exc
    raw_params = data.get("parameters", {})
    if not isinstance(raw_params, dict) or not raw_params:
        raise SpecError(f"{origin}: [parameters] must vary at least one parameter")
    params = tuple(_param(k, v, sampler, f"{origin}: parameters") for k, v in raw_params.items())
    limits = _limits(data.get("limits", {}), origin)
    fixed_raw = data.get("fixed", {})
    if not isinstance(fixed_raw, dict):
        raise SpecError(f"{origin}: fixed = {fixed_raw!r}: [fixed] must be a table NAME = VALUE")
    fixed: list[tuple[str, float]] = []
    for k, v in fixed_raw.items():
        if k not in PARAMETERS:
            raise SpecError(
                f"{origin}: fixed.{k}: unknown parameter; allowed: {', '.join(PARAMETERS)}"
            )
        if k in raw_params:
            raise SpecError(f"{origin}: {k} is both varied and fixed")
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise SpecError(f"{origin}: fixed.{k} = {v!r} must be a finite number")
        fixed.append((k, float(v)))
    if sampler == "grid":
        n = math.prod(len(p.values) if p.categorical else int(p.points or 0) for p in params)
        if n > limits["samples"]:
            raise SpecError(
                f"{origin}: the grid has {n} points, more than the cap of {limits['samples']} "
                f"samples; lift it with [limits] samples = {n} if that is meant"
            )
        if "samples" in data and data["samples"] != n:
            raise SpecError(
                f"{origin}: samples = {data['samples']} but the grid has {n} points; omit samples"
            )
    else:
        n = data.get("samples")
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise SpecError(f"{origin}: samples = {n!r}: a positive integer is needed")
        if n > limits["samples"]:
            raise SpecError(
                f"{origin}: samples = {n} is more than the cap of {limits['samples']}; "
                f"lift it with [limits] samples = {n} if that is meant"
            )
    numerics = data.get("numerics", {})
    if not isinstance(numerics, dict):
        raise SpecError(f"{origin}: [numerics] must be a table")
    _check_numerics_ranges(solver, numerics, limits, origin)
    spec = SweepSpec(
        name=data["name"],
        solver=solver,
        case=case,
        parameters=params,
        fixed=tuple(sorted(fixed)),
        samples=n,
        seed=seed,
        sampler=sampler,
        numerics=tuple(sorted(numerics.items())),
        source_text=text,
        description=str(data.get("description", "")),
        limits=tuple(sorted(limits.items())),
    )
    try:
        SOLVERS[solver].check_numerics(dict(spec.numerics))
    except (CaseFormatError, ValueError) as exc:
        raise SpecError(f"{origin}: numerics: {exc}") from exc
    spec.cases()  # every sample must be a valid case
    return spec


def load_spec(path: str | Path) -> SweepSpec:
    """Read and validate a sweep spec file."""
    path = Path(path)
    if not path.is_file():
        raise SpecError(f"sweep spec {path} does not exist")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise SpecError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from exc
    except OSError as exc:
        raise SpecError(f"{path}: cannot be read ({exc.strerror or exc})") from exc
    return parse_spec(text, origin=str(path), base_dir=path.parent)


def spec_of_dataset(attrs: dict[str, object]) -> SweepSpec:
    """Rebuild the sweep spec a dataset was made with (from its stored spec and base case)."""
    text = str(attrs.get("spec_toml", ""))
    if not text:
        raise SpecError("the dataset carries no spec_toml attribute")
    case = Case.from_toml(str(attrs["base_case_toml"]), origin="dataset base_case_toml")
    return parse_spec(text, origin=f"dataset spec {attrs.get('spec_name')}", case_override=case)
