"""A DEM simulation: the state arrays of one system and the calls that advance it.

A :class:`Simulation` owns the particle arrays, the neighbour list with its tangential histories,
the per-particle wall histories and the packed wall table; :meth:`Simulation.run` hands them to
the jitted time loop in ``dem_core._kernels.step``. The time step is derived from the contact
laws (:func:`dem_core.params.time_step`); the user never types one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np

from ._kernels import diagnostics as k_diag
from ._kernels import neighbors as k_nbr
from ._kernels import step as k_step
from ._kernels.contact import GN, KN, LAW_SIZE, MU, MUR, RESTITUTION
from ._kernels.neighbors import FIXED, MOBILE, REMOVED
from .openmp import set_default_wait_policy
from .params import ContactParameters, Numerics, law_row_for_step, time_step
from .walls import wall_table

# arrays that make up the dynamic state (saved by checkpoints, restored bitwise)
_STATE = tuple(
    """x v w force torque radius mass inv_mass inertia inv_inertia alive xref row nbr hist wmask
    whist wall_kind wall_f wall_law wall_on wall_off wall_active pp_law gravity box_lo box_hi
    counters pbox fext pending ids""".split()
)
_SCALARS = ("dt", "skin", "damp_rate", "density", "threads", "sort_every")
# per-particle arrays, permuted together when the particles are reordered for locality;
# ``ids[k]`` is the user's index of the particle in slot ``k``
_PER_PARTICLE = tuple(
    """x v w force torque radius mass inv_mass inertia inv_inertia alive xref wmask whist fext
    pending ids""".split()
)


#: Magnitude of the default gravity, along -z [m/s^2].
DEFAULT_GRAVITY_M_S2 = 9.81


@dataclass(frozen=True)
class ContactCount:
    """Contacts in the current state: touching pairs and particle-wall contacts."""

    pairs: int
    walls: int
    n_alive: int

    @property
    def pair_contacts_per_particle(self) -> float:
        """2 pairs / N [-] (the coordination number Z_pp)."""
        return 2.0 * self.pairs / max(self.n_alive, 1)

    @property
    def wall_contacts_per_particle(self) -> float:
        """Wall contacts / N [-]."""
        return self.walls / max(self.n_alive, 1)


class Simulation:
    """Soft-sphere DEM of one system.

    Parameters
    ----------
    radius_m : array_like, shape (N,)
        Particle radii [m] (monodisperse or drawn from a size distribution).
    density_kg_m3 : float
        Particle (solid) density [kg/m^3]; masses ``4/3 pi rho r^3``, moments of inertia
        ``0.4 m r^2`` (solid spheres).
    positions_m : array_like, shape (N, 3)
        Initial centres [m].
    contact_pp, contact_pw : ContactParameters
        Particle-particle law and the default particle-wall law.
    walls : sequence of walls
        From :mod:`dem_core.walls`.
    velocities_m_s, angular_velocities_rad_s : array_like, shape (N, 3), optional
        Initial velocities [m/s] and angular velocities [rad/s]; zero by default.
    gravity_m_s2 : tuple of float
        Gravitational acceleration [m/s^2].
    numerics : Numerics
        Steps per collision, skin, threads.
    removal_box_m : tuple of two 3-tuples, optional
        ``(lo, hi)`` [m]: particles leaving the box are removed at the next list rebuild.
    viscous_damping_time_s : float, optional
        Global viscous damping ``F -= (m / tau) v``, ``T -= (I / tau) w`` (settling only).
    periodic_m : sequence of three (lo, hi) pairs or None, optional
        Periodic boundaries: ``periodic_m[a] = (lo, hi)`` makes axis ``a`` periodic with period
        ``hi - lo`` [m] (at least 3 list cutoffs); None for a bounded axis. Walls are not
        repeated across a periodic boundary.
    fixed : array_like of bool, shape (N,), optional
        Fixed particles (rough walls, e.g. from :func:`dem_core.insertion.rough_wall_particles`):
        immobile with infinite mass, never removed, in contact with mobile particles only
        (particle-particle law ``contact_pp``), not with walls or each other; their velocities
        must be zero. ``array("alive")`` holds 2 for them (1 mobile, 0 removed); observables,
        :attr:`n_particles` and the energies count mobile particles only; ``array("force")``
        of a fixed particle is the contact force on it at the end of the last run [N].
    pending : array_like of bool, shape (N,), optional
        Particles held back for later insertion (:meth:`insert`, e.g. by
        :class:`dem_core.insertion.Pouring`): out of the simulation until inserted, their
        positions meanwhile ignored; not counted as removed or discharged.
    """

    def __init__(
        self,
        *,
        radius_m,
        density_kg_m3: float,
        positions_m,
        contact_pp: ContactParameters,
        contact_pw: ContactParameters,
        walls: Sequence = (),
        velocities_m_s=None,
        angular_velocities_rad_s=None,
        gravity_m_s2: tuple[float, float, float] = (0.0, 0.0, -DEFAULT_GRAVITY_M_S2),
        numerics: Numerics | None = None,
        removal_box_m=None,
        viscous_damping_time_s: float | None = None,
        periodic_m=None,
        fixed=None,
        pending=None,
    ) -> None:
        numerics = numerics or Numerics()
        walls = list(walls)
        radius = np.array(radius_m, dtype=float).ravel()  # a copy: the state is permuted in place
        n = radius.size
        x = np.array(positions_m, dtype=float).reshape(n, 3)
        laws = [contact_pp, contact_pw] + [wl.contact for wl in walls if wl.contact is not None]
        s: dict[str, np.ndarray] = {}
        s["x"] = x
        s["v"] = _vec_or_zero(velocities_m_s, n)
        s["w"] = _vec_or_zero(angular_velocities_rad_s, n)
        s["radius"] = radius
        s["mass"] = density_kg_m3 * (4.0 / 3.0) * math.pi * radius**3
        s["inv_mass"] = 1.0 / s["mass"]
        s["inertia"] = 0.4 * s["mass"] * radius**2
        s["inv_inertia"] = 1.0 / s["inertia"]
        s["force"] = np.zeros((n, 3))
        s["fext"] = np.zeros((n, 3))
        s["torque"] = np.zeros((n, 3))
        s["alive"] = np.full(n, MOBILE, dtype=np.uint8)
        if fixed is not None:
            fx = np.asarray(fixed)
            if fx.shape != (n,) or fx.dtype.kind not in "bui":
                raise ValueError(f"fixed must be a boolean mask of shape ({n},), got {fx.shape}")
            fx = fx.astype(bool)
            if np.any(s["v"][fx]) or np.any(s["w"][fx]):
                raise ValueError("fixed particles must have zero (angular) velocities")
            s["alive"][fx] = FIXED
            s["inv_mass"][fx] = 0.0  # infinite mass: never accelerated
            s["inv_inertia"][fx] = 0.0
        s["pending"] = np.zeros(n, dtype=np.uint8)
        if pending is not None:
            pm = np.asarray(pending)
            if pm.shape != (n,) or pm.dtype.kind not in "bui":
                raise ValueError(f"pending must be a boolean mask of shape ({n},), got {pm.shape}")
            pm = pm.astype(bool)
            if np.any(pm & (s["alive"] == FIXED)):
                raise ValueError("a particle cannot be both fixed and pending")
            s["alive"][pm] = REMOVED
            s["pending"][pm] = 1
            s["v"][pm] = 0.0
            s["w"][pm] = 0.0
        s["xref"] = x.copy()
        table = wall_table(walls, contact_pw)
        s["wall_kind"], s["wall_f"], s["wall_law"] = table.kind, table.floats, table.law
        s["wall_on"], s["wall_off"] = table.on, table.off
        s["wall_active"] = ((table.on <= 0.0) & (0.0 < table.off)).astype(np.uint8)
        # EPSD rolling keeps a rolling-torque history next to the tangential one
        hw = 6 if any(law.rolling_model == "epsd" for law in laws) else 3
        s["whist"] = np.zeros((n, len(walls), hw))
        s["pp_law"] = contact_pp.as_array()
        s["gravity"] = np.asarray(gravity_m_s2, dtype=float).reshape(3)
        lo, hi = removal_box_m if removal_box_m is not None else ((-np.inf,) * 3, (np.inf,) * 3)
        s["box_lo"] = np.asarray(lo, dtype=float).reshape(3)
        s["box_hi"] = np.asarray(hi, dtype=float).reshape(3)
        s["counters"] = np.zeros(3, dtype=np.int64)
        s["pbox"] = np.zeros((2, 3))
        self.skin = numerics.skin_fraction * 2.0 * float(radius.max())
        for a, span in enumerate(periodic_m or (None, None, None)):
            if span is None:
                continue
            lo_a, hi_a = float(span[0]), float(span[1])
            cutoff = 2.0 * float(radius.max()) + self.skin
            if hi_a - lo_a < 3.0 * cutoff:
                raise ValueError(
                    f"periodic axis {a}: period {hi_a - lo_a:g} m is shorter than 3 list "
                    f"cutoffs ({3.0 * cutoff:g} m)"
                )
            s["pbox"][0, a] = hi_a - lo_a
            s["pbox"][1, a] = lo_a
            s["box_lo"][a], s["box_hi"][a] = -np.inf, np.inf
        s["row"] = np.zeros(n + 1, dtype=np.int64)
        s["nbr"] = np.zeros(0, dtype=np.int32)
        s["hist"] = np.zeros((0, hw))
        s["wmask"] = np.zeros(n, dtype=np.int64)
        s["ids"] = np.arange(n, dtype=np.int64)
        self._s = s
        self._slot: np.ndarray | None = None  # user index -> slot; None while in user order
        self.sort_every = int(numerics.sort_every_steps)
        self.dt = time_step(laws, numerics)
        # clipped laws: damping solved for this step (the integrated rebound is then e)
        s["pp_law"] = law_row_for_step(s["pp_law"], self.dt)
        for k in range(s["wall_law"].shape[0]):
            s["wall_law"][k] = law_row_for_step(s["wall_law"][k], self.dt)
        self.damp_rate = 0.0
        self.density = float(density_kg_m3)
        self.threads = int(numerics.threads)
        self.set_viscous_damping(viscous_damping_time_s)
        self._alloc_buffers()
        # first list and set-up forces (LAMMPS "setup": no history update)
        self._rebuild()
        self._setup_forces()

    # ---- internal -------------------------------------------------------------------------
    def _alloc_buffers(self) -> None:
        n = self._s["x"].shape[0]
        self._buf = k_step.chunk_buffer(self.threads, n)

    def _rebuild(self) -> None:
        s = self._s
        s["row"], s["nbr"], s["hist"], s["wmask"], removed = k_step.rebuild_serial(
            s["x"],
            s["v"],
            s["w"],
            s["force"],
            s["torque"],
            s["radius"],
            s["alive"],
            s["xref"],
            self.skin,
            s["row"],
            s["nbr"],
            s["hist"],
            s["whist"],
            s["wall_kind"],
            s["wall_f"],
            s["box_lo"],
            s["box_hi"],
            s["pbox"],
            1,
        )
        s["counters"][2] += removed

    def _setup_forces(self) -> None:
        s = self._s
        k_step.setup_forces(
            self.dt,
            s["x"],
            s["v"],
            s["w"],
            s["force"],
            s["torque"],
            s["radius"],
            s["mass"],
            s["inv_mass"],
            s["inertia"],
            s["inv_inertia"],
            s["alive"],
            s["xref"],
            s["row"],
            s["nbr"],
            s["hist"],
            s["wmask"],
            s["whist"],
            s["wall_kind"],
            s["wall_f"],
            s["wall_law"],
            s["wall_active"],
            s["pp_law"],
            s["pbox"],
            s["gravity"],
            s["fext"],
            self.damp_rate,
            self._buf,
        )

    # ---- public ---------------------------------------------------------------------------
    @property
    def n_particles(self) -> int:
        """Mobile particles still in the simulation (fixed ones not counted)."""
        return int(np.count_nonzero(self._s["alive"] == MOBILE))

    @property
    def n_fixed(self) -> int:
        """Fixed (rough-wall) particles."""
        return int(np.count_nonzero(self._s["alive"] == FIXED))

    def mobile_mask(self) -> np.ndarray:
        """Boolean mask, shape (N,), of the mobile particles still in the simulation."""
        return self.array("alive") == MOBILE

    def fixed_mask(self) -> np.ndarray:
        """Boolean mask, shape (N,), of the fixed (rough-wall) particles."""
        return self.array("alive") == FIXED

    @property
    def step(self) -> int:
        """Steps done since the start."""
        return int(self._s["counters"][0])

    @property
    def time_s(self) -> float:
        """Simulated time [s] (``step * dt``)."""
        return self.step * self.dt

    @property
    def n_rebuilds(self) -> int:
        """Neighbour-list rebuilds during :meth:`run` calls."""
        return int(self._s["counters"][1])

    @property
    def n_removed(self) -> int:
        """Particles removed for leaving the removal box."""
        return int(self._s["counters"][2])

    def array(self, name: str) -> np.ndarray:
        """A state array (``x``, ``v``, ``w``, ``alive``, ``radius``, ...), read-only.

        Per-particle arrays are in the user's particle numbering (the order given at
        construction), whatever the internal order after reordering for locality: a view
        while the two agree, a copy otherwise, so do not keep it across :meth:`run`. The pair
        arrays (``row``, ``nbr``, ``hist``) are internal (slot numbering).
        """
        a = self._s[name]
        if self._slot is not None and name in _PER_PARTICLE:
            a = a[self._slot]
        else:
            a = a.view()
        a.flags.writeable = False
        return a

    def _slots(self, user_indices: np.ndarray) -> np.ndarray:
        """Internal slots of the given user particle indices."""
        return user_indices if self._slot is None else self._slot[user_indices]

    def _reorder(self) -> None:
        """Sort the particles by list cell along a Morton (Z-order) curve for memory locality:
        the cells around any cell are mostly in a short stretch of memory, at any bed size.

        Positions are not changed, so the list stays valid: it is only renumbered
        (:func:`~dem_core._kernels.neighbors.permute_pairs`). Removed and pending particles go
        to the end. Deterministic (stable sort of the current state).
        """
        s = self._s
        live = s["alive"] != REMOVED
        if not np.any(live):
            return
        cut = 2.0 * float(s["radius"][live].max()) + self.skin
        x = s["x"]
        lo = x[live].min(axis=0)
        cell = np.floor((x - lo) / cut)
        cell[~live] = 0.0
        key = _morton_key(cell.astype(np.uint64))
        key[~live] = np.iinfo(np.uint64).max
        perm = np.argsort(key, kind="stable")  # new slot k holds old slot perm[k]
        if np.array_equal(perm, np.arange(perm.size)):
            return
        inv = np.empty_like(perm)
        inv[perm] = np.arange(perm.size)
        s["row"], s["nbr"], s["hist"] = k_nbr.permute_pairs(s["row"], s["nbr"], s["hist"], inv)
        for name in _PER_PARTICLE:
            s[name][...] = s[name][perm]
        self._set_slots()

    def _set_slots(self) -> None:
        ids = self._s["ids"]
        if np.array_equal(ids, np.arange(ids.size)):
            self._slot = None
        else:
            self._slot = np.empty_like(ids)
            self._slot[ids] = np.arange(ids.size)

    def pending_indices(self) -> np.ndarray:
        """Indices of the particles still waiting for insertion, in increasing order."""
        return np.sort(self._s["ids"][np.flatnonzero(self._s["pending"])])

    def insert(self, indices, positions_m, velocities_m_s=None) -> None:
        """Bring pending particles into the simulation at the given centres [m], shape (k, 3),
        with velocities [m/s] (zero by default) and no rotation.

        The caller keeps them clear of other particles and walls (an overlap would launch
        them). The neighbour list is rebuilt. Raises ValueError for a particle that is not
        pending, a repeated index or a wrong shape.
        """
        s = self._s
        idx = np.asarray(indices, dtype=np.int64).ravel()
        if idx.size == 0:
            return
        if np.unique(idx).size != idx.size:
            raise ValueError("insert: repeated particle indices")
        if np.any(idx < 0) or np.any(idx >= s["x"].shape[0]):
            raise ValueError("insert: only pending particles can be inserted")
        idx = self._slots(idx)
        if not np.all(s["pending"][idx]):
            raise ValueError("insert: only pending particles can be inserted")
        x = np.asarray(positions_m, dtype=float)
        v = np.zeros_like(x) if velocities_m_s is None else np.asarray(velocities_m_s, float)
        if x.shape != (idx.size, 3) or v.shape != x.shape:
            raise ValueError(f"insert: positions and velocities need shape ({idx.size}, 3)")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(v))):
            raise ValueError("insert: non-finite position or velocity")
        s["x"][idx] = x
        s["xref"][idx] = x
        s["v"][idx] = v
        s["w"][idx] = 0.0
        s["whist"][idx] = 0.0
        s["pending"][idx] = 0
        s["alive"][idx] = MOBILE
        self._rebuild()
        self._setup_forces()

    def set_friction_scale(self, factor: float) -> None:
        """Scale the sliding and rolling friction of every law by ``factor`` (>= 0) against the
        laws the simulation was built with (1 restores them); a packing protocol's lever.

        Stored tangential springs above the new Coulomb cap are brought onto it at the next
        step. A checkpoint keeps the scaled laws.
        """
        if not factor >= 0.0 or not math.isfinite(factor):
            raise ValueError(f"friction scale must be finite and >= 0, got {factor}")
        s = self._s
        if "pp_law_base" not in s:
            s["pp_law_base"] = s["pp_law"].copy()
            s["wall_law_base"] = s["wall_law"].copy()
        for key in ("pp_law", "wall_law"):
            base = s[key + "_base"]
            s[key][..., MU] = factor * base[..., MU]
            s[key][..., MUR] = factor * base[..., MUR]

    def set_viscous_damping(self, time_s: float | None) -> None:
        """Switch global viscous damping on (time constant ``time_s`` [s]) or off (None)."""
        self.damp_rate = 0.0 if time_s is None else 1.0 / float(time_s)

    def set_external_force(self, force_N) -> None:
        """Set a constant external force per particle [N], shape (N, 3) (e.g. gas drag).

        It is added to gravity and the contact forces at every step until set again; removed
        particles ignore theirs. Saved by checkpoints. Raises ValueError for a wrong shape or a
        non-finite value.
        """
        f = np.asarray(force_N, dtype=float)
        n = self._s["x"].shape[0]
        if f.shape != (n, 3):
            raise ValueError(f"external force must have shape ({n}, 3), got {f.shape}")
        if not np.all(np.isfinite(f)):
            raise ValueError("external force contains non-finite values")
        self._s["fext"][...] = f if self._slot is None else f[self._s["ids"]]
        self._setup_forces()  # the stored force enters the next first half kick

    def set_wall_window(self, index: int, active_from_s: float, active_until_s: float) -> None:
        """Change when wall ``index`` is present (e.g. open a slide gate once a bed has settled).

        A wall that switches on or off restarts its contact histories at zero.
        """
        self._s["wall_on"][index] = float(active_from_s)
        self._s["wall_off"][index] = float(active_until_s)

    def run_until_settled(
        self, kinetic_energy_per_particle_J: float, check_every: int, max_steps: int
    ) -> bool:
        """Run until the mean kinetic energy per particle falls below the given value [J].

        Checked every ``check_every`` steps; gives up after ``max_steps``. Returns True if
        settled.
        """
        done = 0
        while done < max_steps:
            self.run(check_every)
            done += check_every
            et, er = self.kinetic_energy()
            if (et + er) / max(self.n_particles, 1) < kinetic_energy_per_particle_J:
                return True
        return False

    def run(self, n_steps: int) -> None:
        """Advance ``n_steps`` time steps."""
        if n_steps <= 0:
            return
        remaining = int(n_steps)
        every = self.sort_every
        while remaining > 0:
            # segments end at multiples of ``sort_every`` steps, so the reordering (and with
            # it the round-off) does not depend on how a run is split into calls
            seg = remaining if every <= 0 else min(remaining, every - self.step % every)
            self._advance(seg)
            remaining -= seg
            if every > 0 and self.step % every == 0:
                self._reorder()

    def _advance(self, n_steps: int) -> None:
        s = self._s
        if self.threads > 1:
            set_default_wait_policy()  # before numba starts its OpenMP layer
            numba.set_num_threads(self.threads)
            driver = k_step.run_parallel
        else:
            driver = k_step.run_serial
        s["row"], s["nbr"], s["hist"], s["wmask"] = driver(
            int(n_steps),
            s["counters"],
            self.dt,
            self.skin,
            s["x"],
            s["v"],
            s["w"],
            s["force"],
            s["torque"],
            s["radius"],
            s["mass"],
            s["inv_mass"],
            s["inertia"],
            s["inv_inertia"],
            s["alive"],
            s["xref"],
            s["row"],
            s["nbr"],
            s["hist"],
            s["wmask"],
            s["whist"],
            s["wall_kind"],
            s["wall_f"],
            s["wall_law"],
            s["wall_on"],
            s["wall_off"],
            s["wall_active"],
            s["pp_law"],
            s["pbox"],
            s["gravity"],
            s["fext"],
            self.damp_rate,
            s["box_lo"],
            s["box_hi"],
            self._buf,
        )

    def contacts(self) -> ContactCount:
        """Touching pairs and wall contacts of the current state."""
        s = self._s
        p, w = k_diag.count_contacts(
            s["x"],
            s["radius"],
            s["alive"],
            s["row"],
            s["nbr"],
            s["wmask"],
            s["wall_kind"],
            s["wall_f"],
            s["wall_active"],
            s["pbox"],
        )
        return ContactCount(int(p), int(w), self.n_particles)

    def kinetic_energy(self) -> tuple[float, float]:
        """Translational and rotational kinetic energy of the live mobile particles [J]."""
        s = self._s
        a = s["alive"] == MOBILE
        et = 0.5 * float(np.sum(s["mass"][a] * np.sum(s["v"][a] ** 2, axis=1)))
        er = 0.5 * float(np.sum(s["inertia"][a] * np.sum(s["w"][a] ** 2, axis=1)))
        return et, er

    def potential_energy(self) -> float:
        """Gravitational potential energy ``-sum m g.x`` of the live mobile particles [J]."""
        s = self._s
        a = s["alive"] == MOBILE
        return -float(np.sum(s["mass"][a] * (s["x"][a] @ s["gravity"])))

    # ---- checkpoint -------------------------------------------------------------------------
    def save(self, path, *, provenance: dict | None = None) -> None:
        """Write the full state (including contact histories and the list) to HDF5.

        A simulation loaded from it continues bitwise identically to one that never stopped
        (serial build; the parallel build's sums depend on the thread count only).
        """
        from .io import save_state

        scalars = {k: getattr(self, k) for k in _SCALARS}
        save_state(path, self._s, scalars, provenance or {})

    @classmethod
    def load(cls, path, *, threads: int | None = None) -> Simulation:
        """Restore a simulation written by :meth:`save`."""
        from .io import load_state

        arrays, scalars = load_state(
            path,
            _STATE,
            _SCALARS,
            optional=("pbox", "fext", "pending", "ids"),
            scalar_defaults={"sort_every": Numerics().sort_every_steps},
        )
        arrays.setdefault("pbox", np.zeros((2, 3)))  # checkpoints from before periodic axes
        arrays.setdefault("fext", np.zeros_like(arrays["x"]))  # ... and before external forces
        arrays.setdefault("pending", np.zeros(arrays["x"].shape[0], dtype=np.uint8))
        arrays.setdefault("ids", np.arange(arrays["x"].shape[0], dtype=np.int64))
        for key in ("pp_law", "wall_law"):
            arrays[key] = _widen_law_rows(arrays[key])  # checkpoints from before clipping
        sim = cls.__new__(cls)
        sim._s = arrays
        for k in _SCALARS:
            setattr(sim, k, scalars[k])
        sim.threads = int(threads if threads is not None else scalars["threads"])
        sim.dt = float(sim.dt)
        sim.skin = float(sim.skin)
        sim.damp_rate = float(sim.damp_rate)
        sim.sort_every = int(sim.sort_every)
        sim._set_slots()
        sim._alloc_buffers()
        return sim


def _widen_law_rows(law: np.ndarray) -> np.ndarray:
    """Law rows of an older checkpoint (7 entries: no clip flag, no restitution) in the current
    layout: unclipped, with the restitution that their stiffness and damping imply."""
    if law.shape[-1] == LAW_SIZE:
        return law
    rows = np.atleast_2d(law)
    out = np.zeros((rows.shape[0], LAW_SIZE))
    out[:, : rows.shape[1]] = rows
    kn, gn = rows[:, KN], rows[:, GN]
    t_c = np.pi / np.sqrt(kn - 0.25 * gn * gn)
    out[:, RESTITUTION] = np.exp(-0.5 * gn * t_c)
    return out.reshape(law.shape[:-1] + (LAW_SIZE,))


def _spread_bits(v: np.ndarray) -> np.ndarray:
    """The low 21 bits of each value, moved to every third bit position (uint64)."""
    v = v & np.uint64(0x1FFFFF)
    for shift, mask in (
        (32, 0x1F00000000FFFF),
        (16, 0x1F0000FF0000FF),
        (8, 0x100F00F00F00F00F),
        (4, 0x10C30C30C30C30C3),
        (2, 0x1249249249249249),
    ):
        v = (v | (v << np.uint64(shift))) & np.uint64(mask)
    return v


def _morton_key(cell: np.ndarray) -> np.ndarray:
    """Morton code of integer cell coordinates, shape (N, 3) uint64 (< 2^21 per axis)."""
    return (
        _spread_bits(cell[:, 0])
        | (_spread_bits(cell[:, 1]) << np.uint64(1))
        | (_spread_bits(cell[:, 2]) << np.uint64(2))
    )


def _vec_or_zero(a, n: int) -> np.ndarray:
    if a is None:
        return np.zeros((n, 3))
    return np.array(a, dtype=float).reshape(n, 3)
