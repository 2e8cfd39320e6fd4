"""Baseline models of the measured-data loop: tube pressure drop, tube discharge, and the dispatch.

A quantity of the loop (``pressure_drop``, ``discharge``, ``descent_profile``) is three things
(types in :mod:`rom.loop.base`):

- :class:`~rom.loop.base.Observations`: the measured points of one kind as arrays in SI units,
  the inputs a model needs per point, the candidate descriptors of the residual structure, the
  measurement noise where the file gives it, and condition groups for the held-out check;
- a baseline :class:`~rom.loop.base.QuantityModel`: the toolkit's closed form with only those
  parameters free that were not measured or are known to be uncertain (a measured property is
  used as given);
- *terms*: the intermediate physical quantities of the model (equivalent diameter, porosity,
  Beverloo constants, ...). Effects (:mod:`rom.loop.effects`) act on the terms, never on the
  observations, so an effect is a model extension and not a correction of the data.

This module holds the two closed-form baselines (Ergun, Beverloo) and :func:`observations` /
:func:`baseline_model`, which dispatch to :mod:`rom.loop.profiles` for descent profiles.

Inside, everything is SI; the loop fits the logarithm of the measured value, since the
measurement errors of pressure drops and mass flows are relative.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from rom.case import Material
from rom.loop.base import (
    BedTerms,
    LoopError,
    Observations,
    OrificeTerms,
    Parameter,
    QuantityModel,
    Terms,
)
from rom.loop.profiles import ProfileModel, profile_observations
from rom.measured.baselines import bed_porosity
from rom.measured.schema import MeasuredData
from rom.physics.constants import G
from rom.physics.correlations import (
    ERGUN_INERTIAL,
    ERGUN_VISCOUS,
    bed_reynolds_bfi,
    beverloo_circular,
    ergun_coefficients,
    ergun_pressure_gradient,
)
from rom.physics.gas import air_density, air_viscosity

#: Quantities the loop knows.
QUANTITIES = ("pressure_drop", "discharge", "descent_profile")

#: State of the air in the discharge runs, which tube_discharge.csv does not record [K], [Pa].
#: Used only for the gas pressure gradient of the counterflow effect; 20 degC and 1 atm.
DISCHARGE_AIR_TEMPERATURE_K = 293.15
DISCHARGE_AIR_PRESSURE_PA = 101325.0

#: Porosity bounds of a calibrated bed porosity [-] (random packings lie within about 0.26-0.7).
POROSITY_BOUNDS = (0.26, 0.70)
#: Beverloo constants: start values (Nedderman 1992) and fit bounds [-].
BEVERLOO_C0, BEVERLOO_C_BOUNDS = 0.58, (0.1, 2.0)
BEVERLOO_K0, BEVERLOO_K_BOUNDS = 1.5, (0.0, 4.0)
#: Smallest free orifice width kept in Beverloo's law, as a fraction of the orifice [-]: keeps
#: the law defined while a fit explores large k (the point then carries a large residual).
MIN_FREE_ORIFICE_FRACTION = 1e-3


# --------------------------------------------------------------------------------------------
# Pressure drop
# --------------------------------------------------------------------------------------------


def wall_layer_pressure_gradient(
    u0: np.ndarray,
    d: np.ndarray,
    eps_core: np.ndarray,
    eps_wall: np.ndarray,
    container_diameter: np.ndarray,
    rho: np.ndarray,
    mu: np.ndarray,
    *,
    thickness: np.ndarray | float = 0.5,
    viscous: np.ndarray | float = ERGUN_VISCOUS,
    inertial: np.ndarray | float = ERGUN_INERTIAL,
    rtol: float = 1e-13,
    max_iterations: int = 60,
) -> np.ndarray:
    """Ergun pressure gradient of a tube with a more open wall layer, parallel flow.

    The bed is split into a core of porosity ``eps_core`` and an annulus of thickness ``t d``
    along the wall with porosity ``eps_wall`` (``t = 0.5``: the first half diameter, where the
    porosity rises towards 1 at the wall). Both carry the same pressure gradient ``G``; the
    superficial velocities from Ergun's law in each region add up, by area, to ``u0``:
    ``(1 - f_w) u(G; eps_core) + f_w u(G; eps_wall) = u0`` with ``f_w = 1 - (1 - 2 t d/D)^2``.
    This is the multi-region (channelling) model of Cohen & Metzner, AIChE J. 27 (1981) 705,
    doi:10.1002/aic.690270502, with the Ergun law in each region (Ergun, Chem. Eng. Prog. 48
    (1952) 89). The extra wall friction of the tube surface is not included.

    The flow is concave and increasing in ``G``, so Newton's method started from the smaller
    of the two single-region gradients (where the flow falls short of ``u0``) rises
    monotonically to the root.

    Parameters
    ----------
    u0 : numpy.ndarray, shape (n,)
        Superficial gas velocity [m/s], >= 0.
    d : numpy.ndarray, shape (n,)
        Equivalent particle diameter [m].
    eps_core, eps_wall : numpy.ndarray, shape (n,)
        Core and wall-layer porosity [-].
    container_diameter : numpy.ndarray, shape (n,)
        Tube diameter D [m].
    rho, mu : numpy.ndarray, shape (n,)
        Gas density [kg/m^3] and viscosity [Pa s].
    thickness : numpy.ndarray or float
        Layer thickness ``t`` in particle diameters [-].
    viscous, inertial : numpy.ndarray or float
        Ergun's constants [-].
    rtol : float
        Relative change of ``G`` at which the iteration stops.
    max_iterations : int
        Newton steps at most.

    Returns
    -------
    numpy.ndarray, shape (n,)
        Pressure gradient [Pa/m].
    """
    f_w = 1.0 - (1.0 - np.clip(2.0 * thickness * d / container_diameter, 0.0, 1.0)) ** 2
    coef = {"viscous": viscous, "inertial": inertial}
    a_c, b_c = ergun_coefficients(d, eps_core, rho, mu, **coef)
    a_w, b_w = ergun_coefficients(d, eps_wall, rho, mu, **coef)
    g = np.minimum(a_c * u0 + b_c * u0**2, a_w * u0 + b_w * u0**2)
    for _ in range(max_iterations):
        u_c = 2.0 * g / (a_c + np.sqrt(a_c**2 + 4.0 * b_c * g))
        u_w = 2.0 * g / (a_w + np.sqrt(a_w**2 + 4.0 * b_w * g))
        flow = (1.0 - f_w) * u_c + f_w * u_w - u0
        slope = (1.0 - f_w) / (a_c + 2.0 * b_c * u_c) + f_w / (a_w + 2.0 * b_w * u_w)
        step = -flow / slope
        g = g + step
        if np.all(np.abs(step) <= rtol * np.abs(g)):
            break
    return g


#: Fewest points of a file for Ergun's two constants to be calibrated; below, one scale.
MIN_POINTS_FOR_CONSTANTS = 12
#: Fit bounds and plausible ranges of Ergun's constants as calibration parameters [-]:
#: measured values lie within 150-180 and 1.75-4.0 (Macdonald et al., Ind. Eng. Chem. Fundam.
#: 18 (1979) 199, doi:10.1021/i160071a001).
ERGUN_VISCOUS_BOUNDS, ERGUN_VISCOUS_PLAUSIBLE = (30.0, 600.0), (100.0, 300.0)
ERGUN_INERTIAL_BOUNDS, ERGUN_INERTIAL_PLAUSIBLE = (0.3, 8.0), (0.9, 4.5)
#: Calibration levels of the pressure-drop baseline, simplest first.
CALIBRATION_LEVELS = ("none", "scale", "constants")
#: Fit bounds and plausible range of the overall scale of a file [-].
SCALE_BOUNDS, SCALE_PLAUSIBLE = (0.2, 5.0), (0.7, 1.4)


#: Parameters by observations (identity) and level: the fit asks for them at every evaluation.
_PARAMETER_CACHE: dict[tuple[int, str], tuple[Observations, tuple[Parameter, ...]]] = {}


@dataclass(frozen=True)
class PressureDropModel:
    """Ergun's law for the tube pressure drop per unit bed height (tube_pressure_drop.csv).

    Baseline: ``dp/H`` from Ergun (Ergun, Chem. Eng. Prog. 48 (1952) 89) with the equivalent
    diameter ``sphericity x d50`` and the measured porosity, both as given. Free are the
    calibration terms and the porosities that were not measured, one per such material:

    - calibration terms (:meth:`calibration`, level ``calibration_level``): one overall scale,
      or Ergun's two constants shared by all materials (they are known only within ranges,
      150-180 and 1.75-4); each further measurement file (``source``) gets its own scale.
      Never a scale per material: that would absorb the size and shape effects the loop looks
      for. The level: :meth:`calibration_variants`.

    The size distribution, the wall corrections, shape beyond the equivalent diameter, wear
    and a non-bed loss are effects (:mod:`rom.loop.effects`), not part of the baseline.

    The closed-form check of :mod:`rom.measured.baselines` (``Material.effective_diameter_m``) uses
    the reference form ``sphericity x d32``; the loop starts one step simpler on purpose, with d50,
    so that the size distribution is a candidate the data must support rather than an assumption:
    the ``sauter_diameter`` effect with exponent 1 is exactly the reference form.
    """

    quantity: str = "pressure_drop"
    calibration_level: str = "scale"

    def __post_init__(self) -> None:
        if self.calibration_level not in CALIBRATION_LEVELS:
            raise LoopError(
                f"calibration level {self.calibration_level!r}; allowed: {CALIBRATION_LEVELS}"
            )

    def calibration_variants(self, obs: Observations) -> tuple[PressureDropModel, ...]:
        """The calibration levels the loop chooses from on ``obs``, simplest first.

        With at least :data:`MIN_POINTS_FOR_CONSTANTS` points only ``constants``: like
        Beverloo's C and k, Ergun's constants are known only within ranges and are always
        calibrated where the data can carry them (a physical effect then has to explain what
        two shared constants cannot). With fewer points every level, chosen by held-out error.
        """
        if obs.n >= MIN_POINTS_FOR_CONSTANTS:
            return (replace(self, calibration_level="constants"),)
        return tuple(replace(self, calibration_level=c) for c in CALIBRATION_LEVELS)

    def calibration(self, obs: Observations) -> tuple[Parameter, ...]:
        """The calibration terms of the level: Ergun's constants or one scale, a scale per file.

        ``none``: nothing; ``scale``: one overall scale; ``constants``: Ergun's two constants.
        With a calibration, each further measurement file (``source``) gets its own scale.
        The terms depend on the level only, never on the number of points, so that a fit on
        some points transfers to others by name.
        """
        if self.calibration_level == "none":
            return ()
        sources = list(dict.fromkeys(obs.inputs_text("source")))
        out = []
        if self.calibration_level == "constants":
            out.append(
                Parameter(
                    "ergun_viscous",
                    ERGUN_VISCOUS,
                    *ERGUN_VISCOUS_BOUNDS,
                    plausible=ERGUN_VISCOUS_PLAUSIBLE,
                )
            )
            out.append(
                Parameter(
                    "ergun_inertial",
                    ERGUN_INERTIAL,
                    *ERGUN_INERTIAL_BOUNDS,
                    plausible=ERGUN_INERTIAL_PLAUSIBLE,
                )
            )
        else:
            out.append(Parameter("scale", 1.0, *SCALE_BOUNDS, plausible=SCALE_PLAUSIBLE))
        for src in sources[1:]:
            out.append(Parameter(f"scale[{src}]", 1.0, *SCALE_BOUNDS, plausible=SCALE_PLAUSIBLE))
        return tuple(out)

    def parameters(self, obs: Observations) -> tuple[Parameter, ...]:
        """The calibration terms, then one porosity per material whose porosity was not measured."""
        key = (id(obs), self.calibration_level)
        hit = _PARAMETER_CACHE.get(key)
        if hit is not None and hit[0] is obs:
            return hit[1]
        params = self._parameters(obs)
        if len(_PARAMETER_CACHE) > 512:
            _PARAMETER_CACHE.clear()
        _PARAMETER_CACHE[key] = (obs, params)
        return params

    def _parameters(self, obs: Observations) -> tuple[Parameter, ...]:
        eps = obs.inputs["eps_measured"]
        start = obs.inputs["eps_estimate"]
        out: list[Parameter] = list(self.calibration(obs))
        first: dict[str, int] = {}
        for i, m in enumerate(obs.materials):
            first.setdefault(m, i)
        lo, hi = POROSITY_BOUNDS
        for mat, i in first.items():
            if np.isnan(eps[i]):
                e0 = float(np.clip(start[i], lo, hi))
                out.append(Parameter(f"porosity[{mat}]", e0, lo, hi, "-", mat))
        return tuple(out)

    def terms(self, obs: Observations, theta: np.ndarray) -> BedTerms:
        """Equivalent diameter sphericity x d50, porosity measured or calibrated, constants."""
        eps = obs.inputs["eps_measured"].copy()
        n = obs.n
        viscous, inertial, factor = (
            np.full(n, ERGUN_VISCOUS),
            np.full(n, ERGUN_INERTIAL),
            np.ones(n),
        )
        source = np.array(obs.inputs_text("source"))
        for p, value in zip(self.parameters(obs), theta, strict=True):
            if p.name == "ergun_viscous":
                viscous[:] = value
            elif p.name == "ergun_inertial":
                inertial[:] = value
            elif p.name == "scale":
                factor = factor * value
            elif p.name.startswith("scale["):
                factor = np.where(source == p.name[6:-1], factor * value, factor)
            else:
                eps[np.array([m == p.owner for m in obs.materials])] = value
        return BedTerms(
            d_eff=obs.inputs["sphericity"] * obs.inputs["d50"],
            eps=eps,
            wall_excess=np.zeros(n),
            wall_thickness=np.full(n, 0.5),
            factor=factor,
            viscous=viscous,
            inertial=inertial,
            extra_gradient=np.zeros(n),
        )

    def evaluate(self, obs: Observations, terms: Terms) -> np.ndarray:
        """Pressure gradient [Pa/m]: Ergun, or the wall-layer model where a layer is set."""
        assert isinstance(terms, BedTerms)
        u0, rho, mu = obs.inputs["u0"], obs.inputs["rho_gas"], obs.inputs["mu_gas"]
        coef = {"viscous": terms.viscous, "inertial": terms.inertial}
        if np.any(terms.wall_excess != 0.0):
            eps_wall = np.clip(terms.eps + terms.wall_excess, 0.2, 0.95)
            base = wall_layer_pressure_gradient(
                u0,
                terms.d_eff,
                terms.eps,
                eps_wall,
                obs.inputs["container_diameter"],
                rho,
                mu,
                thickness=terms.wall_thickness,
                **coef,
            )
        else:
            base = ergun_pressure_gradient(u0, terms.d_eff, terms.eps, rho, mu, **coef)
        return terms.factor * (base + terms.extra_gradient)


#: Kinds of reader findings that keep a row out of the loop's calibration.
FLAGGED_KINDS = ("implausible", "unit", "conflict")


def flagged_rows(data: MeasuredData, file: str) -> dict[str, str]:
    """Rows of ``file`` that the reader flagged (warnings of :data:`FLAGGED_KINDS`): id -> why."""
    out: dict[str, str] = {}
    for f in data.findings:
        if f.severity == "warning" and f.kind in FLAGGED_KINDS and f.file == file:
            out.setdefault(f.where, f"flagged by the reader ({f.kind}): {f.message}")
    return out


def _positive_finite(**values: float | None) -> str | None:
    """None if every given value is finite and > 0, else which is not."""
    for name, v in values.items():
        if v is None:
            continue
        if not (math.isfinite(v) and v > 0.0):
            return f"{name} = {v!r}: a finite positive value is needed"
    return None


def pressure_drop_observations(data: MeasuredData) -> Observations:
    """Observations of tube_pressure_drop.csv, joined with the materials.

    Descriptors: ``d_over_D`` (d50 / tube diameter), ``size_spread`` (ln(d50/d32)),
    ``sphericity``, ``reynolds`` (BFI bed Reynolds number with the measured or estimated
    porosity), ``superficial_velocity_m_s`` and ``trial_index``.
    """
    flagged = flagged_rows(data, "tube_pressure_drop.csv")
    rows, skipped_l = [], []
    for p in data.pressure_drop:
        mat = data.materials.get(p.material)
        why = None
        if mat is None:
            why = f"material {p.material!r} unknown"
        elif p.case_id in flagged:
            why = flagged[p.case_id]
        else:
            why = _positive_finite(
                dp_per_m_Pa_m=p.dp_per_m_Pa_m,
                gas_flow_m3_s=p.gas_flow_m3_s,
                container_diameter_m=p.container_diameter_m,
                bed_height_m=p.bed_height_m,
                gas_density_kg_m3=p.gas_density_kg_m3,
                gas_viscosity_Pa_s=p.gas_viscosity_Pa_s,
                d50_m=mat.d50_m,
                sphericity=mat.sphericity,
            )
        if why:
            skipped_l.append((p.case_id, why))
        else:
            rows.append(p)
    skipped = tuple(skipped_l)
    if not rows:
        reasons = "; ".join(f"{c}: {w}" for c, w in skipped[:3])
        raise LoopError(
            f"{data.folder}: no usable rows in tube_pressure_drop.csv"
            + (f" ({len(skipped)} excluded, e.g. {reasons})" if skipped else "")
        )
    notes: list[str] = []
    cols: dict[str, list[float]] = {
        k: []
        for k in (
            "u0",
            "rho_gas",
            "mu_gas",
            "d50",
            "d32",
            "sphericity",
            "container_diameter",
            "eps_measured",
            "eps_estimate",
            "trial_index",
            "bed_height",
        )
    }
    noise: list[float] = []
    for p in rows:
        mat = data.materials[p.material]
        eps_est, how = bed_porosity(mat, p.container_diameter_m, data)
        note = f"{p.material}: {how}; used as start value of the calibrated porosity"
        if how and note not in notes:
            notes.append(note)
        cols["u0"].append(p.superficial_velocity_m_s)
        cols["rho_gas"].append(p.gas_density_kg_m3)
        cols["mu_gas"].append(p.gas_viscosity_Pa_s)
        cols["d50"].append(mat.d50_m)
        cols["d32"].append(mat.sauter_diameter_m)
        cols["sphericity"].append(mat.sphericity)
        cols["container_diameter"].append(p.container_diameter_m)
        cols["eps_measured"].append(math.nan if mat.bulk_porosity is None else mat.bulk_porosity)
        cols["eps_estimate"].append(eps_est)
        cols["trial_index"].append(math.nan if p.trial_index is None else float(p.trial_index))
        cols["bed_height"].append(p.bed_height_m)
        noise.append(math.nan if p.dp_std_Pa_m is None else p.dp_std_Pa_m / p.dp_per_m_Pa_m)
    inputs = {k: np.asarray(v, dtype=float) for k, v in cols.items()}
    sources = [p.source for p in rows]
    rel = np.asarray(noise)
    if np.any(~np.isfinite(rel) | (rel <= 0.0)):
        if np.any(np.isfinite(rel)):
            notes.append("pressure-drop noise not given for every row: noise treated as unknown")
        noise_opt = None
    else:
        noise_opt = rel
    eps_for_re = np.where(
        np.isnan(inputs["eps_measured"]), inputs["eps_estimate"], inputs["eps_measured"]
    )
    descriptors = {
        "d_over_D": inputs["d50"] / inputs["container_diameter"],
        "size_spread": np.log(inputs["d50"] / inputs["d32"]),
        "sphericity": inputs["sphericity"],
        "reynolds": np.array(
            [
                float(bed_reynolds_bfi(u, d, e, r, m))
                for u, d, e, r, m in zip(
                    inputs["u0"],
                    inputs["d32"],
                    eps_for_re,
                    inputs["rho_gas"],
                    inputs["mu_gas"],
                    strict=True,
                )
            ]
        ),
        "superficial_velocity_m_s": inputs["u0"],
        "trial_index": inputs["trial_index"],
    }
    return Observations(
        quantity="pressure_drop",
        case_ids=tuple(p.case_id for p in rows),
        materials=tuple(p.material for p in rows),
        groups=tuple(
            f"{p.material}|{p.container_diameter_m:.4g}|{p.gas_flow_m3_s * 3600.0:.0f}"
            for p in rows
        ),
        measured=np.array([p.dp_per_m_Pa_m for p in rows]),
        unit="Pa/m",
        noise=noise_opt,
        inputs=inputs,
        descriptors=descriptors,
        skipped=skipped,
        notes=tuple(notes),
        text={"source": tuple(sources)},
    )


# --------------------------------------------------------------------------------------------
# Discharge
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DischargeModel:
    """Beverloo's law for the mass discharge through a circular orifice (tube_discharge.csv).

    ``W = C rho_b sqrt(g) (D0 - k d)^(5/2)`` (Beverloo, Leniger & van de Velde, Chem. Eng. Sci.
    15 (1961) 260, doi:10.1016/0009-2509(61)85030-6) with ``d = d50`` and the bulk density as
    measured (or as implied by the measured mass flow and descent rate where the material's bulk
    density is not known). C and k are fitted, shared by all materials: they are the two
    constants of the law that are known only within ranges (C 0.55-0.65, k 1.3-1.6).
    """

    quantity: str = "discharge"
    c0: float = BEVERLOO_C0
    k0: float = BEVERLOO_K0

    def parameters(self, obs: Observations) -> tuple[Parameter, ...]:
        """Beverloo's C and k."""
        return (
            Parameter("beverloo_c", self.c0, *BEVERLOO_C_BOUNDS),
            Parameter("beverloo_k", self.k0, *BEVERLOO_K_BOUNDS),
        )

    def terms(self, obs: Observations, theta: np.ndarray) -> OrificeTerms:
        """d = d50, the fitted C and k, the bulk density per point."""
        n = obs.n
        return OrificeTerms(
            d=obs.inputs["d50"].copy(),
            c=np.full(n, float(theta[0])),
            k=np.full(n, float(theta[1])),
            rho_b=obs.inputs["rho_b"].copy(),
            factor=np.ones(n),
        )

    def evaluate(self, obs: Observations, terms: Terms) -> np.ndarray:
        """Mass flow [kg/s]."""
        assert isinstance(terms, OrificeTerms)
        d0 = obs.inputs["orifice_diameter"]
        # the flow multiplier (e.g. the gas counterflow) scales the discharge constant C
        return beverloo_circular(
            d0,
            terms.d,
            terms.rho_b,
            c=terms.factor * terms.c,
            k=terms.k,
            min_free_fraction=MIN_FREE_ORIFICE_FRACTION,
        )


def _implied_bulk_density(data: MeasuredData, material: str) -> float | None:
    vals = [
        q.mass_flow_kg_s / q.volume_flow_m3_s
        for q in data.discharge
        if q.material == material and q.volume_flow_m3_s
    ]
    return float(np.mean(vals)) if vals else None


def discharge_observations(data: MeasuredData) -> Observations:
    """Observations of tube_discharge.csv (circular orifices), joined with the materials.

    Descriptors: ``d_over_D0`` (d50 / orifice), ``d_over_D`` (d50 / container), ``sphericity``,
    ``gas_flow_m3_s``, ``gas_load`` (Ergun gradient of the counter-flowing air over the bulk
    weight per volume, ``G / (rho_b g)``) and ``trial_index``.
    """
    notes: list[str] = []
    skipped: list[tuple[str, str]] = []
    rows = []
    bulk: dict[str, float] = {}
    flagged = flagged_rows(data, "tube_discharge.csv")
    for q in data.discharge:
        mat: Material | None = data.materials.get(q.material)
        if mat is None:
            skipped.append((q.case_id, f"material {q.material!r} unknown"))
            continue
        if q.orifice_shape != "circle":
            skipped.append((q.case_id, "slot orifice: its length is not in the exchange format"))
            continue
        if q.case_id in flagged:
            skipped.append((q.case_id, flagged[q.case_id]))
            continue
        why = _positive_finite(
            mass_flow_kg_s=q.mass_flow_kg_s,
            orifice_diameter_m=q.orifice_diameter_m,
            container_diameter_m=q.container_diameter_m,
            d50_m=mat.d50_m,
            sphericity=mat.sphericity,
        )
        if why is None and q.orifice_diameter_m >= q.container_diameter_m:
            why = (
                f"orifice {q.orifice_diameter_m:g} m not smaller than the container "
                f"{q.container_diameter_m:g} m"
            )
        if why is None and not (math.isfinite(q.gas_flow_m3_s) and q.gas_flow_m3_s >= 0.0):
            why = f"gas_flow_m3_s = {q.gas_flow_m3_s!r}: a finite value >= 0 is needed"
        if why:
            skipped.append((q.case_id, why))
            continue
        if q.material not in bulk:
            rho_b = mat.bulk_density_kg_m3
            if rho_b is None:
                rho_b = _implied_bulk_density(data, q.material)
                if rho_b is not None:
                    notes.append(
                        f"{q.material}: bulk density not measured; {rho_b:.4g} kg/m3 implied by "
                        "mass flow / (descent rate x tube area) of its discharge rows"
                    )
            if rho_b is None or not (math.isfinite(rho_b) and rho_b > 0.0):
                skipped.append((q.case_id, "bulk density neither measured nor implied"))
                continue
            bulk[q.material] = rho_b
        rows.append((q, mat))
    if not rows:
        reasons = "; ".join(f"{c}: {w}" for c, w in skipped[:3])
        raise LoopError(
            f"{data.folder}: no usable rows in tube_discharge.csv"
            + (f" ({len(skipped)} excluded, e.g. {reasons})" if skipped else "")
        )
    rho_g = air_density(DISCHARGE_AIR_TEMPERATURE_K, DISCHARGE_AIR_PRESSURE_PA)
    mu_g = air_viscosity(DISCHARGE_AIR_TEMPERATURE_K)
    if any(q.gas_flow_m3_s > 0.0 for q, _ in rows):
        notes.append(
            f"air state of the discharge runs not recorded: {DISCHARGE_AIR_TEMPERATURE_K:g} K, "
            f"{DISCHARGE_AIR_PRESSURE_PA:g} Pa assumed for the gas pressure gradient"
        )
    load, eps_used = [], []
    for q, mat in rows:
        eps, how = bed_porosity(mat, q.container_diameter_m, data)
        if how and f"{mat.name}: {how}" not in notes:
            notes.append(f"{mat.name}: {how}")
        eps_used.append(eps)
        u0 = q.gas_flow_m3_s / q.container_area_m2
        grad = float(ergun_pressure_gradient(u0, mat.effective_diameter_m, eps, rho_g, mu_g))
        load.append(grad / (bulk[q.material] * G))
    inputs = {
        "orifice_diameter": np.array([q.orifice_diameter_m for q, _ in rows]),
        "container_diameter": np.array([q.container_diameter_m for q, _ in rows]),
        "d50": np.array([m.d50_m for _, m in rows]),
        "sphericity": np.array([m.sphericity for _, m in rows]),
        "rho_b": np.array([bulk[q.material] for q, _ in rows]),
        "gas_load": np.array(load),
        "gas_flow": np.array([q.gas_flow_m3_s for q, _ in rows]),
        "porosity": np.array(eps_used),
        "trial_index": np.array(
            [math.nan if q.trial_index is None else float(q.trial_index) for q, _ in rows]
        ),
    }
    descriptors = {
        "d_over_D0": inputs["d50"] / inputs["orifice_diameter"],
        "d_over_D": inputs["d50"] / inputs["container_diameter"],
        "sphericity": inputs["sphericity"],
        "gas_flow_m3_s": inputs["gas_flow"],
        "gas_load": inputs["gas_load"],
        "trial_index": inputs["trial_index"],
    }
    return Observations(
        quantity="discharge",
        case_ids=tuple(q.case_id for q, _ in rows),
        materials=tuple(q.material for q, _ in rows),
        groups=tuple(
            f"{q.material}|{q.orifice_diameter_m:.4g}|{q.gas_flow_m3_s * 3600.0:.0f}"
            for q, _ in rows
        ),
        measured=np.array([q.mass_flow_kg_s for q, _ in rows]),
        unit="kg/s",
        noise=None,
        inputs=inputs,
        descriptors=descriptors,
        skipped=tuple(skipped),
        notes=tuple(notes),
        text={"source": tuple(q.source for q, _ in rows)},
    )


def observations(data: MeasuredData, quantity: str) -> Observations:
    """Observations of ``quantity`` from a measured-data folder."""
    if quantity == "pressure_drop":
        return pressure_drop_observations(data)
    if quantity == "discharge":
        return discharge_observations(data)
    if quantity == "descent_profile":
        return profile_observations(data)
    raise LoopError(f"unknown quantity {quantity!r}; known: {', '.join(QUANTITIES)}")


def baseline_model(quantity: str) -> QuantityModel:
    """The baseline model of ``quantity``."""
    if quantity == "pressure_drop":
        return PressureDropModel()
    if quantity == "discharge":
        return DischargeModel()
    if quantity == "descent_profile":
        return ProfileModel()
    raise LoopError(f"unknown quantity {quantity!r}; known: {', '.join(QUANTITIES)}")


def available_quantities(data: MeasuredData) -> tuple[str, ...]:
    """Quantities with rows in ``data``."""
    out = []
    if data.pressure_drop:
        out.append("pressure_drop")
    if data.discharge:
        out.append("discharge")
    if data.descent_profiles:
        out.append("descent_profile")
    return tuple(out)


__all__ = [
    "CALIBRATION_LEVELS",
    "FLAGGED_KINDS",
    "DischargeModel",
    "PressureDropModel",
    "QUANTITIES",
    "available_quantities",
    "baseline_model",
    "discharge_observations",
    "flagged_rows",
    "observations",
    "pressure_drop_observations",
    "wall_layer_pressure_gradient",
]
