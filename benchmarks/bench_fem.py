"""fem_core benchmark: demonstrator solid-flow and gas solves at three mesh sizes.

Times the default BFI demonstrator case (DR pellets, 106 mm opening, imposed discharge) through
``rom.fem_bridge`` at three element sizes: meshing (gmsh, uncached), the solid solve (Anderson-
accelerated Picard) and the gas solve at 1200 m3/h. Prints a markdown section; ``--append``
adds it to BENCHMARKS.md at the repository root.

    .venv/bin/python benchmarks/bench_fem.py --sizes 0.1 0.07 0.05 [--append]
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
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


def run(sizes: list[float]) -> str:
    inputs = fem_inputs(demonstrator_case())
    q_gas = GAS_FLOW_M3_S / inputs.depth_m
    rows = []
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as cache:
        for h in sizes:
            mesh_opts = MeshOptions(h)
            t = time.perf_counter()
            mesh = build_mesh(inputs.domain, mesh_opts, cache_dir=cache)
            t_mesh = time.perf_counter() - t
            solid = solve_solid(
                inputs.domain, inputs.solid, SolidNumerics(mesh=mesh_opts, cache_dir=cache)
            )
            gas = solve_gas(
                inputs.domain, inputs.bed, inputs.gas, q_gas,
                GasNumerics(mesh=mesh_opts, cache_dir=cache),
            )  # fmt: skip
            rows.append(
                f"| {h:.3f} | {mesh.t.shape[1]} | {t_mesh:.2f} | {solid.dofs} | "
                f"{solid.iterations} | {solid.system.factorisations} | "
                f"{solid.seconds_per_iteration:.3f} | {solid.wall_s:.1f} | {gas.dofs} | "
                f"{gas.iterations} | {gas.wall_s:.2f} |"
            )
            print(rows[-1], flush=True)
    load1 = os.getloadavg()[0]
    head = [
        f"## fem_core demonstrator solves ({datetime.date.today().isoformat()})",
        "",
        f"Machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}; load average {load0:.1f} at start, "
        f"{load1:.1f} at end (other jobs share the cores: treat times as upper bounds).",
        "Case: default BFI demonstrator (DR pellets, 106 mm, imposed 3.2 dm3/s, m_p = 1000 s, "
        "lithostatic yield pressure), gas 1200 m3/h. Mesh refined 3x near outlet and internals.",
        "",
        "| h [m] | triangles | mesh [s] | solid DOFs | Picard its | LU | s/it | solid [s] "
        "| gas DOFs | Newton its | gas [s] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    return "\n".join(head + rows) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=float, nargs="+", default=[0.1, 0.07, 0.05])
    parser.add_argument("--append", action="store_true", help="Append to BENCHMARKS.md.")
    args = parser.parse_args()
    text = run(args.sizes)
    print(text)
    if args.append:
        with open(HERE.parent / "BENCHMARKS.md", "a", encoding="utf-8") as fh:
            fh.write("\n" + text)


if __name__ == "__main__":
    main()
