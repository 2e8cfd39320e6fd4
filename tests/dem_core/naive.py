"""Slow, obvious NumPy references for the dem_core kernels (compared in test_dem_kernels.py).

All pairs are tested (no lists); histories live in dictionaries keyed by ``(i, j)`` with
``i < j`` for pairs and ``(i, wall)`` for walls. Laws are ``[kn_coef, gn_coef, kappa, mu, mu_r]``
arrays as in ``dem_core._kernels.contact``.
"""

from __future__ import annotations

import numpy as np

PLANE, POLYGON, BOX, REVOLVED = 0, 1, 2, 3


def closest_point(kind: int, row: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest wall point ``q`` to ``p`` and the unit normal ``(p - q)/|p - q|``.

    For a plane the "nearest point" is the foot of the perpendicular and the normal is the
    plane's normal even behind it (one-sided half-space).
    """
    if kind == PLANE:
        n = row[3:6]
        return p - np.dot(p - row[0:3], n) * n, n
    if kind == BOX:
        q = np.clip(p, row[0:3], row[3:6])
    elif kind == POLYGON:
        n = row[0:3]
        nv = int(row[3])
        verts = row[4 : 4 + 3 * nv].reshape(nv, 3)
        foot = p - np.dot(p - verts[0], n) * n
        # inside test via barycentric fan (convex polygon)
        inside = all(
            np.dot(np.cross(verts[(k + 1) % nv] - verts[k], foot - verts[k]), n) >= 0.0
            for k in range(nv)
        )
        if inside:
            q = foot
        else:
            cands = [_seg(p, verts[k], verts[(k + 1) % nv]) for k in range(nv)]
            q = min(cands, key=lambda c: float(np.sum((p - c) ** 2)))
    else:
        a, u = row[0:3], row[3:6]
        s0, r0, s1, r1 = row[6:10]
        d = p - a
        s = float(d @ u)
        radial = d - s * u
        rho = float(np.linalg.norm(radial))
        e = radial / rho
        q2 = _seg(np.array([s, rho, 0.0]), np.array([s0, r0, 0.0]), np.array([s1, r1, 0.0]))
        q = a + q2[0] * u + q2[1] * e
    dvec = p - q
    dist = np.linalg.norm(dvec)
    return q, dvec / dist if dist > 0 else np.full(3, np.nan)


def _seg(p, a, b):
    e = b - a
    t = np.clip(np.dot(p - a, e) / np.dot(e, e), 0.0, 1.0)
    return a + t * e


def wall_overlap(kind, row, p, r):
    """Overlap [m] (``<= 0`` no contact) and normal of a sphere at ``p`` with a wall."""
    q, n = closest_point(kind, row, p)
    if kind == PLANE:
        return r - float(np.dot(p - row[0:3], row[3:6])), n
    return r - float(np.linalg.norm(p - q)), n


def contact(n, delta, vrel, lever_w, wrel, m_eff, r_eff, law, h, dt, mroll=None, i_roll=0.0):
    """Force on i, friction torque per unit lever arm, rolling torque on i, new tangential
    history and (EPSD, law[5] == 1) new rolling spring torque."""
    kn = m_eff * law[0]
    vn = float(vrel @ n)
    fn = kn * delta - m_eff * law[1] * vn
    vt = vrel - vn * n + np.cross(n, lever_w)
    h = h + vt * dt
    h = h - (h @ n) * n
    ft = -law[2] * kn * h
    cap = law[3] * fn
    if ft @ ft > cap * cap:
        s = abs(cap) / np.linalg.norm(ft)
        ft, h = ft * s, h * s
    tau = -np.cross(n, ft)
    roll = np.zeros(3)
    wr = wrel - (wrel @ n) * n
    mmax = law[4] * r_eff * abs(fn)
    mroll = np.zeros(3) if mroll is None else mroll
    if law[4] > 0 and law[5] == 1.0:
        kr = 2.25 * kn * law[4] ** 2 * r_eff**2
        mroll = mroll - (mroll @ n) * n - kr * wr * dt
        if np.linalg.norm(mroll) > mmax:
            mroll = mroll * mmax / np.linalg.norm(mroll)
            roll = mroll
        else:
            roll = mroll - law[6] * 2.0 * np.sqrt(i_roll * kr) * wr
    elif law[4] > 0 and np.linalg.norm(wr) > 0:
        roll = -mmax * wr / np.linalg.norm(wr)
    return fn * n + ft, tau, roll, h, mroll


def forces(x, v, w, radius, mass, pp_law, hist, walls, whist, dt):
    """Contact forces and torques on every particle, shape (N, 3) each, and new histories.

    ``walls`` is a list of ``(kind, row, law)``; ``hist``/``whist`` dictionaries (not mutated).
    """
    n = len(x)
    f = np.zeros((n, 3))
    t = np.zeros((n, 3))
    new_h, new_wh = {}, {}
    for i in range(n):
        for j in range(i + 1, n):
            d = x[i] - x[j]
            dist = float(np.linalg.norm(d))
            rs = radius[i] + radius[j]
            if dist >= rs:
                continue
            nn = d / dist
            ja = 1.4 * mass[i] * radius[i] ** 2  # I + m r^2 of a solid sphere
            jb = 1.4 * mass[j] * radius[j] ** 2
            h0 = hist.get((i, j), np.zeros(6))
            fi, tau, roll, h, mr = contact(
                nn,
                rs - dist,
                v[i] - v[j],
                radius[i] * w[i] + radius[j] * w[j],
                w[i] - w[j],
                mass[i] * mass[j] / (mass[i] + mass[j]),
                radius[i] * radius[j] / rs,
                pp_law,
                h0[:3],
                dt,
                h0[3:6],
                ja * jb / (ja + jb),
            )
            new_h[(i, j)] = np.concatenate([h, mr])
            f[i] += fi
            f[j] -= fi
            t[i] += radius[i] * tau + roll
            t[j] += radius[j] * tau - roll
        for k, (kind, row, law) in enumerate(walls):
            delta, nn = wall_overlap(kind, row, x[i], radius[i])
            if delta <= 0:
                continue
            h0 = whist.get((i, k), np.zeros(6))
            fi, tau, roll, h, mr = contact(
                nn,
                delta,
                v[i],
                radius[i] * w[i],
                w[i],
                mass[i],
                radius[i],
                law,
                h0[:3],
                dt,
                h0[3:6],
                1.4 * mass[i] * radius[i] ** 2,
            )
            new_wh[(i, k)] = np.concatenate([h, mr])
            f[i] += fi
            t[i] += radius[i] * tau + roll
    return f, t, new_h, new_wh


def separation(a, b, period=None):
    """``a - b`` with the minimum-image convention on axes with ``period[k] > 0``."""
    d = a - b
    if period is not None:
        for k in range(3):
            if period[k] > 0:
                d[k] -= period[k] * np.round(d[k] / period[k])
    return d


def neighbour_pairs(x, radius, skin, period=None):
    """All pairs ``(i, j)``, ``i < j``, closer than ``r_i + r_j + skin``."""
    n = len(x)
    return {
        (i, j)
        for i in range(n)
        for j in range(i + 1, n)
        if np.linalg.norm(separation(x[i], x[j], period)) < radius[i] + radius[j] + skin
    }


def run(state, walls, pp_law, gravity, dt, n_steps, wall_windows, t0=0.0):
    """Velocity Verlet with rotation, ``n_steps`` steps; ``state`` is a dict of arrays
    (x, v, w, radius, mass, inertia, force, torque) updated in place; ``wall_windows`` a list of
    ``(on, off)`` times; wall histories restart when a wall switches."""
    x, v, w = state["x"], state["v"], state["w"]
    m, inertia = state["mass"], state["inertia"]
    hist, whist = {}, {}
    f, t = state["force"], state["torque"]
    active_prev = [on <= t0 < off for on, off in wall_windows]
    for s in range(n_steps):
        v += 0.5 * dt * f / m[:, None]
        w += 0.5 * dt * t / inertia[:, None]
        x += dt * v
        time = t0 + (s + 1) * dt
        active = [on <= time < off for on, off in wall_windows]
        for k in range(len(walls)):
            if active[k] != active_prev[k]:
                whist = {key: h for key, h in whist.items() if key[1] != k}
        active_prev = active
        idx = [k for k, a in enumerate(active) if a]
        sub = [walls[k] for k in idx]
        sub_wh = {(i, idx.index(k)): h for (i, k), h in whist.items() if k in idx}
        fc, tc, hist, nwh = forces(x, v, w, state["radius"], m, pp_law, hist, sub, sub_wh, dt)
        whist = {(i, idx[k]): h for (i, k), h in nwh.items()}
        f = fc + m[:, None] * gravity
        t = tc
        v += 0.5 * dt * f / m[:, None]
        w += 0.5 * dt * t / inertia[:, None]
    state["force"], state["torque"] = f, t
    return hist, whist
