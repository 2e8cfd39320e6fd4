"""Scalar contact helpers: one particle pair or one particle-wall pair.

Everything here takes and returns scalars (tuples), never small scratch arrays: an array
allocated per contact costs far more than the arithmetic of the contact itself.

Contact law (Cundall & Strack 1979, doi:10.1680/geot.1979.29.1.47; parameters in the
mass-related form of Thornton 2015, doi:10.1007/978-3-319-18711-2):

* normal: ``F_n = k_n delta - m* gamma_n v_n`` along ``n``, with ``k_n = m* kn_coef`` and
  ``gamma_n`` the per-mass damping rate ``gn_coef`` [1/s]; clipped at zero where the law's
  ``clip`` entry is set (``dem_core.params``: then ``gamma_n`` is solved for the clipped law);
* tangential: history ``xi += v_t dt``, projected onto the current tangent plane, trial force
  ``F_t = -k_t xi`` with ``k_t = kappa k_n``, capped by Coulomb ``|F_t| <= mu |F_n|`` (history
  rescaled onto the cap), no tangential dashpot;
* rolling, ``ROLL_CONSTANT``: constant directional torque ``tau_r = -mu_r R* |F_n| w_r / |w_r|``
  with ``w_r`` the relative angular velocity projected on the tangent plane (model A of Ai,
  Chen, Rotter & Ooi 2011, doi:10.1016/j.powtec.2010.09.030); ``mu_r`` is dimensionless;
* rolling, ``ROLL_EPSD``: elastic-plastic spring-dashpot (model C of Ai et al. 2011): spring
  torque history ``M += -k_r w_r dt`` with ``k_r = 2.25 k_n mu_r^2 R*^2``, capped at
  ``M_m = mu_r R* |F_n|`` (full mobilisation, then no dashpot), dashpot ``-C_r w_r`` with
  ``C_r = 2 eta_r sqrt(I_r k_r)`` below the cap, ``I_r`` the reduced rolling inertia
  ``(1/(I_i + m_i r_i^2) + 1/(I_j + m_j r_j^2))^-1``. Unlike the constant torque it holds a
  sphere at rest without chatter. As in Ai et al. (and LIGGGHTS ``epsd``) only the spring is
  capped: while it mobilises, the total torque ``M - C_r w_r`` exceeds ``M_m`` (up to
  ``C_r |w_r| / M_m`` times: about 9 for the test's 12 mm sphere rolling at 0.1 m/s), an extra
  angular impulse of about ``C_r M_m / k_r`` each time a contact mobilises. Fully mobilised
  (steady rolling) the torque is exactly ``M_m`` and the dashpot is off (tested in
  tests/dem_core/test_dem_physics.py). LAMMPS ``rolling sds`` caps spring plus dashpot
  (``-k xi - gamma v``) instead, so it has no such impulse.

A law is a float64 array of ``LAW_SIZE`` entries:
``[kn_coef, gn_coef, kappa, mu, mu_r, rolling model, eta_r, clip, e]`` (``e`` only so that
the layout can be inverted). The kernels hand it to
:func:`contact_force` as a tuple of scalars (:func:`law_tuple`), not as an array: an array
argument of an inlined helper is reference-counted on every call, two atomic operations per
contact in the hottest loop.
"""

from __future__ import annotations

import math

from ._jit import jit_inline, jit_norc

LAW_SIZE = 9
KN, GN, KAPPA, MU, MUR, ROLL_MODEL, ETA_R, CLIP, RESTITUTION = 0, 1, 2, 3, 4, 5, 6, 7, 8
ROLL_CONSTANT = 0.0
ROLL_EPSD = 1.0

# Wall kinds understood by ``wall_geometry`` (see dem_core.walls for the parameter layouts).
PLANE = 0
POLYGON = 1
BOX = 2
REVOLVED = 3
WALL_FLOATS = 32
MAX_POLYGON_VERTICES = 8


@jit_norc
def law_tuple(table, k):
    """Row ``k`` of a law table (n, LAW_SIZE) as a tuple of ``LAW_SIZE`` floats."""
    return (
        table[k, 0],
        table[k, 1],
        table[k, 2],
        table[k, 3],
        table[k, 4],
        table[k, 5],
        table[k, 6],
        table[k, 7],
        table[k, 8],
    )


@jit_inline
def contact_force(
    nx,
    ny,
    nz,
    delta,
    vx,
    vy,
    vz,
    wsx,
    wsy,
    wsz,
    wrx,
    wry,
    wrz,
    m_eff,
    ri,
    rj,
    law,
    hx,
    hy,
    hz,
    mx,
    my,
    mz,
    i_roll,
    dt,
):
    """Force on body i and the updated history of one contact.

    Parameters
    ----------
    nx, ny, nz : float
        Unit normal from body j (or the wall's contact point) towards the centre of i.
    delta : float
        Overlap [m], positive.
    vx, vy, vz : float
        Relative translational velocity ``v_i - v_j`` [m/s].
    wsx, wsy, wsz : float
        ``r_i w_i + r_j w_j`` [m/s] (lever arms are the full radii), for the slip velocity.
    wrx, wry, wrz : float
        Relative angular velocity ``w_i - w_j`` [rad/s], for rolling resistance.
    m_eff : float
        Reduced mass [kg] of the pair.
    ri, rj : float
        Radii [m]; ``rj = 0`` for a wall. The reduced radius ``R* = ri rj / (ri + rj)`` (wall:
        ``ri``) is only formed when rolling resistance is on (it costs a division).
    law : tuple of float, length LAW_SIZE
        ``(kn_coef (1/s^2), gn_coef (1/s), kappa, mu, mu_r, model, eta_r, clip, e)``
        (:func:`law_tuple`).
    hx, hy, hz : float
        Tangential history (spring elongation) [m] before this step.
    mx, my, mz : float
        Rolling spring torque [N m] before this step (EPSD only; otherwise passed through).
    i_roll : float
        Reduced rolling inertia I_r [kg m^2] (EPSD only).
    dt : float
        Time step [s].

    Returns
    -------
    tuple of float
        ``(fx, fy, fz, tx, ty, tz, rx, ry, rz, hx, hy, hz, mx, my, mz)``: force on i [N];
        ``tx..tz`` the friction torque on i divided by ``r_i`` [N] (multiply by ``r_i`` for i,
        ``r_j`` for j: both get ``-r n x F_t``); ``rx..rz`` the rolling torque on i [N m] (j gets
        minus it); the new tangential history [m] and rolling spring torque [N m].
    """
    kn = m_eff * law[KN]
    vn = vx * nx + vy * ny + vz * nz
    damp = m_eff * law[GN] * vn
    if law[CLIP] != 0.0:
        # the dashpot jumps on at contact onset, part way into a step: weight the step's dashpot
        # impulse by (tau + dt/2) / dt, tau = delta / |v_n| the time since onset (< dt only in
        # the first step of a contact); without it the rebound depends on the onset phase
        avn = abs(vn)
        if delta < avn * dt:
            damp *= (delta / avn + 0.5 * dt) / dt
    fn = kn * delta - damp
    if law[CLIP] != 0.0 and fn < 0.0:
        fn = 0.0  # clipped (LAMMPS limit_damping): no attraction, no friction while separating
    # slip velocity of the contact point: v_rel - v_n n + n x (r_i w_i + r_j w_j)
    tvx = vx - vn * nx + (ny * wsz - nz * wsy)
    tvy = vy - vn * ny + (nz * wsx - nx * wsz)
    tvz = vz - vn * nz + (nx * wsy - ny * wsx)
    hx += tvx * dt
    hy += tvy * dt
    hz += tvz * dt
    hn = hx * nx + hy * ny + hz * nz
    hx -= hn * nx
    hy -= hn * ny
    hz -= hn * nz
    kt = law[KAPPA] * kn
    ftx = -kt * hx
    fty = -kt * hy
    ftz = -kt * hz
    ft2 = ftx * ftx + fty * fty + ftz * ftz
    cap = law[MU] * fn
    # compare squares: no root unless the contact slides
    if ft2 > cap * cap:
        scale = abs(cap) / math.sqrt(ft2)
        ftx *= scale
        fty *= scale
        ftz *= scale
        hx *= scale
        hy *= scale
        hz *= scale
    # -n x F_t (per unit lever arm)
    tx = -(ny * ftz - nz * fty)
    ty = -(nz * ftx - nx * ftz)
    tz = -(nx * fty - ny * ftx)
    rx = 0.0
    ry = 0.0
    rz = 0.0
    mur = law[MUR]
    if mur > 0.0:
        wn = wrx * nx + wry * ny + wrz * nz
        px = wrx - wn * nx
        py = wry - wn * ny
        pz = wrz - wn * nz
        r_eff = ri if rj == 0.0 else ri * rj / (ri + rj)
        mmax = mur * r_eff * abs(fn)
        if law[ROLL_MODEL] == ROLL_EPSD:
            kr = 2.25 * kn * mur * mur * r_eff * r_eff
            # keep the spring torque in the current tangent plane, then load it
            mn = mx * nx + my * ny + mz * nz
            mx -= mn * nx + kr * px * dt
            my -= mn * ny + kr * py * dt
            mz -= mn * nz + kr * pz * dt
            m2 = mx * mx + my * my + mz * mz
            if m2 > mmax * mmax:
                sc = mmax / math.sqrt(m2)
                mx *= sc
                my *= sc
                mz *= sc
                rx = mx
                ry = my
                rz = mz
            else:
                cr = law[ETA_R] * 2.0 * math.sqrt(i_roll * kr)
                rx = mx - cr * px
                ry = my - cr * py
                rz = mz - cr * pz
        else:
            p2 = px * px + py * py + pz * pz
            if p2 > 0.0:
                s = -mmax / math.sqrt(p2)
                rx = s * px
                ry = s * py
                rz = s * pz
    return (
        fn * nx + ftx,
        fn * ny + fty,
        fn * nz + ftz,
        tx,
        ty,
        tz,
        rx,
        ry,
        rz,
        hx,
        hy,
        hz,
        mx,
        my,
        mz,
    )


@jit_norc
def _segment_closest(px, py, pz, ax, ay, az, bx, by, bz):
    """Closest point to p on the segment a-b."""
    ex = bx - ax
    ey = by - ay
    ez = bz - az
    e2 = ex * ex + ey * ey + ez * ez
    t = 0.0
    if e2 > 0.0:
        t = ((px - ax) * ex + (py - ay) * ey + (pz - az) * ez) / e2
        t = min(1.0, max(0.0, t))
    return ax + t * ex, ay + t * ey, az + t * ez


@jit_norc
def wall_geometry(kind, wf, w, x, y, z, r):
    """Overlap and contact normal of a sphere with wall ``w``.

    Parameters
    ----------
    kind : int
        PLANE, POLYGON, BOX or REVOLVED.
    wf : ndarray, shape (n_walls, WALL_FLOATS)
        Wall parameters [m] (layouts in ``dem_core.walls``).
    w : int
        Row of ``wf``.
    x, y, z : float
        Sphere centre [m].
    r : float
        Sphere radius [m] (or radius plus a search margin).

    Returns
    -------
    tuple of float
        ``(delta, nx, ny, nz)``: overlap [m] (``<= 0``: no contact) and the unit normal from
        the wall's closest point to the centre. The normal is only meaningful if delta > 0.
    """
    if kind == PLANE:
        nx = wf[w, 3]
        ny = wf[w, 4]
        nz = wf[w, 5]
        s = (x - wf[w, 0]) * nx + (y - wf[w, 1]) * ny + (z - wf[w, 2]) * nz
        return r - s, nx, ny, nz
    if kind == BOX:
        qx = min(max(x, wf[w, 0]), wf[w, 3])
        qy = min(max(y, wf[w, 1]), wf[w, 4])
        qz = min(max(z, wf[w, 2]), wf[w, 5])
    elif kind == POLYGON:
        # layout: normal (3), vertex count, vertices (3 each), counter-clockwise about normal
        nx = wf[w, 0]
        ny = wf[w, 1]
        nz = wf[w, 2]
        nv = int(wf[w, 3])
        s = (x - wf[w, 4]) * nx + (y - wf[w, 5]) * ny + (z - wf[w, 6]) * nz
        if s * s >= r * r:
            return -1.0, nx, ny, nz
        px = x - s * nx
        py = y - s * ny
        pz = z - s * nz
        inside = True
        for k in range(nv):
            k1 = (k + 1) % nv
            ax = wf[w, 4 + 3 * k]
            ay = wf[w, 5 + 3 * k]
            az = wf[w, 6 + 3 * k]
            ex = wf[w, 4 + 3 * k1] - ax
            ey = wf[w, 5 + 3 * k1] - ay
            ez = wf[w, 6 + 3 * k1] - az
            # outward in-plane edge normal e x n
            mx = ey * nz - ez * ny
            my = ez * nx - ex * nz
            mz = ex * ny - ey * nx
            if (px - ax) * mx + (py - ay) * my + (pz - az) * mz > 0.0:
                inside = False
                break
        if inside:
            sg = 1.0 if s >= 0.0 else -1.0
            return r - abs(s), sg * nx, sg * ny, sg * nz
        best = 1e300
        qx = 0.0
        qy = 0.0
        qz = 0.0
        for k in range(nv):
            k1 = (k + 1) % nv
            cx, cy, cz = _segment_closest(
                x,
                y,
                z,
                wf[w, 4 + 3 * k],
                wf[w, 5 + 3 * k],
                wf[w, 6 + 3 * k],
                wf[w, 4 + 3 * k1],
                wf[w, 5 + 3 * k1],
                wf[w, 6 + 3 * k1],
            )
            d2 = (x - cx) ** 2 + (y - cy) ** 2 + (z - cz) ** 2
            if d2 < best:
                best = d2
                qx = cx
                qy = cy
                qz = cz
    else:
        # REVOLVED: axis point (3), unit axis (3), segment (s0, rho0, s1, rho1) in the meridian
        # half-plane; the surface swept by the segment about the axis (cylinder, cone, disc).
        ux = wf[w, 3]
        uy = wf[w, 4]
        uz = wf[w, 5]
        dx = x - wf[w, 0]
        dy = y - wf[w, 1]
        dz = z - wf[w, 2]
        s = dx * ux + dy * uy + dz * uz
        ex = dx - s * ux
        ey = dy - s * uy
        ez = dz - s * uz
        rho = math.sqrt(ex * ex + ey * ey + ez * ez)
        if rho > 0.0:
            ex /= rho
            ey /= rho
            ez /= rho
        else:
            # on the axis every meridian is equally close: pick one perpendicular to u
            if abs(ux) < 0.9:
                ex, ey, ez = 0.0, -uz, uy
            else:
                ex, ey, ez = uz, 0.0, -ux
            nrm = math.sqrt(ex * ex + ey * ey + ez * ez)
            ex /= nrm
            ey /= nrm
            ez /= nrm
        qs, qr, _ = _segment_closest(s, rho, 0.0, wf[w, 6], wf[w, 7], 0.0, wf[w, 8], wf[w, 9], 0.0)
        qx = wf[w, 0] + qs * ux + qr * ex
        qy = wf[w, 1] + qs * uy + qr * ey
        qz = wf[w, 2] + qs * uz + qr * ez
    dx = x - qx
    dy = y - qy
    dz = z - qz
    d2 = dx * dx + dy * dy + dz * dz
    if d2 >= r * r:
        return -1.0, 0.0, 0.0, 1.0
    dist = math.sqrt(d2)
    if dist == 0.0:
        return r, 0.0, 0.0, 1.0
    return r - dist, dx / dist, dy / dist, dz / dist


@jit_norc
def wall_shadowed(wall_kind, wf, wall_active, mask, a, x, y, z, r, delta_a, nx, ny, nz):
    """True where the touching wall ``a`` repeats a contact of another wall of the particle.

    Adjacent primitives (coplanar panels sharing an edge, a ridge, stacked or overlapping
    plates) each report the sphere's contact with their common surface. Contact ``a`` is
    dropped when another touching wall ``b`` of the candidate ``mask`` touches deeper (ties:
    the lower index wins) and ``a``'s contact point ``q_a = x - (r - delta_a) n_a`` lies on or
    behind ``b``'s tangent plane, ``(q_a - q_b) . n_b <= 0``: on one continuous surface a sphere
    touches once. Two faces of a concave corner (a hopper valley) both stay. This is the aim of
    the active edges and corners of LIGGGHTS' mesh walls (Kloss et al. 2012,
    doi:10.1504/PCFD.2012.047457), written here for any pair of primitives. The dropped
    contact's tangential history is cleared, not handed over to the wall that shadows it.

    Parameters
    ----------
    wall_kind, wf, wall_active : ndarray
        Wall kinds (n_walls,), parameters (n_walls, WALL_FLOATS) and active flags.
    mask : int
        Candidate walls of the particle (bit ``w`` for wall ``w``).
    a : int
        The wall tested.
    x, y, z, r : float
        Sphere centre and radius [m].
    delta_a, nx, ny, nz : float
        Overlap [m] and unit normal of the contact with wall ``a``.
    """
    tol = 1e-9 * r
    da = r - delta_a
    for b in range(wall_kind.shape[0]):
        if b == a or not ((mask >> b) & 1) or not wall_active[b]:
            continue
        delta_b, mx, my, mz = wall_geometry(wall_kind[b], wf, b, x, y, z, r)
        if delta_b <= 0.0 or delta_b < delta_a or (delta_b == delta_a and b > a):
            continue
        # (q_a - q_b) . n_b with q = x - (r - delta) n
        if (r - delta_b) - da * (nx * mx + ny * my + nz * mz) <= tol:
            return True
    return False
