"""fem_core benchmark: demonstrator solid-flow and gas solves at three mesh sizes.

Times the default BFI demonstrator case (DR pellets, 106 mm opening, imposed discharge) through
``rom.fem_bridge`` at three element sizes: meshing (gmsh, uncached), the solid solve (Anderson-
accelerated Picard) with the lithostatic and, with ``--feedback``, the solved yield pressure,
and the gas solve at 1200 m3/h. Prints a markdown section (machine, load, DOFs, iterations,
LU factorisations, seconds); ``--out FILE`` appends it to a results file (the project's
convention: ``benchmarks/results/fem.md``; the lead merges figures into BENCHMARKS.md).

    .venv/bin/python benchmarks/bench_fem.py --sizes 0.1 0.07 0.05 [--feedback] [--out FILE]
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
from pathlib import Path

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
from rom.defaults import demonstrator_case  # noqa: E402
from rom.fem_bridge import fem_inputs  # noqa: E402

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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=float, nargs="+", default=[0.1, 0.07, 0.05])
    parser.add_argument(
        "--feedback", action="store_true", help="Also time the solved-pressure yield stress."
    )
    parser.add_argument("--out", type=Path, default=None, help="Append the section to FILE.")
    args = parser.parse_args()
    text = run(args.sizes, args.feedback)
    print(text)
    if args.out is not None:
        with open(args.out, "a", encoding="utf-8") as fh:
            fh.write("\n" + text)


if __name__ == "__main__":
    main()
