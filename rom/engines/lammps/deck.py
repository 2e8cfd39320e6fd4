"""Export of a :class:`dem_core.Simulation` as a LAMMPS input deck and data file.

Mapping (LAMMPS 22 Jul 2025, GRANULAR package; Thornton 2015 mass-related parameters as in
:mod:`dem_core.params`):

* particles -> ``atom_style sphere`` (diameter, density: the same ``rho pi d^3 / 6`` masses and
  solid-sphere inertia), velocities and angular velocities, atom types by radius; fixed
  (rough-wall) particles -> own types in a ``fix freeze`` group (LAMMPS then uses the other
  particle's mass as m*, as the engine does), no fixed-fixed pairs, no wall contacts;
* particle-particle law -> ``pair_style granular``: ``hooke k_n gamma_n damping mass_velocity``
  (``F_n = k_n delta - m* gamma_n v_n``, not clipped), ``tangential linear_history k_t 0 mu``
  (no tangential dashpot, Coulomb cap on the full normal force), with ``k_n = m*_IJ (pi^2 +
  ln^2 e) / t_c^2`` of the type pair and ``gamma_n = -2 ln e / t_c``;
* walls -> ``fix wall/gran/region`` with the same law and ``m* = m`` (one fix per wall and
  atom type): :class:`~dem_core.walls.Plane` -> ``region plane``; :class:`~dem_core.walls.Box`
  -> ``region block side out``; :class:`~dem_core.walls.RevolvedSegment` about a coordinate axis
  -> ``region cylinder`` / ``cone`` with both end faces open (a two-sided shell with rim edges,
  like the engine's; a disc becomes a cone of height ``DISC_HEIGHT_FRACTION`` of its radius);
  a parallelogram :class:`~dem_core.walls.ConvexPolygon` with one horizontal edge (hopper panels,
  slide plates) -> one face of a ``region prism`` whose other five faces are open;
* wall time windows (a slide gate) -> the region is moved out of reach from that step on
  (exactly the engine's switching; deleting the fix would need a LAMMPS setup);
* periodic axes -> ``boundary p``; the removal box -> the LAMMPS box (atoms leaving it are
  lost, as the engine removes them at the next list rebuild);
* time step and skin: the engine's ``dt`` and ``skin`` (``neighbor skin bin``, checked every
  step); velocity Verlet (``fix nve/sphere``), ``newton off``.

Differences, stated in every export's ``notes``:

* rolling resistance: LAMMPS has no constant directional torque (the engine's ``constant``
  model A); both engine models are exported as ``rolling sds`` (model C, elastic-plastic
  spring-dashpot) with the engine's EPSD parameters (``k_roll = 2.25 k_n mu_r^2``, dashpot
  ``eta_r`` of critical): identical for ``epsd``, the same limiting torque ``mu_r R* |F_n|``
  but a spring instead of chatter at rest for ``constant``;
* tangential history: LAMMPS rotates it onto the new tangent plane keeping its length before
  adding ``v_t dt``, the engine adds then projects (a difference in the 8th digit);
* friction torque of a particle pair: LAMMPS granular uses the lever ``r_i - delta / 2``, the
  engine ``r_i`` (walls: both ``r_i``); a few per cent of the torque in soft, deep contacts;
* polydisperse beds: ``k_n`` is per type pair; with more distinct radii than ``max_types``
  radii are binned and a bin's mean mass sets ``k_n`` (the dashpot uses the true pair masses);
* external forces (gas drag) are not exported (refused, not dropped).
"""

from __future__ import annotations

import datetime as _dt
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

import dem_core as dc
from dem_core.layout import (
    BOX,
    CLIP,
    ETA_R,
    FIXED,
    GN,
    KAPPA,
    KN,
    MU,
    MUR,
    PLANE,
    POLYGON,
    REMOVED,
    RESTITUTION,
    REVOLVED,
)
from rom.engines.lammps.library import LammpsError
from rom.engines.settle import SettleProtocol
from rom.provenance import provenance

#: A flat disc (RevolvedSegment with s0 == s1) becomes a cone of this height / its radius
#: (a tilt of 1e-8 rad: the contact point moves by 1e-8 of the radius).
DISC_HEIGHT_FRACTION = 1e-8
#: How far [m] an absent wall's region is moved (out of reach of every particle).
WALL_AWAY_M = 1.0e4
#: File names inside an export directory.
INPUT_NAME, DATA_NAME, DUMP_NAME, LOG_NAME = "in.case", "data.case", "dump.case", "log.case"
#: Fields written per particle and snapshot.
DUMP_FIELDS = ("id", "type", "radius", "mass", "x", "y", "z", "vx", "vy", "vz")
_AXES = "xyz"


# ---- walls ---------------------------------------------------------------------------------
def walls_from_simulation(sim: dc.Simulation) -> list:
    """The walls of ``sim`` as :mod:`dem_core.walls` objects (geometry and time window).

    Inverse of the kernel packing; the contact law of each wall is in ``sim.array("wall_law")``.
    """
    kinds = sim.array("wall_kind")
    wf = sim.array("wall_f")
    on, off = sim.array("wall_on"), sim.array("wall_off")
    out: list = []
    for k in range(len(kinds)):
        f = wf[k]
        win = {"active_from_s": float(on[k]), "active_until_s": float(off[k]), "name": f"w{k}"}
        if kinds[k] == PLANE:
            out.append(dc.Plane(point_m=tuple(f[0:3]), normal=tuple(f[3:6]), **win))
        elif kinds[k] == POLYGON:
            nv = int(f[3])
            verts = tuple(tuple(map(float, f[4 + 3 * i : 7 + 3 * i])) for i in range(nv))
            out.append(dc.ConvexPolygon(vertices_m=verts, **win))
        elif kinds[k] == BOX:
            out.append(dc.Box(lo_m=tuple(f[0:3]), hi_m=tuple(f[3:6]), **win))
        elif kinds[k] == REVOLVED:
            out.append(
                dc.RevolvedSegment(
                    axis_point_m=tuple(f[0:3]),
                    axis=tuple(f[3:6]),
                    s0_m=float(f[6]),
                    rho0_m=float(f[7]),
                    s1_m=float(f[8]),
                    rho1_m=float(f[9]),
                    **win,
                )
            )
        else:
            raise LammpsError(f"wall {k}: unknown kernel kind {kinds[k]}")
    return out


def _num(a: float) -> str:
    return repr(float(a))


def _axis_index(u: np.ndarray, what: str) -> tuple[int, float]:
    k = int(np.argmax(np.abs(u)))
    if abs(abs(u[k]) - 1.0) > 1e-12:
        raise LammpsError(
            f"{what}: axis {tuple(np.round(u, 6))} is not a coordinate axis; LAMMPS cylinder "
            "and cone regions need an axis along x, y or z"
        )
    return k, float(np.sign(u[k]))


def _revolved_region(rid: str, f: np.ndarray, what: str) -> str:
    k, sgn = _axis_index(np.asarray(f[3:6]), what)
    p = np.asarray(f[0:3])
    c1, c2 = (p[a] for a in range(3) if a != k)
    a0, r0 = p[k] + sgn * f[6], float(f[7])
    a1, r1 = p[k] + sgn * f[8], float(f[9])
    if a0 > a1:
        a0, r0, a1, r1 = a1, r1, a0, r0
    if max(r0, r1) <= 0.0:
        raise LammpsError(f"{what}: a surface of revolution with both radii 0 is a line")
    if a1 - a0 == 0.0:
        if r0 == r1:
            raise LammpsError(f"{what}: zero-length segment (s0 == s1 and rho0 == rho1)")
        a0 -= DISC_HEIGHT_FRACTION * max(r0, r1)
        # a flat annulus/disc: the inner radius at the lower end
        r0, r1 = min(r0, r1), max(r0, r1)
    ax = _AXES[k]
    if r0 == r1:
        geo = f"cylinder {ax} {_num(c1)} {_num(c2)} {_num(r0)} {_num(a0)} {_num(a1)}"
    else:
        geo = f"cone {ax} {_num(c1)} {_num(c2)} {_num(r0)} {_num(r1)} {_num(a0)} {_num(a1)}"
    return f"region {rid} {geo} side in open 1 open 2 units box"


def _polygon_region(rid: str, verts: np.ndarray, what: str) -> str:
    """A parallelogram as the one closed face of a LAMMPS prism (faces 1-6: xlo xhi ylo yhi
    zlo zhi; a = (Lx,0,0), b = (xy,Ly,0), c = (xz,yz,Lz))."""
    if len(verts) != 4 or not np.allclose(verts[0] + verts[2], verts[1] + verts[3], atol=1e-12):
        raise LammpsError(
            f"{what}: a {len(verts)}-vertex polygon that is not a parallelogram; LAMMPS has no "
            "polygon region: only parallelograms (rectangles) with one horizontal edge export"
        )
    scale = float(np.max(np.ptp(verts, axis=0)))
    tol = 1e-12 * max(scale, 1.0)
    thick = max(1e-3 * scale, 1e-6)
    # the parallelogram {p + s u + t w}; try every corner and edge pair
    for i in range(4):
        p = verts[i]
        u0, w0 = verts[(i + 1) % 4] - p, verts[(i + 3) % 4] - p
        for u, w in ((u0, w0), (w0, u0)):
            # zlo face: a along +x (u), b horizontal with +y (w)
            if abs(u[1]) < tol and abs(u[2]) < tol and u[0] > 0 and abs(w[2]) < tol and w[1] > 0:
                return _prism(rid, p, (u[0], w[1], thick), (w[0], 0.0, 0.0), 5)
            # ylo face: a along +x (u), c with +z (w)
            if abs(u[1]) < tol and abs(u[2]) < tol and u[0] > 0 and w[2] > tol:
                return _prism(rid, p, (u[0], thick, w[2]), (0.0, w[0], w[1]), 3)
            # xlo face: b horizontal with +y (u), c with +z (w)
            if abs(u[2]) < tol and u[1] > tol and w[2] > tol:
                return _prism(rid, p, (thick, u[1], w[2]), (u[0], w[0], w[1]), 1)
    raise LammpsError(
        f"{what}: a parallelogram without an edge along x or a horizontal edge cannot be a face "
        "of a LAMMPS prism region; allowed: panels with one horizontal edge"
    )


def _prism(rid: str, p, lengths, tilts, keep: int) -> str:
    lo = [float(v) for v in p]
    hi = [lo[a] + float(lengths[a]) for a in range(3)]
    opens = " ".join(f"open {k}" for k in range(1, 7) if k != keep)
    nums = " ".join(_num(v) for v in (lo[0], hi[0], lo[1], hi[1], lo[2], hi[2], *tilts))
    return f"region {rid} prism {nums} side in {opens} units box"


def wall_region(rid: str, kind: int, f: np.ndarray, what: str) -> str:
    """The LAMMPS ``region`` command of one wall (kernel ``kind`` and parameter row ``f``)."""
    if kind == PLANE:
        nums = " ".join(_num(v) for v in f[0:6])
        return f"region {rid} plane {nums} side in units box"
    if kind == BOX:
        lo, hi = f[0:3], f[3:6]
        nums = " ".join(_num(v) for a in range(3) for v in (lo[a], hi[a]))
        return f"region {rid} block {nums} side out units box"
    if kind == REVOLVED:
        return _revolved_region(rid, f, what)
    if kind == POLYGON:
        nv = int(f[3])
        return _polygon_region(rid, np.asarray(f[4 : 4 + 3 * nv]).reshape(nv, 3), what)
    raise LammpsError(f"{what}: unknown wall kind {kind}")


def _wall_extent(kind: int, f: np.ndarray) -> np.ndarray | None:
    """Bounding points of a finite wall (None for a plane)."""
    if kind == PLANE:
        return None
    if kind == BOX:
        return np.array([f[0:3], f[3:6]])
    if kind == POLYGON:
        nv = int(f[3])
        return np.asarray(f[4 : 4 + 3 * nv]).reshape(nv, 3)
    p, u = np.asarray(f[0:3]), np.asarray(f[3:6])
    rho = max(f[7], f[9])
    ends = np.array([p + f[6] * u, p + f[8] * u])
    return np.vstack([ends - rho, ends + rho])


# ---- contact law ---------------------------------------------------------------------------
def _law_args(law: np.ndarray, m_eff: float, r_eff: float, i_roll: float) -> str:
    """``hooke ... tangential ... [rolling ...]`` of one law for a pair of reduced mass
    ``m_eff`` [kg], reduced radius ``r_eff`` [m] and reduced rolling inertia [kg m^2]."""
    kn = m_eff * law[KN]
    s = (
        f"hooke {_num(kn)} {_num(law[GN])} damping mass_velocity "
        f"tangential linear_history {_num(law[KAPPA] * kn)} 0.0 {_num(law[MU])}"
    )
    mur = float(law[MUR])
    if mur > 0.0:
        k_roll = 2.25 * kn * mur * mur  # torque stiffness k_roll R*^2 = engine's k_r
        g_roll = law[ETA_R] * 2.0 * math.sqrt(i_roll * k_roll) / r_eff
        s += f" rolling sds {_num(k_roll)} {_num(g_roll)} {_num(mur)}"
    if law[CLIP]:
        s += " limit_damping"  # the engine's normal force clipped at zero
    return s


@dataclass(frozen=True)
class _Types:
    index: np.ndarray  # (N,) 1-based LAMMPS type of each particle
    mass: np.ndarray  # (T,) representative mass per type [kg]
    radius: np.ndarray  # (T,) representative radius per type [m]
    inertia: np.ndarray  # (T,) representative moment of inertia [kg m^2]
    exact: bool
    n_mobile: int  # types 1..n_mobile are mobile, the rest fixed (rough-wall particles)

    def fixed(self, t: int) -> bool:
        """Whether 0-based type ``t`` holds fixed particles."""
        return t >= self.n_mobile


def _bin_types(radius: np.ndarray, max_types: int) -> tuple[np.ndarray, bool]:
    uniq = np.unique(radius)
    if len(uniq) <= max_types:
        return np.searchsorted(uniq, radius), True
    edges = np.quantile(radius, np.linspace(0.0, 1.0, max_types + 1)[1:-1])
    idx = np.unique(np.searchsorted(edges, radius, side="right"), return_inverse=True)[1]
    return idx, False


def _atom_types(radius, mass, inertia, fixed: np.ndarray, max_types: int) -> _Types:
    """Atom types by radius (binned beyond ``max_types``), mobile ones first, then fixed."""
    idx = np.zeros(len(radius), dtype=np.int64)
    im, exact_m = _bin_types(radius[~fixed], max_types) if np.any(~fixed) else (idx[:0], True)
    n_mobile = int(im.max()) + 1 if len(im) else 0
    idx[~fixed] = im
    exact_f = True
    if np.any(fixed):
        jf, exact_f = _bin_types(radius[fixed], max_types)
        idx[fixed] = n_mobile + jf
    t = int(idx.max()) + 1
    rep = np.array(
        [
            [radius[idx == k].mean(), mass[idx == k].mean(), inertia[idx == k].mean()]
            for k in range(t)
        ]
    )
    return _Types(idx + 1, rep[:, 1], rep[:, 0], rep[:, 2], exact_m and exact_f, n_mobile)


# ---- export --------------------------------------------------------------------------------
@dataclass(frozen=True)
class LammpsDeck:
    """An exported case: the files and what is needed to read its output back.

    Attributes
    ----------
    directory : Path
        Holds ``in.case``, ``data.case`` and, after a run, ``dump.case`` and ``log.case``.
    dt_s : float
        Time step [s] (the engine's).
    start_step : int
        Engine step at export (LAMMPS continues the step count).
    sample_steps : int
        Steps between snapshots of the discharge.
    n_samples : int
        Snapshots after the first (taken at the start of the discharge).
    total_mass_kg : float
        Mass of the exported particles [kg].
    notes : tuple of str
        Differences from the engine's law or geometry for this case.
    provenance : dict
    n_mobile_types : int or None
        Atom types ``1..n_mobile_types`` are mobile, higher ones fixed (rough-wall particles);
        None: all mobile.
    z_period_m : float or None
        Period of a periodic vertical axis [m] (refill at the top), None if bounded.
    """

    directory: Path
    dt_s: float
    start_step: int
    sample_steps: int
    n_samples: int
    total_mass_kg: float
    notes: tuple[str, ...]
    provenance: dict = field(repr=False)
    n_mobile_types: int | None = None
    z_period_m: float | None = None

    @property
    def input_path(self) -> Path:
        """The LAMMPS input deck."""
        return self.directory / INPUT_NAME

    @property
    def dump_path(self) -> Path:
        """The snapshot file a run writes."""
        return self.directory / DUMP_NAME


def export_simulation(
    sim: dc.Simulation,
    directory,
    *,
    n_samples: int,
    sample_steps: int,
    settle: SettleProtocol | None = None,
    gate_index: int | None = None,
    max_types: int = 8,
) -> LammpsDeck:
    """Write ``sim`` as a LAMMPS deck: optional settling, then ``n_samples * sample_steps``
    steps with a snapshot at the start and after every ``sample_steps``.

    Parameters
    ----------
    sim : dem_core.Simulation
        The system in its current state (positions, velocities, walls and their windows, laws,
        gravity, removal box, periodic axes, viscous damping, time step, skin).
    directory : str or os.PathLike
        Output folder (created; ``in.case`` and ``data.case`` are overwritten).
    n_samples, sample_steps : int
        Snapshots and steps between them (both >= 1).
    settle : rom.engines.settle.SettleProtocol, optional
        Settle first (:func:`settle_lines`, the protocol :func:`rom.engines.settle.settle` runs
        in dem_core) and then open the gate; the windows of the other walls must then be
        permanent.
    gate_index : int, optional
        Wall index of the gate that opens after settling (needed with ``settle``).
    max_types : int
        Most atom types (distinct radii) before radii are binned.

    Raises
    ------
    LammpsError
        For a wall LAMMPS cannot represent, an external force, or bad sampling arguments.
    """
    if n_samples < 1 or sample_steps < 1:
        raise LammpsError(
            f"n_samples and sample_steps must be >= 1, got {n_samples}, {sample_steps}"
        )
    if np.any(sim.array("fext") != 0.0):
        raise LammpsError("per-particle external forces (gas drag) are not exported to LAMMPS")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    state = sim.array("alive")
    alive = state != REMOVED
    fixed = state[alive] == FIXED
    x, v, w = sim.array("x")[alive], sim.array("v")[alive], sim.array("w")[alive]
    r, m = sim.array("radius")[alive], sim.array("mass")[alive]
    inertia = sim.array("inertia")[alive]
    if not np.any(~fixed):
        raise LammpsError("the simulation has no mobile particles left")
    types = _atom_types(r, m, inertia, fixed, max_types)
    notes = _notes(sim, types)
    dt, step0 = sim.dt, sim.step
    t0 = sim.time_s
    kinds, wf, wlaw = sim.array("wall_kind"), sim.array("wall_f"), sim.array("wall_law")
    on, off = sim.array("wall_on"), sim.array("wall_off")
    total = n_samples * sample_steps
    if settle is not None:
        g = gate_index
        if g is None or not 0 <= g < len(kinds):
            raise LammpsError(f"gate_index {g} is not a wall index (0..{len(kinds) - 1})")
        others = [k for k in range(len(kinds)) if k != g]
        if any(on[k] > t0 or math.isfinite(off[k]) for k in others):
            raise LammpsError("with settle, only the gate may have a time window")
    # A wall with a time window stays defined and its region is moved WALL_AWAY_M away while it
    # is absent: the engine applies a wall in the forces of step n iff on <= n dt < off, and a
    # moved region does that step for step, where deleting a fix would need a LAMMPS setup that
    # recomputes all forces from full-step velocities (the engine never does).
    lines = _deck_header(sim, types, x, r, kinds, wf)
    lines.append("# ---- walls (a windowed wall's region is moved away while it is absent)")
    last = step0 + total
    for k in range(len(kinds)):
        rid = f"w{k}"
        reg = wall_region(rid, int(kinds[k]), wf[k], f"wall {k}")
        if settle is not None and k == gate_index:
            lines += [
                "variable kopen equal 1e18",
                f'variable d{rid} equal "{WALL_AWAY_M!r}*(step>=v_kopen)"',
            ]
            reg += f" move NULL NULL v_d{rid}"
        else:
            n_on = _first_step(on[k], dt) if on[k] > -math.inf else -math.inf
            n_off = _first_step(off[k], dt) if math.isfinite(off[k]) else math.inf
            if n_off <= max(n_on, step0 + 1) or n_on > last:
                continue  # absent during the whole run
            away = [f"(step<{n_on})"] if n_on > step0 + 1 else []
            away += [f"(step>={n_off})"] if n_off <= last else []
            if away:
                lines.append(f'variable d{rid} equal "{WALL_AWAY_M!r}*({"||".join(away)})"')
                reg += f" move NULL NULL v_d{rid}"
        lines.append(reg)
        for t in range(types.n_mobile):  # fixed particles have no wall contacts
            mi, ri, ii = types.mass[t], types.radius[t], types.inertia[t]
            law = _law_args(wlaw[k], mi, ri, ii + mi * ri * ri)
            lines.append(f"fix {rid}t{t + 1} t{t + 1} wall/gran/region granular {law} region {rid}")
    lines += [
        "compute ke all ke",
        "compute ker all erotate/sphere",
        "variable kepp equal (c_ke+c_ker)/count(mobile)",
        "thermo_style custom step time atoms c_ke c_ker cpu",
        "thermo_modify lost ignore norm no flush yes",
        f"thermo {max(1, sample_steps)}",
    ]
    if settle is not None:
        lines += settle_lines(settle)
    dump = (
        f"write_dump all custom {DUMP_NAME} {' '.join(DUMP_FIELDS)} "
        "modify sort id append yes format float %.12g"
    )
    lines += ["# ---- discharge: a snapshot at the start and every sample", dump]
    # "pre no": no setup between runs, so the next step kicks with the last step's forces (a
    # setup would recompute them from full-step velocities)
    for k in range(1, n_samples + 1):
        pre = "yes" if k == 1 and settle is None else "no"
        lines += [
            f"run {sample_steps} pre {pre} post no",
            dump,
            f'print "SAMPLE {k} of {n_samples}"',
        ]
    lines.append('print "DONE"')
    header = [
        "# dem_core case exported by rom.engines.lammps; SI units",
        f"# run: lmp -in {INPUT_NAME}   or on a cluster: mpirun -np <N> lmp -in {INPUT_NAME}",
        f"# exported {_dt.datetime.now(_dt.UTC).isoformat(timespec='seconds')}, "
        f"{len(r)} particles, dt {dt!r} s, engine step {step0}",
    ] + [f"# note: {n}" for n in notes]
    (directory / INPUT_NAME).write_text("\n".join(header + lines) + "\n")
    _write_data(directory / DATA_NAME, sim, types, x, v, w, r, m)
    zper = float(sim.array("pbox")[0, 2]) if sim.array("pbox")[0, 2] > 0.0 else None
    for stale in (DUMP_NAME, LOG_NAME):
        (directory / stale).unlink(missing_ok=True)
    prov = provenance(
        backend="lammps",
        n_particles=int(len(r)),
        dt_s=dt,
        skin_m=sim.skin,
        start_step=step0,
        n_samples=n_samples,
        sample_steps=sample_steps,
        settle=None if settle is None else _settle_record(settle, gate_index),
        atom_types=int(len(types.mass)),
        exact_types=types.exact,
        notes=list(notes),
        n_fixed=int(fixed.sum()),
    )
    return LammpsDeck(
        directory,
        dt,
        step0,
        sample_steps,
        n_samples,
        float(m[~fixed].sum()),
        notes,
        prov,
        types.n_mobile,
        zper,
    )


def _first_step(t_s: float, dt: float) -> int:
    """The first step number n with ``n * dt >= t_s`` in floating point (as the engine tests)."""
    if t_s == -math.inf:
        return -(2**62)
    n = math.ceil(t_s / dt)
    while (n - 1) * dt >= t_s:
        n -= 1
    while n * dt < t_s:
        n += 1
    return n


def _notes(sim: dc.Simulation, types: _Types) -> tuple[str, ...]:
    laws = [sim.array("pp_law")] + list(sim.array("wall_law"))
    out = [
        "tangential history rotated then incremented (engine: incremented then projected)",
        "pair friction torque lever r - delta/2 (LAMMPS granular; engine and walls: r)",
    ]
    if any(law[MUR] > 0.0 and law[5] == 0.0 for law in laws):
        out.append(
            "rolling: engine model 'constant' (directional torque) exported as LAMMPS 'rolling "
            "sds' with the engine's EPSD stiffness and dashpot (same limiting torque)"
        )
    if any(law[CLIP] != 0.0 for law in laws):
        out.append(
            "normal force clipped at zero: LAMMPS 'limit_damping' with the engine's damping; "
            "the engine also weights the dashpot of a contact's first step by the part of the "
            "step in contact, LAMMPS does not"
        )
    if not types.exact:
        out.append(
            f"{len(types.mass)} radius bins: k_n per bin pair from the bins' mean masses "
            "(engine: per particle pair)"
        )
    if sim.damp_rate > 0.0 and not types.exact:
        out.append("viscous damping per bin from the bins' mean mass and inertia")
    return tuple(out)


def _box(sim: dc.Simulation, x, r, fixed, kinds, wf) -> tuple[np.ndarray, np.ndarray]:
    """LAMMPS box: the removal box, cut to the particles and finite walls plus a margin."""
    pts = [x - r[:, None], x + r[:, None]]
    for k in range(len(kinds)):
        e = _wall_extent(int(kinds[k]), wf[k])
        if e is not None:
            pts.append(e)
    allp = np.vstack(pts)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    pad = np.maximum(20.0 * 2.0 * r.max(), 0.25 * (hi - lo))
    blo = np.maximum(lo - pad, sim.array("box_lo"))
    bhi = np.minimum(hi + pad, sim.array("box_hi"))
    if np.any(fixed):  # fixed particles are never removed: the box holds them
        blo = np.minimum(blo, (x[fixed] - r[fixed, None]).min(axis=0))
        bhi = np.maximum(bhi, (x[fixed] + r[fixed, None]).max(axis=0))
    pbox = sim.array("pbox")
    for a in range(3):
        if pbox[0, a] > 0.0:
            blo[a], bhi[a] = pbox[1, a], pbox[1, a] + pbox[0, a]
    return blo, bhi


def _deck_header(sim, types: _Types, x, r, kinds, wf) -> list[str]:
    pbox = sim.array("pbox")
    bounds = " ".join("p" if pbox[0, a] > 0.0 else "f" for a in range(3))
    pp = sim.array("pp_law")
    g = sim.array("gravity")
    gmag = float(np.linalg.norm(g))
    lines = [
        "units si",
        "atom_style sphere",
        f"boundary {bounds}",
        "newton off",
        "comm_modify vel yes",
        f"read_data {DATA_NAME}",
    ]
    if sim.step > 0:
        lines.append(f"reset_timestep {sim.step}")
    lines.append("pair_style granular")
    nt = len(types.mass)
    for i in range(nt):
        for j in range(i, nt):
            # a fixed particle has infinite mass: the pair's m* is the other's mass (LAMMPS
            # does the same for the damping of atoms in a 'fix freeze' group)
            fi, fj = types.fixed(i), types.fixed(j)
            mi, mj = types.mass[i], types.mass[j]
            ri, rj = types.radius[i], types.radius[j]
            ii, ij = types.inertia[i] + mi * ri * ri, types.inertia[j] + mj * rj * rj
            m_eff = mj if fi else mi if fj else mi * mj / (mi + mj)
            i_r = ij if fi else ii if fj else 1.0 / (1.0 / ii + 1.0 / ij)
            law = _law_args(pp, m_eff, ri * rj / (ri + rj), i_r)
            lines.append(f"pair_coeff {i + 1} {j + 1} {law}")
    lines += [
        f"neighbor {_num(sim.skin)} bin",
        "neigh_modify delay 0 every 1 check yes",
        f"timestep {_num(sim.dt)}",
        "fix integ all nve/sphere",
    ]
    if gmag > 0.0:
        gv = " ".join(_num(c / gmag) for c in g)
        lines.append(f"fix grav all gravity {_num(gmag)} vector {gv}")
    for t in range(nt):
        lines.append(f"group t{t + 1} type {t + 1}")
    lines.append(f"group mobile type 1:{types.n_mobile}")
    if nt > types.n_mobile:
        # rough-wall particles: never moved, no contacts among themselves
        lines += [
            f"group fixed type {types.n_mobile + 1}:{nt}",
            "neigh_modify exclude group fixed fixed",
            "fix freeze fixed freeze",
        ]
    if sim.damp_rate > 0.0:
        # engine: F -= (m / tau) v, T -= (I / tau) w per particle; LAMMPS: one gamma, scaled by type
        gam = [types.mass[t] * sim.damp_rate for t in range(nt)]
        gamr = [types.inertia[t] * sim.damp_rate for t in range(nt)]
        sc = " ".join(f"scale {t + 1} {_num(gam[t] / gam[0])}" for t in range(types.n_mobile))
        lines.append(f"fix dampv mobile viscous {_num(gam[0])} {sc}")
        for t in range(types.n_mobile):
            lines.append(f"fix dampr{t + 1} t{t + 1} viscous/sphere {_num(gamr[t])}")
    return lines


def settle_lines(s: SettleProtocol) -> list[str]:
    """The LAMMPS commands of a settle protocol (:func:`rom.engines.settle.settle` in dem_core):
    the collapse run, then at most ``s.max_checks`` runs of ``s.check_steps`` until the kinetic
    energy per mobile particle ``kepp`` is below the limit; the gate opens on the next step."""
    return [
        "# ---- settle with the gate closed (engine: run_until_settled)",
        f"run {s.collapse_steps} post no",
        f"variable kcheck loop {s.max_checks}",
        "label settle_loop",
        f"run {s.check_steps} pre no post no",
        f'if "${{kepp}} < {s.kinetic_energy_per_particle_J!r}" then "jump SELF settled"',
        "next kcheck",
        "jump SELF settle_loop",
        "label settled",
        'print "OPEN step=$(step) time=$(time:%.10g) kepp=$(v_kepp:%.10g)"',
        "variable kopen equal $(step+1)",  # the gate leaves the forces of the next step on
    ]


def _settle_record(s: SettleProtocol, gate_index: int | None) -> dict:
    """The settle protocol as the deck's provenance records it."""
    return {
        "gate_index": gate_index,
        "kinetic_energy_per_particle_J": s.kinetic_energy_per_particle_J,
        "collapse_steps": s.collapse_steps,
        "check_steps": s.check_steps,
        "max_checks": s.max_checks,
    }


def _write_data(path: Path, sim, types: _Types, x, v, w, r, m) -> None:
    fixed = types.index > types.n_mobile
    blo, bhi = _box(sim, x, r, fixed, sim.array("wall_kind"), sim.array("wall_f"))
    vol = 4.0 / 3.0 * math.pi * r**3
    rho = m / vol
    ids = np.arange(1, len(r) + 1)
    with open(path, "w") as f:
        f.write("dem_core particles (rom.engines.lammps)\n\n")
        f.write(f"{len(r)} atoms\n{len(types.mass)} atom types\n\n")
        for a in range(3):
            f.write(f"{_num(blo[a])} {_num(bhi[a])} {_AXES[a]}lo {_AXES[a]}hi\n")
        f.write("\nAtoms # sphere\n\n")
        cols = np.column_stack([ids, types.index, 2.0 * r, rho, x, np.zeros((len(r), 3))])
        np.savetxt(f, cols, fmt=["%d", "%d"] + ["%.17g"] * 5 + ["%d"] * 3)
        f.write("\nVelocities\n\n")
        np.savetxt(f, np.column_stack([ids, v, w]), fmt=["%d"] + ["%.17g"] * 6)


# ---- the same system with other laws --------------------------------------------------------
def with_rolling_model(sim: dc.Simulation, model: str) -> dc.Simulation:
    """:func:`with_contact_laws` setting every law's rolling model to ``model`` (``"constant"``
    or ``"epsd"``): to run dem_core with exactly the law that LAMMPS gets (``"epsd"``)."""
    if model not in ("constant", "epsd"):
        raise LammpsError(f"rolling model must be 'constant' or 'epsd', got {model!r}")
    return with_contact_laws(sim, lambda law: replace(law, rolling_model=model))


def with_contact_laws(
    sim: dc.Simulation, change: Callable[[dc.ContactParameters], dc.ContactParameters]
) -> dc.Simulation:
    """A fresh copy of ``sim`` (live particles in their current state, walls with their windows,
    gravity, boxes, periodic axes, damping, time step, skin) whose particle-particle law and
    every wall's law are ``change(law)``. Contact histories start at zero; the step count too."""
    walls = [
        replace(wl, contact=change(_law_from_array(sim.array("wall_law")[k])))
        for k, wl in enumerate(walls_from_simulation(sim))
    ]
    pp = change(_law_from_array(sim.array("pp_law")))
    state = sim.array("alive")
    alive = state != REMOVED
    r = sim.array("radius")[alive]
    rho = float(np.mean(sim.array("mass")[alive] / (4.0 / 3.0 * math.pi * r**3)))
    pbox = sim.array("pbox")
    periodic = [(pbox[1, a], pbox[1, a] + pbox[0, a]) if pbox[0, a] > 0 else None for a in range(3)]
    lo, hi = np.array(sim.array("box_lo")), np.array(sim.array("box_hi"))
    for a in range(3):
        if pbox[0, a] > 0:
            lo[a], hi[a] = -np.inf, np.inf
    new = dc.Simulation(
        radius_m=r,
        density_kg_m3=rho,
        positions_m=sim.array("x")[alive],
        velocities_m_s=sim.array("v")[alive],
        angular_velocities_rad_s=sim.array("w")[alive],
        contact_pp=pp,
        contact_pw=walls[0].contact if walls else pp,
        walls=walls,
        gravity_m_s2=tuple(sim.array("gravity")),
        numerics=dc.Numerics(
            time_step_s=sim.dt,
            skin_fraction=sim.skin / (2.0 * float(r.max())),
            steps_per_collision=dc.MIN_STEPS_PER_COLLISION,
            threads=sim.threads,
        ),
        removal_box_m=(tuple(lo), tuple(hi)),
        periodic_m=periodic,
        viscous_damping_time_s=None if sim.damp_rate == 0.0 else 1.0 / sim.damp_rate,
        fixed=(state[alive] == FIXED) if np.any(state == FIXED) else None,
    )
    return new


def _law_from_array(law: np.ndarray) -> dc.ContactParameters:
    """Invert :meth:`dem_core.ContactParameters.as_array`."""
    kn, e = float(law[KN]), float(law[RESTITUTION])
    t_c = math.sqrt((math.pi**2 + math.log(e) ** 2) / kn)
    return dc.ContactParameters(
        friction=float(law[MU]),
        collision_time_s=t_c,
        restitution=e,
        clip_normal_force=bool(law[CLIP]),
        stiffness_ratio=float(law[KAPPA]),
        rolling_friction=float(law[MUR]),
        rolling_model="epsd" if law[5] == 1.0 else "constant",
        rolling_damping_ratio=float(law[ETA_R]),
    )
