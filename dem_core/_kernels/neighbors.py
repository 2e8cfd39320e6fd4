"""Cell list and half Verlet list with skin; tangential histories carried over at rebuilds.

The list is in compressed-row form: row ``i``, ``nbr[row[i]:row[i + 1]]``, holds the partners
``j > i`` within ``r_i + r_j + skin`` (Allen & Tildesley, Computer Simulation of Liquids,
2nd ed. 2017, sec. 5.3, doi:10.1093/oso/9780198803195.001.0001). The tangential history of
each pair lives in the slot of the same index as the partner; at a rebuild it is
copied by searching the old row for the same partner. Rows keep their owner (the lower index).
When the particles are reordered for locality (:func:`permute_pairs`), a pair whose owner
changes has its history negated: it is defined from the owner's side (``v_i - v_j``,
``w_i - w_j``, normal towards ``i``).
"""

from __future__ import annotations

import numpy as np
from numba import prange

from ._jit import jit, jit_parallel
from .contact import wall_geometry

_MAX_CELLS_PER_PARTICLE = 8
# values of the per-particle state flag ``alive``
REMOVED = 0
MOBILE = 1
FIXED = 2  # immobile, infinite mass (rough-wall particle); never paired with another fixed one


@jit
def _cell_grid(x, alive, cell_size, period, origin):
    """Grid origin, cell sizes and cell counts, each shape (3,), covering the live particles.

    A periodic axis (``period[a] > 0``) is cut into a whole number of cells spanning exactly
    one period from ``origin[a]``; the other axes cover the particles' bounding box.
    """
    n = x.shape[0]
    lo = np.full(3, 1e300)
    hi = np.full(3, -1e300)
    n_alive = 0
    for i in range(n):
        if alive[i]:
            n_alive += 1
            for a in range(3):
                lo[a] = min(lo[a], x[i, a])
                hi[a] = max(hi[a], x[i, a])
    cs = np.full(3, cell_size)
    nc = np.ones(3, dtype=np.int64)
    if n_alive == 0:
        lo[:] = 0.0
        return lo, cs, nc
    scale = 1.0
    # coarsen the grid if stray particles would make it huge (memory O(N), not O(volume))
    while True:
        for a in range(3):
            if period[a] > 0.0:
                lo[a] = origin[a]
                # never below 3 cells: with fewer, the 27-cell stencil wraps onto one cell
                # twice and lists its pairs twice (the Simulation checks period >= 3 cutoffs)
                nc[a] = max(
                    int(period[a] / (cell_size * scale)), min(int(period[a] / cell_size), 3), 1
                )
                cs[a] = period[a] / nc[a]
            else:
                cs[a] = cell_size * scale
                nc[a] = int((hi[a] - lo[a]) / cs[a]) + 1
        if nc[0] * nc[1] * nc[2] <= _MAX_CELLS_PER_PARTICLE * n_alive + 64:
            return lo, cs, nc
        scale *= 1.5


@jit
def min_image(d, length):
    """Minimum-image component of a separation ``d`` for a period ``length`` (> 0)."""
    return d - length * np.floor(d / length + 0.5)


@jit
def _stencil(period, n_cells):
    """Offsets ``range(lo, hi)`` of the cells visited along one axis (distinct cells only)."""
    if period > 0.0 and n_cells < 3:
        return 0, n_cells
    return -1, 2


@jit
def _scan_row(i, tmp, tmpd, x, radius, alive, skin, cell, count, order, nc, period):
    """Partners j > i of particle i in the 27 surrounding cells, sorted by distance.

    Writes them to ``tmp`` (squared distances to ``tmpd``) and returns their number. Sorting
    puts touching pairs first in every row, so that the contact test in the force loop
    branches in a regular pattern (a shorter pair loop than with random order).
    Periodic axes wrap the stencil (each cell visited once) and use minimum-image distances.
    """
    c = cell[i]
    if c < 0:
        return 0
    n0 = nc[0]
    n1 = nc[1]
    n2 = nc[2]
    c0 = c % n0
    c1 = (c // n0) % n1
    c2 = c // (n0 * n1)
    xi0 = x[i, 0]
    xi1 = x[i, 1]
    xi2 = x[i, 2]
    p0 = period[0]
    p1 = period[1]
    p2 = period[2]
    ri = radius[i] + skin
    fixed_i = alive[i] == FIXED
    # a periodic axis of fewer than 3 cells: visit each of its cells once, not -1, 0, +1
    lo0, hi0 = _stencil(p0, n0)
    lo1, hi1 = _stencil(p1, n1)
    lo2, hi2 = _stencil(p2, n2)
    k = 0
    for o2 in range(lo2, hi2):
        d2 = c2 + o2
        if p2 > 0.0:
            d2 %= n2
        elif d2 < 0 or d2 >= n2:
            continue
        for o1 in range(lo1, hi1):
            d1 = c1 + o1
            if p1 > 0.0:
                d1 %= n1
            elif d1 < 0 or d1 >= n1:
                continue
            for o0 in range(lo0, hi0):
                d0 = c0 + o0
                if p0 > 0.0:
                    d0 %= n0
                elif d0 < 0 or d0 >= n0:
                    continue
                cc = (d2 * n1 + d1) * n0 + d0
                # a cell lists its particles in increasing index: skip it whole if its last
                # (largest) one is not above i (about half the stencil once sorted by cell)
                if count[cc + 1] == count[cc] or order[count[cc + 1] - 1] <= i:
                    continue
                for p in range(count[cc], count[cc + 1]):
                    j = order[p]
                    if j <= i or (fixed_i and alive[j] == FIXED):
                        continue
                    a = x[j, 0] - xi0
                    b = x[j, 1] - xi1
                    e = x[j, 2] - xi2
                    if p0 > 0.0:
                        a = min_image(a, p0)
                    if p1 > 0.0:
                        b = min_image(b, p1)
                    if p2 > 0.0:
                        e = min_image(e, p2)
                    cut = ri + radius[j]
                    dd = a * a + b * b + e * e
                    if dd < cut * cut:
                        # insertion into the sorted prefix (rows are short)
                        q = k - 1
                        while q >= 0 and tmpd[q] > dd:
                            tmpd[q + 1] = tmpd[q]
                            tmp[q + 1] = tmp[q]
                            q -= 1
                        tmpd[q + 1] = dd
                        tmp[q + 1] = j
                        k += 1
    return k


@jit
def split_rows(row, n_chunks):
    """Row boundaries, shape (n_chunks + 1,), that give each chunk about equal pair work."""
    n = row.shape[0] - 1
    bounds = np.empty(n_chunks + 1, dtype=np.int64)
    total = row[n] + n
    bounds[0] = 0
    acc = 0
    c = 1
    for i in range(n):
        acc += row[i + 1] - row[i] + 1
        while c < n_chunks and acc * n_chunks >= c * total:
            bounds[c] = i + 1
            c += 1
    while c <= n_chunks:
        bounds[c] = n
        c += 1
    bounds[n_chunks] = n
    return bounds


def _make_list_builder(parallel):
    """Build the serial or the chunk-parallel list builder from one source."""
    loop = prange if parallel else range
    deco = jit_parallel if parallel else jit

    def build(x, radius, alive, skin, old_row, old_nbr, old_hist, period, origin, n_chunks):
        n = x.shape[0]
        rmax = 0.0
        for i in range(n):
            if alive[i]:
                rmax = max(rmax, radius[i])
        lo, cs, nc = _cell_grid(x, alive, 2.0 * rmax + skin, period, origin)
        n0 = nc[0]
        n1 = nc[1]
        n2 = nc[2]
        ncell = n0 * n1 * n2
        cell = np.empty(n, dtype=np.int64)
        count = np.zeros(ncell + 1, dtype=np.int64)
        for i in range(n):
            if alive[i]:
                c0 = min(max(int((x[i, 0] - lo[0]) / cs[0]), 0), n0 - 1)
                c1 = min(max(int((x[i, 1] - lo[1]) / cs[1]), 0), n1 - 1)
                c2 = min(max(int((x[i, 2] - lo[2]) / cs[2]), 0), n2 - 1)
                c = (c2 * n1 + c1) * n0 + c0
                cell[i] = c
                count[c + 1] += 1
            else:
                cell[i] = -1
        max_occ = 0
        for c in range(ncell):
            max_occ = max(max_occ, count[c + 1])
            count[c + 1] += count[c]
        start = count.copy()
        order = np.empty(n, dtype=np.int64)
        for i in range(n):
            c = cell[i]
            if c >= 0:
                order[start[c]] = i
                start[c] += 1
        # rows split into chunks of about equal work (by the old list); each chunk scans its
        # rows into its own segment of ``flat``; a segment that fills up is retried bigger
        bounds = split_rows(old_row, n_chunks)  # an empty old list: equal row counts
        rowcnt = np.zeros(n, dtype=np.int64)
        used = np.zeros(n_chunks, dtype=np.int64)
        seg = np.empty(n_chunks + 1, dtype=np.int64)
        grow = 1
        while True:
            seg[0] = 0
            for c in range(n_chunks):
                est = old_row[bounds[c + 1]] - old_row[bounds[c]]
                seg[c + 1] = seg[c] + grow * (est + est // 4 + 4 * (bounds[c + 1] - bounds[c]) + 16)
            flat = np.empty(seg[n_chunks], dtype=np.int32)
            for c in loop(n_chunks):
                # one row has at most 27 * max_occ candidates
                tmp = np.empty(27 * max_occ + 1, dtype=np.int32)
                tmpd = np.empty(27 * max_occ + 1)
                mc = seg[c]
                for i in range(bounds[c], bounds[c + 1]):
                    k = _scan_row(
                        i, tmp, tmpd, x, radius, alive, skin, cell, count, order, nc, period
                    )
                    if mc + k > seg[c + 1]:
                        mc = -1
                        break
                    for q in range(k):
                        flat[mc + q] = tmp[q]
                    mc += k
                    rowcnt[i] = k
                used[c] = mc - seg[c] if mc >= 0 else -1
            ok = True
            for c in range(n_chunks):
                if used[c] < 0:
                    ok = False
            if ok:
                break
            grow *= 2
        row = np.empty(n + 1, dtype=np.int64)
        row[0] = 0
        for i in range(n):
            row[i + 1] = row[i] + rowcnt[i]
        m = row[n]
        nbr = np.empty(m, dtype=np.int32)
        hw = old_hist.shape[1]
        hist = np.zeros((m, hw))
        for c in loop(n_chunks):
            src = seg[c]
            dst = row[bounds[c]]
            for q in range(used[c]):
                nbr[dst + q] = flat[src + q]
            # carry histories: same owner (the lower index), same partner
            for i in range(bounds[c], bounds[c + 1]):
                o0 = old_row[i]
                o1 = old_row[i + 1]
                if o0 == o1:
                    continue
                for p in range(row[i], row[i + 1]):
                    j = nbr[p]
                    for q in range(o0, o1):
                        if old_nbr[q] == j:
                            for a in range(hw):
                                hist[p, a] = old_hist[q, a]
                            break
        return row, nbr, hist

    build.__name__ = "build_list_parallel" if parallel else "build_list_serial"
    build.__qualname__ = build.__name__
    return deco(build)


build_list_serial = _make_list_builder(False)
build_list_parallel = _make_list_builder(True)


@jit
def permute_pairs(row, nbr, hist, inv):
    """The half list in a new particle order: old particle ``i`` becomes ``inv[i]``.

    Each pair moves to the row of its new lower index; where that swaps the two particles the
    history is negated (all columns: tangential elongation and rolling torque are both odd in
    the exchange of i and j). Returns ``(row, nbr, hist)``; rows are not sorted by distance
    until the next rebuild.
    """
    n = row.shape[0] - 1
    new_row = np.zeros(n + 1, dtype=np.int64)
    for i in range(n):
        for k in range(row[i], row[i + 1]):
            new_row[min(inv[i], inv[nbr[k]]) + 1] += 1
    for i in range(n):
        new_row[i + 1] += new_row[i]
    fill = new_row[:-1].copy()
    m = nbr.shape[0]
    hw = hist.shape[1]
    new_nbr = np.empty(m, dtype=np.int32)
    new_hist = np.empty((m, hw))
    for i in range(n):
        a = inv[i]
        for k in range(row[i], row[i + 1]):
            b = inv[nbr[k]]
            sign = 1.0
            if b < a:
                owner, partner, sign = b, a, -1.0
            else:
                owner, partner = a, b
            p = fill[owner]
            fill[owner] += 1
            new_nbr[p] = partner
            for q in range(hw):
                new_hist[p, q] = sign * hist[k, q]
    return new_row, new_nbr, new_hist


@jit
def build_half_list(x, radius, alive, skin, old_row, old_nbr, old_hist, period, origin):
    """Build the half neighbour list (CSR layout) and carry the pair histories over.

    Parameters
    ----------
    x : ndarray, shape (N, 3)
        Positions [m].
    radius : ndarray, shape (N,)
        Radii [m].
    alive : ndarray of uint8, shape (N,)
        0 removed (empty row), 1 mobile, 2 fixed (pairs of two fixed particles are not
        listed).
    skin : float
        Verlet skin [m]: pairs closer than ``r_i + r_j + skin`` are listed.
    old_row : ndarray of int64, shape (N + 1,)
        Previous row offsets: row i is ``old_nbr[old_row[i]:old_row[i + 1]]``.
    old_nbr : ndarray of int32, shape (M_old,)
        Previous partner indices.
    old_hist : ndarray, shape (M_old, H)
        Previous contact histories (H = 3: tangential elongation [m]; H = 6: plus the EPSD
        rolling torque [N m]).
    period, origin : ndarray, shape (3,)
        Period [m] of each axis (0: not periodic) and the periodic domain's lower bound [m];
        positions must already be wrapped into ``[origin, origin + period)``.

    Returns
    -------
    row : ndarray of int64, shape (N + 1,)
    nbr : ndarray of int32, shape (M,)
    hist : ndarray, shape (M, H)
        New offsets, partners (each row sorted by distance) and histories. The result does not
        depend on how the rows are split: :func:`build_list_parallel` with ``n_chunks`` chunks
        (one thread each) builds the same list.
    """
    return build_list_serial(x, radius, alive, skin, old_row, old_nbr, old_hist, period, origin, 1)


def _make_wall_candidates(parallel):
    """Build the serial or the parallel wall-candidate pass from one source."""
    loop = prange if parallel else range
    deco = jit_parallel if parallel else jit

    def _wall_candidates(x, radius, alive, margin, wall_kind, wall_f, wall_hist):
        """Bit mask of the walls each particle may touch before the next rebuild.

        A particle moves at most ``margin`` (half the skin) between rebuilds, so walls farther than
        ``r + margin`` need not be tested until then; their histories are cleared here.

        Parameters
        ----------
        x : ndarray, shape (N, 3)
            Positions [m].
        radius : ndarray, shape (N,)
            Radii [m].
        alive : ndarray of uint8, shape (N,)
            State flags (only mobile particles, 1, get candidates).
        margin : float
            Search margin [m].
        wall_kind : ndarray of int64, shape (n_walls,)
            Wall kinds (at most 63 walls).
        wall_f : ndarray, shape (n_walls, WALL_FLOATS)
            Wall parameters.
        wall_hist : ndarray, shape (N, n_walls, 3)
            Per-particle wall tangential histories [m], cleared in place for non-candidates.

        Returns
        -------
        ndarray of int64, shape (N,)
            Bit ``w`` set where wall ``w`` is a candidate.
        """
        n = x.shape[0]
        nw = wall_kind.shape[0]
        mask = np.zeros(n, dtype=np.int64)
        for i in loop(n):
            mobile = alive[i] == MOBILE  # removed and fixed particles touch no wall
            bits = 0
            for w in range(nw):
                near = False
                if mobile:
                    d = wall_geometry(
                        wall_kind[w], wall_f, w, x[i, 0], x[i, 1], x[i, 2], radius[i] + margin
                    )
                    near = d[0] > 0.0
                if near:
                    bits |= 1 << w
                else:
                    # write only where needed: whist is N x n_walls x 3 doubles
                    nonzero = False
                    for a in range(wall_hist.shape[2]):
                        if wall_hist[i, w, a] != 0.0:
                            nonzero = True
                    if nonzero:
                        for a in range(wall_hist.shape[2]):
                            wall_hist[i, w, a] = 0.0
            mask[i] = bits
        return mask

    _wall_candidates.__name__ = "wall_candidates_parallel" if parallel else "wall_candidates"
    _wall_candidates.__qualname__ = _wall_candidates.__name__
    return deco(_wall_candidates)


wall_candidates = _make_wall_candidates(False)
wall_candidates_parallel = _make_wall_candidates(True)
