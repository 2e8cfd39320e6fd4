"""The effects library: model extensions the loop may add to a baseline.

An :class:`Effect` is one physical mechanism that the baseline of a quantity lacks, with one or
two parameters, a rationale and a reference, and a category from :data:`CATEGORIES`. It acts
on the terms of a model (:mod:`rom.loop.models`): a modified diameter, porosity, Beverloo
constant or a multiplier. At its parameters' ``initial`` values every effect is switched off,
so the baseline is the effect's null model. Parameters are bounded to the sign in which the
mechanism acts (a wall layer is more open, wear shrinks particles, counterflow slows the
discharge), so the loop cannot use an effect as a free correction in the opposite direction.
An effect only exists for quantities where it is meaningful, and says when the data cannot
identify it (``applicable``). Fitted values outside a parameter's plausible range (or an
effect's own plausibility check, such as the total size loss of wear) make the effect
implausible: the loop rejects it and says so.

Two categories are not physics of the bed: ``calibration`` (the instrument: a drifting offset)
and ``non_bed_loss`` (a loss in the inlet, distributor or screen). The loop prefers them to a
physical effect that explains no more (:mod:`rom.loop.select`). Further categories (solver
effects such as ``geometry``) are added to :data:`CATEGORIES` with their effects.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from rom.loop.base import BedTerms, Observations, OrificeTerms, Parameter, ProfileTerms, Terms
from rom.loop.profiles import JANSSEN_LENGTH_M

#: Effect categories: the mechanisms an effect may belong to.
CATEGORIES = (
    "wall_channelling",
    "size_distribution",
    "particle_shape",
    "wall_friction",
    "front_back_friction",
    "gas_counterflow",
    "particle_wear",
    "calibration",
    "non_bed_loss",
)
#: Categories that are not a property of the particles or the bed.
NON_PHYSICAL = ("calibration", "non_bed_loss")

#: Smallest relative spread of a descriptor for an effect driven by it to be identifiable [-].
MIN_DESCRIPTOR_SPREAD = 1e-3
#: Lower limit of the counterflow correction ``1 - beta G / (rho_b g)``: the law describes a
#: slowed discharge, not the fluidised state where it would reach zero.
MIN_GAS_FACTOR = 0.01
#: Largest plausible relative size loss by wear over the trials of a data set [-]: abrasion
#: of pellets in handling tests removes a few per cent of the mass (a third of the diameter
#: would leave dust, not pellets).
MAX_WEAR_LOSS = 0.15


@dataclass(frozen=True)
class Effect:
    """A candidate model extension.

    Attributes
    ----------
    name : str
        Identifier.
    category : str
        One of :data:`CATEGORIES`.
    quantity : str
        The quantity it extends.
    parameters : tuple of Parameter
        One or two; ``initial`` switches the effect off.
    apply : callable
        ``apply(terms, obs, phi) -> terms``.
    descriptor : str
        The descriptor of the residual structure it is expected to trace.
    rationale, reference : str
        Why the effect exists and where its law comes from.
    plausibility : callable or None
        ``plausibility(obs, phi) -> str | None``: a check beyond the parameters' own plausible
        ranges (None: none).
    """

    name: str
    category: str
    quantity: str
    parameters: tuple[Parameter, ...]
    apply: Callable[[Terms, Observations, np.ndarray], Terms]
    descriptor: str
    rationale: str
    reference: str
    plausibility: Callable[[Observations, np.ndarray], str | None] | None = None

    @property
    def physical(self) -> bool:
        """Whether the effect is a property of the particles or the bed."""
        return self.category not in NON_PHYSICAL

    def implausible(self, obs: Observations, phi: np.ndarray) -> str | None:
        """None if the fitted parameters ``phi`` are plausible on ``obs``, else why not."""
        for p, v in zip(self.parameters, phi, strict=True):
            why = p.implausible(float(v))
            if why:
                return why
        return self.plausibility(obs, phi) if self.plausibility else None

    def __post_init__(self) -> None:
        if self.category not in CATEGORIES:
            raise ValueError(f"effect {self.name}: category {self.category!r} not in {CATEGORIES}")
        if not 1 <= len(self.parameters) <= 2:
            raise ValueError(f"effect {self.name}: one or two parameters, not more")

    def applicable(self, obs: Observations) -> str | None:
        """None if the data can identify the effect, else the reason why not.

        The effect's descriptor must be known for every point and vary over them.
        """
        if obs.quantity != self.quantity:
            return f"not an effect on {obs.quantity}"
        x = obs.descriptors.get(self.descriptor)
        if x is None or not np.all(np.isfinite(x)):
            return f"{self.descriptor} not given for every point"
        spread = float(np.ptp(x)) / max(float(np.max(np.abs(x))), 1e-300)
        if spread < MIN_DESCRIPTOR_SPREAD:
            return f"{self.descriptor} does not vary over the points"
        return None


# --------------------------------------------------------------------------------------------
# Pressure drop
# --------------------------------------------------------------------------------------------


def apply_wall_layer(terms: Terms, obs: Observations, phi: np.ndarray) -> Terms:
    """Wall channelling: a wall layer half a diameter thick, porosity ``eps + delta``.

    Rationale: a random packing is more open within about half a particle diameter of a flat
    wall (porosity 1 at the wall itself), so gas bypasses the core through that layer; the
    pressure drop of a tube with D/d of 20-25 lies below Ergun's (the wood spheres of the
    D2.2 tube measurements). Law: the parallel-flow two-region model of Cohen & Metzner, AIChE J. 27
    (1981) 705, doi:10.1002/aic.690270502, evaluated by
    :func:`rom.loop.models.wall_layer_pressure_gradient`; radial porosity profiles, e.g.
    de Klerk, AIChE J. 49 (2003) 2022, doi:10.1002/aic.690490812, place the mean porosity of
    the first half diameter near 0.5-0.6.

    Parameters
    ----------
    phi : numpy.ndarray, shape (1,)
        ``delta``, porosity excess of the wall layer over the core [-], >= 0.
    """
    assert isinstance(terms, BedTerms)
    return replace(terms, wall_excess=terms.wall_excess + float(phi[0]))


def apply_sauter_diameter(terms: Terms, obs: Observations, phi: np.ndarray) -> Terms:
    """Size distribution: Ergun's diameter moves from d50 towards the Sauter diameter.

    ``d = d50 (d32 / d50)^a`` (``a = 1``: the Sauter diameter). Rationale: the viscous and
    inertial resistance of a bed scale with the particles' specific surface, whose mean is
    that of the Sauter (surface-volume) diameter, not the median of the mass distribution;
    for a broad distribution d32 lies clearly below d50 (Carman, Trans. Inst. Chem. Eng. 15
    (1937) 150; Macdonald et al., Ind. Eng. Chem. Fundam. 18 (1979) 199,
    doi:10.1021/i160071a001). d32 is the measured one or that of the log-normal through d10,
    d50, d90 (:class:`rom.case.QuantilePSD`).

    Parameters
    ----------
    phi : numpy.ndarray, shape (1,)
        Exponent ``a`` [-].
    """
    assert isinstance(terms, BedTerms)
    ratio = obs.inputs["d32"] / obs.inputs["d50"]
    return replace(terms, d_eff=terms.d_eff * ratio ** float(phi[0]))


def apply_shape_resistance(terms: Terms, obs: Observations, phi: np.ndarray) -> Terms:
    """Particle shape: resistance beyond the equivalent diameter, ``dp x sphericity^(-a)``.

    Rationale: the equivalent diameter ``sphericity x d`` accounts for the larger surface of a
    non-spherical particle, but not for the more tortuous pores and the form drag of angular
    shapes; measured Ergun constants of non-spherical packings rise as the sphericity falls
    (Nemec & Levec, Chem. Eng. Sci. 60 (2005) 6947, doi:10.1016/j.ces.2005.05.068).

    Parameters
    ----------
    phi : numpy.ndarray, shape (1,)
        Exponent ``a`` [-].
    """
    assert isinstance(terms, BedTerms)
    return replace(terms, factor=terms.factor * obs.inputs["sphericity"] ** (-float(phi[0])))


def apply_wear_bed(terms: Terms, obs: Observations, phi: np.ndarray) -> Terms:
    """Particle wear: the diameter drifts with the trial index, ``d exp(-w t)``.

    Rationale: abrasion of pellets in repeated trials shifts the size distribution to smaller
    sizes (DR pellets after about 30 trials: MaxH2DR D2.3 (2024));
    the size loss per impact or per pass is about constant for a given material and load
    (Ghadiri & Zhang, Chem. Eng. Sci. 57 (2002) 3659, doi:10.1016/S0009-2509(02)00240-3),
    hence an exponential drift with the trial index. Smaller particles raise the pressure drop
    at a given flow through Ergun's ``1/d`` and ``1/d^2``.

    Parameters
    ----------
    phi : numpy.ndarray, shape (1,)
        Relative size loss per trial ``w`` [-].
    """
    assert isinstance(terms, BedTerms)
    return replace(terms, d_eff=terms.d_eff * np.exp(-float(phi[0]) * obs.inputs["trial_index"]))


def wear_plausibility(obs: Observations, phi: np.ndarray) -> str | None:
    """The size loss ``1 - exp(-w t_max)`` over the data's trials is at most MAX_WEAR_LOSS."""
    t_max = float(np.nanmax(obs.inputs["trial_index"]))
    loss = 1.0 - math.exp(-float(phi[0]) * t_max)
    if loss <= MAX_WEAR_LOSS:
        return None
    return (
        f"wear would shrink the particles by {100.0 * loss:.0f} % over {t_max:g} trials "
        f"(plausible: <= {100.0 * MAX_WEAR_LOSS:.0f} %)"
    )


def apply_mehta_hawley_wall(terms: Terms, obs: Observations, phi: np.ndarray) -> Terms:
    """Wall friction: the tube wall adds wetted surface, ``M = 1 + a 2 d / (3 (1 - eps) D)``.

    Ergun's viscous term is multiplied by ``M^2`` and the inertial one by ``M`` (``a = 1``:
    Mehta & Hawley's wall factor, the ratio of the wetted surface of bed and wall to that of
    the bed, Ind. Eng. Chem. Process Des. Dev. 8 (1969) 280, doi:10.1021/i260030a021; the same
    ``A_w`` is in Reichelt's and in Eisfeld & Schnitzlein's correlation, Chem. Eng. Sci. 56
    (2001) 4321, doi:10.1016/S0009-2509(00)00533-9). Rationale: at small D/d the wall surface
    adds friction, mostly at low Reynolds numbers; it raises the pressure drop, whereas the
    more open wall layer (:func:`apply_wall_layer`) lowers it.

    Parameters
    ----------
    phi : numpy.ndarray, shape (1,)
        ``a``, strength of the wall surface [-] (1: Mehta & Hawley).
    """
    assert isinstance(terms, BedTerms)
    m = 1.0 + float(phi[0]) * 2.0 * terms.d_eff / (
        3.0 * (1.0 - terms.eps) * obs.inputs["container_diameter"]
    )
    return replace(terms, viscous=terms.viscous * m**2, inertial=terms.inertial * m)


def apply_wall_zone_inertial(terms: Terms, obs: Observations, phi: np.ndarray) -> Terms:
    """Wall channelling at high Reynolds numbers: the inertial term falls with the wall zone.

    The inertial term is multiplied by ``(1 - d/D)^(2 a)``, the area fraction of the core
    outside a wall zone half a particle diameter wide, to the power ``a``. Rationale: in
    turbulent flow the more open wall zone carries more of the gas and the inertial loss of a
    tube falls as d/D grows, while the viscous loss rises with the wall surface
    (:func:`apply_mehta_hawley_wall`): the inertial wall functions of Reichelt, Chem. Ing. Tech.
    44 (1972) 1068, doi:10.1002/cite.330441806, of Eisfeld & Schnitzlein, Chem. Eng. Sci. 56
    (2001) 4321, doi:10.1016/S0009-2509(00)00533-9, and of Foumeny et al., Int. J. Heat Mass
    Transfer 36 (1993) 536, doi:10.1016/0017-9310(93)80028-R, disagree on how fast it falls,
    hence the free exponent.

    Parameters
    ----------
    phi : numpy.ndarray, shape (1,)
        ``a``, strength of the wall zone [-].
    """
    assert isinstance(terms, BedTerms)
    core = np.clip(1.0 - terms.d_eff / obs.inputs["container_diameter"], 1e-6, 1.0)
    return replace(terms, inertial=terms.inertial * core ** (2.0 * float(phi[0])))


def apply_non_bed_loss(terms: Terms, obs: Observations, phi: np.ndarray) -> Terms:
    """Non-bed loss: an inlet, distributor or screen loss, ``K rho u0^2 / (2 H)``.

    Rationale: a differential pressure taken across more than the bed includes the loss of the
    gas distributor or support screen, quadratic in the superficial velocity and independent
    of the particles (a loss coefficient K as for perforated plates and screens: Idelchik,
    Handbook of Hydraulic Resistance, 3rd ed. (1994), ch. 8); spread over the bed height H it
    looks like a bed property unless the particles vary.

    Parameters
    ----------
    phi : numpy.ndarray, shape (1,)
        ``K``, loss coefficient on the superficial dynamic pressure [-].
    """
    assert isinstance(terms, BedTerms)
    u0, rho, h = obs.inputs["u0"], obs.inputs["rho_gas"], obs.inputs["bed_height"]
    return replace(
        terms, extra_gradient=terms.extra_gradient + float(phi[0]) * rho * u0**2 / (2.0 * h)
    )


def apply_offset_drift(terms: Terms, obs: Observations, phi: np.ndarray) -> Terms:
    """Calibration drift: the instrument's scale drifts with the trial index, ``exp(c t)``.

    Rationale: the zero and span of a differential-pressure transducer or a load cell drift
    slowly with time and temperature (the systematic and drift errors of measurement systems:
    Bentley, Principles of Measurement Systems, 4th ed., Pearson (2005), ch. 2-3; the reference
    data's trial index is the order of the trials, against which wear
    and drift both show up). A drift is a property of the instrument, not of the bed: a uniform
    relative factor, where wear acts through the particle size and so changes the viscous and
    inertial terms (or the empty annulus) by different amounts. A constant offset is absorbed
    by the baseline's calibration terms.

    Parameters
    ----------
    phi : numpy.ndarray, shape (1,)
        ``c``, relative drift per trial [-].
    """
    factor = np.exp(float(phi[0]) * obs.inputs["trial_index"])
    if isinstance(terms, OrificeTerms):
        return replace(terms, factor=terms.factor * factor)
    assert isinstance(terms, BedTerms)
    return replace(terms, factor=terms.factor * factor)


#: Largest plausible total drift of an instrument over the trials of a data set [-].
MAX_DRIFT = 0.3


def drift_plausibility(obs: Observations, phi: np.ndarray) -> str | None:
    """The total drift ``|c| t_max`` over the data's trials is at most MAX_DRIFT."""
    t_max = float(np.nanmax(obs.inputs["trial_index"]))
    total = abs(float(phi[0])) * t_max
    if total <= MAX_DRIFT:
        return None
    return f"the instrument would drift by {100.0 * total:.0f} % over {t_max:g} trials"


# --------------------------------------------------------------------------------------------
# Discharge
# --------------------------------------------------------------------------------------------


def apply_gas_counterflow(terms: Terms, obs: Observations, phi: np.ndarray) -> Terms:
    """Gas counterflow: an upward gas pressure gradient slows the discharge.

    ``W = W_Beverloo sqrt(1 - beta G / (rho_b g))`` with ``G`` the Ergun gradient of the
    counter-flowing gas in the bed. Rationale: the gas pressure gradient at the orifice acts
    like a reduction of gravity in the free-fall arch, ``W ~ sqrt(g + (dp/dz)/rho_b)``; the
    gradient at the orifice is proportional to, not equal to, the gradient in the bed, hence
    ``beta`` (Crewdson, Ormond & Nedderman, Powder Technol. 16 (1977) 197,
    doi:10.1016/0032-5910(77)87007-7; Nedderman, Statics and Kinematics of Granular Materials,
    CUP 1992, ch. 10).

    Parameters
    ----------
    phi : numpy.ndarray, shape (1,)
        ``beta`` [-].
    """
    assert isinstance(terms, OrificeTerms)
    load = obs.inputs["gas_load"]
    factor = np.sqrt(np.maximum(1.0 - float(phi[0]) * load, MIN_GAS_FACTOR))
    return replace(terms, factor=terms.factor * factor)


def apply_shape_annulus(terms: Terms, obs: Observations, phi: np.ndarray) -> Terms:
    """Particle shape: a wider empty annulus for angular particles, ``k (1 + a (1 - psi))``.

    Rationale: Beverloo's ``k d`` is the band at the orifice edge where particles cannot pack
    as in the bulk; for angular, interlocking particles it is wider (k from about 1.4 for
    spheres to above 2 for sands; Beverloo et al., Chem. Eng. Sci. 15 (1961) 260,
    doi:10.1016/0009-2509(61)85030-6; Nedderman 1992, ch. 10).

    Parameters
    ----------
    phi : numpy.ndarray, shape (1,)
        ``a`` [-].
    """
    assert isinstance(terms, OrificeTerms)
    return replace(terms, k=terms.k * (1.0 + float(phi[0]) * (1.0 - obs.inputs["sphericity"])))


def apply_wear_orifice(terms: Terms, obs: Observations, phi: np.ndarray) -> Terms:
    """Particle wear: the diameter drifts with the trial index, ``d exp(-w t)``.

    Rationale: abrasion in repeated trials shrinks the particles (MaxH2DR D2.3 (2024); Ghadiri
    & Zhang, Chem. Eng. Sci. 57 (2002) 3659, doi:10.1016/S0009-2509(02)00240-3; see
    :func:`apply_wear_bed`); in Beverloo's law smaller particles narrow the empty annulus
    ``k d`` and raise the discharge.

    Parameters
    ----------
    phi : numpy.ndarray, shape (1,)
        Relative size loss per trial ``w`` [-].
    """
    assert isinstance(terms, OrificeTerms)
    return replace(terms, d=terms.d * np.exp(-float(phi[0]) * obs.inputs["trial_index"]))


# --------------------------------------------------------------------------------------------
# Descent profiles
# --------------------------------------------------------------------------------------------

#: Thickness of the wall layer in which rough walls retard the descent, in d50 [-]: about five
#: particle diameters in the PARDEM DEM study.
WALL_LAYER_DIAMETERS = 5.0


def apply_wall_retardation(terms: Terms, obs: Observations, phi: np.ndarray) -> Terms:
    """Wall friction: descent slowed near rough side walls, ``1 - f exp(-(W - x) / (5 d))``.

    Rationale: DEM and continuum models over-predict the near-wall descent in a layer of about
    five particle diameters; a wall of fixed particles (a rough wall) slows it by 40-60 %, which
    a kinematic model without wall friction cannot show (PARDEM study and D2.3; the kinematic
    model: Nedderman & Tuzun, Powder Technol. 22 (1979) 243,
    doi:10.1016/0032-5910(79)80030-3). The flux of each level is kept, so the core speeds up.

    Parameters
    ----------
    phi : numpy.ndarray, shape (1,)
        ``f``, fraction of the velocity lost at the wall [-], in [0, 1).
    """
    assert isinstance(terms, ProfileTerms)
    return replace(
        terms,
        wall_retardation=terms.wall_retardation + float(phi[0]),
        wall_layer=WALL_LAYER_DIAMETERS * obs.inputs["d50"],
    )


def apply_plate_friction(terms: Terms, obs: Observations, phi: np.ndarray) -> Terms:
    """Front/back plate friction: the layer seen at the plate lags, more so deeper in the bed.

    ``v_plate = v (1 - c (1 - exp(-depth / L)))`` with ``L = D_h / (4 mu_w K)`` the Janssen
    length (Janssen, Z. Ver. Dtsch. Ing. 39 (1895) 1045; Nedderman 1992, ch. 3). Rationale: the
    quasi-2D rig is 0.3 m deep and its profiles are filmed through the front plate; Coulomb
    friction on the plates, proportional to the plate normal stress, which grows with depth
    below the surface towards its Janssen limit, slows the particles that the camera sees
    relative to the depth mean (the depth-averaged friction term
    ``-2 mu_w p u / (W |u|)`` of quasi-2D continuum models). The depth-mean flux is unchanged.

    Parameters
    ----------
    phi : numpy.ndarray, shape (1,)
        ``c``, fraction of the velocity lost at the plate at the Janssen limit stress [-].
    """
    assert isinstance(terms, ProfileTerms)
    stress = 1.0 - np.exp(-obs.inputs["depth"] / JANSSEN_LENGTH_M)
    return replace(terms, plate_factor=terms.plate_factor * (1.0 - float(phi[0]) * stress))


def apply_sauter_diffusion(terms: Terms, obs: Observations, phi: np.ndarray) -> Terms:
    """Size distribution: the diffusion length follows the Sauter diameter, ``B (d32/d50)^a``.

    Rationale: the kinematic diffusion length is a few particle diameters (Nedderman & Tuzun,
    Powder Technol. 22 (1979) 243, doi:10.1016/0032-5910(79)80030-3); in a broad distribution
    the fines fill the voids and segregate, so the bed deforms on the scale of a smaller size
    than d50; using a mean size instead of the distribution biases the predicted descent
    (PARDEM: an 18 % smaller diameter gave a 50 % higher peak velocity).

    Parameters
    ----------
    phi : numpy.ndarray, shape (1,)
        Exponent ``a`` [-].
    """
    assert isinstance(terms, ProfileTerms)
    ratio = obs.inputs["d32"] / obs.inputs["d50"]
    return replace(terms, diffusion_length=terms.diffusion_length * ratio ** float(phi[0]))


def _first_line(f: Callable[..., object]) -> str:
    return (f.__doc__ or "").strip().splitlines()[0]


def _reference(f: Callable[..., object]) -> str:
    doc = " ".join((f.__doc__ or "").split())
    start = doc.find("Rationale:")
    end = doc.find("Parameters ---")
    return doc[start + len("Rationale:") : end].strip() if start >= 0 else ""


def _effect(
    name: str,
    category: str,
    quantity: str,
    params: tuple[Parameter, ...],
    apply: Callable[[Terms, Observations, np.ndarray], Terms],
    descriptor: str,
    plausibility: Callable[[Observations, np.ndarray], str | None] | None = None,
) -> Effect:
    return Effect(
        name=name,
        category=category,
        quantity=quantity,
        parameters=params,
        apply=apply,
        descriptor=descriptor,
        rationale=_first_line(apply),
        reference=_reference(apply),
        plausibility=plausibility,
    )


def library() -> tuple[Effect, ...]:
    """All effects, for every quantity."""
    return (
        _effect(
            "wall_layer_porosity",
            "wall_channelling",
            "pressure_drop",
            (Parameter("wall_porosity_excess", 0.0, 0.0, 0.45, plausible=(0.0, 0.35)),),
            apply_wall_layer,
            "d_over_D",
        ),
        _effect(
            "wall_surface_mehta_hawley",
            "wall_friction",
            "pressure_drop",
            (Parameter("wall_surface_strength", 0.0, 0.0, 5.0, plausible=(0.0, 2.5)),),
            apply_mehta_hawley_wall,
            "d_over_D",
        ),
        _effect(
            "wall_zone_inertial",
            "wall_channelling",
            "pressure_drop",
            (Parameter("wall_zone_strength", 0.0, 0.0, 20.0, plausible=(0.0, 8.0)),),
            apply_wall_zone_inertial,
            "d_over_D",
        ),
        _effect(
            "distributor_loss",
            "non_bed_loss",
            "pressure_drop",
            (Parameter("loss_coefficient", 0.0, 0.0, 5000.0),),
            apply_non_bed_loss,
            "superficial_velocity_m_s",
        ),
        _effect(
            "transducer_drift",
            "calibration",
            "pressure_drop",
            (Parameter("drift_per_trial", 0.0, -0.05, 0.05),),
            apply_offset_drift,
            "trial_index",
            drift_plausibility,
        ),
        _effect(
            "sauter_diameter",
            "size_distribution",
            "pressure_drop",
            (Parameter("sauter_exponent", 0.0, 0.0, 3.0, plausible=(0.0, 1.5)),),
            apply_sauter_diameter,
            "size_spread",
        ),
        _effect(
            "shape_resistance",
            "particle_shape",
            "pressure_drop",
            (Parameter("sphericity_exponent", 0.0, 0.0, 10.0, plausible=(0.0, 4.0)),),
            apply_shape_resistance,
            "sphericity",
        ),
        _effect(
            "wear_size_drift",
            "particle_wear",
            "pressure_drop",
            (Parameter("size_loss_per_trial", 0.0, 0.0, 0.05),),
            apply_wear_bed,
            "trial_index",
            wear_plausibility,
        ),
        _effect(
            "counterflow_gradient",
            "gas_counterflow",
            "discharge",
            (Parameter("orifice_gradient_ratio", 0.0, 0.0, 5.0, plausible=(0.0, 3.0)),),
            apply_gas_counterflow,
            "gas_load",
        ),
        _effect(
            "shape_annulus",
            "particle_shape",
            "discharge",
            (Parameter("annulus_shape_coefficient", 0.0, 0.0, 20.0, plausible=(0.0, 8.0)),),
            apply_shape_annulus,
            "sphericity",
        ),
        _effect(
            "rough_wall_retardation",
            "wall_friction",
            "descent_profile",
            (Parameter("wall_velocity_loss", 0.0, 0.0, 0.95),),
            apply_wall_retardation,
            "wall_distance_over_d",
        ),
        _effect(
            "plate_friction_lag",
            "front_back_friction",
            "descent_profile",
            (Parameter("plate_velocity_loss", 0.0, 0.0, 0.9, plausible=(0.0, 0.85)),),
            apply_plate_friction,
            "level_height_m",
        ),
        _effect(
            "sauter_diffusion_length",
            "size_distribution",
            "descent_profile",
            (Parameter("sauter_exponent", 0.0, 0.0, 3.0, plausible=(0.0, 2.5)),),
            apply_sauter_diffusion,
            "size_spread",
        ),
        _effect(
            "transducer_drift",
            "calibration",
            "discharge",
            (Parameter("drift_per_trial", 0.0, -0.05, 0.05),),
            apply_offset_drift,
            "trial_index",
            drift_plausibility,
        ),
        _effect(
            "wear_size_drift",
            "particle_wear",
            "discharge",
            (Parameter("size_loss_per_trial", 0.0, 0.0, 0.05),),
            apply_wear_orifice,
            "trial_index",
            wear_plausibility,
        ),
    )


def effects_for(quantity: str) -> tuple[Effect, ...]:
    """The effects that extend ``quantity``."""
    return tuple(e for e in library() if e.quantity == quantity)


__all__ = ["CATEGORIES", "NON_PHYSICAL", "Effect", "effects_for", "library"]
