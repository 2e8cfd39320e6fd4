"""Descent profiles (descent_profile.csv): a kinematic baseline and its observations.

The FEM solver is too slow inside a loop that refits many times; the kinematic model of
Nedderman & Tuzun (Powder Technol. 22 (1979) 243, doi:10.1016/0032-5910(79)80030-3) is a fast,
physical baseline: the downward velocity ``v`` satisfies ``dv/dz = B d2v/dx2`` with ``z`` the
height above the outlet and ``B`` a diffusion length of a few particle diameters (B = 2-3 d).
For a flat-bottomed quasi-2D bin of half-width ``W`` with a central outlet of half-width ``a``,
no flux through the side walls and the symmetry axis, the solution is a cosine series
(:func:`rom.physics.kinematic.kinematic_shape`). The mean velocity over the width is the same
at every level (continuity), so each profile case has one mean velocity; the diffusion length
is ``b d50`` with ``b`` shared by all materials. Hopper and internals are not in this baseline
(it sees the shaft as a box of the case's width; the level height counts from the outlet plane).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rom.loop.base import LoopError, Observations, Parameter, ProfileTerms, Terms
from rom.measured.schema import MeasuredData
from rom.physics.kinematic import kinematic_shape, mode_count

#: Bounds of the diffusion length in particle diameters and its start value [-]
#: (Nedderman & Tuzun 1979: B about 2-3 d).
DIFFUSION_RATIO_BOUNDS, DIFFUSION_RATIO0 = (0.3, 20.0), 2.5
#: Bounds of a case's mean descent velocity [m/s].
MEAN_VELOCITY_BOUNDS = (1e-6, 0.5)


@dataclass(frozen=True)
class ProfileModel:
    """Kinematic baseline of descent profiles: ``v = V(case) S(x, z; b d50, W, a)``.

    Free: ``b`` (diffusion length over d50, shared) and one mean velocity per case, since the
    profile files carry no discharge rate.
    """

    quantity: str = "descent_profile"

    def parameters(self, obs: Observations) -> tuple[Parameter, ...]:
        """``diffusion_ratio`` and ``mean_velocity[<case>]`` per case."""
        out = [Parameter("diffusion_ratio", DIFFUSION_RATIO0, *DIFFUSION_RATIO_BOUNDS)]
        lo, hi = MEAN_VELOCITY_BOUNDS
        first, inverse = _cases(obs)
        start = np.bincount(inverse, weights=obs.measured) / np.bincount(inverse)
        for i, v in zip(first, start, strict=True):
            case = obs.owner_of[i]
            out.append(
                Parameter(f"mean_velocity[{case}]", float(np.clip(v, lo, hi)), lo, hi, "m/s", case)
            )
        return tuple(out)

    def terms(self, obs: Observations, theta: np.ndarray) -> ProfileTerms:
        """B = b d50; V of each point's case."""
        _, inverse = _cases(obs)
        return ProfileTerms(
            diffusion_length=float(theta[0]) * obs.inputs["d50"],
            mean_velocity=np.asarray(theta[1:], dtype=float)[inverse],
            wall_retardation=np.zeros(obs.n),
            wall_layer=np.ones(obs.n),
            plate_factor=np.ones(obs.n),
        )

    def evaluate(self, obs: Observations, terms: Terms) -> np.ndarray:
        """Descent velocity [m/s], with the flux of each level kept when a wall effect acts."""
        assert isinstance(terms, ProfileTerms)
        x, z = obs.inputs["x"], obs.inputs["z"]
        w, a = obs.inputs["half_width"], obs.inputs["outlet_half_width"]
        shape = kinematic_shape(x, z, w, a, terms.diffusion_length)
        if np.any(terms.wall_retardation != 0.0):
            shape = shape * _retardation(x, w, terms) / _mean_retardation(obs, terms)
        return terms.mean_velocity * shape * terms.plate_factor


def _cases(obs: Observations) -> tuple[np.ndarray, np.ndarray]:
    """First point of each case (in order of appearance) and each point's case number."""
    _, first, inverse = np.unique(obs.inputs["case_code"], return_index=True, return_inverse=True)
    return first, inverse


def _retardation(x: np.ndarray, w: np.ndarray, t: ProfileTerms) -> np.ndarray:
    return 1.0 - t.wall_retardation * np.exp(-(w - x) / t.wall_layer)


def _mean_retardation(obs: Observations, t: ProfileTerms) -> np.ndarray:
    """Width mean of ``shape x retardation`` at each point's level (so the flux stays ``V W``).

    In closed form: with ``alpha = 1 / layer`` and the series of :func:`kinematic_shape`,
    ``mean = 1 - (f / W) [layer (1 - e^(-alpha W)) + sum_n c_n e^(-B k_n^2 z) alpha
    ((-1)^n - e^(-alpha W)) / (alpha^2 + k_n^2)]``, ``c_n = 2 sinc(k_n a)``.
    """
    w, a = obs.inputs["half_width"], obs.inputs["outlet_half_width"]
    z, b, lay = obs.inputs["z"], t.diffusion_length, t.wall_layer
    n_modes = mode_count(z, w, b)
    n = np.arange(1, n_modes + 1)[None, :]
    k = n * math.pi / w[:, None]
    ka = k * a[:, None]
    alpha = (1.0 / lay)[:, None]
    decay = np.exp(-alpha * w[:, None])
    terms = 2.0 * (np.sin(ka) / ka) * np.exp(-b[:, None] * k**2 * z[:, None])
    terms *= alpha * ((-1.0) ** n - decay) / (alpha**2 + k**2)
    integral = lay * (1.0 - decay[:, 0]) + terms.sum(axis=1)
    return 1.0 - t.wall_retardation * integral / w


#: Janssen length of the plate normal stress, ``D_h / (4 mu_w K)`` [m]: hydraulic diameter
#: 0.48 m of the 1.2 m x 0.3 m section, wall friction 0.3 and K = 0.4 (assumed values, the same
#: for every material).
JANSSEN_LENGTH_M = 0.48 / (4.0 * 0.3 * 0.4)


def profile_observations(data: MeasuredData, half_width_m: float | None = None) -> Observations:
    """Observations of descent_profile.csv, joined with the materials.

    Parameters
    ----------
    data : MeasuredData
        The folder.
    half_width_m : float, optional
        Half-width of the shaft [m]; default: that of the demonstrator case
        (:func:`rom.case.defaults.demonstrator_case`), since the exchange format does not carry it.

    Descriptors: ``wall_distance_over_d`` ((W - x) / d50), ``x_over_W``, ``level_height_m``,
    ``size_spread`` (ln(d50/d32)), ``gas_flow_m3_s``, ``trial_index``.
    """
    rows = [p for p in data.descent_profiles if p.material in data.materials]
    skipped = tuple(
        (p.case_id, f"material {p.material!r} unknown")
        for p in data.descent_profiles
        if p.material not in data.materials
    )
    if not rows:
        raise LoopError(f"{data.folder}: no usable rows in descent_profile.csv")
    notes = []
    from rom.case.defaults import demonstrator_case

    geometry = demonstrator_case().geometry
    fill_height = geometry.fill_height_m
    if half_width_m is None:
        half_width_m = 0.5 * geometry.width_m
        notes.append(
            f"shaft width not in descent_profile.csv: half-width {half_width_m:g} m of the "
            "demonstrator case used; kinematic baseline without hopper and internals"
        )
    notes.append(
        f"fill height not in descent_profile.csv: {fill_height:g} m of the demonstrator case "
        "used for the depth below the surface (plate-friction effect)"
    )
    d50 = np.array([data.materials[p.material].d50_m for p in rows])
    d32 = np.array([data.materials[p.material].sauter_diameter_m for p in rows])
    x = np.array([p.x_m for p in rows])
    code = {c: float(i) for i, c in enumerate(dict.fromkeys(p.case_id for p in rows))}
    inputs = {
        "case_code": np.array([code[p.case_id] for p in rows]),
        "x": x,
        "z": np.array([p.level_height_m for p in rows]),
        "half_width": np.full(len(rows), half_width_m),
        "outlet_half_width": np.array([0.5 * p.slide_opening_m for p in rows]),
        "d50": d50,
        "d32": d32,
        "depth": np.clip(fill_height - np.array([p.level_height_m for p in rows]), 0.0, None),
        "trial_index": np.array(
            [math.nan if p.trial_index is None else float(p.trial_index) for p in rows]
        ),
    }
    std = np.array([math.nan if p.v_std_m_s is None else p.v_std_m_s for p in rows])
    noise = std if np.all(np.isfinite(std) & (std > 0.0)) else None
    if noise is None and np.any(np.isfinite(std)):
        notes.append("v_std_m_s not given (or zero) for every row: noise treated as unknown")
    descriptors = {
        "wall_distance_over_d": (half_width_m - x) / d50,
        "x_over_W": x / half_width_m,
        "level_height_m": inputs["z"],
        "size_spread": np.log(d50 / d32),
        "gas_flow_m3_s": np.array([p.gas_flow_m3_s for p in rows]),
        "trial_index": inputs["trial_index"],
    }
    return Observations(
        quantity="descent_profile",
        case_ids=tuple(p.case_id for p in rows),
        materials=tuple(p.material for p in rows),
        groups=tuple(f"{p.case_id}|{p.level}|{p.x_m:.4g}" for p in rows),
        measured=np.array([p.v_m_s for p in rows]),
        unit="m/s",
        noise=noise,
        inputs=inputs,
        descriptors=descriptors,
        skipped=skipped,
        notes=tuple(notes),
        residual="linear",
        owners=tuple(p.case_id for p in rows),
    )


__all__ = ["ProfileModel", "ProfileTerms", "profile_observations"]
