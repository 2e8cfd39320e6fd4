"""The time loop: velocity Verlet with rotation, contact forces, rebuilds, all in one jitted call.

Velocity Verlet for translation and rotation (Allen & Tildesley 2017, sec. 3.2; LAMMPS
``fix nve/sphere``): ``v += dt/2 F/m; w += dt/2 T/I; x += dt v``; forces from the new positions
and the half-step velocities; ``v += dt/2 F/m; w += dt/2 T/I``. The second half kick of one step
and the first of the next are done in one pass over the particles.

Race-free parallelism: the half list is split into ``n_chunks`` row ranges of
equal work; chunk ``c`` accumulates its forces and torques into its own buffer ``buf[c]``
(force in columns 0-2, torque in 3-5, padded to 8 so that one particle's entry is one 64-byte
cache line: a pair's scatter to its partner then touches one line, not two); the kick pass
sums the buffers of each particle in a fixed order and zeroes them.
The result depends on the number of chunks but not on thread scheduling. The serial driver is
the same code with one chunk and no ``prange``.

State layout shared by all functions (N particles, W list width, n_walls walls):
``x, v, w, force, torque`` (N, 3) [m, m/s, rad/s, N, N m]; ``radius, mass, inv_mass,
inertia, inv_inertia`` (N,) [m, kg, 1/kg, kg m^2, 1/(kg m^2)]; ``alive`` (N,) uint8: 0 removed,
1 mobile, 2 fixed (a rough-wall particle: infinite mass, never moved or removed, no wall
contacts, no contact with other fixed particles; its contact force is kept in ``force``);
``xref`` (N, 3) positions at the last rebuild [m]; ``row`` (N + 1,) int64 row offsets,
``nbr`` (M,) int32 partners, ``hist`` (M, 3) [m] (the half list); ``wmask`` (N,) int64
candidate walls; ``whist`` (N, n_walls, 3) [m];
``wall_kind`` (n_walls,) int64, ``wall_f`` (n_walls, WALL_FLOATS) [m], ``wall_law``
(n_walls, LAW_SIZE), ``wall_on``, ``wall_off`` (n_walls,) [s], ``wall_active`` (n_walls,) uint8;
``pp_law`` (LAW_SIZE,); ``pbox`` (2, 3): period of each axis [m] (0: not periodic) and the
periodic domain's lower corner [m]; ``gravity`` (3,) [m/s^2]; ``fext`` (N, 3) [N]: external
force per particle (gas drag; zero by default); ``box_lo``, ``box_hi`` (3,) [m]:
particles leaving this box are removed at the next rebuild; ``buf`` (n_chunks, N, 8)
[N, N m], see :func:`chunk_buffer`.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from ._jit import jit, jit_norc, jit_parallel
from .contact import (
    LAW_SIZE,
    ROLL_EPSD,
    ROLL_MODEL,
    contact_force,
    law_tuple,
    wall_geometry,
    wall_shadowed,
)
from .neighbors import (
    FIXED,
    REMOVED,
    build_list_parallel,
    build_list_serial,
    min_image,
    split_rows,
    wall_candidates,
    wall_candidates_parallel,
)


@jit_norc
def force_rows(
    r0,
    r1,
    c,
    update,
    dt,
    x,
    v,
    w,
    radius,
    mass,
    inertia,
    alive,
    row,
    nbr,
    hist,
    wmask,
    whist,
    wall_kind,
    wall_f,
    wall_law,
    wall_active,
    pp_law,
    pbox,
    buf,
):
    """Contact forces of rows ``r0 <= i < r1`` into buffer ``c``.

    ``update`` False leaves the histories untouched (set-up force evaluation).
    Buffers are accumulated into, not overwritten. Arrays as in the module docstring; with an
    EPSD rolling law the histories have 6 columns (tangential elongation, rolling torque).
    """
    nw = wall_kind.shape[0]
    hw = hist.shape[1]
    epsd = hw > 3
    p0 = pbox[0, 0]
    p1 = pbox[0, 1]
    p2 = pbox[0, 2]
    ppl = law_tuple(pp_law.reshape((1, LAW_SIZE)), 0)
    cu = np.uint64(c)
    for ii in range(r0, r1):
        i = np.uint64(ii)
        fixed_i = alive[i] == FIXED
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2]
        ri = radius[i]
        mi = mass[i]
        vi0 = v[i, 0]
        vi1 = v[i, 1]
        vi2 = v[i, 2]
        wi0 = w[i, 0]
        wi1 = w[i, 1]
        wi2 = w[i, 2]
        fx = 0.0
        fy = 0.0
        fz = 0.0
        tx = 0.0
        ty = 0.0
        tz = 0.0
        for ks in range(row[i], row[i + 1]):
            # unsigned indices: numba adds a negative-index fix-up to every signed index
            k = np.uint64(ks)
            j = np.uint64(nbr[k])
            dx = xi0 - x[j, 0]
            dy = xi1 - x[j, 1]
            dz = xi2 - x[j, 2]
            if p0 > 0.0:
                dx = min_image(dx, p0)
            if p1 > 0.0:
                dy = min_image(dy, p1)
            if p2 > 0.0:
                dz = min_image(dz, p2)
            d2 = dx * dx + dy * dy + dz * dz
            rj = radius[j]
            rs = ri + rj
            if d2 >= rs * rs:
                # a pair that separated restarts from zero; only write where needed (writing
                # every untouching slot each step cost ~10 % of the pair loop)
                if update and (
                    hist[k, 0] != 0.0
                    or hist[k, 1] != 0.0
                    or hist[k, 2] != 0.0
                    or (epsd and (hist[k, 3] != 0.0 or hist[k, 4] != 0.0 or hist[k, 5] != 0.0))
                ):
                    for a in range(hw):
                        hist[k, a] = 0.0
                continue
            dist = np.sqrt(d2)
            inv = 1.0 / dist
            mj = mass[j]
            # a fixed particle has infinite mass: the pair's reduced mass is the other's
            if fixed_i:
                m_eff = mj
            elif alive[j] == FIXED:
                m_eff = mi
            else:
                m_eff = mi * mj / (mi + mj)
            i_roll = 0.0
            mx = 0.0
            my = 0.0
            mz = 0.0
            if epsd:
                mx = hist[k, 3]
                my = hist[k, 4]
                mz = hist[k, 5]
                if ppl[ROLL_MODEL] == ROLL_EPSD:
                    ja = inertia[i] + mi * ri * ri
                    jb = inertia[j] + mj * rj * rj
                    if fixed_i:
                        i_roll = jb
                    elif alive[j] == FIXED:
                        i_roll = ja
                    else:
                        i_roll = ja * jb / (ja + jb)
            res = contact_force(
                dx * inv,
                dy * inv,
                dz * inv,
                rs - dist,
                vi0 - v[j, 0],
                vi1 - v[j, 1],
                vi2 - v[j, 2],
                ri * wi0 + rj * w[j, 0],
                ri * wi1 + rj * w[j, 1],
                ri * wi2 + rj * w[j, 2],
                wi0 - w[j, 0],
                wi1 - w[j, 1],
                wi2 - w[j, 2],
                m_eff,
                ri,
                rj,
                ppl,
                hist[k, 0],
                hist[k, 1],
                hist[k, 2],
                mx,
                my,
                mz,
                i_roll,
                dt,
            )
            if update:
                hist[k, 0] = res[9]
                hist[k, 1] = res[10]
                hist[k, 2] = res[11]
                if epsd:
                    hist[k, 3] = res[12]
                    hist[k, 4] = res[13]
                    hist[k, 5] = res[14]
            fx += res[0]
            fy += res[1]
            fz += res[2]
            tx += ri * res[3] + res[6]
            ty += ri * res[4] + res[7]
            tz += ri * res[5] + res[8]
            buf[cu, j, 0] -= res[0]
            buf[cu, j, 1] -= res[1]
            buf[cu, j, 2] -= res[2]
            buf[cu, j, 3] += rj * res[3] - res[6]
            buf[cu, j, 4] += rj * res[4] - res[7]
            buf[cu, j, 5] += rj * res[5] - res[8]
        m = wmask[i]
        if m != 0:
            for ws in range(nw):
                if not ((m >> ws) & 1):
                    continue
                wl = np.uint64(ws)
                if not wall_active[wl]:
                    continue
                delta, nx, ny, nz = wall_geometry(wall_kind[wl], wall_f, wl, xi0, xi1, xi2, ri)
                # several candidate walls: a contact another wall repeats is counted once
                if delta <= 0.0 or (
                    (m & (m - 1)) != 0
                    and wall_shadowed(
                        wall_kind, wall_f, wall_active, m, ws, xi0, xi1, xi2, ri, delta, nx, ny, nz
                    )
                ):
                    if update:
                        for a in range(hw):
                            whist[i, wl, a] = 0.0
                    continue
                mx = 0.0
                my = 0.0
                mz = 0.0
                if epsd:
                    mx = whist[i, wl, 3]
                    my = whist[i, wl, 4]
                    mz = whist[i, wl, 5]
                res = contact_force(
                    nx,
                    ny,
                    nz,
                    delta,
                    vi0,
                    vi1,
                    vi2,
                    ri * wi0,
                    ri * wi1,
                    ri * wi2,
                    wi0,
                    wi1,
                    wi2,
                    mi,
                    ri,
                    0.0,
                    law_tuple(wall_law, wl),
                    whist[i, wl, 0],
                    whist[i, wl, 1],
                    whist[i, wl, 2],
                    mx,
                    my,
                    mz,
                    inertia[i] + mi * ri * ri,
                    dt,
                )
                if update:
                    whist[i, wl, 0] = res[9]
                    whist[i, wl, 1] = res[10]
                    whist[i, wl, 2] = res[11]
                    if epsd:
                        whist[i, wl, 3] = res[12]
                        whist[i, wl, 4] = res[13]
                        whist[i, wl, 5] = res[14]
                fx += res[0]
                fy += res[1]
                fz += res[2]
                tx += ri * res[3] + res[6]
                ty += ri * res[4] + res[7]
                tz += ri * res[5] + res[8]
        buf[cu, i, 0] += fx
        buf[cu, i, 1] += fy
        buf[cu, i, 2] += fz
        buf[cu, i, 3] += tx
        buf[cu, i, 4] += ty
        buf[cu, i, 5] += tz


@jit_norc
def kick_rows(
    i0,
    i1,
    reduce,
    second,
    first,
    dt,
    half_skin2,
    x,
    v,
    w,
    force,
    torque,
    mass,
    inv_mass,
    inertia,
    inv_inertia,
    alive,
    xref,
    gravity,
    fext,
    damp_rate,
    buf,
):
    """Particle pass over ``i0 <= i < i1``.

    ``reduce``: sum and zero the chunk buffers (plus gravity, the external force ``fext`` (N, 3)
    [N] set by the caller (e.g. gas drag) and the global viscous damping
    ``-damp_rate m v``, ``-damp_rate I w``), stored in ``force``, ``torque`` only if not
    ``first`` (the state at the end of a run); without ``reduce`` the stored values are used;
    ``second``: second half kick; ``first``: first half kick of the next step and drift.
    Returns 1 if a particle moved farther than half the skin since the last rebuild
    (``half_skin2`` is its square), else 0.
    """
    nc = buf.shape[0]
    h = 0.5 * dt
    moved = 0
    for ii in range(i0, i1):
        i = np.uint64(ii)  # unsigned: no negative-index fix-up (see force_rows)
        st = alive[i]
        if st == REMOVED:
            continue
        if reduce:
            fx = 0.0
            fy = 0.0
            fz = 0.0
            tx = 0.0
            ty = 0.0
            tz = 0.0
            for cs in range(nc):
                cc = np.uint64(cs)
                fx += buf[cc, i, 0]
                fy += buf[cc, i, 1]
                fz += buf[cc, i, 2]
                tx += buf[cc, i, 3]
                ty += buf[cc, i, 4]
                tz += buf[cc, i, 5]
                buf[cc, i, 0] = 0.0
                buf[cc, i, 1] = 0.0
                buf[cc, i, 2] = 0.0
                buf[cc, i, 3] = 0.0
                buf[cc, i, 4] = 0.0
                buf[cc, i, 5] = 0.0
            if st == FIXED:
                # a fixed particle never moves; its contact force is kept (wall stress)
                force[i, 0] = fx
                force[i, 1] = fy
                force[i, 2] = fz
                torque[i, 0] = tx
                torque[i, 1] = ty
                torque[i, 2] = tz
                continue
            mi = mass[i]
            ii = inertia[i]
            fx += mi * gravity[0] + fext[i, 0] - damp_rate * mi * v[i, 0]
            fy += mi * gravity[1] + fext[i, 1] - damp_rate * mi * v[i, 1]
            fz += mi * gravity[2] + fext[i, 2] - damp_rate * mi * v[i, 2]
            tx -= damp_rate * ii * w[i, 0]
            ty -= damp_rate * ii * w[i, 1]
            tz -= damp_rate * ii * w[i, 2]
            if not first:
                # only kept when a run ends here: saves memory traffic in the fused pass
                force[i, 0] = fx
                force[i, 1] = fy
                force[i, 2] = fz
                torque[i, 0] = tx
                torque[i, 1] = ty
                torque[i, 2] = tz
        else:
            if st == FIXED:
                continue
            fx = force[i, 0]
            fy = force[i, 1]
            fz = force[i, 2]
            tx = torque[i, 0]
            ty = torque[i, 1]
            tz = torque[i, 2]
        im = inv_mass[i]
        ij = inv_inertia[i]
        if second:
            v[i, 0] += h * fx * im
            v[i, 1] += h * fy * im
            v[i, 2] += h * fz * im
            w[i, 0] += h * tx * ij
            w[i, 1] += h * ty * ij
            w[i, 2] += h * tz * ij
        if first:
            v[i, 0] += h * fx * im
            v[i, 1] += h * fy * im
            v[i, 2] += h * fz * im
            w[i, 0] += h * tx * ij
            w[i, 1] += h * ty * ij
            w[i, 2] += h * tz * ij
            x[i, 0] += dt * v[i, 0]
            x[i, 1] += dt * v[i, 1]
            x[i, 2] += dt * v[i, 2]
            d0 = x[i, 0] - xref[i, 0]
            d1 = x[i, 1] - xref[i, 1]
            d2 = x[i, 2] - xref[i, 2]
            if d0 * d0 + d1 * d1 + d2 * d2 > half_skin2:
                moved = 1
    return moved


def chunk_buffer(n_chunks: int, n: int) -> np.ndarray:
    """Zeroed force/torque accumulation buffer, shape (n_chunks, n, 8), rows 64-byte aligned."""
    raw = np.zeros(n_chunks * n * 8 + 8)
    off = (-raw.ctypes.data % 64) // 8
    return raw[off : off + n_chunks * n * 8].reshape(n_chunks, n, 8)


def _make_rebuild(parallel):
    """Build the serial or the parallel rebuild (list and wall candidates) from one source."""
    build = build_list_parallel if parallel else build_list_serial
    candidates = wall_candidates_parallel if parallel else wall_candidates
    deco = jit  # the parallel loops are in the callees

    def rebuild(
        x,
        v,
        w,
        force,
        torque,
        radius,
        alive,
        xref,
        skin,
        row,
        nbr,
        hist,
        whist,
        wall_kind,
        wall_f,
        box_lo,
        box_hi,
        pbox,
        n_chunks,
    ):
        """Remove particles outside the box, wrap periodic axes, rebuild the lists, reset the
        reference positions.

        ``n_chunks`` threads share the list build (the list does not depend on it).
        Returns ``(row, nbr, hist, wmask, n_removed)``.
        """
        n = x.shape[0]
        removed = 0
        has_period = pbox[0, 0] > 0.0 or pbox[0, 1] > 0.0 or pbox[0, 2] > 0.0
        for i in range(n):
            if not alive[i]:
                continue
            out = False
            if alive[i] == FIXED:
                pass  # fixed particles are never removed
            else:
                for a in range(3):
                    if x[i, a] < box_lo[a] or x[i, a] > box_hi[a]:
                        out = True
            if out:
                alive[i] = 0
                removed += 1
                for a in range(3):
                    v[i, a] = 0.0
                    w[i, a] = 0.0
                    force[i, a] = 0.0
                    torque[i, a] = 0.0
            elif has_period:
                # wrap into [origin, origin + period): the list and min-image assume it
                for a in range(3):
                    if pbox[0, a] > 0.0:
                        x[i, a] = pbox[1, a] + (x[i, a] - pbox[1, a]) % pbox[0, a]
        row, nbr, hist = build(x, radius, alive, skin, row, nbr, hist, pbox[0], pbox[1], n_chunks)
        wmask = candidates(x, radius, alive, 0.5 * skin, wall_kind, wall_f, whist)
        for i in range(n):
            for a in range(3):
                xref[i, a] = x[i, a]
        return row, nbr, hist, wmask, removed

    rebuild.__name__ = "rebuild_parallel" if parallel else "rebuild_serial"
    rebuild.__qualname__ = rebuild.__name__
    return deco(rebuild)


rebuild_serial = _make_rebuild(False)
rebuild_parallel = _make_rebuild(True)


@jit
def update_walls(t, wall_on, wall_off, wall_active, whist):
    """Switch walls on/off at time ``t`` [s]; a switched wall's histories restart at zero."""
    for wl in range(wall_on.shape[0]):
        act = 1 if (t >= wall_on[wl] and t < wall_off[wl]) else 0
        if act != wall_active[wl]:
            wall_active[wl] = act
            for i in range(whist.shape[0]):
                for a in range(whist.shape[2]):
                    whist[i, wl, a] = 0.0


def _make_driver(parallel):
    """Build the serial or the parallel time loop from one source."""
    loop = prange if parallel else range
    deco = jit_parallel if parallel else jit
    rebuild = rebuild_parallel if parallel else rebuild_serial

    def run(
        n_steps,
        counters,
        dt,
        skin,
        x,
        v,
        w,
        force,
        torque,
        radius,
        mass,
        inv_mass,
        inertia,
        inv_inertia,
        alive,
        xref,
        row,
        nbr,
        hist,
        wmask,
        whist,
        wall_kind,
        wall_f,
        wall_law,
        wall_on,
        wall_off,
        wall_active,
        pp_law,
        pbox,
        gravity,
        fext,
        damp_rate,
        box_lo,
        box_hi,
        buf,
    ):
        """Advance ``n_steps``; ``counters`` (int64, 3): step, rebuilds, removed (updated).

        Returns the (possibly reallocated) ``row, nbr, hist`` and ``wmask``.
        """
        n = x.shape[0]
        nc = buf.shape[0]
        half_skin2 = 0.25 * skin * skin
        pbounds = np.empty(nc + 1, dtype=np.int64)
        for c in range(nc + 1):
            pbounds[c] = (n * c) // nc
        rbounds = split_rows(row, nc)
        moved = np.zeros(nc, dtype=np.int64)
        for c in loop(nc):
            moved[c] = kick_rows(
                pbounds[c],
                pbounds[c + 1],
                False,
                False,
                True,
                dt,
                half_skin2,
                x,
                v,
                w,
                force,
                torque,
                mass,
                inv_mass,
                inertia,
                inv_inertia,
                alive,
                xref,
                gravity,
                fext,
                damp_rate,
                buf,
            )
        for s in range(n_steps):
            counters[0] += 1
            t = counters[0] * dt
            if moved.sum() > 0:
                row, nbr, hist, wmask, removed = rebuild(
                    x,
                    v,
                    w,
                    force,
                    torque,
                    radius,
                    alive,
                    xref,
                    skin,
                    row,
                    nbr,
                    hist,
                    whist,
                    wall_kind,
                    wall_f,
                    box_lo,
                    box_hi,
                    pbox,
                    nc,
                )
                counters[1] += 1
                counters[2] += removed
                rbounds = split_rows(row, nc)
            update_walls(t, wall_on, wall_off, wall_active, whist)
            for c in loop(nc):
                force_rows(
                    rbounds[c],
                    rbounds[c + 1],
                    c,
                    True,
                    dt,
                    x,
                    v,
                    w,
                    radius,
                    mass,
                    inertia,
                    alive,
                    row,
                    nbr,
                    hist,
                    wmask,
                    whist,
                    wall_kind,
                    wall_f,
                    wall_law,
                    wall_active,
                    pp_law,
                    pbox,
                    buf,
                )
            more = s < n_steps - 1
            for c in loop(nc):
                moved[c] = kick_rows(
                    pbounds[c],
                    pbounds[c + 1],
                    True,
                    True,
                    more,
                    dt,
                    half_skin2,
                    x,
                    v,
                    w,
                    force,
                    torque,
                    mass,
                    inv_mass,
                    inertia,
                    inv_inertia,
                    alive,
                    xref,
                    gravity,
                    fext,
                    damp_rate,
                    buf,
                )
        return row, nbr, hist, wmask

    run.__name__ = "run_parallel" if parallel else "run_serial"
    run.__qualname__ = run.__name__
    return deco(run)


run_serial = _make_driver(False)
run_parallel = _make_driver(True)


@jit
def setup_forces(
    dt,
    x,
    v,
    w,
    force,
    torque,
    radius,
    mass,
    inv_mass,
    inertia,
    inv_inertia,
    alive,
    xref,
    row,
    nbr,
    hist,
    wmask,
    whist,
    wall_kind,
    wall_f,
    wall_law,
    wall_active,
    pp_law,
    pbox,
    gravity,
    fext,
    damp_rate,
    buf,
):
    """Fill ``force`` and ``torque`` for the current state without touching the histories."""
    n = x.shape[0]
    force_rows(
        0,
        n,
        0,
        False,
        dt,
        x,
        v,
        w,
        radius,
        mass,
        inertia,
        alive,
        row,
        nbr,
        hist,
        wmask,
        whist,
        wall_kind,
        wall_f,
        wall_law,
        wall_active,
        pp_law,
        pbox,
        buf,
    )
    kick_rows(
        0,
        n,
        True,
        False,
        False,
        dt,
        0.0,
        x,
        v,
        w,
        force,
        torque,
        mass,
        inv_mass,
        inertia,
        inv_inertia,
        alive,
        xref,
        gravity,
        fext,
        damp_rate,
        buf,
    )
