"""fem_core benchmark: demonstrator solid-flow and gas solves at three mesh sizes.

Times the default BFI demonstrator case (DR pellets, 106 mm opening, imposed discharge) through
``rom.engines.fem_bridge`` at three element sizes: meshing (gmsh, uncached), the solid solve (Anderson-
accelerated Picard) with the lithostatic and, with ``--feedback``, the solved yield pressure,
and the gas solve at 1200 m3/h. Prints a markdown section (machine, load, DOFs, iterations,
LU factorisations, seconds); ``--out FILE`` appends it to a results file (the project's
convention: ``benchmarks/results/fem.md``; current figures go to docs/validation.md through benchmarks/results/*.json).

    .venv/bin/python benchmarks/bench_fem.py --sizes 0.1 0.07 0.05 [--feedback] [--out FILE]

``--convergence adaptive`` instead runs the mesh-convergence study of the descent profiles on
solution-adapted meshes (``fem_core.adapt``): one adaptive sequence from the ``--start-size``
mesh, ``--cycles`` remeshings marking ``--fraction`` of the elements, every solve converged to
``--tolerance``; per mesh the relative L2 difference of the four level profiles (fixed 25 mm
grid, points inside internals excluded) from the previous mesh, the largest pointwise
difference over the peak, and the observed order from successive differences.

    .venv/bin/python benchmarks/bench_fem.py --convergence adaptive --cycles 3 [--out FILE]

``--demonstrator MATERIAL`` instead solves the demonstrator at the material's rig operating
point (``rom.case.defaults.demonstrator_case``) and over the band of the assumed geometry values
(:data:`DEMONSTRATOR_BAND`), and tabulates the front-plate peaks on levels 3 and 4 against the
measured DR-pellet peaks (11.5 mm/s); ``--speed [--base-tree DIR]`` times the default solve here
and in a baseline worktree, alternating, in one run.

    .venv/bin/python benchmarks/bench_fem.py --demonstrator dr_pellet [--json FILE]
    .venv/bin/python benchmarks/bench_fem.py --speed --base-tree /work/base-fem --repeats 2

``--sweep SPEC`` instead solves the solid flow of every sample of a dataset spec (default:
the main job's ``datasets/specs/default_fem.toml``, 64 samples) with the ``--yield-pressure``
model, one after the other in this process: per sample converged yes/no, Picard iterations,
LU factorisations, solid seconds and the continuity error between the evaluation levels
(``--json FILE`` keeps the rows; ``--set NAME=VALUE`` overrides a ``SolidNumerics`` field).

    .venv/bin/python benchmarks/bench_fem.py --sweep datasets/specs/default_fem.toml \
        --yield-pressure solved [--json FILE] [--set anderson_depth=8] [--out FILE]
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
# run as a script, sys.path[0] is benchmarks/: make the repository's packages importable
sys.path.insert(0, str(HERE.parent))
from fem_core import (  # noqa: E402
    GasNumerics,
    MeshOptions,
    SolidNumerics,
    build_mesh,
    solve_gas,
    solve_solid,
)
from fem_core.adapt import INDICATORS, AdaptSettings, solve_solid_adaptive  # noqa: E402
from fem_core.post import VelocityEvaluator, descent_profile  # noqa: E402
from rom.case.defaults import demonstrator_case  # noqa: E402
from rom.engines.fem_bridge import fem_inputs  # noqa: E402
from rom.engines.fem_run import profile_grid  # noqa: E402

#: The dynamic gas trial of D2.3: 1200 m3/h.
GAS_FLOW_M3_S = 1200.0 / 3600.0


def _git_commit() -> str:
    try:
        out = subprocess.run(
            ["git", "-C", str(HERE.parent), "rev-parse", "--short=12", "HEAD"],
            capture_output=True, text=True, check=True,
        )  # fmt: skip
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def run(sizes: list[float], feedback: bool) -> str:
    inputs = fem_inputs(demonstrator_case())
    q_gas = GAS_FLOW_M3_S / inputs.depth_m
    rows = []
    modes = (False, True) if feedback else (False,)
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as cache:
        for h in sizes:
            mesh_opts = MeshOptions(h)
            t = time.perf_counter()
            mesh = build_mesh(inputs.domain, mesh_opts, cache_dir=cache)
            t_mesh = time.perf_counter() - t
            gas = solve_gas(
                inputs.domain, inputs.bed, inputs.gas, q_gas,
                GasNumerics(mesh=mesh_opts, cache_dir=cache),
            )  # fmt: skip
            for fb in modes:
                num = SolidNumerics(mesh=mesh_opts, cache_dir=cache, pressure_feedback=fb)
                solid = solve_solid(inputs.domain, inputs.solid, num)
                rows.append(
                    f"| {h:.3f} | {mesh.t.shape[1]} | {t_mesh:.2f} | "
                    f"{'solved' if fb else 'lithostatic'} | {solid.dofs} | "
                    f"{solid.iterations} | {solid.system.factorisations} | "
                    f"{solid.seconds_per_iteration:.3f} | {solid.wall_s:.1f} | {gas.dofs} | "
                    f"{gas.iterations} | {gas.wall_s:.2f} | {os.getloadavg()[0]:.1f} |"
                )
                print(rows[-1], flush=True)
    load1 = os.getloadavg()[0]
    head = [
        f"## fem_core demonstrator solves ({datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M}"
        f" UTC, git {_git_commit()})",
        "",
        f"Machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}; load average {load0:.1f} at start, "
        f"{load1:.1f} at end (other jobs share the cores: treat times as upper bounds).",
        "Command: `.venv/bin/python benchmarks/bench_fem.py --sizes "
        + " ".join(f"{h:g}" for h in sizes)
        + (" --feedback`" if feedback else "`"),
        "Case: default BFI demonstrator (DR pellets, 106 mm, imposed 3.2 dm3/s, m_p = 1000 s), "
        "gas 1200 m3/h. Mesh refined 3x near outlet and internals.",
        "",
        "| h [m] | triangles | mesh [s] | yield pressure | solid DOFs | Picard its | LU | s/it "
        "| solid [s] | gas DOFs | Newton its | gas [s] | load |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    return "\n".join(head + rows) + "\n"


def _profiles(result, inputs) -> np.ndarray:
    """The four level profiles on the fixed grid, concatenated (m/s; NaN inside internals)."""
    ev = VelocityEvaluator(result)
    x = profile_grid(inputs.half_width_m)
    return np.concatenate([descent_profile(ev, n, z, x).v_m_s for n, z in inputs.levels])


def _difference(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Relative L2 difference and largest difference over the peak, points valid in both."""
    ok = ~np.isnan(a) & ~np.isnan(b)
    rel = float(np.linalg.norm(a[ok] - b[ok]) / np.linalg.norm(b[ok]))
    return rel, float(np.max(np.abs(a[ok] - b[ok])) / np.max(np.abs(b[ok])))


def run_adaptive(
    start_size: float, cycles: int, fraction: float, tolerance: float, indicator: str
) -> str:
    """The adaptive mesh-convergence study; returns its markdown section."""
    inputs = fem_inputs(demonstrator_case())
    settings = AdaptSettings(cycles=cycles, fraction=fraction, indicator=indicator)
    numerics = SolidNumerics(mesh=MeshOptions(start_size), tolerance=tolerance, max_iterations=1000)
    load0 = os.getloadavg()[0]
    rows: list[str] = []
    profiles: list[np.ndarray] = []
    dofs: list[int] = []
    diffs: list[float] = []

    def record(index, result, cycle) -> None:
        profiles.append(_profiles(result, inputs))
        dofs.append(cycle.dofs)
        rel = peak = order = float("nan")
        if index:
            rel, peak = _difference(profiles[-2], profiles[-1])
            diffs.append(rel)
        if len(diffs) >= 2:
            # d_k ~ C N_k^(-p/2) (N ~ h^-2): p from the last two differences and DOF ratios
            ratio = np.log(dofs[-1] / dofs[-2]) if len(dofs) >= 2 else np.nan
            order = 2.0 * np.log(diffs[-2] / diffs[-1]) / ratio
        rows.append(
            f"| {index} | {cycle.elements} | {cycle.dofs} | {cycle.iterations} | "
            f"{cycle.mesh_s:.2f} | {cycle.solve_s:.1f} | "
            + ("-" if not index else f"{rel:.2%}")
            + " | "
            + ("-" if not index else f"{peak:.2%}")
            + " | "
            + ("-" if np.isnan(order) else f"{order:.2f}")
            + f" | {os.getloadavg()[0]:.1f} |"
        )
        print(rows[-1], flush=True)

    with tempfile.TemporaryDirectory() as cache:
        numerics = replace(numerics, cache_dir=cache)
        out = solve_solid_adaptive(inputs.domain, inputs.solid, numerics, settings, record)
    head = [
        "## fem_core adaptive mesh convergence "
        f"({datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC, git {_git_commit()})",
        "",
        f"Machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}; load average {load0:.1f} at start, "
        f"{os.getloadavg()[0]:.1f} at end (other jobs share the cores: treat times as upper "
        "bounds).",
        f"Command: `.venv/bin/python benchmarks/bench_fem.py --convergence adaptive "
        f"--start-size {start_size:g} --cycles {cycles} --fraction {fraction:g} "
        f"--tolerance {tolerance:g} --indicator {indicator}`",
        "Case: default BFI demonstrator (DR pellets, 106 mm, imposed 3.2 dm3/s, m_p = 1000 s), "
        f"{'solved' if numerics.pressure_feedback else 'lithostatic'} yield pressure, "
        f"Picard tolerance {tolerance:g}, every solve with the "
        "full continuation in m_p (no warm start). Norm: relative L2 difference of the four level profiles from the "
        "previous mesh (fixed 25 mm grid, points inside internals excluded); peak: largest "
        "pointwise difference over the largest descent; order p: from d ~ h^p with "
        "h ~ DOFs^-1/2 and the last two differences.",
        "",
        "| cycle | triangles | DOFs | Picard its | mesh [s] | solve [s] | rel. L2 vs previous "
        "| largest / peak | order p | load |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    tail = ["", f"Whole sequence: {out.wall_s:.1f} s."]
    return "\n".join(head + rows + tail) + "\n"


def run_sweep(
    spec_path: Path, yield_pressure: str, overrides: dict[str, float], json_path: Path | None
) -> str:
    """Solid solves of every sample of a spec, one after the other (see the module doc)."""
    import json

    from fem_core import ConvergenceError
    from fem_core.post import level_flux
    from rom.sweeps.spec import load_spec

    spec = load_spec(spec_path)
    size = dict(spec.numerics).get("mesh_size_m")
    rows, records = [], []
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as cache:
        for i, (point, case) in enumerate(zip(spec.design(), spec.cases(), strict=True)):
            inputs = fem_inputs(case)
            num = SolidNumerics(cache_dir=cache, pressure_feedback=yield_pressure == "solved")
            if size is not None:
                num = replace(num, mesh=MeshOptions(float(size)))
            num = replace(num, **overrides)
            rec: dict[str, object] = {"sample": i, **{k: float(v) for k, v in point.items()}}
            t = time.perf_counter()
            try:
                solid = solve_solid(inputs.domain, inputs.solid, num)
            except ConvergenceError as err:
                rec.update(converged=False, seconds=time.perf_counter() - t, error=str(err),
                           iterations=len(err.history), last_change=float(err.history[-1]))  # fmt: skip
            else:
                ev = VelocityEvaluator(solid)
                hw, q = inputs.half_width_m, inputs.solid.outlet_flux_m2_s
                cont = max(abs(level_flux(ev, z, -hw, hw) / q - 1.0) for _, z in inputs.levels)
                rec.update(converged=True, seconds=solid.wall_s, iterations=solid.iterations,
                           lu=solid.system.factorisations, continuity=cont,
                           stages=[list(s) for s in solid.stages])  # fmt: skip
            rec["load"] = os.getloadavg()[0]
            records.append(rec)
            par = " | ".join(f"{float(v):.4g}" for v in point.values())
            rows.append(
                f"| {i} | {par} | {'yes' if rec['converged'] else 'NO'} | {rec['iterations']} | "
                f"{rec.get('lu', '')} | {rec['seconds']:.1f} | "
                f"{100 * rec.get('continuity', float('nan')):.2f} | {rec['load']:.1f} |"
            )
            print(rows[-1], flush=True)
            if json_path is not None:
                json_path.write_text(json.dumps(records, indent=1))
    ok = [r for r in records if r["converged"]]
    its = np.array([r["iterations"] for r in ok]) if ok else np.zeros(1)
    sec = np.array([r["seconds"] for r in ok]) if ok else np.zeros(1)
    cont = np.array([r["continuity"] for r in ok]) if ok else np.zeros(1)
    head = [
        f"## fem_core sweep robustness: {spec.name}, yield pressure {yield_pressure} "
        f"({datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC, git {_git_commit()})",
        "",
        f"Machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} cores, "
        f"1 thread, load average {load0:.1f} at start, {os.getloadavg()[0]:.1f} at end. "
        f"Overrides: {overrides or 'none'}.",
        f"Converged {len(ok)} of {len(records)}; iterations {its.min()}-{its.max()} (median "
        f"{np.median(its):.0f}); solid seconds {sec.min():.1f}-{sec.max():.1f} (median "
        f"{np.median(sec):.1f}, total {sec.sum():.0f}); continuity {100 * cont.max():.2f} % "
        "at most.",
        "",
        "| sample | " + " | ".join(spec.parameter_names) + " | converged | Picard its | LU | "
        "solid [s] | continuity [%] | load |",
        "|---" * (len(spec.parameter_names) + 7) + "|",
    ]
    return "\n".join(head + rows) + "\n"


#: Assumed demonstrator geometry values and the alternatives of the band (data/demonstrator.toml
#: says which are assumed): hopper angle inside its inferred range (hopper top at or below level
#: 3: <= 54.5 deg with the 0.2 m gap), tree width and bottom gap +-0.05 m.
DEMONSTRATOR_BAND = {
    "hopper_panel_angle_deg": (40.0, 50.0, 54.0),
    "tree_base_width_m": (0.25, 0.35),
    "hopper_outlet_width_m": (0.15, 0.25),
}
#: The measured DR-pellet front-plate peaks (D2.3 Fig. 20, shaft_descent_summary.csv): 11-12
#: mm/s at the Christmas-tree level (level 4) and 10 cm above it (level 3).
DR_PEAK_MM_S = 11.5


def _variant(geo, name: str, value: float):
    import math

    if name == "hopper_panel_angle_deg":
        return replace(geo, hopper_panel_angle_rad=math.radians(value))
    if name == "tree_base_width_m":
        return replace(geo, christmas_tree=replace(geo.christmas_tree, base_width_m=value))
    return replace(geo, **{name: value})


def run_demonstrator(material: str, json_path: Path | None) -> str:
    """Front-plate peaks of the demonstrator at its rig operating point, nominal and over the
    band of the assumed geometry values; nothing is fitted to the peaks."""
    import json

    from rom.engines.fem_run import run_fem

    base = demonstrator_case(material)
    cases = [("nominal", "", None, base)]
    for name, values in DEMONSTRATOR_BAND.items():
        for v in values:
            cases.append(
                (f"{name}={v:g}", name, v, base.with_(geometry=_variant(base.geometry, name, v)))
            )
    rows = []
    for label, _name, _v, case in cases:
        t0 = time.perf_counter()
        try:
            r = run_fem(case)
        except Exception as exc:  # a failed variant is a row of the band, not a crash
            rows.append({"variant": label, "error": str(exc)[:200]})
            continue
        peaks = {
            n: {
                "front_plate_mm_s": float(np.nanmax(r.profiles_front_plate_m_s[i]) * 1e3),
                "depth_average_mm_s": float(np.nanmax(r.profiles_m_s[i]) * 1e3),
            }
            for i, (n, _z) in enumerate(r.levels)
        }
        rows.append(
            {
                "variant": label,
                "peaks": peaks,
                "iterations": r.solid.iterations,
                "plateau": r.solid.plateau,
                "continuity": r.continuity_error,
                "tensile_fraction": r.tensile_fraction,
                "wall_s": time.perf_counter() - t0,
            }
        )
        print(json.dumps(rows[-1]), flush=True)
    if json_path is not None:
        json_path.write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")
    lines = [
        f"## Demonstrator {material}: front-plate peaks (commit {_git_commit()})",
        "",
        "| variant | level 3 peak [mm/s] | level 4 peak [mm/s] | error vs 11.5 (l3, l4) | iterations |",
        "|---|---|---|---|---|",
    ]
    for row in rows:
        if "error" in row:
            lines.append(f"| {row['variant']} | failed: {row['error']} | | | |")
            continue
        p3 = row["peaks"]["level_3"]["front_plate_mm_s"]
        p4 = row["peaks"]["level_4"]["front_plate_mm_s"]
        e3, e4 = p3 / DR_PEAK_MM_S - 1.0, p4 / DR_PEAK_MM_S - 1.0
        lines.append(
            f"| {row['variant']} | {p3:.2f} | {p4:.2f} | {e3:+.1%}, {e4:+.1%} | {row['iterations']} |"
        )
    return "\n".join(lines) + "\n"


def run_speed(base_tree: Path | None, repeats: int) -> str:
    """Wall time of the default ``run_fem`` here and, with ``base_tree``, in that tree (the
    previous commit's worktree run with this venv), alternating in one run."""
    code = (
        "import time, sys; from rom.case.defaults import demonstrator_case; "
        "from rom.engines.fem_run import run_fem; import tempfile; "
        "t=time.perf_counter(); r=run_fem(demonstrator_case(), cache_dir=tempfile.mkdtemp()); "
        "print(time.perf_counter()-t, r.solid.iterations, r.solid.dofs)"
    )
    trees = [("this tree", HERE.parent)] + ([("base", base_tree)] if base_tree else [])
    out = {name: [] for name, _ in trees}
    for _ in range(repeats):
        for name, tree in trees:
            env = dict(os.environ, PYTHONPATH=str(tree), OMP_NUM_THREADS="1")
            res = subprocess.run(
                [sys.executable, "-c", code], capture_output=True, text=True, env=env,
                cwd=str(tree), check=True,
            )  # fmt: skip
            out[name].append(res.stdout.split())
    load = os.getloadavg()[0]
    lines = [f"## Default solve speed (load {load:.1f}, 1 thread, mesh build included)", ""]
    for name, runs in out.items():
        secs = [float(r[0]) for r in runs]
        lines.append(
            f"- {name}: {min(secs):.2f}-{max(secs):.2f} s, iterations {runs[0][1]}, dofs {runs[0][2]}"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=float, nargs="+", default=[0.1, 0.07, 0.05])
    parser.add_argument(
        "--feedback", action="store_true", help="Also time the solved-pressure yield stress."
    )
    parser.add_argument("--out", type=Path, default=None, help="Append the section to FILE.")
    parser.add_argument(
        "--convergence",
        choices=["adaptive"],
        default=None,
        help="Run the mesh-convergence study of the descent profiles on adapted meshes.",
    )
    parser.add_argument("--start-size", type=float, default=0.07, help="First mesh size [m].")
    parser.add_argument("--cycles", type=int, default=3, help="Adaptive remeshings.")
    parser.add_argument("--fraction", type=float, default=0.15, help="Marked fraction per cycle.")
    parser.add_argument("--tolerance", type=float, default=1e-5, help="Picard tolerance.")
    parser.add_argument("--indicator", choices=INDICATORS, default="velocity_jump")
    parser.add_argument("--sweep", type=Path, default=None, help="Solve every sample of SPEC.")
    parser.add_argument("--yield-pressure", choices=["lithostatic", "solved"], default="solved")
    parser.add_argument("--json", type=Path, default=None, help="Sweep rows as JSON.")
    parser.add_argument(
        "--set", action="append", default=[], metavar="NAME=VALUE",
        help="Override a SolidNumerics field in the sweep (float).",
    )  # fmt: skip
    parser.add_argument(
        "--demonstrator", default=None, metavar="MATERIAL",
        help="Front-plate peaks at the material's rig point and over the geometry band.",
    )  # fmt: skip
    parser.add_argument(
        "--speed", action="store_true", help="Time the default solve (with --base-tree: both)."
    )
    parser.add_argument("--base-tree", type=Path, default=None, help="Worktree of the baseline.")
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    if args.demonstrator is not None:
        text = run_demonstrator(args.demonstrator, args.json)
    elif args.speed:
        text = run_speed(args.base_tree, args.repeats)
    elif args.sweep is not None:
        overrides = {}
        for item in args.set:
            name, _, value = item.partition("=")
            overrides[name] = int(value) if value.isdigit() else float(value)
        text = run_sweep(args.sweep, args.yield_pressure, overrides, args.json)
    elif args.convergence == "adaptive":
        text = run_adaptive(
            args.start_size, args.cycles, args.fraction, args.tolerance, args.indicator
        )
    else:
        text = run(args.sizes, args.feedback)
    print(text)
    if args.out is not None:
        with open(args.out, "a", encoding="utf-8") as fh:
            fh.write("\n" + text)


if __name__ == "__main__":
    main()
