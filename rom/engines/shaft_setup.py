"""The reduced shaft for the DEM: one-way translation of a shaft case into a dem_core setup.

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

The default reduction is coarse 2, a 4 d periodic slab and refill at the top. At coarse 2 the
demonstrator's 106 mm slot holds too few scaled diameters to flow steadily, so the default
reduced *case* opens the slide gates fully (:func:`default_reduced_case`, 200 mm = 7 scaled
diameters).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

import dem_core as dc
from rom.case import Case, CaseError, Material, ShaftGeometry
from rom.case.polygon import inside_polygon, polygon_distance
from rom.engines.dem_tube import DEFAULT_ROLLING_UNIT, material_laws, sample_diameters
from rom.engines.settle import SettleProtocol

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
#: Rolling-resistance models a run may override the material's with (dem_core's names).
ROLLING_MODELS = ("constant", "epsd")
#: Longest settling of the shaft bed before the gate opens [s].
SETTLE_MAX_S = 5.0


def default_reduced_case(case: Case) -> Case:
    """The case with the slide gates fully open (opening = hopper bottom gap): the default run.

    A slot outlet needs about 7 scaled diameters to discharge steadily (fewer arch after a
    short burst); the 200 mm gap holds 7 at coarse 2, the default reduction, where the
    demonstrator's 106 mm would need coarse ~1.
    """
    geo = case.geometry
    if not isinstance(geo, ShaftGeometry):
        raise CaseError("the DEM shaft run needs a case with ShaftGeometry")
    src = dict(case.operating.sources)
    src["slide_opening_m"] = "DEM default reduced run: slide gates fully open (hopper gap)"
    op = replace(
        case.operating, slide_opening_m=geo.hopper_outlet_width_m, sources=tuple(src.items())
    )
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
        d = polygon_distance(px, pz, tri)
        out = np.minimum(out, np.where(inside_polygon(px, pz, tri), -d, d))
    return out


def _largest_diameter(material: Material, n_probe: int = 20000) -> float:
    """Largest diameter the size sampling can return [m] (unscaled)."""
    d = sample_diameters(material, n_probe, np.random.default_rng(0))
    return float(max(np.max(d), material.largest_particle_m))


def _lattice_sites(
    geo: ShaftGeometry, a: float, clear: float, z_top: float
) -> tuple[np.ndarray, np.ndarray]:
    """Cross-section sites (x, z) of a square lattice of spacing ``a`` up to ``z_top``."""
    hw = 0.5 * geo.width_m
    poly = list(geo.outline())
    poly[3] = (hw, z_top + a)
    poly[4] = (-hw, z_top + a)
    xs = np.arange(-hw + clear, hw - clear + 1e-12, a)
    zs = np.arange(clear, z_top, a)
    gx, gz = np.meshgrid(xs, zs, indexing="ij")
    gx, gz = gx.ravel(), gz.ravel()
    ok = inside_polygon(gx, gz, poly) & (polygon_distance(gx, gz, poly) > clear)
    ok &= internals_clearance(geo, gx, gz) > clear
    return gx[ok], gz[ok]


def _lattice(
    geo: ShaftGeometry, y_sites: np.ndarray, d_max: float, n: int, rng: np.random.Generator
) -> np.ndarray:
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
    poly = list(geo.outline())
    h = geo.fill_height_m
    poly[3] = (poly[3][0], h)
    poly[4] = (poly[4][0], h)
    xs, zs = np.array([p[0] for p in poly]), np.array([p[1] for p in poly])
    area = 0.5 * abs(float(np.dot(xs, np.roll(zs, -1)) - np.dot(zs, np.roll(xs, -1))))
    area -= sum(math.pi * c.radius_m**2 for c in geo.cylinders)
    tree = geo.christmas_tree
    if tree is not None:
        area -= 0.5 * tree.base_width_m * tree.height_m
    eps = case.material.bulk_porosity
    eps = FALLBACK_POROSITY if eps is None else eps
    v_mean = float(np.mean(math.pi / 6.0 * d**3))
    return int(round(area * depth_m * (1.0 - eps) / v_mean))


def _rect_xz(
    x0: float, z0: float, x1: float, z1: float, y0: float, y1: float, **kw: str
) -> dc.ConvexPolygon:
    """Quadrilateral spanning the depth between the cross-section points (x0, z0)-(x1, z1)."""
    return dc.ConvexPolygon(
        vertices_m=((x0, y0, z0), (x1, y0, z1), (x1, y1, z1), (x0, y1, z0)), **kw
    )


def shaft_walls(
    geo: ShaftGeometry, opening_m: float, y0: float, y1: float, plates: bool, pad_m: float
) -> tuple[list, int]:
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
        walls.append(
            dc.RevolvedSegment(
                axis_point_m=(c.x_m, y0, c.z_m),
                axis=(0.0, 1.0, 0.0),
                s0_m=0.0,
                rho0_m=c.radius_m,
                s1_m=y1 - y0,
                rho1_m=c.radius_m,
                name=f"cylinder {i}",
            )
        )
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
    rolling_unit: str = DEFAULT_ROLLING_UNIT,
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
        Overrides the rolling-resistance model of both contact laws (default
        :data:`rom.engines.dem_tube.DEFAULT_ROLLING_MODEL`, ``"epsd"``: the law the LAMMPS
        backend runs, ``rolling sds``, :mod:`rom.engines.lammps`).
    rolling_unit : {"coefficient", "length"}
        How the material's rolling resistance is read (:func:`rom.engines.dem_tube.contact_law`;
        a length is converted at the unscaled median size, so mu_r is kept under coarse
        graining).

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
    num = dc.Numerics(
        steps_per_collision=base.steps_per_collision,
        skin_fraction=base.skin_fraction,
        threads=threads,
        time_step_s=base.time_step_s,
    )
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
        )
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
    pp, pw = material_laws(mat, mat.d50_m, rolling_unit)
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
        radius_m=0.5 * diam,
        density_kg_m3=rho,
        positions_m=x,
        velocities_m_s=rng.uniform(-0.1, 0.1, x.shape),
        contact_pp=pp,
        contact_pw=pw,
        walls=walls,
        numerics=num,
        removal_box_m=((-np.inf, -np.inf, z_lo), (np.inf, np.inf, np.inf)),
        periodic_m=((None, (0.0, depth) if periodic else None, span)),
    )
    return ShaftSetup(
        simulation=sim,
        gate_index=gate,
        wall_names=tuple(w.name for w in walls),
        reduction=red,
        diameter_m=d,
        slab_depth_m=depth,
        z_exit_m=z_exit,
        z_period_m=span,
        n_inserted=n,
        inserted_mass_kg=float(np.sum(sim.array("mass"))),
    )


def settle_protocol(setup: ShaftSetup) -> SettleProtocol:
    """The shaft's settling (:class:`rom.engines.settle.SettleProtocol`): the kinetic-energy limit
    on the scaled median diameter, at most :data:`SETTLE_MAX_S`."""
    sim = setup.simulation
    return SettleProtocol.for_bed(sim.array("mass"), setup.diameter_m, sim.dt, max_s=SETTLE_MAX_S)
