"""Data types of the measured-data loop: parameters, observations, model terms, the model protocol.

A quantity of the loop is three things: its :class:`Observations` (measured points as SI arrays
with the inputs a model needs), a baseline model (:class:`QuantityModel`) with free calibration
:class:`Parameter` s, and the model's *terms* (:class:`BedTerms`, :class:`OrificeTerms`,
:class:`ProfileTerms`): the intermediate physical quantities that effects act on.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


class LoopError(ValueError):
    """The loop cannot run on the given data (no rows for a quantity, unknown quantity)."""


@dataclass(frozen=True)
class Parameter:
    """A free parameter: calibration parameter of a baseline or parameter of an effect.

    Attributes
    ----------
    name : str
        Identifier, unique within a model (``porosity[wood_15]``, ``beverloo_c``).
    initial : float
        Start value of the fit; for an effect, the value that switches the effect off.
    lower, upper : float
        Bounds of the fit (``lower <= initial <= upper``).
    unit : str
        SI unit (``"-"`` for dimensionless).
    owner : str or None
        The material (or case) this parameter belongs to; a held-out point whose owner has no
        training point cannot be predicted by such a parameter.
    plausible : tuple of (float, float) or None
        Range of physically plausible values, inside the fit bounds; a fitted value outside it
        is reported as implausible and the effect is rejected (None: the fit bounds).
    """

    name: str
    initial: float
    lower: float
    upper: float
    unit: str = "-"
    owner: str | None = None
    plausible: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if not self.lower <= self.initial <= self.upper:
            raise ValueError(
                f"parameter {self.name}: initial {self.initial} outside [{self.lower}, "
                f"{self.upper}]"
            )

    def implausible(self, value: float) -> str | None:
        """None if ``value`` lies in the plausible range, else why not."""
        if self.plausible is None:
            return None
        lo, hi = self.plausible
        if lo <= value <= hi:
            return None
        return f"{self.name} = {value:.4g} outside the plausible range [{lo:g}, {hi:g}]"


@dataclass(frozen=True)
class Observations:
    """Measured points of one quantity as arrays (SI).

    Attributes
    ----------
    quantity : str
        ``pressure_drop`` or ``discharge``.
    case_ids, materials, groups : tuple of str, length n
        Row identifiers, material names and condition groups (points of one group are held out
        together).
    measured : numpy.ndarray, shape (n,)
        Measured values in ``unit``.
    unit : str
        SI unit of ``measured``.
    noise : numpy.ndarray or None, shape (n,)
        Standard deviation of each measured value in the units of the residual: relative [-]
        for ``residual == "log"``, absolute [unit] for ``"linear"``; None when not given.
    inputs : dict of str to numpy.ndarray, shape (n,) each
        Model inputs per point (SI; NaN where not measured).
    descriptors : dict of str to numpy.ndarray, shape (n,) each
        Candidate descriptors of the residual structure (NaN where not known).
    skipped : tuple of (case_id, reason)
        Rows of the file that the model cannot address.
    notes : tuple of str
        How missing inputs were obtained (estimates, assumptions).
    residual : {"log", "linear"}
        ``log``: the loop fits ``ln(pred / meas)`` (relative errors: pressure drop, mass flow);
        ``linear``: ``pred - meas`` (velocities that reach zero near walls).
    owners : tuple of str
        Owner of each point's calibration parameters (the material, or the case of a profile);
        empty: the material.
    text : dict of str to tuple of str, length n each
        Text inputs per point (``source``: the measurement file or table of the row).
    """

    quantity: str
    case_ids: tuple[str, ...]
    materials: tuple[str, ...]
    groups: tuple[str, ...]
    measured: np.ndarray
    unit: str
    noise: np.ndarray | None
    inputs: dict[str, np.ndarray]
    descriptors: dict[str, np.ndarray]
    skipped: tuple[tuple[str, str], ...] = ()
    notes: tuple[str, ...] = ()
    residual: str = "log"
    owners: tuple[str, ...] = ()
    text: dict[str, tuple[str, ...]] = field(default_factory=dict)

    def inputs_text(self, name: str) -> tuple[str, ...]:
        """Text input ``name`` per point (empty strings where the quantity has none)."""
        return self.text.get(name, ("",) * self.n)

    @property
    def owner_of(self) -> tuple[str, ...]:
        """Owner of each point's calibration parameters (``owners`` or the materials)."""
        return self.owners or self.materials

    @property
    def n(self) -> int:
        """Number of points."""
        return len(self.case_ids)

    def subset(self, index: np.ndarray) -> Observations:
        """The points ``index`` (integer array) as new observations."""
        idx = np.asarray(index, dtype=int)
        pick = lambda t: tuple(t[i] for i in idx)  # noqa: E731
        return Observations(
            quantity=self.quantity,
            case_ids=pick(self.case_ids),
            materials=pick(self.materials),
            groups=pick(self.groups),
            measured=self.measured[idx],
            unit=self.unit,
            noise=None if self.noise is None else self.noise[idx],
            inputs={k: v[idx] for k, v in self.inputs.items()},
            descriptors={k: v[idx] for k, v in self.descriptors.items()},
            skipped=self.skipped,
            notes=self.notes,
            residual=self.residual,
            owners=pick(self.owners) if self.owners else (),
            text={k: pick(v) for k, v in self.text.items()},
        )


@dataclass(frozen=True)
class BedTerms:
    """Intermediate quantities of the packed-bed pressure drop, per point (arrays, SI).

    Attributes
    ----------
    d_eff : numpy.ndarray
        Equivalent particle diameter in Ergun's law [m].
    eps : numpy.ndarray
        Bed (core) porosity [-].
    wall_excess : numpy.ndarray
        Porosity excess of a wall layer over the core [-] (0: no wall layer).
    wall_thickness : numpy.ndarray
        Thickness of the wall layer in equivalent particle diameters [-].
    factor : numpy.ndarray
        Multiplier of the pressure gradient [-] (calibration scale, shape resistance).
    viscous, inertial : numpy.ndarray
        Ergun's constants of the linear and the quadratic term [-] (calibrated, and modified by
        wall corrections).
    extra_gradient : numpy.ndarray
        Pressure gradient that does not belong to the bed (inlet, distributor, screen) [Pa/m].
    """

    d_eff: np.ndarray
    eps: np.ndarray
    wall_excess: np.ndarray
    wall_thickness: np.ndarray
    factor: np.ndarray
    viscous: np.ndarray
    inertial: np.ndarray
    extra_gradient: np.ndarray


@dataclass(frozen=True)
class OrificeTerms:
    """Intermediate quantities of Beverloo's discharge law, per point (arrays, SI).

    Attributes
    ----------
    d : numpy.ndarray
        Particle diameter in the empty annulus ``k d`` [m].
    c, k : numpy.ndarray
        Discharge and empty-annulus constants [-].
    rho_b : numpy.ndarray
        Flowing bulk density [kg/m^3].
    factor : numpy.ndarray
        Multiplier of the mass flow [-] (e.g. the gas counterflow correction).
    """

    d: np.ndarray
    c: np.ndarray
    k: np.ndarray
    rho_b: np.ndarray
    factor: np.ndarray


@dataclass(frozen=True)
class ProfileTerms:
    """Intermediate quantities of the kinematic profile, per point (arrays, SI).

    Attributes
    ----------
    diffusion_length : numpy.ndarray
        B [m].
    mean_velocity : numpy.ndarray
        Width-mean descent velocity V of the point's case [m/s].
    wall_retardation : numpy.ndarray
        Fraction ``f`` by which the velocity at the side wall is slowed [-] (0: none).
    wall_layer : numpy.ndarray
        Decay length of the retardation away from the wall [m].
    plate_factor : numpy.ndarray
        Ratio of the velocity seen at the front plate to the depth mean [-] (1: none).
    """

    diffusion_length: np.ndarray
    mean_velocity: np.ndarray
    wall_retardation: np.ndarray
    wall_layer: np.ndarray
    plate_factor: np.ndarray


#: Terms of a baseline model: closed forms (pressure drop, discharge) and descent profiles.
Terms = BedTerms | OrificeTerms | ProfileTerms


class QuantityModel(Protocol):
    """A baseline model of one quantity: calibration parameters, terms and evaluation."""

    quantity: str

    def parameters(self, obs: Observations) -> tuple[Parameter, ...]:
        """Free calibration parameters for these observations."""
        ...

    def terms(self, obs: Observations, theta: np.ndarray) -> Terms:
        """The model's terms at calibration parameters ``theta``."""
        ...

    def evaluate(self, obs: Observations, terms: Terms) -> np.ndarray:
        """Predicted values, shape (n,), in ``obs.unit``."""
        ...


__all__ = [
    "BedTerms",
    "LoopError",
    "Observations",
    "OrificeTerms",
    "Parameter",
    "ProfileTerms",
    "QuantityModel",
    "Terms",
]
