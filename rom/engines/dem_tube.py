"""One-way translation of a :class:`rom.case.Case` into dem_core inputs (the tube rig).

The case stays the single description of geometry, material and operating point; this module
only maps it onto the engine's spheres, walls and contact laws, and runs the tube discharge.

Choices made here (documented, not hidden in the engine):

* ``ContactParameters.rolling_resistance`` (the measured table's ``rolling_resistance_m``
  column) is passed to the engine as the dimensionless rolling-friction coefficient mu_r
  (torque ``mu_r R* |F_n|``): the particle-particle values 0.12-0.30 exceed the particle radii,
  so they cannot be lengths. The dr_pellet particle-wall value 4e-4 then means almost no wall
  rolling resistance; if it were a length it would be mu_r = 4e-4 / 7.15e-3 = 0.056.
* A size distribution given by mass (sieving) is sampled by number: for a log-normal PSD the
  number median is the mass median times exp(-3 sigma^2) (Hatch-Choate); table classes are drawn
  with probability proportional to mass fraction / d^3.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

import dem_core as dc
from dem_core.insertion import lattice_in_cylinder
from dem_core.observables import MassFlow, run_discharge
from rom.case import Case, CaseError, QuantilePSD, TablePSD, TubeGeometry
from rom.engines.settle import PackingProtocol, PackingResult, SettleProtocol, pack, settle
from rom.engines.types import TubeDischarge

#: Longest settling of the tube bed before the gate opens [s].
TUBE_SETTLE_MAX_S = 3.0

#: Steps per collision of the tube runs: the clipped laws' damping is solved for the step, so
#: the restitution is exact at the engine's minimum (tests/dem_core/test_clipped_restitution.py)
TUBE_STEPS_PER_COLLISION = 20

#: steady-flow detection on the sampled discharge rate (:func:`fit_start_s`): two consecutive
#: windows of this length [s] whose mean rates differ by less than the relative tolerance
STEADY_WINDOW_S = 0.5
STEADY_REL_TOL = 0.03


#: How the measured ``rolling_resistance`` column is read (a DEM setting, in provenance):
#: "coefficient" (dimensionless mu_r, torque mu_r R* |F_n|) or "length" (torque lambda |F_n|,
#: converted to mu_r = lambda / R* with the pair's reduced radius at the median size).
ROLLING_UNITS = ("coefficient", "length")
DEFAULT_ROLLING_UNIT = "coefficient"
#: Rolling model of both backends by default: LAMMPS offers only the spring-dashpot
#: (``rolling sds``), dem_core's "epsd" is the same law (:mod:`rom.engines.lammps`).
DEFAULT_ROLLING_MODEL = "epsd"
#: Bed packings: "measured" packs to the material's measured bulk porosity
#: (:class:`rom.engines.settle.PackingProtocol`; plain settling where none is measured),
#: "settle" only settles the poured lattice with the measured contact parameters.
PACKINGS = ("measured", "settle")


def contact_law(
    c,
    *,
    rolling_unit: str = DEFAULT_ROLLING_UNIT,
    reduced_radius_m: float | None = None,
    rolling_model: str = DEFAULT_ROLLING_MODEL,
) -> dc.ContactParameters:
    """dem_core law from a case's :class:`rom.case.ContactParameters`.

    Parameters
    ----------
    c : rom.case.ContactParameters
    rolling_unit : {"coefficient", "length"}
        How ``c.rolling_resistance`` is read (:data:`ROLLING_UNITS`).
    reduced_radius_m : float, optional
        Reduced radius R* of the pair [m] (equal spheres: d / 4; sphere-wall: d / 2); needed
        for ``rolling_unit="length"``.
    rolling_model : {"constant", "epsd"}
        dem_core's rolling model (default the one both backends run).

    Raises
    ------
    CaseError
        For an unknown unit or model, or a length without a reduced radius.
    """
    if rolling_unit not in ROLLING_UNITS:
        raise CaseError(f"rolling_unit = {rolling_unit!r} is not one of {ROLLING_UNITS}")
    if rolling_model not in ("constant", "epsd"):
        raise CaseError(f"rolling_model = {rolling_model!r} is not one of ('constant', 'epsd')")
    mu_r = c.rolling_resistance
    if rolling_unit == "length":
        if reduced_radius_m is None or not reduced_radius_m > 0.0:
            raise CaseError("rolling_unit='length' needs the pair's reduced radius (> 0 m)")
        mu_r = c.rolling_resistance / reduced_radius_m
    return dc.ContactParameters(
        friction=c.friction,
        collision_time_s=c.collision_time_s,
        restitution=c.restitution,
        stiffness_ratio=c.stiffness_ratio,
        rolling_friction=mu_r,
        rolling_model=rolling_model,
    )


def material_laws(
    src, d50_m: float, rolling_unit: str = DEFAULT_ROLLING_UNIT
) -> tuple[dc.ContactParameters, dc.ContactParameters]:
    """Particle-particle and particle-wall laws of a material (``src.contact_pp``,
    ``src.contact_pw``) with the rolling resistance read in ``rolling_unit``; the reduced radii
    of a length are those of median spheres, ``d50_m / 4`` and ``d50_m / 2``."""
    return (
        contact_law(src.contact_pp, rolling_unit=rolling_unit, reduced_radius_m=0.25 * d50_m),
        contact_law(src.contact_pw, rolling_unit=rolling_unit, reduced_radius_m=0.5 * d50_m),
    )


def bed_porosity(sim: dc.Simulation, tube_radius_m: float, d50_m: float) -> float:
    """Bulk porosity of a tube bed [-]: the solid volume between ``3 d50`` above the floor and
    ``3 d50`` below the surface (99th percentile of the sphere tops), exact per sphere slice,
    over the tube's whole cross-section (the wall layer included, as a rig's bulk density)."""
    alive = sim.array("alive") == 1
    z, r = sim.array("x")[alive, 2], sim.array("radius")[alive]
    top = float(np.percentile(z + r, 99.0))
    a, b = 3.0 * d50_m, top - 3.0 * d50_m
    if not b > a:
        raise CaseError(f"bed of {top:.3f} m is too low for a porosity over its interior")
    lo = np.clip(a - z, -r, r)
    hi = np.clip(b - z, -r, r)
    solid = float(np.sum(math.pi * (r * r * (hi - lo) - (hi**3 - lo**3) / 3.0)))
    return 1.0 - solid / (math.pi * tube_radius_m**2 * (b - a))


def sample_diameters(material, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` particle diameters [m] drawn by number from the material's size distribution."""
    psd = material.size_distribution
    if psd is None:
        return np.full(n, material.d50_m)
    if isinstance(psd, QuantilePSD):
        s = psd.log_sigma
        if s == 0.0:
            return np.full(n, psd.d50_m)
        med = psd.d50_m * math.exp(-3.0 * s * s)
        d = med * np.exp(s * rng.standard_normal(n))
        # bounded, so that the list cutoff and the time step stay controlled
        return np.clip(d, psd.d50_m * math.exp(-2.5 * s), psd.d50_m * math.exp(2.5 * s))
    if isinstance(psd, TablePSD):
        sizes = np.asarray(psd.sizes_m)
        w = np.asarray(psd.mass_fractions) / sizes**3
        return rng.choice(sizes, size=n, p=w / w.sum())
    raise CaseError(f"unsupported size distribution {type(psd).__name__}")


def tube_settle_protocol(sim: dc.Simulation, d50_m: float) -> SettleProtocol:
    """The tube bed's settling: the kinetic-energy limit on the median diameter ``d50_m`` [m],
    at most :data:`TUBE_SETTLE_MAX_S`."""
    return SettleProtocol.for_bed(sim.array("mass"), d50_m, sim.dt, max_s=TUBE_SETTLE_MAX_S)


def settle_bed(sim: dc.Simulation, d50_m: float) -> bool:
    """Settle a tube bed with :func:`tube_settle_protocol`; whether it came to rest."""
    return settle(sim, tube_settle_protocol(sim, d50_m))


@dataclass(frozen=True)
class TubeSetup:
    """A tube-rig simulation ready to settle, and the wall index of its slide gate."""

    simulation: dc.Simulation
    gate_index: int
    orifice_m: float
    fill_height_m: float


def tube_simulation(
    case: Case,
    *,
    fill_height_m: float | None = None,
    density_kg_m3: float | None = None,
    contact_from=None,
    numerics: dc.Numerics | None = None,
    seed: int = 0,
    threads: int = 1,
    rolling_unit: str = DEFAULT_ROLLING_UNIT,
) -> TubeSetup:
    """Spheres in the tube of ``case`` above a closed circular slide gate.

    Parameters
    ----------
    case : Case
        A case with :class:`TubeGeometry`; the orifice diameter is the operating point's
        ``slide_opening_m``.
    fill_height_m : float, optional
        Height of the initial lattice [m] (default: the geometry's fill height). The settled bed
        is lower (the lattice is looser than the packing).
    density_kg_m3 : float, optional
        Particle density [kg/m^3]; required if the material has none (wood_15).
    contact_from : rom.case.Material, optional
        Take the DEM contact parameters from this material (wood_15 has none: the measured
        table's wood row, i.e. wood_12's, serves for it).
    numerics : dem_core.Numerics, optional
    seed : int
        Random seed for sizes, jitter and initial velocities.
    threads : int
        Threads of the run.
    rolling_unit : {"coefficient", "length"}
        How the rolling resistance is read (:func:`contact_law`).
    """
    geo = case.geometry
    if not isinstance(geo, TubeGeometry):
        raise CaseError("the DEM tube run needs a case with TubeGeometry")
    mat = case.material
    src = contact_from if contact_from is not None else mat
    if src.contact_pp is None or src.contact_pw is None:
        raise CaseError(f"material {src.name} has no DEM contact parameters: pass contact_from")
    rho = density_kg_m3 if density_kg_m3 is not None else mat.particle_density_kg_m3
    if rho is None:
        raise CaseError(f"material {mat.name} has no particle density: pass density_kg_m3")
    rng = np.random.default_rng(seed)
    d_max = mat.d50_m if mat.size_distribution is None else mat.largest_particle_m
    r_tube = 0.5 * geo.inner_diameter_m
    h = geo.fill_height_m if fill_height_m is None else fill_height_m
    x = lattice_in_cylinder(r_tube, 0.6 * d_max, h, d_max, rng)
    d = sample_diameters(mat, len(x), rng)
    r_o = 0.5 * case.operating.slide_opening_m
    top = h + 2.0 * d_max
    walls = [
        dc.RevolvedSegment(
            axis_point_m=(0, 0, 0),
            axis=(0, 0, 1),
            s0_m=0.0,
            rho0_m=r_tube,
            s1_m=top,
            rho1_m=r_tube,
            name="tube",
        ),
        dc.RevolvedSegment(
            axis_point_m=(0, 0, 0),
            axis=(0, 0, 1),
            s0_m=0.0,
            rho0_m=r_o,
            s1_m=0.0,
            rho1_m=r_tube + d_max,
            name="bottom plate",
        ),
        dc.RevolvedSegment(
            axis_point_m=(0, 0, 0),
            axis=(0, 0, 1),
            s0_m=0.0,
            rho0_m=0.0,
            s1_m=0.0,
            rho1_m=r_o,
            name="slide gate",
        ),
    ]
    base = numerics or dc.Numerics(steps_per_collision=TUBE_STEPS_PER_COLLISION)
    pp, pw = material_laws(src, mat.d50_m, rolling_unit)
    num = dc.Numerics(
        steps_per_collision=base.steps_per_collision,
        skin_fraction=base.skin_fraction,
        threads=threads,
        time_step_s=base.time_step_s,
    )
    sim = dc.Simulation(
        radius_m=0.5 * d,
        density_kg_m3=rho,
        positions_m=x,
        velocities_m_s=rng.uniform(-0.1, 0.1, x.shape),
        contact_pp=pp,
        contact_pw=pw,
        walls=walls,
        numerics=num,
        removal_box_m=((-1e3, -1e3, -0.3), (1e3, 1e3, 1e3)),
    )
    return TubeSetup(sim, 2, 2.0 * r_o, h)


def packing_protocol(material, packing: str) -> PackingProtocol | None:
    """The packing protocol of ``packing`` (:data:`PACKINGS`) for ``material``: the measured
    bulk porosity as target, or None (plain settling: "settle", or no porosity measured)."""
    if packing not in PACKINGS:
        raise CaseError(f"packing = {packing!r} is not one of {PACKINGS}")
    if packing == "settle" or material.bulk_porosity is None:
        return None
    return PackingProtocol(target_porosity=material.bulk_porosity)


def packed_tube(
    case: Case,
    *,
    packing: str = "measured",
    fill_height_m: float | None = None,
    density_kg_m3: float | None = None,
    contact_from=None,
    seed: int = 0,
    threads: int = 1,
    rolling_unit: str = DEFAULT_ROLLING_UNIT,
) -> tuple[TubeSetup, PackingResult | None]:
    """A settled tube bed, packed to the measured porosity where ``packing="measured"``.

    Returns the setup (gate closed, at rest, measured contact parameters) and the packing
    result (None for plain settling). Parameters as in :func:`tube_simulation`.

    Raises
    ------
    rom.engines.settle.PackingError
        If the protocol cannot reach the measured porosity.
    """
    made: list[TubeSetup] = []

    def make() -> dc.Simulation:
        made.append(
            tube_simulation(
                case,
                fill_height_m=fill_height_m,
                density_kg_m3=density_kg_m3,
                contact_from=contact_from,
                seed=seed,
                threads=threads,
                rolling_unit=rolling_unit,
            )
        )
        return made[-1].simulation

    d50 = case.material.d50_m
    protocol = packing_protocol(case.material, packing)
    if protocol is None:
        sim = make()
        settle_bed(sim, d50)
        return made[-1], None
    r_tube = 0.5 * case.geometry.inner_diameter_m
    sim, result = pack(
        make,
        lambda s: tube_settle_protocol(s, d50),
        lambda s: bed_porosity(s, r_tube, d50),
        protocol,
    )
    return made[-1], result


def fit_start_s(
    flow: MassFlow,
    t_min_s: float,
    window_s: float = STEADY_WINDOW_S,
    rel_tol: float = STEADY_REL_TOL,
) -> tuple[float, float | None]:
    """Start of a mass-flow fit: the first sample at or after the end of the start-up transient.

    The transient ends where :meth:`dem_core.observables.MassFlow.steady_from_s` finds the rate
    signal steady (two consecutive windows of ``window_s`` [s] whose mean rates differ by less
    than ``rel_tol``), but not before ``t_min_s`` [s] (absolute time).

    Returns
    -------
    tuple
        ``(t_from, t_steady)``: the fit start [s] (``t_min_s`` itself when the steady start is
        not later or was not found) and the detected steady start [s] (the sample opening the
        first steady rate interval) or None.

    Raises
    ------
    ValueError
        If ``window_s`` is shorter than one sample interval or ``rel_tol`` is not positive.
    """
    t = np.asarray(flow.time_s)
    dt_sample = float(np.min(np.diff(t))) if t.size > 1 else math.inf
    if not window_s >= dt_sample:
        raise ValueError(
            f"window_s = {window_s} s must cover at least one sample interval ({dt_sample:.4g} s)"
        )
    t_mid = flow.steady_from_s(max(1, round(window_s / dt_sample)), rel_tol)
    if t_mid is None:
        return float(t_min_s), None
    # the first steady rate is that of the interval centred on t_mid: the fit starts at the
    # sample that opens it
    mids = 0.5 * (t[1:] + t[:-1])
    t_steady = float(t[int(np.argmin(np.abs(mids - t_mid)))])
    return max(float(t_min_s), t_steady), t_steady


def tube_discharge(
    case: Case,
    *,
    fill_height_m: float = 0.6,
    transient_s: float = 0.5,
    measure_s: float = 1.5,
    density_kg_m3: float | None = None,
    contact_from=None,
    seed: int = 0,
    threads: int = 1,
    packing: str = "measured",
    rolling_unit: str = DEFAULT_ROLLING_UNIT,
) -> TubeDischarge:
    """Settle the tube bed, open the gate, fit the mass flow after the start-up transient.

    The fit starts where the sampled rate becomes steady (:func:`fit_start_s`), at least
    ``transient_s`` after the opening; a later start extends the run so that the fit still
    covers ``measure_s``. The default fill (0.6 m of lattice, about 0.36 m of settled bed,
    12 mm spheres) keeps the outlet flow independent of the bed height (Beverloo regime: bed
    above about one container diameter while measuring) and lasts longer than
    ``transient_s + measure_s``. ``packing`` and ``rolling_unit`` as in :func:`packed_tube`.
    """
    setup, packed = packed_tube(
        case,
        packing=packing,
        fill_height_m=fill_height_m,
        density_kg_m3=density_kg_m3,
        contact_from=contact_from,
        seed=seed,
        threads=threads,
        rolling_unit=rolling_unit,
    )
    sim = setup.simulation
    eps_bed = bed_porosity(sim, 0.5 * case.geometry.inner_diameter_m, case.material.d50_m)
    t_open = sim.time_s
    sim.set_wall_window(setup.gate_index, 0.0, t_open)
    x = sim.array("x")
    bed = float(np.percentile(x[:, 2], 99.0))
    n_samples = 40
    steps = max(1, round((transient_s + measure_s) / n_samples / sim.dt))
    flow = run_discharge(sim, n_samples, steps, outlet_z_m=0.0)
    t_from, t_steady = fit_start_s(flow, t_open + transient_s)
    extra = int(np.count_nonzero(flow.time_s < t_from)) - int(
        np.count_nonzero(flow.time_s < t_open + transient_s)
    )
    if extra > 0:  # the fit starts later: keep measure_s of data after it
        more = run_discharge(sim, extra, steps, outlet_z_m=0.0)
        flow = MassFlow(
            np.concatenate([flow.time_s, more.time_s[1:]]),
            np.concatenate([flow.mass_kg, more.mass_kg[1:]]),
        )
    return TubeDischarge(
        mass_flow_kg_s=flow.rate_kg_s(t_from),
        averaged_from_s=t_from - t_open,
        averaged_to_s=float(flow.time_s[-1]) - t_open,
        n_particles=len(x),
        bed_height_m=bed,
        bed_mass_kg=float(np.sum(sim.array("mass"))),
        settle_time_s=t_open,
        steady_from_s=None if t_steady is None else t_steady - t_open,
        porosity=eps_bed,
        measured_porosity=case.material.bulk_porosity,
        packing=None if packed is None else packed.as_dict(),
        rolling_unit=rolling_unit,
    )
