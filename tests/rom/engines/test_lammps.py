"""rom/engines/lammps/: export of dem_core cases to LAMMPS, and (slow, with lammps) the runs.

The default tests need no LAMMPS: they check the deck (laws, walls, regions, timeline) and the
reader. Tests marked ``lammps`` run LAMMPS through the ``lammps`` package and are skipped
without it (``python -m pip install "lammps[mpi]"``, or its site-packages on PYTHONPATH).
"""

from __future__ import annotations

import math
import re
from dataclasses import replace

import numpy as np
import pytest

import dem_core as dc
import rom.engines.lammps as dl
import rom.engines.lammps.rigs as rigs
from dem_core.observables import DescentProfile
from dem_core.walls import wall_table
from rom.case.defaults import tube_case
from rom.engines.dem_tube import contact_law, tube_simulation
from rom.engines.lammps.deck import _law_from_array
from rom.engines.settle import SettleProtocol

HAVE_LAMMPS = dl.lammps_available()
needs_lammps = pytest.mark.skipif(not HAVE_LAMMPS, reason='needs lammps: pip install "lammps[mpi]"')

LAW = dc.ContactParameters(friction=0.5, collision_time_s=2e-3, restitution=0.5)


@pytest.fixture(scope="module")
def tube():
    case = tube_case("wood_12", 0.106)
    return case, tube_simulation(case, fill_height_m=0.04, seed=3)


def _floats(line: str) -> list[float]:
    """The numbers of a command, up to a region's ``side`` keyword."""
    words = line.split(" side ")[0].split()
    return [float(t) for t in words if re.fullmatch(r"-?[0-9.]+(e-?[0-9]+)?", t)]


def test_regions_of_each_wall_kind():
    tab = wall_table(
        [
            dc.Plane(point_m=(0, 0, 1), normal=(0, 0, -1)),
            dc.Box(lo_m=(0, 0, 0), hi_m=(1, 2, 3)),
            *dc.cylinder((0.0, 0.1, 0.5), (0, 1, 0), 0.05, 0.3),
            dc.cone((0, 0, 0.2), (0, 0, -1), 0.1, 0.05),
            dc.RevolvedSegment(s0_m=0.0, rho0_m=0.05, s1_m=0.0, rho1_m=0.2),
            dc.rectangle((0, 0.5, 0), (1, 0, 0), (0, 1, 0), 0.2, 0.5),
            dc.ConvexPolygon(vertices_m=((-0.1, 0, 0), (-0.4, 0, 0.3), (-0.4, 1, 0.3), (-0.1, 1, 0))),
        ],
        LAW,
    )  # fmt: skip
    reg = [dl.wall_region(f"r{k}", int(tab.kind[k]), tab.floats[k], "w") for k in range(7)]
    assert reg[0] == "region r0 plane 0.0 0.0 1.0 0.0 0.0 -1.0 side in units box"
    assert reg[1] == "region r1 block 0.0 1.0 0.0 2.0 0.0 3.0 side out units box"
    # horizontal cylinder along y: centre (x, z), axial range, both ends open (a shell)
    assert reg[2].startswith("region r2 cylinder y 0.0 0.5 0.05 0.1 0.4")
    assert reg[2].endswith("side in open 1 open 2 units box")
    # cone opening downwards from z = 0.2 to radius 0.05 at z = 0.1: lower end is the wide one
    assert _floats(reg[3])[-4:] == pytest.approx([0.05, 0.0, 0.1, 0.2])
    # flat annulus: a cone of height 1e-8 of its radius, inner radius at the lower end
    lo_r, hi_r, lo, hi = _floats(reg[4])[-4:]
    assert (lo_r, hi_r, hi) == (0.05, 0.2, 0.0) and lo == pytest.approx(
        -0.2 * dl.DISC_HEIGHT_FRACTION
    )
    # horizontal rectangle: the zlo face of a prism (face 5 kept)
    assert "open 5" not in reg[5] and reg[5].count("open") == 5
    x0, x1, y0, y1, z0, _, xy, xz, yz = _floats(reg[5])
    assert (x0, x1, y0, y1, z0, xy, xz, yz) == pytest.approx((-0.2, 0.2, 0.0, 1.0, 0.0, 0, 0, 0))
    # inclined hopper panel spanning y: the xlo face (1) from (-0.1, z=0) tilted to x = -0.4
    assert "open 1" not in reg[6]
    x0, _, y0, y1, z0, z1, xy, xz, yz = _floats(reg[6])
    assert (x0, y0, y1, z0, z1, xy, xz, yz) == pytest.approx((-0.1, 0, 1, 0, 0.3, 0, -0.3, 0))


def test_unsupported_walls_are_refused_with_the_reason():
    tilted = wall_table([dc.RevolvedSegment(axis=(1, 1, 0), rho0_m=0.1, rho1_m=0.1)], LAW)
    with pytest.raises(dl.LammpsError, match="not a coordinate axis"):
        dl.wall_region("a", int(tilted.kind[0]), tilted.floats[0], "wall 0")
    tri = wall_table([dc.ConvexPolygon(vertices_m=((0, 0, 0), (1, 0, 0), (0, 1, 0)))], LAW)
    with pytest.raises(dl.LammpsError, match="not a parallelogram"):
        dl.wall_region("a", int(tri.kind[0]), tri.floats[0], "wall 0")
    skew = wall_table([dc.ConvexPolygon(vertices_m=((0, 0, 0), (0, 1, 1), (0, 2, 3), (0, 1, 2)))],
                      LAW)  # fmt: skip
    with pytest.raises(dl.LammpsError, match="horizontal edge"):
        dl.wall_region("a", int(skew.kind[0]), skew.floats[0], "wall 0")


def test_walls_and_laws_round_trip(tube):
    _, setup = tube
    sim = setup.simulation
    walls = dl.walls_from_simulation(sim)
    tab = wall_table(walls, LAW)
    np.testing.assert_array_equal(tab.kind, sim.array("wall_kind"))
    np.testing.assert_array_equal(tab.floats, sim.array("wall_f"))
    for law in (LAW, dc.ContactParameters(0.6, 4e-3, 0.45, 0.3, 0.2, "epsd", 0.25)):
        back = _law_from_array(law.as_array())
        np.testing.assert_allclose(back.as_array(), law.as_array(), rtol=1e-12)
    epsd = dl.with_rolling_model(sim, "epsd")
    assert epsd.array("pp_law")[5] == 1.0 and np.all(epsd.array("wall_law")[:, 5] == 1.0)
    np.testing.assert_array_equal(epsd.array("x"), sim.array("x"))
    assert epsd.dt == sim.dt and epsd.skin == pytest.approx(sim.skin)
    with pytest.raises(dl.LammpsError, match="'constant' or 'epsd'"):
        dl.with_rolling_model(sim, "viscous")


def test_deck_carries_the_engine_law_step_and_skin(tube, tmp_path):
    case, setup = tube
    sim = setup.simulation
    settle = SettleProtocol(1e-6, collapse_steps=100, check_steps=50, max_steps=200)
    deck = dl.export_simulation(
        sim, tmp_path, n_samples=3, sample_steps=20, settle=settle, gate_index=setup.gate_index
    )
    text = deck.input_path.read_text()
    pp, pw = contact_law(case.material.contact_pp), contact_law(case.material.contact_pw)
    m = float(sim.array("mass")[0])
    r = float(sim.array("radius")[0])
    pair = next(ln for ln in text.splitlines() if ln.startswith("pair_coeff 1 1"))
    kn, gn, kt, gt, mu, k_roll, g_roll, mu_r = _floats(pair)[2:]
    assert kn == pytest.approx(pp.normal_stiffness(m / 2.0), rel=1e-12)
    assert gn == pytest.approx(pp.damping_rate(), rel=1e-12)
    assert (kt / kn, gt, mu, mu_r) == pytest.approx((pp.stiffness_ratio, 0.0, pp.friction, 0.2))
    assert k_roll == pytest.approx(2.25 * kn * 0.2**2)
    # dashpot: eta_r of critical for the reduced rolling inertia, per R*^2
    i_r = 0.5 * 1.4 * m * r * r
    assert g_roll == pytest.approx(
        0.3 * 2.0 * math.sqrt(i_r * k_roll * (r / 2) ** 2) / (r / 2) ** 2
    )
    wall = next(ln for ln in text.splitlines() if ln.startswith("fix w0t1"))
    assert _floats(wall)[0] == pytest.approx(pw.normal_stiffness(m), rel=1e-12)  # m* = m
    assert f"timestep {sim.dt!r}" in text and f"neighbor {sim.skin!r} bin" in text
    assert "damping mass_velocity" in pair and "rolling sds" in wall
    # the gate region leaves at the step after the settle loop, before the first snapshot
    lines = text.splitlines()
    g = setup.gate_index
    assert f'variable dw{g} equal "{dl.WALL_AWAY_M!r}*(step>=v_kopen)"' in lines
    assert next(ln for ln in lines if ln.startswith(f"region w{g} ")).endswith(
        f"move NULL NULL v_dw{g}"
    )
    k_open = lines.index("variable kopen equal $(step+1)")
    first_dump = next(i for i, ln in enumerate(lines) if ln.startswith("write_dump"))
    assert lines.index("label settled") < k_open < first_dump
    runs = [ln for ln in lines if ln.startswith("run ")]
    assert runs == ["run 100 post no"] + ["run 50 pre no post no"] + ["run 20 pre no post no"] * 3
    assert "variable kcheck loop 4" in lines  # max_steps / check_steps checks, as dem_core
    # the default rolling model is the one LAMMPS runs: no model note; wood (e >= 0.3) unclipped
    assert not any("rolling: engine model" in n for n in deck.notes)
    assert "limit_damping" not in pair
    data = (tmp_path / dl.DATA_NAME).read_text()
    assert f"{sim.n_particles} atoms" in data
    assert deck.total_mass_kg == pytest.approx(float(np.sum(sim.array("mass"))))


def test_gate_window_becomes_an_unfix_at_its_step(tmp_path):
    sim = dc.Simulation(
        radius_m=[0.005], density_kg_m3=1000.0, positions_m=[[0, 0, 0.1]], contact_pp=LAW,
        contact_pw=LAW, walls=[dc.slide_gate(dc.Plane(), 0.0105)],
        numerics=dc.Numerics(time_step_s=1e-4), removal_box_m=((-1, -1, -1), (1, 1, 1)),
    )  # fmt: skip
    deck = dl.export_simulation(sim, tmp_path, n_samples=2, sample_steps=100)
    lines = deck.input_path.read_text().splitlines()
    runs = [ln for ln in lines if ln.startswith("run ")]
    assert runs == ["run 100 pre yes post no", "run 100 pre no post no"]
    # the engine drops the wall from the forces of step 105 on (105 dt >= 0.0105 s)
    assert f'variable dw0 equal "{dl.WALL_AWAY_M!r}*((step>=105))"' in lines
    with pytest.raises(dl.LammpsError, match="not a wall index"):
        dl.export_simulation(sim, tmp_path, n_samples=1, sample_steps=1,
                             settle=SettleProtocol(1e-6, 1, 1, 1), gate_index=1)  # fmt: skip
    sim.set_external_force([[0.0, 0.0, 1e-3]])
    with pytest.raises(dl.LammpsError, match="external forces"):
        dl.export_simulation(sim, tmp_path, n_samples=1, sample_steps=1)


def _write_dump(path, rows) -> None:
    """A LAMMPS custom text dump: rows of (step, [(id, mass, z, vz), ...])."""
    with open(path, "w") as f:
        for step, atoms in rows:
            f.write(f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ATOMS\n{len(atoms)}\n")
            f.write("ITEM: BOX BOUNDS ff ff ff\n-1 1\n-1 1\n-1 1\n")
            f.write("ITEM: ATOMS id type radius mass x y z vx vy vz\n")
            for i, m, z, vz in atoms:
                f.write(f"{i} 1 0.01 {m} 0.1 0 {z} 0 0 {vz}\n")


def test_reader_gives_engine_observables(tmp_path):
    """Hand-written dumps: discharged mass = lost particles + particles below the outlet;
    with refill (periodic z) the particles that left or wrapped round are summed."""
    deck = dl.LammpsDeck(tmp_path, 1e-3, 0, 10, 2, 3.0, (), {})
    _write_dump(deck.dump_path, [
        (10, [(1, 1.0, 0.5, -0.1), (2, 1.0, 0.2, -0.2), (3, 1.0, 0.1, -0.3)]),
        (20, [(1, 1.0, 0.4, -0.1), (2, 1.0, 0.1, -0.2), (3, 1.0, -0.1, -0.3)]),
        (30, [(1, 1.0, 0.3, -0.1), (3, 1.0, -0.3, -0.3)]),
    ])  # fmt: skip
    prof = DescentProfile([0.3], [0.1], 0.05, 0.0)
    run = dl.read_run(deck, 0.0, profile=prof)
    np.testing.assert_allclose(run.mass_flow.time_s, [0.01, 0.02, 0.03])
    np.testing.assert_allclose(run.mass_flow.mass_kg, [0.0, 1.0, 2.0])
    assert run.mass_flow.rate_kg_s() == pytest.approx(100.0)
    assert run.n_particles == 3 and run.open_time_s == pytest.approx(0.01)
    assert prof.n_snapshots == 2 and 0.1 < prof.velocity_m_s()[0, 0] < 0.3
    np.testing.assert_allclose(run.exit_time_s, [np.nan, 0.02, 0.01])
    per = dl.LammpsDeck(tmp_path, 1e-3, 0, 10, 2, 3.0, (), {}, None, 1.0)
    _write_dump(per.dump_path, [
        (10, [(1, 1.0, 0.5, -0.1), (2, 1.0, 0.2, -0.2), (3, 1.0, 0.1, -0.3)]),
        (20, [(1, 1.0, 0.4, -0.1), (2, 1.0, 0.1, -0.2), (3, 1.0, 0.05, -0.3)]),
        (30, [(1, 1.0, 0.3, -0.1), (3, 1.0, 0.9, -0.3)]),  # 2 lost, 3 wrapped to the top
    ])  # fmt: skip
    run = dl.read_run(per, 0.0)
    np.testing.assert_allclose(run.mass_flow.mass_kg, [0.0, 0.0, 2.0])
    np.testing.assert_allclose(run.exit_time_s, [np.nan, 0.02, 0.02])


def test_missing_lammps_names_the_install_command(monkeypatch):
    import builtins

    real = builtins.__import__

    def no_lammps(name, *a, **k):
        if name == "lammps":
            raise ImportError("No module named 'lammps'")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_lammps)
    with pytest.raises(dl.LammpsUnavailableError, match=re.escape('pip install "lammps[mpi]"')):
        dl.import_lammps()
    assert not dl.lammps_available()


# ---- the shaft read back into the same DemShaftRun (no LAMMPS needed) ------------------------
def _fake_lammps(case, red, seed: int):  # type: ignore[no-untyped-def]
    """A ``run_deck`` stand-in that plays the deck with dem_core on the same bed and writes
    what LAMMPS writes: the dump (full precision, shuffled atom order, ids ``k + 1``) and the
    log lines the reader parses (OPEN with the kinetic energy, Loop time of each run, DONE)."""
    import rom.engines.dem_shaft as ds

    def run_deck(deck, *, ranks=1, progress=None, poll_s=0.5):  # type: ignore[no-untyped-def]
        setup = ds.shaft_simulation(case, red, seed=seed)
        plan = ds.discharge_plan(deck.n_samples * deck.sample_steps * deck.dt_s + 1e-12,
                                 ds.SteadyCriterion(window_s=1e9), deck.sample_steps * deck.dt_s,
                                 deck.dt_s)  # fmt: skip
        plan = replace(plan, n_windows=1, per_window=deck.n_samples, steps=deck.sample_steps)
        eng = ds.DemCoreEngine(case, setup, plan)
        sim = setup.simulation
        mass, r = sim.array("mass"), sim.array("radius")
        order = np.random.default_rng(0).permutation(len(mass))
        log = ["LAMMPS (fake)", "Loop time of 9.0 on 1 procs for 2958 steps with 776 atoms"]
        with open(deck.dump_path, "w") as f:

            def dump(s) -> None:  # type: ignore[no-untyped-def]
                k = order[s.alive[order]]
                f.write(f"ITEM: TIMESTEP\n{s.step}\nITEM: NUMBER OF ATOMS\n{len(k)}\n")
                f.write("ITEM: BOX BOUNDS ff pp pp\n-1 1\n-1 1\n-1 1\n")
                f.write("ITEM: ATOMS id type radius mass x y z vx vy vz\n")
                cols = np.column_stack([k + 1, np.ones(len(k)), r[k], mass[k], s.x[k], s.v[k]])
                np.savetxt(f, cols, fmt=["%d", "%d"] + ["%.17g"] * 8)

            first, _ = eng.open()
            et, er = sim.kinetic_energy()
            log.append(f"OPEN step={first.step} time={first.time_s} kepp={(et + er) / len(mass)!r}")
            dump(first)
            for s in eng.samples():
                dump(s)
                log.append(
                    f"Loop time of 0.5 on 2 procs for {deck.sample_steps} steps with 7 atoms"
                )
        (deck.directory / dl.LOG_NAME).write_text("\n".join([*log, "DONE"]) + "\n")
        return 1.0

    return run_deck


def test_shaft_read_back_gives_the_dem_core_run(tmp_path, monkeypatch):
    """The LAMMPS path (export, settle protocol, dump read back by atom id, log parsed) fed with
    dem_core's own trajectory gives the identical DemShaftRun; its provenance names the
    backend, version, deck and ranks; the cost is LAMMPS's loop time of the discharge."""
    from test_dem_shaft import TINY, assert_same_results, tiny_case

    import rom.engines.dem_shaft as ds

    case = tiny_case()
    crit = ds.SteadyCriterion(window_s=0.1, windows=2, tolerance=0.5)
    ref = ds.run_shaft(case, TINY, sim_time_s=0.2, steady=crit, seed=2)
    # the shaft rig looks both up in its own module
    monkeypatch.setattr(rigs, "run_deck", _fake_lammps(case, TINY, 2))
    monkeypatch.setattr(rigs, "lammps_version", lambda: {"lammps": 20250722, "package": "fake"})
    got = ds.run_shaft(case, TINY, sim_time_s=0.2, steady=crit, seed=2, backend="lammps",
                       lammps_dir=tmp_path, ranks=2)  # fmt: skip
    assert isinstance(got, ds.DemShaftRun)
    assert_same_results(got, ref)
    assert got.discharged_mass_kg > 0.0 and got.provenance["inputs"]["settled"]
    inp = got.provenance["inputs"]
    assert inp["backend"] == "lammps" and inp["reduction"] == ref.provenance["inputs"]["reduction"]
    assert inp["lammps"]["deck"] == str((tmp_path / dl.INPUT_NAME).resolve())
    assert inp["lammps"]["ranks"] == 2 and inp["lammps"]["lammps"] == 20250722
    # both backends run the same rolling law by default; the clipped DR law is noted
    assert not any("rolling: engine model" in n for n in inp["lammps"]["notes"])
    assert any("limit_damping" in n for n in inp["lammps"]["notes"])
    n = ref.simulated_s / ref.provenance["inputs"]["dt_s"]
    assert got.wall_s_per_simulated_s == pytest.approx(0.5 * 10 / ref.simulated_s)
    assert got.cpu_s_per_simulated_s == pytest.approx(2.0 * got.wall_s_per_simulated_s)
    assert got.steps_per_s == pytest.approx(n / 5.0)
    deck = (tmp_path / dl.INPUT_NAME).read_text()
    assert "kepp=$(v_kepp:%.10g)" in deck and deck.count("write_dump") == 11
    with pytest.raises(dl.LammpsError, match="no gas-solid coupling"):
        dl.shaft_discharge_lammps(case.with_(operating=replace(case.operating,
                                                               gas_flow_m3_s=0.01)), tmp_path)  # fmt: skip


def test_shaft_backend_without_lammps_names_the_install_command(monkeypatch, tmp_path):
    import builtins

    from click.testing import CliRunner
    from test_dem_shaft import TINY, tiny_case

    import rom.engines.dem_shaft as ds
    from rom.cli.dem import dem

    real = builtins.__import__

    def no_lammps(name, *a, **k):  # type: ignore[no-untyped-def]
        if name == "lammps":
            raise ImportError("No module named 'lammps'")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_lammps)
    with pytest.raises(dl.LammpsUnavailableError, match=re.escape('pip install "lammps[mpi]"')):
        ds.run_shaft(tiny_case(), TINY, backend="lammps", lammps_dir=tmp_path)
    assert not (tmp_path / dl.INPUT_NAME).exists()  # refused before anything is exported
    path = tiny_case().save(tmp_path / "tiny.toml")
    res = CliRunner().invoke(dem, ["shaft", "--case", str(path), "--coarse", "3", "--backend",
                                   "lammps", "--sim-time", "0.1", "--no-progress"])  # fmt: skip
    assert res.exit_code == 1 and 'pip install "lammps[mpi]"' in res.output
    res = CliRunner().invoke(dem, ["shaft", "--mpi-ranks", "2", "--no-progress"])
    assert res.exit_code == 2 and "--mpi-ranks is for --backend lammps" in res.output


# ---- with LAMMPS ---------------------------------------------------------------------------
def _frictionless(law: dc.ContactParameters) -> dc.ContactParameters:
    return replace(law, friction=0.0, rolling_friction=0.0)


def _agree_after(sim: dc.Simulation, directory, steps: int, ranks: int = 1) -> tuple[float, ...]:
    """Run ``sim`` in LAMMPS and in dem_core; (largest move, |dx| max, |dv| max)."""
    x0 = np.array(sim.array("x"))
    deck = dl.export_simulation(sim, directory, n_samples=1, sample_steps=steps)
    dl.run_deck(deck, ranks=ranks)
    snap = list(dl.read_snapshots(deck))[-1]
    sim.run(steps)
    ids = snap.columns["id"].astype(int) - 1
    dx = snap.x - sim.array("x")[ids]
    pbox = sim.array("pbox")
    for a in range(3):
        if pbox[0, a] > 0.0:  # compare periodic coordinates modulo the period
            dx[:, a] -= pbox[0, a] * np.round(dx[:, a] / pbox[0, a])
    assert len(ids) == sim.n_particles
    moved = float(np.abs(sim.array("x") - x0).max())
    return moved, float(np.abs(dx).max()), float(np.abs(snap.v - sim.array("v")[ids]).max())


@pytest.mark.slow
@needs_lammps
@pytest.mark.parametrize("ranks", [1, 2])
def test_frictionless_bed_follows_dem_core_step_by_step(tube, tmp_path, ranks):
    """Normal law, wall geometry (tube shell, annulus with its rim, gate disc), gate removal and
    integration are the same: 200 steps of a falling, colliding bed agree to round-off."""
    _, setup = tube
    sim = dl.with_contact_laws(setup.simulation, _frictionless)
    sim.set_wall_window(setup.gate_index, 0.0, 100 * sim.dt)
    moved, dx, dv = _agree_after(sim, tmp_path, 200, ranks)
    assert moved > 1e-3  # the bed did fall and collide
    assert dx < 1e-8 and dv < 1e-5


@pytest.mark.slow
@needs_lammps
def test_shaft_walls_follow_dem_core_step_by_step(tmp_path):
    """The reduced demonstrator (hopper panels and tree faces as prism faces, horizontal
    cylinders, the gate, periodic depth and height): 800 frictionless steps agree to round-off."""
    ds = pytest.importorskip("rom.engines.dem_shaft")
    from rom.case.defaults import demonstrator_case

    case = ds.default_reduced_case(demonstrator_case())
    setup = ds.shaft_simulation(case, ds.ShaftReduction(coarse=3.0))
    sim = dl.with_contact_laws(setup.simulation, _frictionless)
    assert sim.array("pbox")[0, 1] > 0 and sim.array("pbox")[0, 2] > 0
    moved, dx, dv = _agree_after(sim, tmp_path, 800)
    assert sim.contacts().walls > 10 and moved > 0.01
    assert dx < 1e-9 and dv < 1e-9


@pytest.mark.slow
@needs_lammps
def test_sliding_sphere_rolls_at_five_sevenths(tmp_path):
    """Friction, tangential spring and the wall law: a sphere launched sliding on a plane ends
    up rolling at 5/7 of its speed (solid sphere, no rolling resistance); the undamped
    tangential spring makes the speed beat about that value the same way in both codes."""
    law = dc.ContactParameters(
        friction=0.6, collision_time_s=4e-3, restitution=0.45, stiffness_ratio=0.3
    )
    r = 0.006
    sim = dc.Simulation(
        radius_m=[r], density_kg_m3=750.0, positions_m=[[0, 0, r - 1e-5]],
        velocities_m_s=[[0.1, 0, 0]], contact_pp=law, contact_pw=law, walls=[dc.Plane()],
        removal_box_m=((-1, -1, -1), (1, 1, 1)),
    )  # fmt: skip
    deck = dl.export_simulation(sim, tmp_path, n_samples=40, sample_steps=50)
    dl.run_deck(deck)
    v_lmp = np.array([s.v[0, 0] for s in dl.read_snapshots(deck)])
    v_dem = [sim.array("v")[0, 0]]
    for _ in range(40):
        sim.run(50)
        v_dem.append(sim.array("v")[0, 0])
    assert np.mean(v_dem[10:]) == pytest.approx(0.1 * 5 / 7, rel=0.01)
    assert np.ptp(v_dem[10:]) > 0.005  # the beat is there ...
    np.testing.assert_allclose(v_lmp, v_dem, atol=2e-4)  # ... and the same in both


@pytest.mark.slow
@needs_lammps
def test_tube_discharge_lammps_matches_dem_core(tmp_path):
    """Same bed, law, step and protocol: the same settled bed (within 1 d) and discharge rate
    within 15 % (single runs of this bed scatter by 5-9 % over seeds: benchmarks/results/
    lammps.md)."""
    from rom.engines.dem_tube import tube_discharge

    case = tube_case("wood_12", 0.106)
    kw = {"fill_height_m": 0.12, "transient_s": 0.3, "measure_s": 0.6, "seed": 1}
    ref = tube_discharge(case, **kw)
    lmp = dl.tube_discharge_lammps(case, tmp_path, **kw)
    assert lmp.n_particles == ref.n_particles
    assert lmp.bed_mass_kg == pytest.approx(ref.bed_mass_kg, rel=1e-12)
    assert lmp.bed_height_m == pytest.approx(ref.bed_height_m, abs=case.material.d50_m)
    assert lmp.mass_flow_kg_s == pytest.approx(ref.mass_flow_kg_s, rel=0.15)
    assert lmp.averaged_over_s == pytest.approx(ref.averaged_over_s, rel=1e-6)


@pytest.mark.slow
@needs_lammps
def test_rough_wall_particles_are_frozen_with_infinite_mass(tmp_path):
    """Fixed (rough-wall) particles: never moved, infinite mass for the pair damping, no
    contacts among themselves; a frictionless heap dropped on a rough patch agrees."""
    from dem_core.insertion import rough_wall_particles

    r = 0.003
    patch = dc.rectangle((0.0, 0.0, 0.0), (1, 0, 0), (0, 1, 0), 0.03, 0.03)
    fx = rough_wall_particles(patch, 2 * r, np.random.default_rng(1))
    g = np.arange(-0.02, 0.021, 2.4 * r)
    gx, gy = np.meshgrid(g, g)
    mob = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, 3 * r)])
    mob = np.vstack([mob, mob + [1.2 * r, 1.2 * r, 2.4 * r]])
    x = np.vstack([mob, fx])
    law = dc.ContactParameters(friction=0.0, collision_time_s=1e-3, restitution=0.5)
    sim = dc.Simulation(
        radius_m=np.full(len(x), r), density_kg_m3=2500.0, positions_m=x, contact_pp=law,
        contact_pw=law, walls=[dc.Plane(point_m=(0, 0, -r))], fixed=np.arange(len(x)) >= len(mob),
        removal_box_m=((-1, -1, -1), (1, 1, 1)),
    )  # fmt: skip
    deck = dl.export_simulation(sim, tmp_path, n_samples=1, sample_steps=1500)
    assert deck.n_mobile_types == 1 and "fix freeze fixed freeze" in deck.input_path.read_text()
    dl.run_deck(deck)
    snaps = list(dl.read_snapshots(deck))
    sim.run(1500)
    c = snaps[-1].columns
    ids = c["id"].astype(int) - 1
    frozen = c["type"] == 2
    np.testing.assert_allclose(
        snaps[-1].x[frozen], x[ids[frozen]], rtol=0, atol=1e-13
    )  # never moved
    assert np.abs(snaps[-1].x - sim.array("x")[ids]).max() < 1e-9
    assert np.abs(snaps[-1].v - sim.array("v")[ids]).max() < 1e-7
    assert np.abs(x[: len(mob), 2] - sim.array("x")[: len(mob), 2]).max() > r  # it fell
    run = dl.read_run(deck, -10.0)
    assert run.n_particles == len(mob) and deck.total_mass_kg == pytest.approx(
        float(sim.array("mass")[: len(mob)].sum())
    )


@pytest.mark.slow
@needs_lammps
def test_shaft_in_lammps_gives_the_same_result_type(tmp_path):
    """The tiny shaft without refill settled, opened and drained in LAMMPS: a DemShaftRun whose
    mass balance closes exactly (every passage counted once, lost atoms included), with exits
    timed after the opening, downward profiles on the four levels and the backend recorded."""
    from test_dem_shaft import TINY, tiny_case

    import rom.engines.dem_shaft as ds

    case = tiny_case()
    crit = ds.SteadyCriterion(window_s=0.25, windows=2, tolerance=0.5)
    run = ds.run_shaft(case, replace(TINY, refill="none"), sim_time_s=0.5, steady=crit,
                       backend="lammps", lammps_dir=tmp_path)  # fmt: skip
    assert isinstance(run, ds.DemShaftRun) and run.profiles_m_s.shape == (4, len(run.x_m))
    assert run.discharged_mass_kg > 0.05 * run.inserted_mass_kg
    assert run.discharged_mass_kg + run.bed_mass_kg == pytest.approx(run.inserted_mass_kg,
                                                                     rel=1e-12)  # fmt: skip
    assert run.n_escaped == 0 and run.mass_flow_kg_s > 0.0 and np.nanmean(run.profiles_m_s) > 0.0
    inp = run.provenance["inputs"]
    assert inp["backend"] == "lammps" and inp["settled"] and inp["lammps"]["ranks"] == 1
    assert inp["lammps"]["lammps"] >= 20230208 and (tmp_path / dl.DUMP_NAME).exists()
    assert 0.0 < run.simulated_s <= 0.5 and run.wall_s_per_simulated_s > 0.0
    with pytest.raises(dl.LammpsError, match="sample_s"):
        dl.shaft_discharge_lammps(case, tmp_path, sim_time_s=0.1, sample_s=0.2)


@pytest.mark.slow
@needs_lammps
def test_shaft_lammps_agrees_with_dem_core_on_the_tiny_shaft(tmp_path):
    """The tiny shaft (776 spheres) with the same law in both codes (DR pellets without rolling
    resistance: LAMMPS has no constant-torque model), same bed, step and protocol: discharge,
    residence times and profiles agree within the seed-to-seed scatter. Measured over 4 seeds
    of 8 s (benchmarks/results/lammps-shaft.md): flow 40.96 +- 0.71 (dem_core) and 42.07 +-
    0.31 kg/s (LAMMPS), RTD mean 3.05 +- 0.11 and 3.01 +- 0.10 s, profile RMS difference of the
    seed means 0.007-0.011 m/s on levels of 0.24-0.35 m/s; single runs differ more."""
    from test_dem_shaft import TINY, tiny_case

    import rom.engines.dem_shaft as ds

    case = tiny_case()
    mat = case.material
    law = {
        k: replace(getattr(mat, k), rolling_resistance=0.0) for k in ("contact_pp", "contact_pw")
    }
    case = case.with_(material=replace(mat, **law))
    crit = ds.SteadyCriterion(window_s=0.5, windows=3, tolerance=0.15)
    kw = {"sim_time_s": 5.0, "steady": crit, "seed": 0}
    ref = ds.run_shaft(case, TINY, **kw)
    lmp = ds.run_shaft(case, TINY, backend="lammps", lammps_dir=tmp_path, **kw)
    assert ref.steady and lmp.steady and not lmp.jammed
    assert lmp.n_particles == ref.n_particles
    assert lmp.bed_height_m == pytest.approx(
        ref.bed_height_m, abs=ref.provenance["inputs"]["diameter_m"]
    )
    assert lmp.mass_flow_kg_s == pytest.approx(ref.mass_flow_kg_s, rel=0.10)
    assert lmp.rtd_arrived_fraction > 0.9 and ref.rtd_arrived_fraction > 0.9
    assert lmp.rtd_mean_s == pytest.approx(ref.rtd_mean_s, rel=0.10)
    assert abs(lmp.rtd_cv - ref.rtd_cv) < 0.08
    rms = np.sqrt(np.nanmean((lmp.profiles_m_s - ref.profiles_m_s) ** 2, axis=1))
    assert np.all(rms < 0.03), rms
    assert lmp.continuity_error < 0.05 and ref.continuity_error < 0.05
