"""Each dem_core kernel against the NumPy reference in naive.py, on small random systems."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import naive  # noqa: E402

import dem_core as dc  # noqa: E402
from dem_core._kernels import contact as kc  # noqa: E402
from dem_core._kernels import neighbors as kn  # noqa: E402
from dem_core._kernels import step as ks  # noqa: E402

PP = dc.ContactParameters(
    friction=0.4, collision_time_s=1e-3, restitution=0.6, stiffness_ratio=0.3, rolling_friction=0.1
)
PW = dc.ContactParameters(friction=0.7, collision_time_s=1.4e-3, restitution=0.5)
NO_PERIOD = (np.zeros(3), np.zeros(3))


def _walls():
    """One wall of every kind, placed so that particles in [0, 0.1]^3 touch several."""
    return [
        dc.Plane(point_m=(0.0, 0.0, 0.0), normal=(0.0, 0.0, 1.0)),
        dc.Plane(point_m=(0.1, 0.0, 0.0), normal=(-1.0, 0.2, 0.0)),
        dc.ConvexPolygon(
            vertices_m=((0.0, 0.05, 0.0), (0.05, 0.05, 0.0), (0.06, 0.05, 0.05), (0.0, 0.05, 0.06))
        ),
        dc.Box(lo_m=(0.02, 0.02, 0.02), hi_m=(0.04, 0.03, 0.05)),
        dc.RevolvedSegment(
            axis_point_m=(0.07, 0.07, 0.0),
            axis=(0.1, 0.0, 1.0),
            s0_m=0.01,
            rho0_m=0.012,
            s1_m=0.08,
            rho1_m=0.004,
        ),
    ]


def _random_system(rng, n=40, box=0.1):
    radius = rng.uniform(0.004, 0.007, n)
    x = rng.uniform(0.0, box, (n, 3))
    # no centre inside the solid box of _walls() (no defined normal there)
    inside = np.all((x > (0.02, 0.02, 0.02)) & (x < (0.04, 0.03, 0.05)), axis=1)
    x[inside, 2] = 0.08
    v = rng.normal(0.0, 0.3, (n, 3))
    w = rng.normal(0.0, 30.0, (n, 3))
    return radius, x, v, w


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_wall_geometry_matches_reference(seed):
    rng = np.random.default_rng(seed)
    walls = _walls()
    table = dc.walls.wall_table(walls, PW)
    pts = rng.uniform(-0.01, 0.11, (300, 3))
    n_contacts = 0
    for k in range(len(walls)):
        for p in pts:
            r = 0.012
            d, nx, ny, nz = kc.wall_geometry(table.kind[k], table.floats, k, p[0], p[1], p[2], r)
            dref, nref = naive.wall_overlap(int(table.kind[k]), table.floats[k], p, r)
            if not np.all(np.isfinite(nref)):
                continue  # centre inside the solid box: no defined normal
            if dref > 0.0:
                n_contacts += 1
                assert d == pytest.approx(dref, abs=1e-12)
                np.testing.assert_allclose([nx, ny, nz], nref, atol=1e-9)
            else:
                assert d <= 1e-12
    assert n_contacts > 100  # the comparison really exercised contacts


def _empty_list(n):
    return np.zeros(n + 1, np.int64), np.zeros(0, np.int32), np.zeros((0, 3))


def _pairs(row, nbr):
    """``{(i, j): slot}`` of a CSR half list."""
    return {(i, int(nbr[p])): p for i in range(len(row) - 1) for p in range(row[i], row[i + 1])}


def test_neighbour_list_and_history_carry_over():
    rng = np.random.default_rng(3)
    radius, x, _, _ = _random_system(rng, n=120)
    alive = np.ones(len(x), dtype=np.uint8)
    alive[5] = 0
    skin = 0.002
    row, nbr, hist = kn.build_half_list(x, radius, alive, skin, *_empty_list(len(x)), *NO_PERIOD)
    got = _pairs(row, nbr)
    ref = {p for p in naive.neighbour_pairs(x, radius, skin) if 5 not in p}
    assert set(got) == ref and len(ref) > 50
    assert len(got) == len(nbr)  # no duplicates
    assert not np.any(hist)
    # rows are sorted by distance (touching pairs first)
    for i in range(len(x)):
        d = [np.linalg.norm(x[i] - x[j]) for j in nbr[row[i] : row[i + 1]]]
        assert d == sorted(d)
    # tag histories, move the particles a little, rebuild: every surviving pair keeps its tag
    for (i, j), p in got.items():
        hist[p] = (i, j, 1.0)
    x2 = x + rng.normal(0.0, 0.002, x.shape)
    row2, nbr2, hist2 = kn.build_half_list(x2, radius, alive, skin, row, nbr, hist, *NO_PERIOD)
    kept = 0
    for (i, j), p in _pairs(row2, nbr2).items():
        if (i, j) in got:
            assert tuple(hist2[p]) == (i, j, 1.0)
            kept += 1
        else:
            assert not np.any(hist2[p])
    assert kept > 20


@pytest.mark.parametrize("n_chunks", [2, 3])
def test_chunked_list_build_equals_serial(n_chunks):
    """The chunk-parallel builder gives the serial list, histories included, also when its
    per-chunk segments overflow (first build: no old list to size them) and are retried."""
    rng = np.random.default_rng(11)
    radius, x, _, _ = _random_system(rng, n=150)
    alive = np.ones(len(x), dtype=np.uint8)
    alive[7] = 0
    skin = 0.003
    row, nbr, hist = kn.build_half_list(x, radius, alive, skin, *_empty_list(len(x)), *NO_PERIOD)
    row_p, nbr_p, hist_p = kn.build_list_parallel(
        x, radius, alive, skin, *_empty_list(len(x)), *NO_PERIOD, n_chunks
    )
    assert np.array_equal(row, row_p) and np.array_equal(nbr, nbr_p)
    hist[:] = rng.normal(size=hist.shape)
    x2 = x + rng.normal(0.0, 0.003, x.shape)
    ref = kn.build_half_list(x2, radius, alive, skin, row, nbr, hist, *NO_PERIOD)
    got = kn.build_list_parallel(x2, radius, alive, skin, row, nbr, hist, *NO_PERIOD, n_chunks)
    for a, b in zip(ref, got, strict=True):
        assert np.array_equal(a, b)
    assert np.count_nonzero(ref[2]) > 30  # histories were really carried
    nw_table = dc.walls.wall_table(_walls(), PW)
    wh = rng.normal(size=(len(x), len(_walls()), 3))
    wh2 = wh.copy()
    m1 = kn.wall_candidates(x2, radius, alive, 0.001, nw_table.kind, nw_table.floats, wh)
    m2 = kn.wall_candidates_parallel(x2, radius, alive, 0.001, nw_table.kind, nw_table.floats, wh2)
    assert np.array_equal(m1, m2) and np.array_equal(wh, wh2) and np.count_nonzero(m1) > 10


def _kernel_forces(x, v, w, radius, mass, hist_dict, whist_dict, table, dt, n_chunks, law, hw):
    n = len(x)
    alive = np.ones(n, dtype=np.uint8)
    skin = 0.001
    row0, nbr0, _ = _empty_list(n)
    row, nbr, hist = kn.build_half_list(
        x, radius, alive, skin, row0, nbr0, np.zeros((0, hw)), *NO_PERIOD
    )
    slots = _pairs(row, nbr)
    for key, p in slots.items():
        hist[p] = hist_dict.get(key, 0.0)
    nw = len(table.kind)
    whist = np.zeros((n, nw, hw))
    for (i, k), h in whist_dict.items():
        whist[i, k] = h
    wmask = kn.wall_candidates(x, radius, alive, 0.5 * skin, table.kind, table.floats, whist)
    buf = ks.chunk_buffer(n_chunks, n)
    bounds = ks.split_rows(row, n_chunks)
    active = np.ones(nw, dtype=np.uint8)
    for c in range(n_chunks):
        ks.force_rows(
            bounds[c],
            bounds[c + 1],
            c,
            True,
            dt,
            x,
            v,
            w,
            radius,
            mass,
            0.4 * mass * radius**2,
            alive,
            row,
            nbr,
            hist,
            wmask,
            whist,
            table.kind,
            table.floats,
            table.law,
            active,
            law.as_array(),
            np.zeros((2, 3)),
            buf,
        )
    hist_out = {key: hist[p].copy() for key, p in slots.items()}
    total = buf.sum(axis=0)
    return total[:, :3], total[:, 3:6], hist_out, whist


PP_EPSD = dc.ContactParameters(
    friction=0.4,
    collision_time_s=1e-3,
    restitution=0.6,
    stiffness_ratio=0.3,
    rolling_friction=0.1,
    rolling_model="epsd",
    rolling_damping_ratio=0.4,
)


@pytest.mark.parametrize(("n_chunks", "law"), [(1, PP), (3, PP), (2, PP_EPSD)])
def test_contact_forces_match_reference(n_chunks, law):
    rng = np.random.default_rng(4)
    radius, x, v, w = _random_system(rng, n=60)
    mass = 2500.0 * 4.0 / 3.0 * math.pi * radius**3
    dt = 1e-5
    walls = _walls()
    epsd = law.rolling_model == "epsd"
    hw = 6 if epsd else 3
    wall_law = PP_EPSD if epsd else PW
    table = dc.walls.wall_table(walls, wall_law)
    # prior histories, some large enough to hit the Coulomb cap (and the rolling cap)
    ref_pairs = [
        (i, j)
        for i in range(len(x))
        for j in range(i + 1, len(x))
        if np.linalg.norm(x[i] - x[j]) < radius[i] + radius[j]
    ]
    scales = np.array([2e-5] * 3 + [1e-5] * 3)[:hw]
    hist = {p: rng.normal(0.0, 1.0, hw) * scales for p in ref_pairs}
    wlist = [(int(table.kind[k]), table.floats[k], table.law[k]) for k in range(len(walls))]
    whist = {}
    for i in range(len(x)):
        for k, (kind, row, _) in enumerate(wlist):
            if naive.wall_overlap(kind, row, x[i], radius[i])[0] > 0:
                whist[(i, k)] = rng.normal(0.0, 1.0, hw) * scales
    assert len(ref_pairs) > 10 and len(whist) > 5
    pad = {k: np.concatenate([hv, np.zeros(6 - hw)]) for k, hv in hist.items()}
    wpad = {k: np.concatenate([hv, np.zeros(6 - hw)]) for k, hv in whist.items()}
    f_ref, t_ref, h_ref, wh_ref = naive.forces(
        x, v, w, radius, mass, law.as_array(), pad, wlist, wpad, dt
    )
    f, t, h, wh = _kernel_forces(x, v, w, radius, mass, hist, whist, table, dt, n_chunks, law, hw)
    scale = np.abs(f_ref).max()
    np.testing.assert_allclose(f, f_ref, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(t, t_ref, rtol=0, atol=1e-10 * np.abs(t_ref).max())
    for p, href in h_ref.items():
        np.testing.assert_allclose(h[p], href[:hw], rtol=1e-12, atol=1e-20)
    for (i, k), href in wh_ref.items():
        np.testing.assert_allclose(wh[i, k], href[:hw], rtol=1e-12, atol=1e-20)
    if epsd:  # the rolling torque was really exercised
        assert np.abs(t).max() > 0 and any(np.any(hv[3:] != 0) for hv in h.values())
    # pairs in the list but not touching have their history cleared
    for p, hv in h.items():
        if p not in h_ref:
            assert not np.any(hv)


def test_time_loop_matches_reference_integrator():
    """Simulation.run (lists, rebuilds, gate switching) against naive velocity Verlet."""
    rng = np.random.default_rng(5)
    n = 25
    radius = rng.uniform(0.004, 0.006, n)
    x = rng.uniform(0.01, 0.09, (n, 3))
    v = rng.normal(0.0, 1.0, (n, 3))
    w = rng.normal(0.0, 50.0, (n, 3))
    walls = _walls()
    walls[0] = dc.slide_gate(walls[0], 0.0031)
    numerics = dc.Numerics(steps_per_collision=20, skin_fraction=0.1)
    sim = dc.Simulation(
        radius_m=radius,
        density_kg_m3=2500.0,
        positions_m=x,
        velocities_m_s=v,
        angular_velocities_rad_s=w,
        contact_pp=PP,
        contact_pw=PW,
        walls=walls,
        numerics=numerics,
        gravity_m_s2=(0.0, 3.0, -9.81),
    )
    table = dc.walls.wall_table(walls, PW)
    wlist = [(int(table.kind[k]), table.floats[k], table.law[k]) for k in range(len(walls))]
    mass = sim.array("mass").copy()
    state = {
        "x": x.copy(),
        "v": v.copy(),
        "w": w.copy(),
        "radius": radius,
        "mass": mass,
        "inertia": sim.array("inertia").copy(),
    }
    f0, t0, _, _ = naive.forces(x, v, w, radius, mass, PP.as_array(), {}, wlist, {}, sim.dt)
    state["force"] = f0 + mass[:, None] * np.array([0.0, 3.0, -9.81])
    state["torque"] = t0
    n_steps = 400
    windows = [(wl.active_from_s, wl.active_until_s) for wl in walls]
    naive.run(state, wlist, PP.as_array(), np.array([0.0, 3.0, -9.81]), sim.dt, n_steps, windows)
    sim.run(n_steps)
    assert sim.n_rebuilds > 2
    np.testing.assert_allclose(sim.array("x"), state["x"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(sim.array("v"), state["v"], rtol=0, atol=1e-6)
    np.testing.assert_allclose(sim.array("w"), state["w"], rtol=0, atol=1e-4)


def test_parallel_build_matches_serial():
    rng = np.random.default_rng(6)
    n = 300
    x = np.stack(np.meshgrid(*[np.arange(0.005, 0.095, 0.0105)] * 3), -1).reshape(-1, 3)[:n]
    x = x + rng.uniform(-5e-4, 5e-4, x.shape)
    common = {
        "radius_m": np.full(n, 0.005),
        "density_kg_m3": 2500.0,
        "positions_m": x,
        "velocities_m_s": rng.normal(0, 0.5, (n, 3)),
        "contact_pp": PP,
        "contact_pw": PW,
        "walls": _walls()[:2],
    }
    ser = dc.Simulation(**common, numerics=dc.Numerics(threads=1))
    par = dc.Simulation(**common, numerics=dc.Numerics(threads=2))
    ser.run(300)
    par.run(300)
    assert ser.contacts().pairs > 10
    np.testing.assert_allclose(par.array("x"), ser.array("x"), rtol=0, atol=1e-12)
    np.testing.assert_allclose(par.array("v"), ser.array("v"), rtol=0, atol=1e-8)


def test_periodic_neighbour_list_uses_minimum_image():
    rng = np.random.default_rng(9)
    n = 150
    radius = rng.uniform(0.003, 0.005, n)
    x = rng.uniform(0.0, 0.06, (n, 3))
    period = np.array([0.06, 0.0, 0.06])
    alive = np.ones(n, dtype=np.uint8)
    skin = 0.002
    row, nbr, _ = kn.build_half_list(x, radius, alive, skin, *_empty_list(n), period, np.zeros(3))
    ref = naive.neighbour_pairs(x, radius, skin, period)
    assert set(_pairs(row, nbr)) == ref
    assert len(ref) > len(naive.neighbour_pairs(x, radius, skin)) + 10  # images really counted


def test_morton_key_interleaves_the_cell_bits():
    from dem_core.simulation import _morton_key

    def brute(a, b, c):
        return sum(
            (((a >> q) & 1) << (3 * q))
            | (((b >> q) & 1) << (3 * q + 1))
            | (((c >> q) & 1) << (3 * q + 2))
            for q in range(21)
        )

    cells = np.random.default_rng(0).integers(0, 2**21, (300, 3)).astype(np.uint64)
    keys = _morton_key(cells)
    assert [int(k) for k in keys] == [brute(*map(int, c)) for c in cells]


@pytest.mark.skipif(bool(os.environ.get("NUMBA_DISABLE_JIT")), reason="already the interpreted run")
def test_kernels_also_pass_interpreted():
    """The kernel tests of this module pass with NUMBA_DISABLE_JIT=1 (the kernels as plain
    Python/NumPy): the compiled-only tricks in them (unsigned indices, tuples of law
    scalars, ``_nrt=False``) must not change what the code means."""
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", __file__],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    assert " passed" in proc.stdout and "failed" not in proc.stdout
