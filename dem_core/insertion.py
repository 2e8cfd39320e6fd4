"""Initial packings: jittered lattices that fill a region without overlaps.

A lattice with spacing a little above the largest diameter, with a random jitter per site and
random velocities, collapses under gravity into a random packing; it is much cheaper than
pouring particles in one by one.
"""

from __future__ import annotations

import numpy as np


def lattice_in_cylinder(
    radius_m: float,
    z_min_m: float,
    z_max_m: float,
    d_max_m: float,
    rng: np.random.Generator,
    *,
    spacing_factor: float = 1.1,
    jitter_fraction: float = 0.02,
    center_xy_m: tuple[float, float] = (0.0, 0.0),
) -> np.ndarray:
    """Jittered simple cubic lattice inside a vertical cylinder.

    Parameters
    ----------
    radius_m : float
        Cylinder (tube) radius [m]; sites keep ``d_max_m`` clear of the wall.
    z_min_m, z_max_m : float
        Height range of the sites' centres [m].
    d_max_m : float
        Largest particle diameter [m].
    rng : numpy.random.Generator
        Source of the jitter.
    spacing_factor : float
        Lattice spacing in units of ``d_max_m`` (> 1 + 2 jitter_fraction: no overlaps).
    jitter_fraction : float
        Jitter amplitude per coordinate in units of ``d_max_m``.
    center_xy_m : tuple of float
        Axis position [m].

    Returns
    -------
    ndarray, shape (n, 3)
        Site centres [m], ordered by height.
    """
    if spacing_factor <= 1.0 + 2.0 * jitter_fraction:
        raise ValueError("spacing_factor must exceed 1 + 2 jitter_fraction (overlaps)")
    a = spacing_factor * d_max_m
    # radial jitter reaches sqrt(2) times the per-coordinate amplitude
    r_in = radius_m - 0.5 * d_max_m - 1.5 * jitter_fraction * d_max_m - 1e-3 * d_max_m
    g = np.arange(-r_in, r_in + 1e-12, a)
    gx, gy = np.meshgrid(g, g, indexing="ij")
    inside = gx**2 + gy**2 <= r_in**2
    xy = np.column_stack([gx[inside], gy[inside]]) + np.asarray(center_xy_m)
    zs = np.arange(z_min_m, z_max_m + 1e-12, a)
    pts = np.column_stack([np.tile(xy, (len(zs), 1)), np.repeat(zs, len(xy))])
    pts += rng.uniform(-jitter_fraction * d_max_m, jitter_fraction * d_max_m, pts.shape)
    return pts


def _hex_grid(len_u: float, len_v: float, spacing: float, shift: np.ndarray) -> np.ndarray:
    """Triangular lattice points (u, v) covering ``[0, len_u] x [0, len_v]``, shifted by
    ``shift`` (2,) modulo the cell; rows along u, ``spacing sqrt(3)/2`` apart."""
    dv = spacing * np.sqrt(3.0) / 2.0
    pts = []
    for k, v in enumerate(np.arange(shift[1] % dv - dv, len_v + dv, dv)):
        u0 = (shift[0] + 0.5 * spacing * (k % 2)) % spacing - spacing
        for u in np.arange(u0, len_u + spacing, spacing):
            pts.append((u, v))
    return np.asarray(pts, dtype=float).reshape(-1, 2)


def rough_wall_particles(
    wall,
    spacing_m: float,
    rng: np.random.Generator,
    *,
    offset_m: float = 0.0,
    side: float = 1.0,
) -> np.ndarray:
    """Centres of fixed particles lining a wall (a rough wall, the PARDEM near-wall remedy).

    The centres lie on a triangular lattice of nearest-neighbour distance ``spacing_m`` on the
    surface, moved ``offset_m`` off it towards ``side``; the lattice's phase is random
    (``rng``). Pass them to :class:`dem_core.Simulation` with ``fixed`` set for them, together
    with radii (a spacing of one diameter gives touching spheres; half of each sphere sticks
    out of the wall with the default ``offset_m = 0``).

    Parameters
    ----------
    wall : ConvexPolygon or RevolvedSegment
        A finite wall (use :func:`dem_core.walls.rectangle` for a finite piece of a plane).
        A revolved segment is lined ring by ring along its meridian.
    spacing_m : float
        Distance between neighbouring centres [m] (> 0).
    rng : numpy.random.Generator
        Source of the lattice phase.
    offset_m : float
        Distance of the centres from the surface [m] (>= 0).
    side : float
        +1 or -1: polygon, along or against its normal (Newell's, counter-clockwise vertices);
        revolved segment, along or against the meridian normal ``(-(rho1 - rho0), s1 - s0)``
        in (axial, radial) coordinates (for a cylinder with ``s1 > s0``: +1 outwards, -1 into
        the tube).

    Returns
    -------
    ndarray, shape (n, 3)
        Centres [m].
    """
    from .walls import ConvexPolygon, RevolvedSegment

    if not spacing_m > 0.0:
        raise ValueError(f"spacing_m must be > 0, got {spacing_m}")
    if not offset_m >= 0.0:
        raise ValueError(f"offset_m must be >= 0, got {offset_m}")
    if side not in (1.0, -1.0):
        raise ValueError(f"side must be +1 or -1, got {side}")
    if isinstance(wall, ConvexPolygon):
        _, row = wall.kernel_row()  # validates planarity and convexity
        nrm = row[0:3]
        p = np.asarray(wall.vertices_m, dtype=float)
        eu = (p[1] - p[0]) / np.linalg.norm(p[1] - p[0])
        ev = np.cross(nrm, eu)
        uv = (p - p[0]) @ np.column_stack([eu, ev])
        lo, hi = uv.min(axis=0), uv.max(axis=0)
        g = _hex_grid(*(hi - lo), spacing_m, rng.uniform(0.0, spacing_m, 2)) + lo
        # inside a counter-clockwise convex polygon: left of every edge
        e = np.roll(uv, -1, axis=0) - uv
        cross = e[None, :, 0] * (g[:, None, 1] - uv[None, :, 1]) - e[None, :, 1] * (
            g[:, None, 0] - uv[None, :, 0]
        )
        g = g[np.all(cross >= 0.0, axis=1)]
        return p[0] + g[:, :1] * eu + g[:, 1:] * ev + side * offset_m * nrm
    if isinstance(wall, RevolvedSegment):
        _, row = wall.kernel_row()
        c0, ax = row[0:3], row[3:6]
        ds, dr = wall.s1_m - wall.s0_m, wall.rho1_m - wall.rho0_m
        length = float(np.hypot(ds, dr))
        if length == 0.0:
            raise ValueError("the revolved segment has zero length")
        n_s, n_r = -dr / length, ds / length  # meridian normal (axial, radial)
        e1 = np.cross(ax, [1.0, 0.0, 0.0] if abs(ax[0]) < 0.9 else [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(ax, e1)
        dl = spacing_m * np.sqrt(3.0) / 2.0
        n_rings = max(int(np.floor(length / dl)) + 1, 1)
        l0 = 0.5 * (length - (n_rings - 1) * dl)
        phase = rng.uniform(0.0, 2.0 * np.pi)
        out = []
        for k in range(n_rings):
            t = (l0 + k * dl) / length
            s = wall.s0_m + t * ds + side * offset_m * n_s
            rho = wall.rho0_m + t * dr + side * offset_m * n_r
            if rho < 0.0:
                continue
            m = max(int(round(2.0 * np.pi * rho / spacing_m)), 1)
            phi = phase + (np.arange(m) + 0.5 * (k % 2)) * (2.0 * np.pi / m)
            ring = c0 + s * ax + rho * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)
            out.append(ring)
        return np.vstack(out) if out else np.zeros((0, 3))
    raise ValueError(
        f"rough walls line ConvexPolygon or RevolvedSegment walls, got {type(wall).__name__} "
        "(use dem_core.walls.rectangle for a finite piece of a plane)"
    )


class Pouring:
    """Pour the pending particles of a simulation into a box-shaped region at a rate.

    The particles keep the radii they were given at construction (sample them from the size
    distribution there, e.g. by number for a PSD given by mass) and are inserted in index
    order. At each insertion event the particles due (``rate * elapsed time`` in all) get
    random centres in the region, ``r`` clear of its faces, that overlap neither a particle in
    the simulation nor one placed before them (``clearance_m`` extra gap); a particle not
    placed in ``max_tries`` draws waits for the next event (:attr:`n_behind` counts them).

    Parameters
    ----------
    sim : Simulation
        With ``pending`` particles.
    lo_m, hi_m : sequence of 3 float
        Insertion region (above the bed, inside the container) [m].
    rate_per_s : float
        Particles per second (> 0); for a mass rate divide by the mean particle mass.
    rng : numpy.random.Generator
        Source of the positions.
    velocity_m_s : sequence of 3 float
        Velocity of the inserted particles [m/s].
    clearance_m : float
        Extra gap to every other particle at insertion [m].
    max_tries : int
        Position draws per particle and event.
    """

    def __init__(
        self,
        sim,
        lo_m,
        hi_m,
        rate_per_s: float,
        rng: np.random.Generator,
        *,
        velocity_m_s=(0.0, 0.0, 0.0),
        clearance_m: float = 0.0,
        max_tries: int = 50,
    ) -> None:
        self.sim = sim
        self.lo = np.asarray(lo_m, dtype=float).reshape(3)
        self.hi = np.asarray(hi_m, dtype=float).reshape(3)
        if np.any(self.hi <= self.lo):
            raise ValueError(f"pouring region needs hi > lo, got {self.lo} .. {self.hi}")
        if not rate_per_s > 0.0:
            raise ValueError(f"rate_per_s must be > 0, got {rate_per_s}")
        if max_tries < 1 or clearance_m < 0.0:
            raise ValueError("max_tries must be >= 1 and clearance_m >= 0")
        pend = sim.pending_indices()
        if pend.size == 0:
            raise ValueError("the simulation has no pending particles to pour")
        if np.any(2.0 * sim.array("radius")[pend][:, None] >= (self.hi - self.lo)[None, :]):
            raise ValueError("the pouring region is thinner than a pending particle's diameter")
        self.rate = float(rate_per_s)
        self.rng = rng
        self.velocity = np.asarray(velocity_m_s, dtype=float).reshape(3)
        self.clearance = float(clearance_m)
        self.max_tries = int(max_tries)
        self.t0 = sim.time_s
        self.n_inserted = 0
        self.n_behind = 0

    def insert_due(self) -> int:
        """Insert the particles due by now; returns how many were placed."""
        sim = self.sim
        pend = sim.pending_indices()
        due = min(
            int(np.floor(self.rate * (sim.time_s - self.t0) + 1e-9)) - self.n_inserted, pend.size
        )
        if due <= 0:
            self.n_behind = 0
            return 0
        radius = sim.array("radius")
        live = sim.array("alive") != 0
        r_new = radius[pend[:due]]
        reach = float(r_new.max()) + float(radius[live].max(initial=0.0)) + self.clearance
        x = sim.array("x")
        near = live & np.all((x > self.lo - reach) & (x < self.hi + reach), axis=1)
        ox, orad = x[near], radius[near]
        placed_i, placed_x = [], []
        for i, r in zip(pend[:due], r_new, strict=True):
            lo, hi = self.lo + r, self.hi - r
            cand = self.rng.uniform(lo, hi, (self.max_tries, 3))
            ok = np.ones(self.max_tries, dtype=bool)
            if len(ox):
                d2 = np.sum((cand[:, None, :] - ox[None, :, :]) ** 2, axis=2)
                ok &= np.all(d2 >= (r + orad[None, :] + self.clearance) ** 2, axis=1)
            if not np.any(ok):
                continue
            c = cand[np.argmax(ok)]
            placed_i.append(i)
            placed_x.append(c)
            ox = np.vstack([ox, c])
            orad = np.append(orad, r)
        if placed_i:
            v = np.tile(self.velocity, (len(placed_i), 1))
            sim.insert(placed_i, np.asarray(placed_x), v)
        self.n_inserted += len(placed_i)
        self.n_behind = due - len(placed_i)
        return len(placed_i)

    def run(self, n_steps: int, insert_every: int) -> None:
        """Advance ``n_steps``, inserting the particles due every ``insert_every`` steps."""
        if insert_every < 1:
            raise ValueError(f"insert_every must be >= 1, got {insert_every}")
        done = 0
        while done < n_steps:
            k = min(insert_every, n_steps - done)
            self.sim.run(k)
            done += k
            self.insert_due()
