"""Diagnostics of a state (not in the time loop): wall loads, contact counts, solid fraction."""

from __future__ import annotations

import numpy as np

from ._jit import jit
from .contact import contact_force, law_tuple, wall_geometry, wall_shadowed
from .neighbors import FIXED, MOBILE, min_image


@jit
def wall_loads(
    x, v, w, radius, mass, inertia, alive, wmask, whist, wall_kind, wall_f, wall_law, wall_active
):
    """Contact forces that the mobile particles exert on each wall in the current state.

    Each contact's force is evaluated from the stored tangential (and rolling) history with a
    zero increment, i.e. the force of the last step with the current velocities in the normal
    dashpot. Arrays as in ``dem_core._kernels.step``.

    Returns
    -------
    force : ndarray, shape (n_walls, 3)
        Total force on each wall [N].
    normal : ndarray, shape (n_walls,)
        Sum over its contacts of the normal component pressing on the wall [N] (``F . n_c``
        per contact, ``n_c`` the contact normal towards the particle; positive in compression).
    shear : ndarray, shape (n_walls, 3)
        Sum of the tangential parts of the contact forces on the wall [N].
    n_contacts : ndarray of int64, shape (n_walls,)
    """
    n = x.shape[0]
    nw = wall_kind.shape[0]
    hw = whist.shape[2]
    force = np.zeros((nw, 3))
    normal = np.zeros(nw)
    shear = np.zeros((nw, 3))
    count = np.zeros(nw, dtype=np.int64)
    for i in range(n):
        if alive[i] != MOBILE or wmask[i] == 0:
            continue
        ri = radius[i]
        mi = mass[i]
        for wl in range(nw):
            if not ((wmask[i] >> wl) & 1) or not wall_active[wl]:
                continue
            delta, nx, ny, nz = wall_geometry(
                wall_kind[wl], wall_f, wl, x[i, 0], x[i, 1], x[i, 2], ri
            )
            m = wmask[i]
            if delta <= 0.0 or (
                (m & (m - 1)) != 0
                and wall_shadowed(
                    wall_kind,
                    wall_f,
                    wall_active,
                    m,
                    wl,
                    x[i, 0],
                    x[i, 1],
                    x[i, 2],
                    ri,
                    delta,
                    nx,
                    ny,
                    nz,
                )
            ):
                continue
            mx = 0.0
            my = 0.0
            mz = 0.0
            if hw > 3:
                mx = whist[i, wl, 3]
                my = whist[i, wl, 4]
                mz = whist[i, wl, 5]
            res = contact_force(
                nx,
                ny,
                nz,
                delta,
                v[i, 0],
                v[i, 1],
                v[i, 2],
                ri * w[i, 0],
                ri * w[i, 1],
                ri * w[i, 2],
                w[i, 0],
                w[i, 1],
                w[i, 2],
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
                0.0,
            )
            # the wall gets minus the force on the particle
            fx = -res[0]
            fy = -res[1]
            fz = -res[2]
            fn = -(fx * nx + fy * ny + fz * nz)
            force[wl, 0] += fx
            force[wl, 1] += fy
            force[wl, 2] += fz
            normal[wl] += fn
            shear[wl, 0] += fx + fn * nx
            shear[wl, 1] += fy + fn * ny
            shear[wl, 2] += fz + fn * nz
            count[wl] += 1
    return force, normal, shear, count


@jit
def solid_fraction(x, radius, use, lo, cell, shape, m):
    """Volume fraction of spheres in each cell of a regular grid.

    A sphere inside one cell adds its exact volume there; a sphere cut by cell faces has its
    exact volume shared among the cells in proportion to the points of an ``m x m x m``
    sampling grid over its bounding cube (midpoint rule) that fall inside the sphere and the
    cell. The total solid volume is therefore exact; the share of a cut sphere has an error of
    O(1/m). Overlapping spheres are counted twice (lens volume ~ pi delta^2 r / 4 per contact of
    overlap delta: 1e-4 of a sphere at delta = 0.01 d). The grid clips spheres that stick out.

    Parameters
    ----------
    x : ndarray, shape (N, 3)
        Centres [m].
    radius : ndarray, shape (N,)
        Radii [m].
    use : ndarray of bool, shape (N,)
        Spheres to include.
    lo, cell : ndarray, shape (3,)
        Grid origin and cell size [m].
    shape : ndarray of int64, shape (3,)
        Cells per axis.
    m : int
        Sampling points per sphere diameter for cut spheres.

    Returns
    -------
    ndarray, shape (shape[0], shape[1], shape[2])
        Solid fraction [-].
    """
    n0 = shape[0]
    n1 = shape[1]
    n2 = shape[2]
    vol = np.zeros((n0, n1, n2))
    for i in range(x.shape[0]):
        if not use[i]:
            continue
        r = radius[i]
        v_sphere = 4.0 / 3.0 * np.pi * r * r * r
        a = np.empty(3, dtype=np.int64)
        b = np.empty(3, dtype=np.int64)
        for ax in range(3):
            a[ax] = int(np.floor((x[i, ax] - r - lo[ax]) / cell[ax]))
            b[ax] = int(np.floor((x[i, ax] + r - lo[ax]) / cell[ax]))
        if a[0] == b[0] and a[1] == b[1] and a[2] == b[2]:
            if 0 <= a[0] < n0 and 0 <= a[1] < n1 and 0 <= a[2] < n2:
                vol[a[0], a[1], a[2]] += v_sphere
            continue
        h = 2.0 * r / m
        r2 = r * r
        total = 0
        cnt = np.zeros((b[0] - a[0] + 1, b[1] - a[1] + 1, b[2] - a[2] + 1), dtype=np.int64)
        for q2 in range(m):
            dz = (q2 + 0.5) * h - r
            c2 = int(np.floor((x[i, 2] + dz - lo[2]) / cell[2])) - a[2]
            for q1 in range(m):
                dy = (q1 + 0.5) * h - r
                dyz = dy * dy + dz * dz
                if dyz >= r2:
                    continue
                c1 = int(np.floor((x[i, 1] + dy - lo[1]) / cell[1])) - a[1]
                for q0 in range(m):
                    dx = (q0 + 0.5) * h - r
                    if dx * dx + dyz < r2:
                        c0 = int(np.floor((x[i, 0] + dx - lo[0]) / cell[0])) - a[0]
                        cnt[c0, c1, c2] += 1
                        total += 1
        if total == 0:
            continue
        for c0 in range(cnt.shape[0]):
            g0 = a[0] + c0
            if g0 < 0 or g0 >= n0:
                continue
            for c1 in range(cnt.shape[1]):
                g1 = a[1] + c1
                if g1 < 0 or g1 >= n1:
                    continue
                for c2 in range(cnt.shape[2]):
                    g2 = a[2] + c2
                    if 0 <= g2 < n2 and cnt[c0, c1, c2] > 0:
                        vol[g0, g1, g2] += v_sphere * cnt[c0, c1, c2] / total
    return vol / (cell[0] * cell[1] * cell[2])


@jit
def count_contacts(x, radius, alive, row, nbr, wmask, wall_kind, wall_f, wall_active, pbox):
    """Numbers of touching pairs (centre distance < r_i + r_j) and of wall contacts.

    A contact with a fixed (rough-wall) particle counts as a wall contact; a wall contact that
    another wall repeats (``contact.wall_shadowed``) is counted once.
    """
    n = x.shape[0]
    npair = 0
    nwall = 0
    for i in range(n):
        if not alive[i]:
            continue
        for k in range(row[i], row[i + 1]):
            j = nbr[k]
            d2 = 0.0
            for a in range(3):
                d = x[i, a] - x[j, a]
                if pbox[0, a] > 0.0:
                    d = min_image(d, pbox[0, a])
                d2 += d * d
            rs = radius[i] + radius[j]
            if d2 < rs * rs:
                if alive[i] == FIXED or alive[j] == FIXED:
                    nwall += 1  # a rough-wall particle is part of a wall
                else:
                    npair += 1
        m = wmask[i]
        for wl in range(wall_kind.shape[0]):
            if (m >> wl) & 1 and wall_active[wl]:
                d = wall_geometry(wall_kind[wl], wall_f, wl, x[i, 0], x[i, 1], x[i, 2], radius[i])
                if d[0] > 0.0 and not (
                    (m & (m - 1)) != 0
                    and wall_shadowed(
                        wall_kind,
                        wall_f,
                        wall_active,
                        m,
                        wl,
                        x[i, 0],
                        x[i, 1],
                        x[i, 2],
                        radius[i],
                        d[0],
                        d[1],
                        d[2],
                        d[3],
                    )
                ):
                    nwall += 1
    return npair, nwall
