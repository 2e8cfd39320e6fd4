"""Measured-like data with hidden effects, in the exchange format, for testing the loop (rom.loop).

Longer than 800 lines because the generators of the three quantities share their materials,
truth record and writers, and each carries a true law of its own that must stay readable beside
the others.

The generators write ``materials.csv`` and ``tube_pressure_drop.csv`` or ``tube_discharge.csv``
into a folder, from a "true" model that may contain effects the loop's baselines lack, with
log-normal measurement noise. The loop is never told which effects are in the data: the
returned :class:`Truth` is for the test's assertions only.

The true laws are written here independently of the loop's effects where a more detailed law
exists, so the loop has to recognise an effect, not re-fit its own formula:

- ``wall_channelling``: a radial porosity profile near the tube wall (damped oscillation, after
  de Klerk, AIChE J. 49 (2003) 2022, doi:10.1002/aic.690490812) with Ergun's law in each of
  many annular rings at a common pressure gradient (the loop's effect has a single wall layer);
- ``size_distribution``: Ergun's viscous term on the Sauter diameter of the log-normal through
  d10, d50, d90 written to materials.csv, the inertial term on ``sqrt(d32 d50)`` (the loop's
  effect moves one diameter for both);
- ``wall_correction``: Foumeny et al.'s wall-corrected law (the loop's wall effects are Mehta &
  Hawley's surface factor, a wall-zone bypass of the inertial term and a wall layer);
- ``offset``, ``drift``: the pressure transducer reads 5 % high, or drifts linearly with the
  trial index (the loop's drift is exponential);
- ``non_bed_loss``: a support screen with a laminar and a quadratic part (the loop's is
  quadratic only);
- ``ergun_form``: Macdonald's constants 180 and 1.8 instead of Ergun's (a model-form error that
  no effect should take);
- ``particle_shape``: shape-dependent Ergun constants, ``150 psi^-1.5`` for the viscous and
  ``1.75 psi^-4/3`` for the inertial term (after the trend reported by Nemec & Levec, Chem.
  Eng. Sci. 60 (2005) 6947, doi:10.1016/j.ces.2005.05.068; the loop's effect is a single power
  of the sphericity); for discharge, a wider empty annulus ``k psi^-2`` (the loop's effect:
  ``k (1 + a (1 - psi))``);
- ``particle_wear``: the diameter shrinks linearly with the trial index (the loop's effect:
  exponentially);
- ``gas_counterflow``: Beverloo times ``(1 - 1.3 G / (rho_b g))^0.6`` with the Ergun gradient
  ``G`` of the counter-flowing air in the bed (after Crewdson et al., Powder Technol. 16 (1977)
  197, doi:10.1016/0032-5910(77)87007-7, whose square root the loop's effect uses; the exponent
  0.6 is the generator's own, so that the loop's law is not the true one).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rom.case import QuantilePSD
from rom.loop.models import DISCHARGE_AIR_PRESSURE_PA, DISCHARGE_AIR_TEMPERATURE_K
from rom.physics.constants import G
from rom.physics.correlations import (
    ERGUN_INERTIAL,
    ERGUN_VISCOUS,
    beverloo_circular,
    de_klerk_wall_porosity,
    ergun_coefficients,
    ergun_pressure_gradient,
    ergun_superficial_velocity,
)
from rom.physics.gas import air_density, air_viscosity

PRESSURE_DROP_EFFECTS = (
    "wall_channelling",
    "wall_correction",
    "size_distribution",
    "particle_shape",
    "particle_wear",
    "offset",
    "drift",
    "non_bed_loss",
    "ergun_form",
)
DISCHARGE_EFFECTS = ("gas_counterflow", "particle_wear", "particle_shape")

#: Gas state of the synthetic pressure-drop runs [K], [Pa].
GAS_TEMPERATURE_K = 293.15
GAS_PRESSURE_PA = 100500.0
#: True relative size loss per trial of the wear effect [-] (linear in the trial index).
WEAR_PER_TRIAL = 0.003
#: Constant relative offset of the pressure transducer [-].
TRUE_OFFSET = 0.05
#: Relative drift of the pressure transducer per trial [-] (linear in the trial index).
TRUE_DRIFT_PER_TRIAL = 0.003
#: Screen below the bed: loss coefficient and its low-Reynolds part on a 1 mm wire [-], [m].
SCREEN_K, SCREEN_LAMINAR, SCREEN_WIRE_M = 300.0, 20.0, 1e-3
#: Ergun constants of a packing that follows Macdonald et al. rather than Ergun [-].
MACDONALD_VISCOUS, MACDONALD_INERTIAL = 180.0, 1.8
#: True ratio of the orifice gas gradient to the bed gradient of the counterflow effect [-] and
#: the exponent of the reduction (the loop's effect: 1/2).
COUNTERFLOW_BETA, COUNTERFLOW_POWER = 1.3, 0.6
#: True Beverloo constants of the synthetic discharge [-].
TRUE_C, TRUE_K = 0.60, 1.4
#: True power of the sphericity in the empty-annulus constant, ``k psi^-p`` [-].
ANNULUS_SHAPE_POWER = 2.0
#: Largest orifice of the synthetic discharge, as a fraction of the tube diameter [-].
MAX_ORIFICE_TO_CONTAINER = 0.4
#: Largest local porosity in the wall profile (Ergun's law is not meant for eps -> 1) [-].
MAX_LOCAL_POROSITY = 0.6


@dataclass(frozen=True)
class SyntheticMaterial:
    """A made-up granular material (SI)."""

    name: str
    d50_m: float
    d10_m: float | None
    d90_m: float | None
    sphericity: float
    particle_density_kg_m3: float
    porosity: float
    porosity_reported: bool = True

    @property
    def d32_m(self) -> float:
        """Sauter diameter of the log-normal through d10, d50, d90 [m] (d50 if monodisperse)."""
        if self.d10_m is None or self.d90_m is None:
            return self.d50_m
        return QuantilePSD(self.d50_m, self.d10_m, self.d90_m).sauter_diameter_m

    @property
    def bulk_density_kg_m3(self) -> float:
        """``rho_p (1 - eps)`` [kg/m^3]."""
        return self.particle_density_kg_m3 * (1.0 - self.porosity)


@dataclass(frozen=True)
class Truth:
    """What the generator put into the data (for assertions only)."""

    quantity: str
    effects: tuple[str, ...]
    materials: tuple[SyntheticMaterial, ...]
    n_points: int
    noise: float


def random_materials(
    rng: np.random.Generator, n: int, *, d_range: tuple[float, float], unreported_porosity: int
) -> tuple[SyntheticMaterial, ...]:
    """``n`` materials with varied size, spread, sphericity, density and porosity.

    Every descriptor varies in every data set, with or without effects, so that the loop cannot
    find an effect from the mere presence of variation. The first ``unreported_porosity``
    materials get no porosity in materials.csv (the loop must calibrate it).
    """
    out = []
    d = np.exp(rng.uniform(math.log(d_range[0]), math.log(d_range[1]), n))
    sigma = rng.uniform(0.3, 0.7, n)
    psi = rng.uniform(0.72, 1.0, n)
    # alternate broad and monodisperse materials so that spread and size are not confounded
    for i in range(n):
        s = sigma[i] if i % 2 == 0 else 0.0
        d10 = d[i] * math.exp(-QuantilePSD.Z90 * s) if s > 0 else None
        d90 = d[i] * math.exp(QuantilePSD.Z90 * s) if s > 0 else None
        out.append(
            SyntheticMaterial(
                name=f"mat{i}",
                d50_m=float(d[i]),
                d10_m=d10,
                d90_m=d90,
                sphericity=float(1.0 if i % 4 == 1 else psi[i]),
                particle_density_kg_m3=float(rng.uniform(600.0, 4000.0)),
                porosity=float(rng.uniform(0.36, 0.46)),
                porosity_reported=i >= unreported_porosity,
            )
        )
    return tuple(out)


def write_materials(folder: Path, materials: tuple[SyntheticMaterial, ...]) -> None:
    """materials.csv with d50, d10, d90, sphericity, particle density and porosity."""
    header = [
        "material",
        "d50_m",
        "d10_m",
        "d90_m",
        "sphericity",
        "particle_density_kg_m3",
        "bulk_porosity",
        "size_distribution",
        "source",
    ]
    with (folder / "materials.csv").open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for m in materials:
            w.writerow(
                [
                    m.name,
                    f"{m.d50_m:.6g}",
                    "" if m.d10_m is None else f"{m.d10_m:.6g}",
                    "" if m.d90_m is None else f"{m.d90_m:.6g}",
                    f"{m.sphericity:.4f}",
                    f"{m.particle_density_kg_m3:.1f}",
                    f"{m.porosity:.4f}" if m.porosity_reported else "",
                    "monodisperse" if m.d10_m is None else "log-normal",
                    "synthetic",
                ]
            )


def _ring_gradient(
    u0: float,
    d: float,
    eps_bulk: float,
    container: float,
    rho: float,
    mu: float,
    viscous: float,
    inertial: float,
) -> float:
    """Common gradient of many annular rings with the wall profile, parallel flow.

    The porosity of each ring is de Klerk's profile at its mid wall distance, clipped to
    [0.2, :data:`MAX_LOCAL_POROSITY`]; ``viscous`` and ``inertial`` are Ergun's constants.
    """
    radius = 0.5 * container
    # rings uniform in wall distance, fine near the wall where the porosity varies
    edges = np.concatenate([np.linspace(0.0, min(5.0 * d, radius), 201), [radius]])
    edges = np.unique(edges)
    mid = 0.5 * (edges[:-1] + edges[1:])
    area = math.pi * ((radius - edges[:-1]) ** 2 - (radius - edges[1:]) ** 2)
    eps = np.clip(de_klerk_wall_porosity(mid / d, eps_bulk), 0.2, MAX_LOCAL_POROSITY)
    coefficients = {"viscous": viscous, "inertial": inertial}

    def flow(g: float) -> float:
        u = ergun_superficial_velocity(g, d, eps, rho, mu, **coefficients)
        return float(np.sum(u * area) / (math.pi * radius**2))

    lo, hi = 1e-6, float(ergun_pressure_gradient(u0, d, eps_bulk, rho, mu, **coefficients)) * 2.0
    for _ in range(80):
        mid_g = math.sqrt(lo * hi)
        lo, hi = (mid_g, hi) if flow(mid_g) < u0 else (lo, mid_g)
    return math.sqrt(lo * hi)


def foumeny_constants(d: float, container: float) -> tuple[float, float]:
    """Viscous and inertial constants of Foumeny et al.'s wall-corrected packed-bed law [-].

    ``f = 130 / Re_m + k / (0.335 k + 2.28)`` with ``k = D / d`` (Foumeny, Benyahia, Castro,
    Moallemi & Roshani, Int. J. Heat Mass Transfer 36 (1993) 536,
    doi:10.1016/0017-9310(93)80028-R, as compared by Eisfeld & Schnitzlein, Chem. Eng. Sci. 56
    (2001) 4321): in Ergun's notation a viscous constant 130 and an inertial one that falls
    from about 3 in wide tubes as d/D grows. The loop's wall effects have other forms.
    """
    k = container / d
    return 130.0, k / (0.335 * k + 2.28)


def screen_gradient(u0: float, rho: float, mu: float, bed_height: float) -> float:
    """Loss of a support screen spread over the bed height [Pa/m]: ``(K + K_l / Re_w) rho u^2/2``."""
    re_w = rho * u0 * SCREEN_WIRE_M / mu
    return (SCREEN_K + SCREEN_LAMINAR / re_w) * 0.5 * rho * u0**2 / bed_height


def true_pressure_gradient(
    m: SyntheticMaterial,
    u0: float,
    container: float,
    trial: int,
    effects: tuple[str, ...],
    bed_height: float = 1.0,
) -> float:
    """The generator's true (measured-as) pressure gradient [Pa/m] with the given effects.

    Forms differ from the loop's effects: the size distribution puts the viscous term on the
    Sauter diameter and the inertial one on ``sqrt(d32 d50)``; wear shrinks the diameter
    linearly; the wall correction is Foumeny et al.'s; a drift is linear in the trial index;
    the screen loss has a laminar part.
    """
    rho = air_density(GAS_TEMPERATURE_K, GAS_PRESSURE_PA)
    mu = air_viscosity(GAS_TEMPERATURE_K)
    d_v = m.d32_m if "size_distribution" in effects else m.d50_m
    d_i = math.sqrt(m.d32_m * m.d50_m) if "size_distribution" in effects else m.d50_m
    shrink = 1.0 - WEAR_PER_TRIAL * trial if "particle_wear" in effects else 1.0
    d_v, d_i = d_v * m.sphericity * shrink, d_i * m.sphericity * shrink
    viscous, inertial = ERGUN_VISCOUS, ERGUN_INERTIAL
    if "ergun_form" in effects:
        viscous, inertial = MACDONALD_VISCOUS, MACDONALD_INERTIAL
    if "wall_correction" in effects:
        viscous, inertial = foumeny_constants(d_v, container)
    if "particle_shape" in effects:
        viscous *= m.sphericity**-1.5
        inertial *= m.sphericity ** (-4.0 / 3.0)
    if "wall_channelling" in effects:
        grad = _ring_gradient(u0, d_v, m.porosity, container, rho, mu, viscous, inertial)
    else:
        # Ergun's two terms, each on its own diameter (equal unless the size distribution acts)
        a, _ = ergun_coefficients(d_v, m.porosity, rho, mu, viscous=viscous, inertial=inertial)
        _, b = ergun_coefficients(d_i, m.porosity, rho, mu, viscous=viscous, inertial=inertial)
        grad = float(a * u0 + b * u0 * u0)
    if "non_bed_loss" in effects:
        grad += screen_gradient(u0, rho, mu, bed_height)
    if "offset" in effects:
        grad *= 1.0 + TRUE_OFFSET
    if "drift" in effects:
        grad *= 1.0 + TRUE_DRIFT_PER_TRIAL * trial
    return grad


def write_pressure_drop_folder(
    folder: str | Path,
    effects: tuple[str, ...] = (),
    *,
    seed: int = 0,
    n_materials: int = 8,
    tubes_m: tuple[float, ...] = (0.15, 0.25, 0.4),
    velocities_m_s: tuple[float, ...] = (0.3, 0.7, 1.2),
    noise: float = 0.03,
) -> Truth:
    """A measured-like tube pressure-drop folder with hidden ``effects``.

    Parameters
    ----------
    folder : str or Path
        Created if missing.
    effects : tuple of str
        Any of :data:`PRESSURE_DROP_EFFECTS`.
    seed : int
        Seed of materials, trial order and noise.
    n_materials : int
        Number of materials (one of them without a reported porosity).
    tubes_m : tuple of float
        Tube diameters [m].
    velocities_m_s : tuple of float
        Superficial gas velocities [m/s].
    noise : float
        Relative standard deviation of the log-normal noise [-], also written as
        ``dp_std_Pa_m``.
    """
    bad = set(effects) - set(PRESSURE_DROP_EFFECTS)
    if bad:
        raise ValueError(f"unknown pressure-drop effects {sorted(bad)}")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    mats = random_materials(rng, n_materials, d_range=(0.004, 0.02), unreported_porosity=1)
    write_materials(folder, mats)
    rows = []
    n_points = n_materials * len(tubes_m) * len(velocities_m_s)
    trials = rng.permutation(n_points)
    k = 0
    for m in mats:
        for tube in tubes_m:
            for u0 in velocities_m_s:
                t = int(trials[k] * 40 // n_points)
                dp = true_pressure_gradient(m, u0, tube, t, effects)
                meas = dp * math.exp(noise * rng.standard_normal())
                q_m3_h = u0 * 0.25 * math.pi * tube**2 * 3600.0
                rows.append(
                    [
                        f"S{k:03d}",
                        m.name,
                        "tube",
                        f"{tube:.4f}",
                        "1.0",
                        "air",
                        f"{GAS_TEMPERATURE_K:.2f}",
                        f"{GAS_PRESSURE_PA:.0f}",
                        f"{q_m3_h:.4f}",
                        f"{meas:.6g}",
                        f"{noise * meas:.4g}",
                        str(t),
                        "synthetic",
                    ]
                )
                k += 1
    header = [
        "case_id",
        "material",
        "container",
        "container_diameter_m",
        "bed_height_m",
        "gas",
        "gas_temperature_K",
        "gas_pressure_Pa",
        "gas_flow_m3_h",
        "dp_per_m_Pa_m",
        "dp_std_Pa_m",
        "trial_index",
        "source",
    ]
    _write(folder / "tube_pressure_drop.csv", header, rows)
    return Truth("pressure_drop", tuple(effects), mats, len(rows), noise)


def true_mass_flow(
    m: SyntheticMaterial, orifice: float, gas_load: float, trial: int, effects: tuple[str, ...]
) -> float:
    """The generator's true discharge [kg/s] with the given effects."""
    d = m.d50_m
    if "particle_wear" in effects:
        d *= 1.0 - WEAR_PER_TRIAL * trial
    k = TRUE_K * m.sphericity**-ANNULUS_SHAPE_POWER if "particle_shape" in effects else TRUE_K
    w = float(beverloo_circular(orifice, d, m.bulk_density_kg_m3, c=TRUE_C, k=k))
    if "gas_counterflow" in effects:
        w *= max(1.0 - COUNTERFLOW_BETA * gas_load, 0.0) ** COUNTERFLOW_POWER
    return w


def write_discharge_folder(
    folder: str | Path,
    effects: tuple[str, ...] = (),
    *,
    seed: int = 0,
    n_materials: int = 10,
    orifice_diameters: tuple[float, ...] = (6.5, 9.0, 13.0, 18.0),
    gas_loads: tuple[float, ...] = (0.0, 0.2, 0.4),
    container_m: float = 0.3,
    noise: float = 0.03,
) -> Truth:
    """A measured-like tube discharge folder with hidden ``effects``.

    Parameters
    ----------
    folder : str or Path
        Created if missing.
    effects : tuple of str
        Any of :data:`DISCHARGE_EFFECTS`.
    seed : int
        Seed of materials, trial order and noise.
    n_materials : int
        Number of materials.
    orifice_diameters : tuple of float
        Orifice diameters in largest particle diameters (d90, or d50 if monodisperse) [-];
        above 6, the arching-limit rule of :meth:`rom.case.Material.minimum_opening_m`.
    gas_loads : tuple of float
        Gas pressure gradient over bulk weight, ``G / (rho_b g)`` [-]; the gas flow written
        to the file is the one that gives it by Ergun's law.
    container_m : float
        Tube diameter [m].
    noise : float
        Relative standard deviation of the log-normal noise [-] (not written: the format has
        no noise column for discharge).
    """
    bad = set(effects) - set(DISCHARGE_EFFECTS)
    if bad:
        raise ValueError(f"unknown discharge effects {sorted(bad)}")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    mats = random_materials(rng, n_materials, d_range=(0.003, 0.012), unreported_porosity=0)
    write_materials(folder, mats)
    rho_g = air_density(DISCHARGE_AIR_TEMPERATURE_K, DISCHARGE_AIR_PRESSURE_PA)
    mu_g = air_viscosity(DISCHARGE_AIR_TEMPERATURE_K)
    area = 0.25 * math.pi * container_m**2
    # orifices above 0.4 D are left out: Beverloo's law assumes the orifice far from the wall
    combos = [
        (m, ratio * (m.d90_m or m.d50_m), load)
        for m in mats
        for ratio in orifice_diameters
        if ratio * (m.d90_m or m.d50_m) <= MAX_ORIFICE_TO_CONTAINER * container_m
        for load in gas_loads
    ]
    trials = rng.permutation(len(combos))
    rows = []
    for k, (m, orifice, load) in enumerate(combos):
        d_eff = m.sphericity * m.d32_m
        grad = load * m.bulk_density_kg_m3 * G
        u0 = float(ergun_superficial_velocity(grad, d_eff, m.porosity, rho_g, mu_g))
        t = int(trials[k] * 40 // len(combos))
        w = true_mass_flow(m, orifice, load, t, effects)
        meas = w * math.exp(noise * rng.standard_normal())
        rows.append(
            [
                f"Q{k:03d}",
                m.name,
                "tube",
                f"{container_m:.4f}",
                "circle",
                f"{orifice:.6g}",
                f"{u0 * area * 3600.0:.6g}",
                f"{meas:.6g}",
                str(t),
                "synthetic",
            ]
        )
    header = [
        "case_id",
        "material",
        "container",
        "container_diameter_m",
        "orifice_shape",
        "orifice_diameter_m",
        "gas_flow_m3_h",
        "mass_flow_kg_s",
        "trial_index",
        "source",
    ]
    _write(folder / "tube_discharge.csv", header, rows)
    return Truth("discharge", tuple(effects), mats, len(rows), noise)


def _write(path: Path, header: list[str], rows: list[list[str]]) -> None:
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)


__all__ = [
    "DISCHARGE_EFFECTS",
    "PRESSURE_DROP_EFFECTS",
    "SyntheticMaterial",
    "Truth",
    "random_materials",
    "true_mass_flow",
    "true_pressure_gradient",
    "write_discharge_folder",
    "write_pressure_drop_folder",
    "write_fem_profile_folder",
    "write_profile_folder",
]


# --------------------------------------------------------------------------------------------
# Descent profiles
# --------------------------------------------------------------------------------------------

PROFILE_EFFECTS = ("wall_friction", "size_distribution", "front_back_friction")
#: True diffusion length over the diameter that sets it [-] (Nedderman & Tuzun: B = 2-3 d).
TRUE_DIFFUSION_RATIO = 2.5
#: True wall retardation: velocity lost at the wall [-] over a linear layer of this many d50.
TRUE_WALL_LOSS, TRUE_WALL_LAYER = 0.5, 6.0
#: True plate lag at the limit stress [-], fill height [m] and Janssen constants of the plate
#: stress (a slice balance with K = 0.5, mu_w = 0.25 over the 0.48 m hydraulic diameter).
TRUE_PLATE_LOSS, FILL_HEIGHT_M = 0.35, 2.3
TRUE_JANSSEN_LENGTH_M = 0.48 / (4.0 * 0.25 * 0.5)


#: Columns of descent_profile.csv as the generators write them.
PROFILE_HEADER = [
    "case_id",
    "material",
    "slide_opening_m",
    "gas_flow_m3_h",
    "level",
    "level_height_m",
    "x_m",
    "v_m_s",
    "v_std_m_s",
]


def _profile_rows(
    case: str,
    material: str,
    opening: float,
    level: float,
    x: np.ndarray,
    v_true: np.ndarray,
    sigma: float,
    rng: np.random.Generator,
) -> list[list[str]]:
    """Rows of one profile: ``v_true`` at ``x`` plus normal noise of standard deviation
    ``sigma`` [m/s] (written as ``v_std_m_s``), no gas."""
    v = np.asarray(v_true) + sigma * rng.standard_normal(len(x))
    return [
        [
            case,
            material,
            f"{opening:.4f}",
            "0",
            f"level_{level:g}",
            f"{level:.4f}",
            f"{xi:.4f}",
            f"{vi:.6g}",
            f"{sigma:.4g}",
        ]
        for xi, vi in zip(x, v, strict=True)
    ]


def kinematic_fd(
    x: np.ndarray,
    z: float | np.ndarray,
    half_width: float,
    outlet_half_width: float,
    b: float,
    n_nodes: int = 301,
    dz: float = 1e-3,
) -> np.ndarray:
    """``v / V`` of the kinematic model by finite differences, independent of the cosine series.

    Solves ``dv/dz = B d2v/dx2`` on ``[0, W]`` with zero flux at both ends (mirror nodes),
    marching up from a uniform outflow through ``x < a`` at ``z = 0``: ten backward-Euler steps
    damp the start discontinuity, then Crank-Nicolson (Nedderman & Tuzun, Powder Technol. 22
    (1979) 243, doi:10.1016/0032-5910(79)80030-3).

    Returns
    -------
    numpy.ndarray
        The profile interpolated at ``x``: shape (len(x),) for a scalar ``z``, else
        (len(z), len(x)).
    """
    from scipy.linalg import solve_banded

    levels = np.atleast_1d(np.asarray(z, dtype=float))
    h = half_width / (n_nodes - 1)
    xs = np.linspace(0.0, half_width, n_nodes)
    # cell-average of the top hat so that the discrete flux is exact
    lo_edge = np.clip(xs - 0.5 * h, 0.0, half_width)
    hi_edge = np.clip(xs + 0.5 * h, 0.0, half_width)
    inside = np.clip(np.minimum(hi_edge, outlet_half_width) - lo_edge, 0.0, None)
    v = inside / (hi_edge - lo_edge) * half_width / outlet_half_width
    lap = np.zeros((3, n_nodes))  # banded second difference with mirror ends
    lap[0, 1:] = 1.0
    lap[1, :] = -2.0
    lap[2, :-1] = 1.0
    lap[0, 1] = 2.0
    lap[2, -2] = 2.0
    lap /= h * h
    out = np.empty((levels.size, np.size(x)))
    z_now, i = 0.0, 0
    for j in np.argsort(levels):
        steps = max(int(math.ceil((levels[j] - z_now) / dz)), 1)
        step = (levels[j] - z_now) / steps
        for _ in range(steps):
            theta = 1.0 if i < 10 else 0.5
            a_band = -theta * step * b * lap
            a_band[1] += 1.0
            rhs = v
            if theta < 1.0:
                lv = lap[1] * v
                lv[:-1] += lap[0, 1:] * v[1:]
                lv[1:] += lap[2, :-1] * v[:-1]
                rhs = v + (1.0 - theta) * step * b * lv
            v = solve_banded((1, 1), a_band, rhs)
            i += 1
        z_now = levels[j]
        out[j] = np.interp(x, xs, v)
    return out[0] if np.ndim(z) == 0 else out


def write_profile_folder(
    folder: str | Path,
    effects: tuple[str, ...] = (),
    *,
    seed: int = 0,
    n_materials: int = 4,
    slide_openings_m: tuple[float, ...] = (0.06, 0.10),
    levels_m: tuple[float, ...] = (1.0, 1.6, 2.2),
    x_m: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3, 0.4, 0.48, 0.53, 0.56, 0.58, 0.59),
    half_width_m: float = 0.6,
    noise: float = 0.01,
) -> Truth:
    """A measured-like descent_profile.csv with hidden ``effects`` (true law by finite differences).

    Parameters
    ----------
    folder : str or Path
        Created if missing.
    effects : tuple of str
        Any of :data:`PROFILE_EFFECTS`: ``wall_friction`` (a linear retardation layer of
        :data:`TRUE_WALL_LAYER` d50, flux kept), ``size_distribution`` (B from d32, not d50),
        ``front_back_friction`` (the plate layer lags by a Janssen-stress fraction).
    seed : int
        Seed of materials, velocities and noise.
    n_materials : int
        Materials; each is run at every slide opening (one case each).
    slide_openings_m, levels_m, x_m : tuple of float
        Outlet widths, level heights above the outlet and distances from the axis [m].
    half_width_m : float
        Half-width of the shaft [m] (that of the demonstrator: 0.6 m).
    noise : float
        Standard deviation of the noise as a fraction of the case's mean velocity [-], written
        as ``v_std_m_s``.
    """
    bad = set(effects) - set(PROFILE_EFFECTS)
    if bad:
        raise ValueError(f"unknown profile effects {sorted(bad)}")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    mats = random_materials(rng, n_materials, d_range=(0.005, 0.016), unreported_porosity=0)
    write_materials(folder, mats)
    x = np.asarray(x_m, dtype=float)
    grid = (np.arange(400) + 0.5) * half_width_m / 400
    rows = []
    k = 0
    for m in mats:
        size = m.d32_m if "size_distribution" in effects else m.d50_m
        b = TRUE_DIFFUSION_RATIO * size
        for opening in slide_openings_m:
            case = f"P{k:02d}"
            k += 1
            mean_v = float(rng.uniform(0.002, 0.008))
            both = kinematic_fd(
                np.concatenate([x, grid]), np.array(levels_m), half_width_m, 0.5 * opening, b
            )
            for level, row in zip(levels_m, both, strict=True):
                shape, shape_g = row[: x.size], row[x.size :]
                if "wall_friction" in effects:
                    layer = TRUE_WALL_LAYER * m.d50_m

                    def slow(xx: np.ndarray, layer: float = layer) -> np.ndarray:
                        return 1.0 - TRUE_WALL_LOSS * np.clip(
                            1.0 - (half_width_m - xx) / layer, 0.0, 1.0
                        )

                    shape = shape * slow(x) / float(np.mean(shape_g * slow(grid)))
                if "front_back_friction" in effects:
                    depth = max(FILL_HEIGHT_M - level, 0.0)
                    stress = 1.0 - math.exp(-depth / TRUE_JANSSEN_LENGTH_M)
                    shape = shape * (1.0 - TRUE_PLATE_LOSS * stress)
                rows += _profile_rows(
                    case, m.name, opening, level, x, mean_v * shape, noise * mean_v, rng
                )
    _write(folder / "descent_profile.csv", PROFILE_HEADER, rows)
    return Truth("descent_profile", tuple(effects), mats, len(rows), noise)


# --------------------------------------------------------------------------------------------
# Descent profiles from the FEM solver
# --------------------------------------------------------------------------------------------

#: Navier slip lengths [m] of the FEM data: walls that let the burden slide (no wall effect)
#: and walls that hold it back (the ``wall_friction`` effect: beta -> 0 is no slip).
FEM_FREE_SLIP_M, FEM_WALL_FRICTION_SLIP_M = 1.0, 0.002
FEM_PROFILE_EFFECTS = ("wall_friction",)


def write_fem_profile_folder(
    folder: str | Path,
    effects: tuple[str, ...] = ("wall_friction",),
    *,
    seed: int = 0,
    slide_openings_m: tuple[float, ...] = (0.06, 0.08, 0.10, 0.12),
    levels_m: tuple[float, ...] = (1.0, 1.3, 1.6, 2.0),
    x_m: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3, 0.4, 0.48, 0.53, 0.56, 0.58, 0.59),
    noise: float = 0.01,
    mesh_size_m: float | None = None,
    yield_pressure: str = "lithostatic",
) -> tuple[Truth, dict]:
    """A measured-like descent_profile.csv from the FEM continuum solver (no kinematic law).

    The demonstrator's shaft without internals (hopper, slide opening, DR pellets with their
    built-in rheology) is solved by :mod:`fem_core` at every slide opening; the profiles are
    sampled on ``levels_m`` (height above the outlet) at ``x_m`` and given noise of ``noise``
    times the case's mean velocity. ``wall_friction`` in ``effects`` solves with nearly
    no-slip walls (slip length :data:`FEM_WALL_FRICTION_SLIP_M`), otherwise the walls slip
    freely (:data:`FEM_FREE_SLIP_M`). The FEM knows nothing about the loop's kinematic baseline:
    the loop has to explain a continuum field. ``yield_pressure``: ``"lithostatic"`` (the
    default here: the stored fixtures in tests/data/loop_fem_profiles were made with it) or
    ``"solved"`` (the FEM's default: a field with arching, further from the loop's kinematic
    baseline).

    Returns
    -------
    (Truth, dict)
        What went in, and the provenance (solver settings, slip length, wall time).
    """
    import dataclasses
    import time

    from fem_core import MeshOptions, SolidNumerics, solve_solid
    from fem_core.post import VelocityEvaluator, descent_profile
    from rom.case import ShaftGeometry
    from rom.case.defaults import demonstrator_case
    from rom.engines.fem_bridge import fem_inputs

    bad = set(effects) - set(FEM_PROFILE_EFFECTS)
    if bad:
        raise ValueError(
            f"unknown FEM profile effects {sorted(bad)}; allowed: {list(FEM_PROFILE_EFFECTS)}"
        )
    if yield_pressure not in ("lithostatic", "solved"):
        raise ValueError(
            f"yield_pressure = {yield_pressure!r}: allowed are 'lithostatic' and 'solved'"
        )
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    base = demonstrator_case()
    geo = ShaftGeometry(cylinders=(), christmas_tree=None)
    slip = FEM_WALL_FRICTION_SLIP_M if "wall_friction" in effects else FEM_FREE_SLIP_M
    mat = base.material
    mat = dataclasses.replace(
        mat, rheology=dataclasses.replace(mat.rheology, wall_slip_length_m=slip)
    )
    syn = SyntheticMaterial(
        name=mat.name,
        d50_m=mat.d50_m,
        d10_m=getattr(mat.size_distribution, "d10_m", None),
        d90_m=getattr(mat.size_distribution, "d90_m", None),
        sphericity=mat.sphericity,
        particle_density_kg_m3=float(mat.particle_density_kg_m3 or 0.0),
        porosity=float(mat.bulk_porosity or 0.4),
    )
    write_materials(folder, (syn,))
    mesh = MeshOptions() if mesh_size_m is None else MeshOptions(mesh_size_m)
    numerics = SolidNumerics(mesh, pressure_feedback=yield_pressure == "solved")
    x = np.asarray(x_m, dtype=float)
    rows, t0 = [], time.perf_counter()
    for k, opening in enumerate(slide_openings_m):
        op = dataclasses.replace(base.operating, slide_opening_m=float(opening))
        case = base.with_(geometry=geo, material=mat, operating=op)
        inputs = fem_inputs(case)
        field = VelocityEvaluator(solve_solid(inputs.domain, inputs.solid, numerics))
        mean_v = base.operating.discharge_rate_m3_s / (geo.width_m * geo.depth_m)
        for level in levels_m:
            v_fem = descent_profile(field, f"level_{level:g}", float(level), x).v_m_s
            rows += _profile_rows(
                f"F{k:02d}", mat.name, opening, level, x, v_fem, noise * mean_v, rng
            )
    _write(folder / "descent_profile.csv", PROFILE_HEADER, rows)
    provenance = {
        "generator": "rom.loop.synthetic.write_fem_profile_folder",
        "solver": "fem_core.solve_solid (Bingham-Papanastasiou, Taylor-Hood, Navier slip)",
        "geometry": "demonstrator shaft without internals",
        "material": mat.name,
        "wall_slip_length_m": slip,
        "effects": list(effects),
        "seed": seed,
        "noise": noise,
        "yield_pressure": yield_pressure,
        "solid_numerics": repr(numerics),
        "wall_s": round(time.perf_counter() - t0, 2),
    }
    return Truth("descent_profile", tuple(effects), (syn,), len(rows), noise), provenance
