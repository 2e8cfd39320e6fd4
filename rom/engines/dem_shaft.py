"""The shaft demonstrator at particle scale: one-way translation of a shaft case into dem_core.

The walls come from the one case geometry (:class:`rom.case.ShaftGeometry`): vertical walls,
hopper panels, the two slide plates left and right of the slide opening, the slide gate (closed
until the bed has settled), the cylindrical inserts (axis along the depth ``y``) and the three
faces of the Christmas-tree prism. Nothing about the shaft is defined a second time here.

The full demonstrator (0.8 m^3 of 14.3 mm DR pellets, about 176 000 particles) is too large for
a 2-core numba DEM, so a run is always made on a documented :class:`ShaftReduction` that is
stored in the result's provenance:

* **slab depth**: the depth is cut to ``depth_d`` scaled particle diameters, with periodic
  front/back boundaries (no wall friction: the bulk of the shaft, away from the plates) or
  frictional front/back plates (the particle-wall law of the material). Flows are scaled from
  the slab depth to the rig depth by the depth ratio (exact for a periodic slab, an
  over-estimate of the plate drag's share for plates).
* **coarse graining** by a factor ``coarse``: every diameter is multiplied by it; the particle
  density stays the same (bulk density and stresses unchanged); the collision times are
  multiplied by it, so that overlaps relative to the diameter under the same bed weight stay
  the same (linear spring ``k ~ m / t_c^2``: ``delta / d ~ g H t_c^2 / d^2``); friction,
  restitution, stiffness ratio and the rolling-friction coefficient (dimensionless, torque
  ``mu_r R* F_n``) are unchanged. The outlet is not scaled, so the opening holds fewer particle
  diameters: the Beverloo discharge ``(b - k d)^(3/2)`` drops by
  ``((b - k c d) / (b - k d))^(3/2)`` (reported as ``beverloo_size_factor``), and openings below
  :data:`MIN_OPENING_DIAMETERS` scaled diameters are refused (they jam).
* **refill**: ``"top"`` makes the vertical axis periodic below the outlet and above the shaft,
  so that a particle leaving the outlet re-enters at the top and falls back onto the bed (the
  bed stays at its fill height and a steady state exists); ``"none"`` removes leaving particles
  and the run stops when the bed surface comes near the highest evaluation level.

The default reduction (coarse 2, 4 d periodic slab, refill at the top) gives 12 149 particles
for the demonstrator at 2.3 m fill (dt 68 us, 14 800 steps per simulated second). At the
demonstrator's 106 mm the slot holds only 3.7 scaled diameters (in the test shaft 4.7 jammed
after a short burst, 7 flowed steadily), so the default reduced *case* opens the slide gates
fully (:func:`default_reduced_case`, 200 mm = 7 scaled diameters); cost and what each
reduction changes: ``benchmarks/results/dem-shaft.md``.

Outputs (:class:`DemShaftRun`): coarse-grained descent profiles on the evaluation levels on the
FEM's folded x grid (:func:`rom.engines.fem_run.profile_grid`), NaN inside internals; outlet mass
flow and bulk volume flow scaled to the rig depth; mass flux through each level (continuity); the
residence-time distribution of tracer particles tagged in the settled surface layer (timed from
the fill height, flux-weighted, as the FEM's); the simulated time to a steady state; cost
figures and provenance.

Engines: :func:`discharge_result` reduces a stream of :class:`ShaftSample` (positions,
velocities, live mask) from a :class:`ShaftEngine` to the result: :class:`DemCoreEngine` steps
dem_core in this process (optionally with the gas coupling), and
:class:`rom.engines.lammps.LammpsShaftEngine` reads back the snapshots of the same bed run in LAMMPS
(``run_shaft(..., backend="lammps")``, for MPI clusters). Both results carry the engine in
``provenance["inputs"]["backend"]``.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field, replace
from typing import Protocol

import numpy as np

import dem_core as dc
from dem_core.observables import DescentProfile, write_snapshot
from rom.case import Case, CaseError, ShaftGeometry
from rom.engines.coupling import CouplingSettings
from rom.engines.dem_tube import SETTLED_KE_FRACTION, contact_law, sample_diameters
from rom.engines.fem_run import profile_grid
from rom.physics.correlations import BEVERLOO_K
from rom.provenance import provenance

#: Smallest slide opening in scaled particle diameters that the DEM accepts: below about 3 d a
#: slot outlet arches within seconds (the demonstrator rule is 0.5 x the 6-7 d circular limit).
MIN_OPENING_DIAMETERS = 3.0
#: Least slab depth with periodic front/back, in list cutoffs (the engine's own limit).
MIN_PERIODIC_CUTOFFS = 3.0
#: Porosity assumed for the fill count when the material has none (random loose packing).
FALLBACK_POROSITY = 0.40
#: Lattice spacing and jitter of the initial packing, in largest diameters.
LATTICE_SPACING = 1.1
LATTICE_JITTER = 0.02
#: Gaussian coarse-graining width of the profiles, in unscaled median diameters (the physical
#: resolution is then the same for every coarse factor).
PROFILE_WIDTH_D50 = 2.5
#: Thickness of the tagged surface layer for the residence times, in scaled diameters.
TRACER_LAYER_D = 2.0
#: Smallest arrived fraction of the tracers for which a mean and CV are reported (else NaN).
RTD_MIN_ARRIVED = 0.9
#: Rolling-resistance models a run may override the material's with (dem_core's names).
ROLLING_MODELS = ("constant", "epsd")
#: Engines that run the shaft (:func:`run_shaft`'s ``backend``).
BACKENDS = ("dem_core", "lammps")


def default_reduced_case(case: Case) -> Case:
    """The case with the slide gates fully open (opening = hopper bottom gap): the default run.

    In the scaled-down test shaft (DR pellets, mu 0.9, 4 d periodic slab) a slot of 4.7 scaled
    diameters jammed after a short burst and one of 7 flowed steadily; at the demonstrator's
    106 mm, 7 diameters means coarse ~1 (about 56 000 particles in a 4 d slab). The 200 mm gap
    holds 7 diameters at coarse 2, the default reduction.
    """
    geo = case.geometry
    if not isinstance(geo, ShaftGeometry):
        raise CaseError("the DEM shaft run needs a case with ShaftGeometry")
    src = dict(case.operating.sources)
    src["slide_opening_m"] = "DEM default reduced run: slide gates fully open (hopper gap)"
    op = replace(case.operating, slide_opening_m=geo.hopper_outlet_width_m,
                 sources=tuple(src.items()))  # fmt: skip
    return case.with_(operating=op)


class ReductionError(CaseError):
    """A reduction of the DEM shaft is not valid for the case; the message says what is allowed."""


@dataclass(frozen=True)
class ShaftReduction:
    """How the demonstrator is reduced for the DEM (stored with every result).

    Parameters
    ----------
    depth_d : float
        Slab depth in scaled median particle diameters [-].
    front_back : {"periodic", "plates"}
        Periodic front/back boundaries or frictional plates (particle-wall law).
    coarse : float
        Coarse-graining factor on all particle diameters [-], >= 1 (1: real pellets).
    refill : {"top", "none"}
        ``"top"``: particles leaving the outlet re-enter above the bed (periodic vertical axis);
        ``"none"``: they are removed.
    """

    depth_d: float = 4.0
    front_back: str = "periodic"
    coarse: float = 2.0
    refill: str = "top"

    FRONT_BACK = ("periodic", "plates")
    REFILL = ("top", "none")

    def __post_init__(self) -> None:
        if self.front_back not in self.FRONT_BACK:
            raise ReductionError(
                f"ShaftReduction.front_back = {self.front_back!r} is not one of {self.FRONT_BACK}"
            )
        if self.refill not in self.REFILL:
            raise ReductionError(
                f"ShaftReduction.refill = {self.refill!r} is not one of {self.REFILL}"
            )
        if not (math.isfinite(self.coarse) and 1.0 <= self.coarse <= 20.0):
            raise ReductionError(
                f"ShaftReduction.coarse = {self.coarse:g} is outside [1, 20]: particles can only "
                "be scaled up"
            )
        if not (math.isfinite(self.depth_d) and 1.0 <= self.depth_d <= 1000.0):
            raise ReductionError(
                f"ShaftReduction.depth_d = {self.depth_d:g} is outside [1, 1000] diameters"
            )


@dataclass(frozen=True)
class ShaftSetup:
    """A shaft simulation ready to settle.

    Attributes
    ----------
    simulation : dem_core.Simulation
    gate_index : int
        Wall index of the slide gate (active until opened).
    wall_names : tuple of str
    reduction : ShaftReduction
    diameter_m : float
        Scaled median particle diameter [m].
    slab_depth_m : float
        Depth of the simulated slab [m].
    z_exit_m : float
        Height below which a particle counts as discharged [m] (one diameter under the outlet).
    z_period_m : tuple of float or None
        Vertical periodic span (refill at the top), else None.
    n_inserted : int
    inserted_mass_kg : float
    """

    simulation: dc.Simulation
    gate_index: int
    wall_names: tuple[str, ...]
    reduction: ShaftReduction
    diameter_m: float
    slab_depth_m: float
    z_exit_m: float
    z_period_m: tuple[float, float] | None
    n_inserted: int
    inserted_mass_kg: float


# --------------------------------------------------------------------------------------------
# Geometry helpers (vectorised over points)
# --------------------------------------------------------------------------------------------


def _segment_distance(px: np.ndarray, pz: np.ndarray, a, b) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Distance of points (px, pz) to the segment a-b [m]."""
    ax, az = a
    dx, dz = b[0] - ax, b[1] - az
    t = np.clip(((px - ax) * dx + (pz - az) * dz) / (dx * dx + dz * dz), 0.0, 1.0)
    return np.hypot(px - ax - t * dx, pz - az - t * dz)


def _inside_polygon(px: np.ndarray, pz: np.ndarray, poly) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Even-odd test of points against a polygon (x, z) vertex list."""
    inside = np.zeros(px.shape, dtype=bool)
    for (x1, z1), (x2, z2) in zip(poly, poly[1:] + poly[:1], strict=True):
        crosses = (z1 > pz) != (z2 > pz)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = x1 + (pz - z1) * (x2 - x1) / (z2 - z1)
        inside ^= crosses & (px < xc)
    return inside


def _polygon_distance(px: np.ndarray, pz: np.ndarray, poly) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Distance of points to the boundary of a polygon [m]."""
    segs = zip(poly, poly[1:] + poly[:1], strict=True)
    return np.min([_segment_distance(px, pz, a, b) for a, b in segs], axis=0)


def internals_clearance(geo: ShaftGeometry, px: np.ndarray, pz: np.ndarray) -> np.ndarray:
    """Signed distance of points (x, z) to the nearest internal (negative inside one) [m].

    ``+inf`` without internals.
    """
    out = np.full(np.shape(px), np.inf)
    for c in geo.cylinders:
        out = np.minimum(out, np.hypot(px - c.x_m, pz - c.z_m) - c.radius_m)
    tree = geo.christmas_tree
    if tree is not None:
        tri = tree.vertices()
        d = _polygon_distance(px, pz, tri)
        out = np.minimum(out, np.where(_inside_polygon(px, pz, tri), -d, d))
    return out


def _largest_diameter(material, n_probe: int = 20000) -> float:  # type: ignore[no-untyped-def]
    """Largest diameter the size sampling can return [m] (unscaled)."""
    d = sample_diameters(material, n_probe, np.random.default_rng(0))
    return float(max(np.max(d), material.largest_particle_m))


def _lattice_sites(geo: ShaftGeometry, a: float, clear: float, z_top: float):  # type: ignore[no-untyped-def]
    """Cross-section sites (x, z) of a square lattice of spacing ``a`` up to ``z_top``."""
    hw = 0.5 * geo.width_m
    poly = list(geo.outline())
    poly[3] = (hw, z_top + a)
    poly[4] = (-hw, z_top + a)
    xs = np.arange(-hw + clear, hw - clear + 1e-12, a)
    zs = np.arange(clear, z_top, a)
    gx, gz = np.meshgrid(xs, zs, indexing="ij")
    gx, gz = gx.ravel(), gz.ravel()
    ok = _inside_polygon(gx, gz, poly) & (_polygon_distance(gx, gz, poly) > clear)
    ok &= internals_clearance(geo, gx, gz) > clear
    return gx[ok], gz[ok]


def _lattice(geo: ShaftGeometry, y_sites: np.ndarray, d_max: float, n: int, rng) -> np.ndarray:  # type: ignore[no-untyped-def]
    """The ``n`` lowest sites of a jittered cubic lattice in the shaft, clear of all walls."""
    a = LATTICE_SPACING * d_max
    clear = 0.5 * d_max + 2.0 * LATTICE_JITTER * d_max + 1e-3 * d_max
    z_top = geo.height_m
    while True:  # the loose lattice may rise above the shaft top: it settles to the fill height
        gx, gz = _lattice_sites(geo, a, clear, z_top)
        if len(gx) * len(y_sites) >= n or z_top > 100.0 * geo.height_m:
            break
        z_top *= 1.5
    order = np.argsort(gz, kind="stable")
    gx, gz = gx[order], gz[order]
    m = len(gx)
    if m * len(y_sites) < n:
        raise CaseError(f"the initial lattice holds {m * len(y_sites)} sites, {n} are needed")
    ny = len(y_sites)
    pts = np.column_stack([np.repeat(gx, ny), np.tile(y_sites, m), np.repeat(gz, ny)])[:n]
    pts += rng.uniform(-LATTICE_JITTER * d_max, LATTICE_JITTER * d_max, pts.shape)
    return pts


def _fill_count(case: Case, depth_m: float, d: np.ndarray) -> int:
    """Particles that fill the shaft to its fill height at the material's porosity."""
    geo = case.geometry
    poly = list(geo.outline())  # type: ignore[union-attr]
    h = geo.fill_height_m
    poly[3] = (poly[3][0], h)
    poly[4] = (poly[4][0], h)
    xs, zs = np.array([p[0] for p in poly]), np.array([p[1] for p in poly])
    area = 0.5 * abs(float(np.dot(xs, np.roll(zs, -1)) - np.dot(zs, np.roll(xs, -1))))
    area -= sum(math.pi * c.radius_m**2 for c in geo.cylinders)  # type: ignore[union-attr]
    tree = geo.christmas_tree  # type: ignore[union-attr]
    if tree is not None:
        area -= 0.5 * tree.base_width_m * tree.height_m
    eps = case.material.bulk_porosity
    eps = FALLBACK_POROSITY if eps is None else eps
    v_mean = float(np.mean(math.pi / 6.0 * d**3))
    return int(round(area * depth_m * (1.0 - eps) / v_mean))


def _rect_xz(x0: float, z0: float, x1: float, z1: float, y0: float, y1: float,
             **kw) -> dc.ConvexPolygon:  # type: ignore[no-untyped-def]  # fmt: skip
    """Quadrilateral spanning the depth between the cross-section points (x0, z0)-(x1, z1)."""
    return dc.ConvexPolygon(
        vertices_m=((x0, y0, z0), (x1, y0, z1), (x1, y1, z1), (x0, y1, z0)), **kw
    )


def shaft_walls(geo: ShaftGeometry, opening_m: float, y0: float, y1: float, plates: bool,
                pad_m: float) -> tuple[list, int]:  # fmt: skip
    """dem_core walls of the shaft between depths ``y0`` and ``y1`` [m]; and the gate's index.

    ``pad_m`` extends the gate and slide plates under their neighbours (no gaps at corners).
    """
    hb, hw, zh = 0.5 * geo.hopper_outlet_width_m, 0.5 * geo.width_m, geo.hopper_height_m
    o = 0.5 * opening_m
    walls: list = [
        dc.Plane(point_m=(-hw, 0.0, 0.0), normal=(1.0, 0.0, 0.0), name="left wall"),
        dc.Plane(point_m=(hw, 0.0, 0.0), normal=(-1.0, 0.0, 0.0), name="right wall"),
        _rect_xz(-hb, 0.0, -hw, zh, y0, y1, name="left hopper panel"),
        _rect_xz(hb, 0.0, hw, zh, y0, y1, name="right hopper panel"),
    ]
    if o < hb:
        walls.append(_rect_xz(-hb - pad_m, 0.0, -o, 0.0, y0, y1, name="left slide plate"))
        walls.append(_rect_xz(o, 0.0, hb + pad_m, 0.0, y0, y1, name="right slide plate"))
    gate = len(walls)
    walls.append(_rect_xz(-o - pad_m, 0.0, o + pad_m, 0.0, y0, y1, name="slide gate"))
    for i, c in enumerate(geo.cylinders):
        walls.append(dc.RevolvedSegment(
            axis_point_m=(c.x_m, y0, c.z_m), axis=(0.0, 1.0, 0.0), s0_m=0.0, rho0_m=c.radius_m,
            s1_m=y1 - y0, rho1_m=c.radius_m, name=f"cylinder {i}"))  # fmt: skip
    tree = geo.christmas_tree
    if tree is not None:
        (xl, zb), (xr, _), (xa, za) = tree.vertices()
        walls.append(_rect_xz(xl, zb, xa, za, y0, y1, name="tree left face"))
        walls.append(_rect_xz(xa, za, xr, zb, y0, y1, name="tree right face"))
        walls.append(_rect_xz(xl, zb, xr, zb, y0, y1, name="tree base"))
    if plates:
        walls.append(dc.Plane(point_m=(0.0, y0, 0.0), normal=(0.0, 1.0, 0.0), name="front plate"))
        walls.append(dc.Plane(point_m=(0.0, y1, 0.0), normal=(0.0, -1.0, 0.0), name="back plate"))
    return walls, gate


def shaft_simulation(
    case: Case,
    reduction: ShaftReduction | None = None,
    *,
    numerics: dc.Numerics | None = None,
    seed: int = 0,
    threads: int = 1,
    rolling_model: str | None = None,
) -> ShaftSetup:
    """Spheres filling the shaft of ``case`` above its closed slide gate, on a reduction.

    Parameters
    ----------
    case : Case
        A shaft case; the slot outlet is the operating point's ``slide_opening_m`` centred at
        ``x = 0``. The bed is filled to ``geometry.fill_height_m`` at the material porosity.
    reduction : ShaftReduction, optional
        Slab depth, front/back, coarse graining, refill (default :class:`ShaftReduction()`).
    numerics : dem_core.Numerics, optional
        Steps per collision and skin (default 20 steps per collision, the engine's minimum;
        the DR pellets' restitution 0.1 leaves little to resolve).
    seed : int
        Random seed for sizes, jitter and initial velocities.
    threads : int
        Threads of the run.
    rolling_model : {"constant", "epsd"}, optional
        Overrides the rolling-resistance model of both contact laws (default: the material's).
        ``"epsd"`` is the law the LAMMPS backend runs (``rolling sds``, :mod:`rom.engines.lammps`).

    Raises
    ------
    ReductionError
        For a periodic slab thinner than three list cutoffs, or an opening below
        :data:`MIN_OPENING_DIAMETERS` scaled diameters.
    CaseError
        For a tube case or a material without contact parameters or density.
    """
    geo = case.geometry
    if not isinstance(geo, ShaftGeometry):
        raise CaseError("the DEM shaft run needs a case with ShaftGeometry")
    red = reduction or ShaftReduction()
    mat = case.material
    if mat.contact_pp is None or mat.contact_pw is None:
        raise CaseError(f"material {mat.name} has no DEM contact parameters")
    rho = mat.particle_density_kg_m3
    if rho is None:
        raise CaseError(f"material {mat.name} has no particle density")
    base = numerics or dc.Numerics(steps_per_collision=20)
    num = dc.Numerics(steps_per_collision=base.steps_per_collision,
                      skin_fraction=base.skin_fraction, threads=threads,
                      time_step_s=base.time_step_s)  # fmt: skip
    c = red.coarse
    d = c * mat.d50_m
    d_max = c * _largest_diameter(mat)
    opening = case.operating.slide_opening_m
    if opening < MIN_OPENING_DIAMETERS * d:
        raise ReductionError(
            f"slide opening {opening * 1e3:g} mm is {opening / d:.2f} scaled diameters "
            f"(coarse {c:g} x {mat.d50_m * 1e3:g} mm); at least {MIN_OPENING_DIAMETERS:g} are "
            f"needed (the outlet jams): lower ShaftReduction.coarse to at most "
            f"{opening / (MIN_OPENING_DIAMETERS * mat.d50_m):.2f}"
        )
    depth = red.depth_d * d
    periodic = red.front_back == "periodic"
    cutoff = d_max * (1.0 + num.skin_fraction)
    if periodic and depth < MIN_PERIODIC_CUTOFFS * cutoff:
        raise ReductionError(
            f"ShaftReduction.depth_d = {red.depth_d:g}: a periodic slab of {depth * 1e3:.4g} mm "
            f"is thinner than {MIN_PERIODIC_CUTOFFS:g} list cutoffs "
            f"({MIN_PERIODIC_CUTOFFS * cutoff * 1e3:.4g} mm); "
            f"allowed: depth_d >= {MIN_PERIODIC_CUTOFFS * cutoff / d:.3g}"
        )  # fmt: skip
    if not periodic and depth < 2.0 * LATTICE_SPACING * d_max:
        raise ReductionError(
            f"ShaftReduction.depth_d = {red.depth_d:g}: plates {depth * 1e3:.4g} mm apart hold "
            f"fewer than two particle layers; allowed: depth_d >= "
            f"{2.0 * LATTICE_SPACING * d_max / d:.3g}"
        )
    rng = np.random.default_rng(seed)
    a = LATTICE_SPACING * d_max
    if periodic:
        ny = max(1, int(math.floor(depth / a)))
        y_sites = (np.arange(ny) + 0.5) * depth / ny
    else:
        clear = 0.5 * d_max + 2.0 * LATTICE_JITTER * d_max
        y_sites = np.arange(clear, depth - clear + 1e-12, a)
    probe = c * sample_diameters(mat, 20000, np.random.default_rng(seed + 1))
    n = _fill_count(case, depth, probe)
    x = _lattice(geo, y_sites, d_max, n, rng)
    diam = c * sample_diameters(mat, n, rng)
    pad = 2.0 * d_max if periodic else 0.0
    walls, gate = shaft_walls(geo, opening, -pad, depth + pad, not periodic, d_max)
    z_exit = -d
    z_lo = -max(0.15, 6.0 * d)
    z_hi = max(geo.height_m, float(x[:, 2].max()) + 2.0 * d_max)
    span = (z_lo, z_hi) if red.refill == "top" else None
    pp = contact_law(mat.contact_pp)
    pw = contact_law(mat.contact_pw)
    pp = replace(pp, collision_time_s=pp.collision_time_s * c)
    pw = replace(pw, collision_time_s=pw.collision_time_s * c)
    if rolling_model is not None:
        if rolling_model not in ROLLING_MODELS:
            raise CaseError(
                f"rolling_model = {rolling_model!r} is not one of {ROLLING_MODELS} (or None: the "
                "material's)"
            )
        pp = replace(pp, rolling_model=rolling_model)
        pw = replace(pw, rolling_model=rolling_model)
    sim = dc.Simulation(
        radius_m=0.5 * diam, density_kg_m3=rho, positions_m=x,
        velocities_m_s=rng.uniform(-0.1, 0.1, x.shape), contact_pp=pp, contact_pw=pw,
        walls=walls, numerics=num,
        removal_box_m=((-np.inf, -np.inf, z_lo), (np.inf, np.inf, np.inf)),
        periodic_m=((None, (0.0, depth) if periodic else None, span)),
    )  # fmt: skip
    return ShaftSetup(
        simulation=sim, gate_index=gate, wall_names=tuple(w.name for w in walls),
        reduction=red, diameter_m=d, slab_depth_m=depth, z_exit_m=z_exit, z_period_m=span,
        n_inserted=n, inserted_mass_kg=float(np.sum(sim.array("mass"))),
    )  # fmt: skip


# --------------------------------------------------------------------------------------------
# Run and outputs
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SteadyCriterion:
    """When a discharge counts as steady.

    Windows of ``window_s`` are formed after the gate opens; the flow is steady from the first
    of ``windows`` consecutive windows whose outlet mass flow and whose level-1 mean descent
    each lie within ``tolerance`` (relative) of their mean over those windows.
    """

    window_s: float = 1.0
    windows: int = 3
    tolerance: float = 0.10

    def __post_init__(self) -> None:
        if not (self.window_s > 0.0 and self.windows >= 2 and 0.0 < self.tolerance < 1.0):
            raise ValueError(
                f"SteadyCriterion: window_s > 0, windows >= 2 and 0 < tolerance < 1 are needed, "
                f"got {self.window_s}, {self.windows}, {self.tolerance}"
            )


@dataclass(frozen=True)
class DemShaftRun:
    """Results of :func:`run_shaft` (SI units; flows scaled to the case depth where so named).

    Attributes
    ----------
    levels : tuple of (name, z_m)
    x_m : ndarray
        Folded profile grid (the FEM's, :func:`rom.engines.fem_run.profile_grid`).
    profiles_m_s : ndarray, shape (levels, x)
        Mean downward velocity over the steady windows (over the second half of the windows
        when no steady state was found); NaN inside internals and outside the container.
    profiles_std_m_s : ndarray
        Standard deviation of the window means (statistical spread of the profiles).
    mass_flow_kg_s : float
        Outlet mass flow of the slab.
    discharge_kg_s, discharge_m3_s : float
        Mass and bulk-volume discharge scaled to the case depth (bulk volume at the measured
        bed bulk density).
    level_flux_kg_s : ndarray, shape (levels,)
        Mass flux of the slab through each level (kernel-weighted, time-averaged).
    continuity_error : float
        Largest relative deviation of a level flux from the outlet flow.
    bulk_density_kg_m3 : float
        Bulk density of the bed measured between level 1 and the surface.
    beverloo_size_factor : float
        Beverloo discharge ratio of the coarse-grained to the real particles at this opening.
    rtd_mean_s, rtd_cv, rtd_arrived_fraction : float
        Residence-time distribution defined as the FEM's (``rom.engines.fem_run``): tracers of the
        settled surface layer, each timed from its first descent through the case's fill
        height ``rtd_start_height_m`` to its exit, flux-weighted (weight: the steady descent
        velocity at the highest evaluation level at the tracer's x; the FEM weights by the
        surface velocity); mean, CV and the arrived fraction of the flux. Mean and CV are NaN
        when less than :data:`RTD_MIN_ARRIVED` has left.
    rtd_times_s, rtd_weights : ndarray
        Residence times [s] of the tracers that left, sorted, and their flux weights (over all
        tracers, so they sum to the arrived fraction).
    rtd_p10_s, rtd_p50_s, rtd_p90_s : float
        Flux-weighted 10 %, 50 % and 90 % quantiles of the residence time [s] of all the
        tracers (those still inside count as later than any); NaN as mean and CV.
    rtd_start_height_m : float
    rtd_number_mean_s, rtd_number_cv, rtd_number_arrived_fraction : float
        The same tracers number-weighted and timed from the gate opening (from the DEM's own
        settled surface): the definition of the first version.
    steady : bool
    jammed : bool
        No particle left the outlet during the last window (an arch formed).
    steady_time_s : float
        Simulated time from the gate opening to the start of the steady state (NaN if none).
    window_time_s, window_mass_flow_kg_s, window_level1_m_s : ndarray
        Window start times after opening, outlet flow and level-1 mean descent of each window.
    settle_time_s, simulated_s, wall_s, wall_s_per_simulated_s, steps_per_s : float
        Simulated settling time before the gate opened, simulated discharge time, wall time of
        the whole run, wall time per simulated second and time steps per wall second of the
        discharge.
    cpu_s_per_simulated_s : float
        Process CPU time per simulated second of the discharge (all threads; on a shared host
        the figure that load does not inflate).
    n_particles : int
    bed_height_m : float
        Surface height of the settled bed (99th percentile of the centres).
    inserted_mass_kg, discharged_mass_kg, bed_mass_kg : float
        Mass inserted, mass that left the outlet after the gate opened (every passage counted;
        with refill at the top particles pass more than once), and mass of the live particles
        above the exit height at the end. Without refill ``discharged + bed = inserted``.
    n_escaped : int
        Live particles whose centre ended inside an internal or outside the container (0 for
        walls that hold).
    provenance : dict
        Inputs include the reduction, seed, step, sampling and the engine: ``backend``
        (``"dem_core"`` or ``"lammps"``; LAMMPS runs add ``lammps``: version, deck, ranks,
        export notes).
    gas_flow_m3_s : float
        Gas flow of the coupled run at the case depth (0: no gas).
    level_pressure_Pa : ndarray, shape (levels,)
        Gas pressure against the bed surface at each evaluation level (row mean over the
        width, averaged over all coupling updates) [Pa]; zeros without gas.
    gas_updates : int
        Coupling updates of the gas force.
    """

    levels: tuple[tuple[str, float], ...]
    x_m: np.ndarray
    profiles_m_s: np.ndarray
    profiles_std_m_s: np.ndarray
    mass_flow_kg_s: float
    discharge_kg_s: float
    discharge_m3_s: float
    level_flux_kg_s: np.ndarray
    continuity_error: float
    bulk_density_kg_m3: float
    beverloo_size_factor: float
    rtd_mean_s: float
    rtd_cv: float
    rtd_arrived_fraction: float
    rtd_times_s: np.ndarray
    steady: bool
    jammed: bool
    steady_time_s: float
    window_time_s: np.ndarray
    window_mass_flow_kg_s: np.ndarray
    window_level1_m_s: np.ndarray
    settle_time_s: float
    simulated_s: float
    wall_s: float
    wall_s_per_simulated_s: float
    cpu_s_per_simulated_s: float
    steps_per_s: float
    n_particles: int
    bed_height_m: float
    inserted_mass_kg: float
    discharged_mass_kg: float
    bed_mass_kg: float
    n_escaped: int
    provenance: dict = field(default_factory=dict)
    gas_flow_m3_s: float = 0.0
    level_pressure_Pa: np.ndarray = field(default_factory=lambda: np.zeros(0))
    gas_updates: int = 0
    rtd_weights: np.ndarray = field(default_factory=lambda: np.zeros(0))
    rtd_start_height_m: float = math.nan
    rtd_number_mean_s: float = math.nan
    rtd_number_cv: float = math.nan
    rtd_number_arrived_fraction: float = math.nan
    rtd_p10_s: float = math.nan
    rtd_p50_s: float = math.nan
    rtd_p90_s: float = math.nan

    def summary(self) -> dict:
        """JSON-ready scalars and profiles (NaN as None)."""

        def clean(v):  # type: ignore[no-untyped-def]
            if isinstance(v, np.ndarray):
                return [clean(u) for u in v.tolist()]
            if isinstance(v, list):
                return [clean(u) for u in v]
            if isinstance(v, float) and not math.isfinite(v):
                return None
            return v

        out = {}
        for k, v in asdict(self).items():
            if k in ("rtd_times_s", "rtd_weights"):
                continue
            out[k] = clean(v.tolist() if isinstance(v, np.ndarray) else v)
        return out


#: Coupling update interval [s] (well below the particles' drag relaxation time) and the gas
#: grid's cell size in scaled diameters.
GAS_UPDATE_S, GAS_CELL_D = 0.01, 2.0


def _gas_coupling(case: Case, setup: ShaftSetup, settings, dt_s: float):  # type: ignore[no-untyped-def]
    """The :class:`rom.engines.coupling.GasCoupling` of a run, or None without gas flow."""
    from rom.engines.coupling import GasCoupling, GasState, shaft_grid, shaft_inflows

    op, geo = case.operating, case.geometry
    if op.gas_flow_m3_s <= 0.0:
        return None
    if settings is None:
        settings = CouplingSettings(interval_steps=max(1, round(GAS_UPDATE_S / dt_s)))
    grid = shaft_grid(geo, GAS_CELL_D * setup.diameter_m, depth_m=setup.slab_depth_m)
    flow = op.gas_flow_m3_s * setup.slab_depth_m / geo.depth_m  # type: ignore[union-attr]
    return GasCoupling(
        grid, GasState(op.gas_density_kg_m3, op.gas_viscosity_Pa_s), shaft_inflows(geo, flow),
        settings, shape_factor=case.material.sphericity / setup.reduction.coarse,
    )  # fmt: skip


def beverloo_size_factor(opening_m: float, d_m: float, coarse: float) -> float:
    """Slot Beverloo ratio ``((b - k c d) / (b - k d))^(3/2)`` of scaled to real particles."""
    lo = opening_m - BEVERLOO_K * coarse * d_m
    hi = opening_m - BEVERLOO_K * d_m
    if lo <= 0.0 or hi <= 0.0:
        return float("nan")
    return (lo / hi) ** 1.5


def _first_steady(rates: np.ndarray, l1: np.ndarray, crit: SteadyCriterion) -> int | None:
    """Index of the first window that starts a steady run of ``crit.windows`` windows."""
    k = crit.windows
    for i in range(len(rates) - k + 1):
        r, p = rates[i : i + k], l1[i : i + k]
        if not (np.all(np.isfinite(p)) and np.mean(r) > 0.0 and np.mean(p) > 0.0):
            continue
        if np.max(np.abs(r / np.mean(r) - 1.0)) <= crit.tolerance and (
            np.max(np.abs(p / np.mean(p) - 1.0)) <= crit.tolerance
        ):
            return i
    return None


@dataclass(frozen=True)
class ShaftSample:
    """The particles at one sample of a shaft run, in the setup's particle order.

    What an engine (:class:`ShaftEngine`) gives the shared post-processing
    (:func:`discharge_result`): dem_core's arrays after stepping, or a LAMMPS snapshot read
    back (:mod:`rom.engines.lammps`).

    Attributes
    ----------
    time_s : float
        Simulated time [s].
    step : int
        Time step count.
    x, v : ndarray, shape (n, 3)
        Positions [m] (the last known one for a particle that has left) and velocities [m/s].
    alive : ndarray of bool, shape (n,)
        Mobile particles still in the simulation.
    """

    time_s: float
    step: int
    x: np.ndarray = field(repr=False)
    v: np.ndarray = field(repr=False)
    alive: np.ndarray = field(repr=False)


@dataclass(frozen=True)
class DischargePlan:
    """Sampling of a discharge: ``n_windows`` windows of ``per_window`` samples, each sample
    ``steps`` time steps of ``dt_s`` after the last (:func:`discharge_plan`)."""

    sim_time_s: float
    sample_s: float
    window_s: float
    n_windows: int
    per_window: int
    steps: int
    dt_s: float
    steady: SteadyCriterion

    @property
    def n_samples(self) -> int:
        """Samples of the whole discharge."""
        return self.n_windows * self.per_window


def discharge_plan(sim_time_s: float, steady: SteadyCriterion | None, sample_s: float,
                   dt_s: float) -> DischargePlan:  # fmt: skip
    """The windows and samples of a ``sim_time_s`` discharge (a run shorter than one window is
    one window of the run's length); ``ValueError`` for a bad time or sample interval."""
    crit = steady or SteadyCriterion()
    if not sim_time_s > 0.0:
        raise ValueError(f"sim_time_s = {sim_time_s} must be > 0")
    window_s = min(crit.window_s, sim_time_s)
    if not 0.0 < sample_s <= window_s:
        raise ValueError(f"sample_s = {sample_s} must lie in (0, window = {window_s}] s")
    return DischargePlan(
        sim_time_s=sim_time_s, sample_s=sample_s, window_s=window_s,
        n_windows=max(1, int(math.floor(sim_time_s / window_s + 1e-9))),
        per_window=max(1, round(window_s / sample_s)), steps=max(1, round(sample_s / dt_s)),
        dt_s=dt_s, steady=crit,
    )  # fmt: skip


@dataclass(frozen=True)
class SettleProtocol:
    """Before the gate opens: ``collapse_steps`` (the lattice collapses), then checks every
    ``check_steps`` until the kinetic energy per particle is below
    ``kinetic_energy_per_particle_J`` [J], for at most ``max_steps`` (:func:`settle_protocol`)."""

    kinetic_energy_per_particle_J: float
    collapse_steps: int
    check_steps: int
    max_steps: int


def settle_protocol(setup: ShaftSetup) -> SettleProtocol:
    """The shaft's settling: 0.3 s of collapse, then the engine's kinetic-energy criterion
    (:data:`rom.engines.dem_tube.SETTLED_KE_FRACTION` of ``m g d``) checked every 0.05 s, at most
    5 s."""
    sim = setup.simulation
    mass = sim.array("mass")
    return SettleProtocol(
        kinetic_energy_per_particle_J=SETTLED_KE_FRACTION * float(np.mean(mass)) * 9.81
        * setup.diameter_m,
        collapse_steps=round(0.3 / sim.dt), check_steps=max(1, round(0.05 / sim.dt)),
        max_steps=round(5.0 / sim.dt),
    )  # fmt: skip


class ShaftEngine(Protocol):
    """What runs a shaft setup: settles and opens the gate, then gives the discharge samples.

    :func:`discharge_result` calls :meth:`open` once, iterates :meth:`samples` (it may stop
    early), then reads :meth:`cost` and :meth:`gas_outputs`.
    """

    name: str

    def open(self) -> tuple[ShaftSample, bool]:
        """Settle, open the gate; the state at the opening and whether the bed settled."""
        ...

    def samples(self) -> Iterator[ShaftSample]:
        """The plan's samples of the discharge, in order."""
        ...

    def cost(self) -> tuple[float, float, int]:
        """Wall [s], CPU [s] and time steps of the discharge run so far."""
        ...

    def gas_outputs(self) -> tuple[float, np.ndarray | None, int]:
        """Gas flow at the case depth [m3/s], level pressures summed over the updates [Pa]
        (None without gas), number of coupling updates."""
        ...


class DemCoreEngine:
    """dem_core's in-process stepping of a :class:`ShaftSetup` (with optional gas coupling and
    HDF5 snapshots) as a :class:`ShaftEngine`."""

    name = "dem_core"

    def __init__(self, case: Case, setup: ShaftSetup, plan: DischargePlan, *,
                 gas: CouplingSettings | None = None, snapshot_path=None,  # type: ignore[no-untyped-def]
                 snapshot_every_s: float = 0.5, provenance: dict | None = None,
                 progress: Callable[[float, float], None] | None = None) -> None:  # fmt: skip
        self.case, self.setup, self.plan = case, setup, plan
        self.sim = setup.simulation
        self.gas = gas
        self.snapshot_path = snapshot_path
        self.snap_every = max(1, round(snapshot_every_s / plan.sample_s))
        self.provenance = provenance or {}
        self.progress = progress
        self.coupling = None
        self.t_open = math.nan
        self._t0 = self._c0 = math.nan
        self._step0 = 0
        levels = case.geometry.evaluation_levels  # type: ignore[union-attr]
        self._level_z = np.array([lv.z_m for lv in levels])
        self._p_sum, self._n_gas = np.zeros(len(self._level_z)), 0

    def _sample(self) -> ShaftSample:
        sim = self.sim
        return ShaftSample(sim.time_s, sim.step, sim.array("x"), sim.array("v"),
                           sim.mobile_mask())  # fmt: skip

    def open(self) -> tuple[ShaftSample, bool]:
        sim, sp = self.sim, settle_protocol(self.setup)
        sim.run(sp.collapse_steps)  # let the lattice collapse before testing for rest
        settled = sim.run_until_settled(sp.kinetic_energy_per_particle_J, sp.check_steps,
                                        sp.max_steps)  # fmt: skip
        self.t_open = sim.time_s
        sim.set_wall_window(self.setup.gate_index, 0.0, self.t_open)
        self.coupling = _gas_coupling(self.case, self.setup, self.gas, sim.dt)
        return self._sample(), settled

    def _on_gas(self, st) -> None:  # type: ignore[no-untyped-def]
        grid = self.coupling.grid  # type: ignore[attr-defined]
        z_rows = 0.5 * (grid.z_edges_m[1:] + grid.z_edges_m[:-1])
        self._p_sum = self._p_sum + np.interp(self._level_z, z_rows,
                                              st.solution.mean_pressure_Pa(grid))  # fmt: skip
        self._n_gas += 1

    def samples(self) -> Iterator[ShaftSample]:
        sim, plan = self.sim, self.plan
        self._t0, self._c0, self._step0 = time.perf_counter(), time.process_time(), sim.step
        for done in range(1, plan.n_samples + 1):
            if self.coupling is None:
                sim.run(plan.steps)
            else:
                self.coupling.run(sim, plan.steps, on_update=self._on_gas)
            if self.snapshot_path is not None and done % self.snap_every == 0:
                write_snapshot(self.snapshot_path, sim, self.provenance)
            if self.progress is not None:
                self.progress(min(sim.time_s - self.t_open, plan.sim_time_s), plan.sim_time_s)
            yield self._sample()

    def cost(self) -> tuple[float, float, int]:
        return (time.perf_counter() - self._t0, time.process_time() - self._c0,
                self.sim.step - self._step0)  # fmt: skip

    def gas_outputs(self) -> tuple[float, np.ndarray | None, int]:
        if self.coupling is None:
            return 0.0, None, 0
        return self.case.operating.gas_flow_m3_s, self._p_sum, self._n_gas


def run_provenance(case: Case, setup: ShaftSetup, plan: DischargePlan, *, seed: int,
                   threads: int, numerics: dc.Numerics | None, backend: str,
                   rolling_model: str | None = None, **extra: object) -> dict:  # fmt: skip
    """The provenance of a shaft run (case, reduction, seed, step, sampling, law, walls, engine)."""
    width = PROFILE_WIDTH_D50 * case.material.d50_m
    return provenance(case=case.name, case_hash=case.hash, reduction=asdict(setup.reduction),
                      seed=seed, dt_s=plan.dt_s, threads=threads, sim_time_s=plan.sim_time_s,
                      steady_criterion=asdict(plan.steady), sample_s=plan.sample_s,
                      numerics=asdict(numerics or dc.Numerics(steps_per_collision=20)),
                      profile_width_m=width, walls=list(setup.wall_names), backend=backend,
                      rolling_model=rolling_model or "material", **extra)  # fmt: skip


def discharge_result(case: Case, setup: ShaftSetup, engine: ShaftEngine, plan: DischargePlan,
                     prov: dict, *, t_wall0: float | None = None) -> DemShaftRun:  # fmt: skip
    """Open the gate with ``engine`` and reduce its discharge samples to a :class:`DemShaftRun`.

    The one post-processing of every engine: tracers in the settled surface layer, bulk
    density, per-window outlet mass flow (exits below ``setup.z_exit_m`` and wraps of the
    periodic height), kernel-weighted level fluxes, coarse-grained profiles per window, steady
    state (:class:`SteadyCriterion`), continuity, residence times, escaped particles, cost.
    ``t_wall0`` is the ``time.perf_counter()`` at which the run started (default: now).
    """
    t_wall0 = time.perf_counter() if t_wall0 is None else t_wall0
    crit = plan.steady
    red = setup.reduction
    geo: ShaftGeometry = case.geometry  # type: ignore[assignment]
    mat = case.material
    d = setup.diameter_m
    mass = setup.simulation.array("mass")
    first, settled = engine.open()
    t_open = first.time_s
    x = first.x
    hw = 0.5 * geo.width_m
    upper = x[:, 2] > geo.hopper_height_m
    bed = float(np.percentile(x[upper, 2], 99.0))
    # tracers: the settled surface layer, by columns of two diameters across the width
    cols = np.floor((x[:, 0] + hw) / (2.0 * d)).astype(int)
    top = np.full(cols.max() + 1, -np.inf)
    np.maximum.at(top, cols, x[:, 2])
    tracer = x[:, 2] > top[cols] - TRACER_LAYER_D * d
    # residence times count, as the FEM's, from the case's fill height (the DEM bed settles a
    # little above or below it): a tracer's clock starts when it first descends through it
    z_start = geo.fill_height_m
    start = np.full(len(mass), np.nan)
    start[tracer & (x[:, 2] <= z_start)] = 0.0
    levels = tuple((lv.name, lv.z_m) for lv in geo.evaluation_levels)
    level_z = np.array([z for _, z in levels])
    grid = profile_grid(hw)
    width = PROFILE_WIDTH_D50 * mat.d50_m
    # bulk density between level 1 and the surface, away from the side walls
    z_a = level_z.max() + 2.0 * width if len(level_z) else geo.hopper_height_m
    z_b = bed - 3.0 * d
    if z_b - z_a < 2.0 * d:
        z_a, z_b = geo.hopper_height_m, bed - 3.0 * d
    x_c = hw - 2.0 * d
    box = (np.abs(x[:, 0]) < x_c) & (x[:, 2] > z_a) & (x[:, 2] < z_b)
    bulk = float(np.sum(mass[box])) / (2.0 * x_c * setup.slab_depth_m * max(z_b - z_a, 1e-9))

    n_windows, per_window, steps = plan.n_windows, plan.per_window, plan.steps
    first_exit = np.full(len(mass), np.nan)
    z_prev = first.x[:, 2].copy()
    out_prev = ~first.alive | (z_prev < setup.z_exit_m)
    last = first
    half_period = 0.5 * (setup.z_period_m[1] - setup.z_period_m[0]) if setup.z_period_m else np.inf
    norm = 1.0 / (math.sqrt(2.0 * math.pi) * width)
    profiles: list[DescentProfile] = []
    flux = np.zeros((n_windows, len(level_z)))
    w_mass = np.zeros(n_windows)
    stopped_early = ""
    stream = iter(engine.samples())
    n_seen = 0
    for w in range(n_windows):
        prof = DescentProfile(level_z, grid, width, 0.0)
        for _ in range(per_window):
            s = next(stream, None)
            if s is None:
                raise RuntimeError(
                    f"the {engine.name} engine gave {n_seen} of {plan.n_samples} samples"
                )
            n_seen += 1
            last = s
            t_rel = s.time_s - t_open
            alive = s.alive
            z = s.x[:, 2]
            out_now = ~alive | (z < setup.z_exit_m)
            event = ~out_prev & (out_now | (z - z_prev > half_period))
            w_mass[w] += float(np.sum(mass[event]))
            new = event & np.isnan(first_exit)
            first_exit[new] = t_rel
            crossed = tracer & np.isnan(start) & (z <= z_start)
            start[crossed] = t_rel
            out_prev, z_prev = out_now, z.copy()
            vz = -s.v[alive, 2]
            za, ma = z[alive], mass[alive]
            prof.add_particles(s.x[alive], vz, ma)
            for li, zl in enumerate(level_z):
                near = np.abs(za - zl) < 4.0 * width
                wz = np.exp(-0.5 * ((za[near] - zl) / width) ** 2) * norm
                flux[w, li] += float(np.sum(ma[near] * vz[near] * wz))
        profiles.append(prof)
        flux[w] /= per_window
        if red.refill == "none" and len(level_z):
            live_z = last.x[last.alive, 2]
            surf = float(np.percentile(live_z, 99.0)) if len(live_z) else 0.0
            if surf < level_z.max() + 3.0 * width:
                stopped_early = (
                    f"bed surface {surf:.3f} m reached the highest level after window {w}"
                )
                break
    close = getattr(stream, "close", None)
    if close is not None:
        close()
    wall_run, cpu_run, n_steps = engine.cost()
    n_done = len(profiles)
    sim_run = n_steps * plan.dt_s
    rates = w_mass[:n_done] / (per_window * steps * plan.dt_s)
    vel = np.array([p.velocity_m_s() for p in profiles])  # (windows, levels, x)
    with warnings.catch_warnings():  # all-NaN slices (no particle near a point) stay NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        l1 = np.array([np.nanmean(v[0]) if len(level_z) else np.nan for v in vel])
        k0 = _first_steady(rates, l1, crit)
        is_steady = k0 is not None
        use = slice(k0, n_done) if is_steady else slice(n_done // 2, n_done)
        prof_mean = np.nanmean(vel[use], axis=0)
        prof_std = np.nanstd(vel[use], axis=0)
    gx = np.broadcast_to(grid, prof_mean.shape)
    gz = np.broadcast_to(level_z[:, None], prof_mean.shape)
    blocked = (internals_clearance(geo, gx, gz) < 0.0) | (gx > np.vectorize(geo.half_width_at)(gz))
    prof_mean = np.where(blocked, np.nan, prof_mean)
    prof_std = np.where(blocked, np.nan, prof_std)
    q_slab = float(np.mean(rates[use]))
    lflux = np.mean(flux[:n_done][use], axis=0)
    cont = float(np.max(np.abs(lflux / q_slab - 1.0))) if q_slab > 0 and len(lflux) else math.nan
    depth_scale = geo.depth_m / setup.slab_depth_m
    # number-weighted, from the opening (the DEM's own settled surface)
    arrived = first_exit[tracer]
    n_frac = float(np.mean(np.isfinite(arrived))) if tracer.any() else 0.0
    n_times = arrived[np.isfinite(arrived)]
    ok_n = n_frac >= RTD_MIN_ARRIVED
    rtd_n_mean = float(np.mean(n_times)) if ok_n else math.nan
    rtd_n_cv = float(np.std(n_times) / np.mean(n_times)) if ok_n else math.nan
    # flux-weighted, from the fill height, as the FEM's: each tracer weighted by the steady
    # descent at the highest level at its x (the FEM weights by the surface velocity)
    top_li = int(np.argmax(level_z)) if len(level_z) else -1
    v_top = np.nan_to_num(prof_mean[top_li], nan=0.0) if top_li >= 0 else np.ones_like(grid)
    wt = np.maximum(np.interp(np.abs(x[tracer, 0]), grid, v_top), 0.0)
    res = first_exit[tracer] - start[tracer]
    got = np.isfinite(res)
    w_all = float(np.sum(wt))
    frac = float(np.sum(wt[got]) / w_all) if w_all > 0.0 else 0.0
    order = np.argsort(res[got])
    times, weights = res[got][order], wt[got][order] / max(w_all, 1e-300)
    if frac >= RTD_MIN_ARRIVED:
        rtd_mean = float(np.sum(weights * times) / np.sum(weights))
        rtd_cv = float(np.sqrt(np.sum(weights * (times - rtd_mean) ** 2) / np.sum(weights))
                       / rtd_mean)  # fmt: skip
    else:
        rtd_mean = rtd_cv = math.nan
    rtd_q = [math.nan] * 3
    if frac >= RTD_MIN_ARRIVED:
        from fem_core.post import weighted_quantile  # the FEM's definition of the quantiles

        # the tracers still inside count as later than any that left
        w_all_q = np.append(weights, max(1.0 - frac, 0.0))
        rtd_q = weighted_quantile(np.append(times, np.inf), w_all_q,
                                  np.array([0.1, 0.5, 0.9])).tolist()  # fmt: skip
    wall = time.perf_counter() - t_wall0
    alive = last.alive
    xa = last.x[alive]
    inside = xa[:, 2] >= setup.z_exit_m
    xe = xa[inside & (xa[:, 2] > 0.0) & (xa[:, 2] < geo.height_m)]
    hwz = np.vectorize(geo.half_width_at)(xe[:, 2])
    bad = (internals_clearance(geo, xe[:, 0], xe[:, 2]) < 0.0) | (np.abs(xe[:, 0]) > hwz)
    if red.front_back == "plates":
        bad |= (xe[:, 1] < 0.0) | (xe[:, 1] > setup.slab_depth_m)
    escaped = int(np.sum(bad))
    prov["inputs"].update(settled=settled, stopped_early=stopped_early,
                          n_tracers=int(tracer.sum()), slab_depth_m=setup.slab_depth_m,
                          window_s_used=plan.window_s,
                          diameter_m=d, depth_scale=depth_scale,
                          discharge_scaling="slab flow x case depth / slab depth")  # fmt: skip
    gas_flow, p_sum, n_gas = engine.gas_outputs()
    return DemShaftRun(
        levels=levels, x_m=grid, profiles_m_s=prof_mean, profiles_std_m_s=prof_std,
        mass_flow_kg_s=q_slab, discharge_kg_s=q_slab * depth_scale,
        discharge_m3_s=q_slab * depth_scale / bulk, level_flux_kg_s=lflux,
        continuity_error=cont, bulk_density_kg_m3=bulk,
        beverloo_size_factor=beverloo_size_factor(case.operating.slide_opening_m, mat.d50_m,
                                                  red.coarse),
        rtd_mean_s=rtd_mean, rtd_cv=rtd_cv, rtd_arrived_fraction=frac, rtd_times_s=times,
        rtd_weights=weights, rtd_start_height_m=z_start, rtd_number_mean_s=rtd_n_mean,
        rtd_number_cv=rtd_n_cv, rtd_number_arrived_fraction=n_frac, rtd_p10_s=rtd_q[0],
        rtd_p50_s=rtd_q[1], rtd_p90_s=rtd_q[2],
        steady=is_steady, jammed=bool(rates[-1] == 0.0),
        steady_time_s=k0 * plan.window_s if is_steady else math.nan,
        window_time_s=np.arange(n_done) * plan.window_s, window_mass_flow_kg_s=rates,
        window_level1_m_s=l1, settle_time_s=t_open, simulated_s=sim_run, wall_s=wall,
        wall_s_per_simulated_s=wall_run / sim_run, cpu_s_per_simulated_s=cpu_run / sim_run,
        steps_per_s=n_steps / wall_run,
        n_particles=setup.n_inserted, bed_height_m=bed, inserted_mass_kg=setup.inserted_mass_kg,
        discharged_mass_kg=float(np.sum(w_mass[:n_done])),
        bed_mass_kg=float(np.sum(mass[alive][inside])), n_escaped=escaped, provenance=prov,
        gas_flow_m3_s=gas_flow,
        level_pressure_Pa=p_sum / n_gas if n_gas else np.zeros(len(level_z)),
        gas_updates=n_gas,
    )  # fmt: skip


def run_shaft(
    case: Case,
    reduction: ShaftReduction | None = None,
    *,
    sim_time_s: float = 6.0,
    steady: SteadyCriterion | None = None,
    numerics: dc.Numerics | None = None,
    sample_s: float = 0.02,
    seed: int = 0,
    threads: int = 1,
    snapshot_path=None,  # type: ignore[no-untyped-def]
    snapshot_every_s: float = 0.5,
    progress: Callable[[float, float], None] | None = None,
    gas: CouplingSettings | None = None,
    rolling_model: str | None = None,
    backend: str = "dem_core",
    lammps_dir=None,  # type: ignore[no-untyped-def]
    ranks: int = 1,
) -> DemShaftRun:
    """Fill, settle, open the gate and discharge the shaft; profiles, flows, residence times.

    Parameters
    ----------
    case : Case
        A shaft case.
    reduction : ShaftReduction, optional
        Default :class:`ShaftReduction()` (coarse 2, 4 d periodic slab, refill at the top).
    sim_time_s : float
        Simulated discharge time after the gate opens [s].
    steady : SteadyCriterion, optional
        Steady-state windows and tolerance (default 3 windows of 1 s within 10 %).
    numerics : dem_core.Numerics, optional
    sample_s : float
        Interval of the samples (exit detection, profile snapshots) [s].
    seed, threads : int
    snapshot_path : path, optional
        HDF5 file to append particle snapshots to (:func:`dem_core.observables.write_snapshot`).
    snapshot_every_s : float
        Interval of the snapshots [s].
    progress : callable, optional
        ``progress(done_s, total_s)`` after every sample of the discharge (simulated seconds).
    gas : rom.engines.coupling.CouplingSettings, optional
        Settings of the gas-solid coupling, used when the operating point has a gas flow
        (default: Ergun drag, 2 d kernel, an update every :data:`GAS_UPDATE_S`). The gas enters
        through the case's side inlets with the flow scaled to the slab depth, leaves at the
        bed surface and acts on the particles from the gate opening on (:mod:`rom.engines.coupling`:
        kernel porosity on a grid of :data:`GAS_CELL_D` scaled diameters, Darcy-Forchheimer
        gas pressure, drag on each particle from its slip velocity). The result then carries
        the gas pressure at the evaluation levels (row means against the bed surface).
    rolling_model : {"constant", "epsd"}, optional
        Overrides the material's rolling-resistance model (:func:`shaft_simulation`).
    backend : {"dem_core", "lammps"}
        The engine: dem_core in this process, or LAMMPS (:func:`rom.engines.lammps.
        shaft_discharge_lammps`: the same bed exported, settled and discharged in LAMMPS, its
        snapshots read back through the same post-processing; needs the ``lammps`` package, no
        gas coupling, no HDF5 snapshots, ``threads`` 1).
    lammps_dir : path, optional
        Folder of the LAMMPS deck and its output (default: a new temporary folder, kept).
    ranks : int
        MPI ranks of the LAMMPS run (``mpirun -np ranks``); 1 with dem_core.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend = {backend!r} is not one of {BACKENDS}")
    if backend == "lammps":
        if threads != 1:
            raise ValueError(
                f"threads = {threads}: the LAMMPS backend runs MPI ranks (ranks=...), not threads"
            )
        if snapshot_path is not None:
            raise ValueError(
                "snapshot_path: the LAMMPS backend writes its snapshots to dump.case in its deck "
                "folder (lammps_dir), not to HDF5"
            )
        if gas is not None:
            raise ValueError("gas: the LAMMPS backend has no gas-solid coupling")
        from rom.engines.lammps import shaft_discharge_lammps

        return shaft_discharge_lammps(
            case, lammps_dir, reduction, sim_time_s=sim_time_s, steady=steady, numerics=numerics,
            sample_s=sample_s, seed=seed, ranks=ranks, progress=progress,
            rolling_model=rolling_model,
        )  # fmt: skip
    if ranks != 1:
        raise ValueError(f"ranks = {ranks}: MPI ranks are for backend='lammps' (dem_core: threads)")
    t_wall0 = time.perf_counter()
    setup = shaft_simulation(case, reduction, numerics=numerics, seed=seed, threads=threads,
                             rolling_model=rolling_model)  # fmt: skip
    plan = discharge_plan(sim_time_s, steady, sample_s, setup.simulation.dt)
    prov = run_provenance(case, setup, plan, seed=seed, threads=threads, numerics=numerics,
                          backend="dem_core", rolling_model=rolling_model)  # fmt: skip
    engine = DemCoreEngine(case, setup, plan, gas=gas, snapshot_path=snapshot_path,
                           snapshot_every_s=snapshot_every_s, provenance=prov,
                           progress=progress)  # fmt: skip
    return discharge_result(case, setup, engine, plan, prov, t_wall0=t_wall0)
