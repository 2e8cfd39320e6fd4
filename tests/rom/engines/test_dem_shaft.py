"""rom/engines/dem_shaft.py, shaft_setup.py, shaft_post.py: the shaft demonstrator in dem_core (walls, reductions, run, solver)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

import dem_core as dc
from rom.case import Case, CaseError, ChristmasTree, Cylinder, OperatingPoint, ShaftGeometry
from rom.case.defaults import demonstrator_case, tube_case
from rom.engines.dem_shaft import (
    ReductionError,
    ShaftReduction,
    SteadyCriterion,
    beverloo_size_factor,
    default_reduced_case,
    internals_clearance,
    run_shaft,
    shaft_simulation,
)
from rom.engines.dem_tube import contact_law
from rom.engines.fem_run import profile_grid
from rom.engines.shaft_post import _first_steady
from rom.measured import builtin_material
from rom.sweeps.solvers import get_solver

#: the tiny test reduction: 43 mm spheres, a 4 d periodic slab (about 800 particles)
TINY = ShaftReduction(coarse=3.0, depth_d=4.0)


def tiny_case(opening_m: float = 0.30) -> Case:
    """A scaled-down shaft with all internals; the 0.3 m slot holds 7 scaled diameters."""
    geo = ShaftGeometry(
        height_m=0.9, width_m=0.5, depth_m=0.3, fill_height_m=0.7, hopper_outlet_width_m=0.3,
        cylinders=(Cylinder(-0.13, 0.45, 0.06), Cylinder(0.13, 0.45, 0.06)),
        christmas_tree=ChristmasTree(0.06, 0.08, 0.10), level_offset_m=0.05, gas_inlets=(),
    )  # fmt: skip
    return Case(
        "tiny_shaft",
        geo,
        builtin_material("dr_pellet"),
        OperatingPoint(opening_m, discharge_model="beverloo_slot"),
    )


def _outside(geo: ShaftGeometry, x: np.ndarray) -> np.ndarray:
    hw = np.vectorize(geo.half_width_at)(np.maximum(x[:, 2], 0.0))
    return (np.abs(x[:, 0]) > hw) | (internals_clearance(geo, x[:, 0], x[:, 2]) < 0.0)


def test_walls_and_fill_come_from_the_case_geometry():
    case = tiny_case(0.25)
    s = shaft_simulation(case, TINY)
    sim, geo = s.simulation, case.geometry
    assert s.wall_names == (
        "left wall", "right wall", "left hopper panel", "right hopper panel", "left slide plate",
        "right slide plate", "slide gate", "cylinder 0", "cylinder 1", "tree left face",
        "tree right face", "tree base",
    )  # fmt: skip
    assert s.gate_index == 6 and sim.array("wall_active")[6] == 1
    x, r = sim.array("x"), sim.array("radius")
    assert 400 < len(x) < 1500
    np.testing.assert_allclose(2.0 * r, 3.0 * 0.0143)
    # clear of every wall and internal, inside the slab
    hw = np.vectorize(geo.half_width_at)(x[:, 2])
    assert np.all(np.abs(x[:, 0]) + r < hw)
    assert np.all(internals_clearance(geo, x[:, 0], x[:, 2]) > r)
    assert np.all((x[:, 1] > 0.0) & (x[:, 1] < s.slab_depth_m))
    assert s.slab_depth_m == pytest.approx(4.0 * 3.0 * 0.0143)
    # contact times scaled with the particle size, friction and restitution kept
    mat = case.material
    laws = [replace(contact_law(c), collision_time_s=3.0 * c.collision_time_s)
            for c in (mat.contact_pp, mat.contact_pw)]  # fmt: skip
    assert sim.dt == pytest.approx(dc.time_step(laws, dc.Numerics(steps_per_collision=20)))
    # the fill count holds the fill height at the material porosity
    area = 0.5 * 0.7 - 0.1 * geo.hopper_height_m - 2 * math.pi * 0.03**2 - 0.5 * 0.1 * 0.08
    v = math.pi / 6.0 * (3.0 * 0.0143) ** 3
    assert s.n_inserted == pytest.approx(area * s.slab_depth_m * (1 - 0.421) / v, rel=0.02)
    # plates at the full opening: no slide plates, front and back plates instead
    s2 = shaft_simulation(tiny_case(0.30), replace(TINY, front_back="plates"))
    assert "left slide plate" not in s2.wall_names
    assert s2.wall_names[-2:] == ("front plate", "back plate")


def test_reduction_errors_name_what_is_allowed():
    with pytest.raises(ReductionError, match="coarse = 0.5"):
        ShaftReduction(coarse=0.5)
    with pytest.raises(ReductionError, match="front_back"):
        ShaftReduction(front_back="glass")
    with pytest.raises(ReductionError, match="refill"):
        ShaftReduction(refill="sideways")
    with pytest.raises(ReductionError, match=r"thinner than 3 list cutoffs.*depth_d >= 3.9"):
        shaft_simulation(tiny_case(), replace(TINY, depth_d=3.0))
    with pytest.raises(ReductionError, match="scaled diameters"):
        shaft_simulation(demonstrator_case(), ShaftReduction(coarse=3.0))
    with pytest.raises(CaseError, match="ShaftGeometry"):
        shaft_simulation(tube_case(), TINY)
    assert issubclass(ReductionError, ValueError)


def test_default_reduced_case_opens_the_gates_and_beverloo_factor():
    case = default_reduced_case(demonstrator_case())
    assert case.operating.slide_opening_m == case.geometry.hopper_outlet_width_m == 0.2
    assert "fully open" in case.operating.sources[0][1] or "fully open" in str(
        case.operating.sources
    )
    assert beverloo_size_factor(0.2, 0.0143, 1.0) == 1.0
    f = beverloo_size_factor(0.2, 0.0143, 2.0)
    assert f == pytest.approx(((0.2 - 3 * 0.0143) / (0.2 - 1.5 * 0.0143)) ** 1.5)
    assert 0.0 < f < 1.0


def test_steady_detection_on_series():
    crit = SteadyCriterion(window_s=1.0, windows=3, tolerance=0.1)
    rates = np.array([30.0, 12.0, 10.5, 10.0, 9.8, 10.1])
    l1 = np.array([0.01, 0.05, 0.06, 0.06, 0.061, 0.059])
    assert _first_steady(rates, l1, crit) == 2
    assert _first_steady(rates[:4], l1[:4], crit) is None  # 12 vs 10 is outside 10 %
    assert _first_steady(rates[:4], l1[:4], replace(crit, tolerance=0.12)) == 1
    assert _first_steady(np.zeros(5), np.ones(5), crit) is None
    with pytest.raises(ValueError, match="windows >= 2"):
        SteadyCriterion(windows=1)


@pytest.fixture(scope="module")
def drained():
    """The tiny shaft without refill, 1 s after opening."""
    crit = SteadyCriterion(window_s=0.5, windows=2, tolerance=0.3)
    return run_shaft(tiny_case(), replace(TINY, refill="none"), sim_time_s=1.0, steady=crit)


@pytest.fixture(scope="module")
def snapshots(tmp_path_factory):
    """HDF5 file the refilled run writes its snapshots to."""
    return tmp_path_factory.mktemp("dem_shaft") / "snapshots.h5"


@pytest.fixture(scope="module")
def refilled(snapshots):
    """The tiny shaft with refill at the top, 1 s after opening."""
    crit = SteadyCriterion(window_s=0.5, windows=2, tolerance=0.3)
    return run_shaft(tiny_case(), TINY, sim_time_s=1.0, steady=crit, seed=3,
                     snapshot_path=snapshots, snapshot_every_s=0.5)  # fmt: skip


def test_mass_is_conserved_without_refill(drained):
    r = drained
    assert r.discharged_mass_kg > 0.1 * r.inserted_mass_kg
    assert r.discharged_mass_kg + r.bed_mass_kg == pytest.approx(r.inserted_mass_kg, rel=1e-12)
    assert r.n_escaped == 0
    assert r.mass_flow_kg_s > 0.0 and not r.jammed


def test_refill_keeps_every_particle_and_level_fluxes_match_the_outlet(refilled):
    r = refilled
    # every particle is in the bed or in flight: passages are counted, none is lost
    assert r.n_escaped == 0
    assert r.bed_mass_kg == pytest.approx(r.inserted_mass_kg, rel=0.1)
    assert r.discharged_mass_kg > 0.15 * r.inserted_mass_kg
    assert r.continuity_error < 0.25
    assert np.all(r.level_flux_kg_s > 0.0)
    assert r.discharge_kg_s == pytest.approx(r.mass_flow_kg_s * 0.3 / (4 * 3 * 0.0143))
    assert r.discharge_m3_s == pytest.approx(r.discharge_kg_s / r.bulk_density_kg_m3)
    assert 1500.0 < r.bulk_density_kg_m3 < 2500.0
    prov = r.provenance["inputs"]
    assert prov["reduction"] == {"depth_d": 4.0, "front_back": "periodic", "coarse": 3.0,
                                 "refill": "top"}  # fmt: skip
    assert prov["case_hash"] == tiny_case().hash and prov["seed"] == 3


def test_snapshots_carry_the_state_and_provenance(refilled, snapshots):
    import json

    import h5py

    with h5py.File(snapshots, "r") as f:
        groups = sorted(k for k in f if k.startswith("step_"))
        assert len(groups) == 2
        assert f[groups[-1]]["x"].shape == (refilled.n_particles, 3)
        prov = json.loads(f.attrs["provenance"])
    assert prov["inputs"]["reduction"]["coarse"] == 3.0


def test_profiles_on_the_fem_grid_finite_in_the_open_and_nan_in_internals(refilled):
    r = refilled
    geo = tiny_case().geometry
    np.testing.assert_array_equal(r.x_m, profile_grid(0.5 * geo.width_m))
    assert r.profiles_m_s.shape == (4, len(r.x_m))
    assert [name for name, _ in r.levels] == ["level_1", "level_2", "level_3", "level_4"]
    z = np.array([z for _, z in r.levels])[:, None] + 0.0 * r.x_m
    x = np.broadcast_to(r.x_m, z.shape)
    blocked = (internals_clearance(geo, x, z) < 0.0) | (x > np.vectorize(geo.half_width_at)(z))
    assert blocked[1].any()  # level 2 cuts the cylinders
    assert np.all(np.isnan(r.profiles_m_s[blocked]))
    open_ = r.profiles_m_s[~blocked]
    assert np.all(np.isfinite(open_)) and np.all(open_ > 0.0)
    assert r.n_particles > 400 and r.wall_s_per_simulated_s > 0.0


def test_solver_is_registered_and_validates_numerics():
    s = get_solver("dem_shaft")
    assert s.name == "dem_shaft"
    s.check_numerics({"depth_d": 4.0, "coarse": 2.0, "front_back": "plates", "sim_time_s": 3.0})
    with pytest.raises(ValueError, match="unknown numerics key 'dt'"):
        s.check_numerics({"dt": 1e-5})
    with pytest.raises(ValueError, match="must be float"):
        s.check_numerics({"coarse": 2})
    with pytest.raises(ValueError, match="front_back"):
        s.check_numerics({"front_back": "glass"})
    with pytest.raises(ValueError, match="sim_time_s"):
        s.check_numerics({"sim_time_s": -1.0})
    case = tiny_case()
    outs = {o.name: o.shape for o in s.outputs(case, {})}
    grids = s.grids(case, {})
    assert outs["profiles_m_s"] == (4, len(grids["x_m"]))
    np.testing.assert_array_equal(grids["x_m"], profile_grid(0.25))
    for name in ("discharge_m3_s", "rtd_mean_s", "rtd_cv", "steady_time_s", "n_particles"):
        assert outs[name] == ()
    with pytest.raises(CaseError, match="shaft"):
        s.outputs(tube_case(), {})


def test_solver_solve_gives_the_declared_outputs():
    s = get_solver("dem_shaft")
    case = tiny_case()
    nm = {"coarse": 3.0, "sim_time_s": 0.5, "window_s": 0.25, "windows": 2}
    s.check_numerics(nm)
    out = s.solve(case, nm, seed=5)
    for spec in s.outputs(case, nm):
        assert out.values[spec.name].shape == spec.shape, spec.name
    assert out.values["discharge_m3_s"] > 0.0 and out.values["n_particles"] > 400
    assert "coarse=3.0" in out.provenance["reduction"]


@pytest.mark.slow
def test_default_reduced_case_level_fluxes_are_continuous():
    """The default reduction on the demonstrator: level mass fluxes match the outlet flow.

    Measured: 0.020 over the three steady windows of a 5 s run (benchmarks/results/dem-shaft.md);
    this 2 s run averages the second window only, hence the wider 10 % bound.
    """
    r = run_shaft(default_reduced_case(demonstrator_case()), sim_time_s=2.0)
    assert not r.jammed and r.n_escaped == 0
    assert 10000 < r.n_particles < 16000
    assert r.continuity_error < 0.10
    assert np.all(np.isfinite(r.profiles_m_s[0]))


def test_cli_shaft_writes_profiles_and_provenance(tmp_path):
    import csv
    import json

    from click.testing import CliRunner

    from rom.cli.dem import dem

    path = tiny_case().save(tmp_path / "tiny.toml")
    out = tmp_path / "out"
    res = CliRunner().invoke(
        dem,
        ["shaft", "--case", str(path), "--coarse", "3", "--sim-time", "0.2", "--out", str(out),
         "--json", str(tmp_path / "s.json"), "--no-progress"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "particles" in res.output and "kg/s" in res.output
    rows = list(csv.DictReader((out / "profiles.csv").open()))
    assert len(rows) == 4 * len(profile_grid(0.25))
    assert {r["level"] for r in rows} == {"level_1", "level_2", "level_3", "level_4"}
    d = json.loads((tmp_path / "s.json").read_text())
    assert d["provenance"]["inputs"]["reduction"]["coarse"] == 3.0
    assert d["n_particles"] > 400 and d["mass_flow_kg_s"] > 0.0
    bad = CliRunner().invoke(dem, ["shaft", "--coarse", "5", "--no-progress"])
    assert bad.exit_code == 2 and "scaled diameters" in bad.output


def test_gas_through_the_side_inlets_of_the_shaft():
    """Coupled cold air: pressure falls from the inlets to the surface at about Ergun's rate,
    and is flat below the inlets, where the gas stands."""
    from rom.case import GasInlet
    from rom.physics.correlations import ergun_pressure_gradient

    base = tiny_case(0.30)
    geo = replace(base.geometry, gas_inlets=(GasInlet("left", 0.20, 0.25),
                                             GasInlet("right", 0.20, 0.25)))  # fmt: skip
    case = base.with_(geometry=geo, operating=replace(base.operating, gas_flow_m3_s=0.05))
    run = run_shaft(case, TINY, sim_time_s=0.3)
    assert run.gas_updates > 0 and run.gas_flow_m3_s == 0.05
    p = run.level_pressure_Pa  # levels from the top: 0.53, 0.45 (above the inlets), 0.19, 0.14
    assert 0.0 < p[0] < p[1] < p[2]
    assert abs(p[3] - p[2]) < 0.05 * p[2]
    mat, op = case.material, case.operating
    u0 = op.gas_flow_m3_s / (geo.width_m * geo.depth_m)
    ergun = float(ergun_pressure_gradient(u0, mat.effective_diameter_m, mat.bulk_porosity,
                                          op.gas_density_kg_m3, op.gas_viscosity_Pa_s))  # fmt: skip
    grad = (p[1] - p[0]) / (run.levels[0][1] - run.levels[1][1])
    assert 0.3 * ergun < grad < 3.0 * ergun, (grad, ergun)
    dry = run_shaft(base, TINY, sim_time_s=0.1)
    assert dry.gas_updates == 0 and not np.any(dry.level_pressure_Pa)


# ---- engines: the one post-processing of dem_core's stepping and of read-back samples --------
def _copy(s):  # type: ignore[no-untyped-def]
    from rom.engines.dem_shaft import ShaftSample

    return ShaftSample(s.time_s, s.step, s.x.copy(), s.v.copy(), s.alive.copy())


class _Recorder:
    """Wraps an engine and keeps copies of everything it gives the post-processing."""

    def __init__(self, inner) -> None:  # type: ignore[no-untyped-def]
        self.inner, self.name, self.seen = inner, inner.name, []

    def open(self):  # type: ignore[no-untyped-def]
        s, ok = self.inner.open()
        self.opened = (_copy(s), ok)
        return s, ok

    def samples(self):  # type: ignore[no-untyped-def]
        for s in self.inner.samples():
            self.seen.append(_copy(s))
            yield s

    def cost(self):  # type: ignore[no-untyped-def]
        self.steps = self.inner.cost()[2]
        return self.inner.cost()

    def gas_outputs(self):  # type: ignore[no-untyped-def]
        return self.inner.gas_outputs()


class _Replay:
    """An engine that replays recorded samples (as the LAMMPS backend replays its dump)."""

    name = "replay"

    def __init__(self, rec: _Recorder) -> None:
        self.rec = rec

    def open(self):  # type: ignore[no-untyped-def]
        return self.rec.opened

    def samples(self):  # type: ignore[no-untyped-def]
        yield from self.rec.seen

    def cost(self):  # type: ignore[no-untyped-def]
        return 1.0, 1.0, self.rec.steps

    def gas_outputs(self):  # type: ignore[no-untyped-def]
        return 0.0, None, 0


#: DemShaftRun fields that are costs or provenance (not results of the particles' motion)
COST_FIELDS = {"wall_s", "wall_s_per_simulated_s", "cpu_s_per_simulated_s", "steps_per_s",
               "provenance"}  # fmt: skip


def assert_same_results(a, b) -> None:  # type: ignore[no-untyped-def]
    """Every result field of two DemShaftRuns is identical (NaN equal to NaN)."""
    from dataclasses import fields

    for f in fields(a):
        if f.name in COST_FIELDS:
            continue
        va, vb = getattr(a, f.name), getattr(b, f.name)
        if isinstance(va, np.ndarray) or isinstance(va, float):
            np.testing.assert_array_equal(va, vb, err_msg=f.name)
        else:
            assert va == vb, f.name


def test_post_processing_consumes_any_engine_stream_identically(refilled):
    """run_shaft is DemCoreEngine + discharge_result (the ``refilled`` run again); a replay of
    its recorded samples through the same post-processing gives the identical result."""
    from rom.engines.dem_shaft import (
        DemCoreEngine,
        discharge_plan,
        discharge_result,
        run_provenance,
    )

    case, ref = tiny_case(), refilled
    crit = SteadyCriterion(window_s=0.5, windows=2, tolerance=0.3)
    setup = shaft_simulation(case, TINY, seed=3)
    plan = discharge_plan(1.0, crit, 0.02, setup.simulation.dt)
    prov = run_provenance(case, setup, plan, seed=3, threads=1, numerics=None, backend="dem_core")
    rec = _Recorder(DemCoreEngine(case, setup, plan))
    assert_same_results(discharge_result(case, setup, rec, plan, prov), ref)
    again = discharge_result(case, shaft_simulation(case, TINY, seed=3), _Replay(rec), plan,
                             run_provenance(case, setup, plan, seed=3, threads=1, numerics=None,
                                            backend="replay"))  # fmt: skip
    assert_same_results(again, ref)
    assert again.simulated_s == ref.simulated_s == len(rec.seen) * plan.steps * plan.dt_s
    assert ref.provenance["inputs"]["backend"] == "dem_core"
    assert again.provenance["inputs"]["backend"] == "replay"
    assert ref.discharged_mass_kg > 0.0
    rec.seen = rec.seen[:3]  # a stream that ends early (a truncated dump) is an error
    with pytest.raises(RuntimeError, match="the replay engine gave 3 of 50 samples"):
        discharge_result(case, shaft_simulation(case, TINY, seed=3), _Replay(rec), plan, prov)


def test_rolling_model_override_and_backend_arguments():
    s = shaft_simulation(tiny_case(), TINY, rolling_model="epsd")
    assert s.simulation.array("pp_law")[5] == 1.0 and np.all(
        s.simulation.array("wall_law")[:, 5] == 1.0
    )
    # the default is the law the LAMMPS backend runs (epsd); "constant" is the override
    assert shaft_simulation(tiny_case(), TINY).simulation.array("pp_law")[5] == 1.0
    s = shaft_simulation(tiny_case(), TINY, rolling_model="constant")
    assert s.simulation.array("pp_law")[5] == 0.0
    with pytest.raises(
        CaseError, match=r"rolling_model = 'sds' is not one of \('constant', 'epsd'\)"
    ):
        shaft_simulation(tiny_case(), TINY, rolling_model="sds")
    with pytest.raises(ValueError, match="backend = 'gpu' is not one of"):
        run_shaft(tiny_case(), TINY, backend="gpu")
    with pytest.raises(ValueError, match="ranks = 2: MPI ranks are for backend='lammps'"):
        run_shaft(tiny_case(), TINY, ranks=2)
    with pytest.raises(ValueError, match="not threads"):
        run_shaft(tiny_case(), TINY, backend="lammps", threads=2)
    with pytest.raises(ValueError, match="dump.case"):
        run_shaft(tiny_case(), TINY, backend="lammps", snapshot_path="x.h5")
    with pytest.raises(ValueError, match="sample_s"):
        run_shaft(tiny_case(), TINY, sim_time_s=0.1, sample_s=0.2)


@pytest.fixture(scope="module")
def long_refilled():
    """The tiny shaft with refill, long enough (8 s) for the surface tracers to leave (the DR
    pellets' clipped, overdamped normal law discharges slower than the unclipped one did: 5 s
    left 27 % of the tracers in the shaft)."""
    crit = SteadyCriterion(window_s=0.5, windows=2, tolerance=0.3)
    return run_shaft(tiny_case(), TINY, sim_time_s=8.0, steady=crit, seed=1)


def test_residence_times_are_timed_from_the_fill_height_and_flux_weighted(long_refilled):
    """The RTD is defined as the FEM's: from the case's fill height, weighted by the surface
    flux; the first version's number-weighted times from the opening are kept alongside."""
    r = long_refilled
    assert r.rtd_start_height_m == tiny_case().geometry.fill_height_m
    assert r.bed_height_m > r.rtd_start_height_m  # the clock starts below the settled surface
    t, w = np.asarray(r.rtd_times_s), np.asarray(r.rtd_weights)
    assert len(t) == len(w) > 20 and np.all(np.diff(t) >= 0.0) and np.all(t > 0.0)
    assert np.all(w >= 0.0) and w.sum() == pytest.approx(r.rtd_arrived_fraction)
    assert r.rtd_arrived_fraction >= 0.9 and r.rtd_number_arrived_fraction >= 0.9
    mean = float(np.sum(w * t) / w.sum())
    assert r.rtd_mean_s == pytest.approx(mean)
    cv = float(np.sqrt(np.sum(w * (t - mean) ** 2) / w.sum()) / mean)
    assert r.rtd_cv == pytest.approx(cv)
    # from a lower start, weighted towards the fast centre: shorter than from the opening
    assert r.rtd_mean_s < r.rtd_number_mean_s
    # steady plug-like flow: the mean is the hold-up time below the start height, within the
    # start-up transient (the gate opens on a bed at rest)
    assert 0.5 < r.rtd_mean_s * r.mass_flow_kg_s / (r.bed_mass_kg * r.rtd_start_height_m
                                                     / r.bed_height_m) < 1.5  # fmt: skip
