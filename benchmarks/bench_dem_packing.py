"""Benchmark: the tube bed packed to the measured bulk porosity (rom.engines.settle.PackingProtocol).

For each material given, builds the 300 mm tube bed of ``rom.engines.dem_tube`` (lattice of
``--fill`` m), packs it with the default protocol and prints one JSON line: particles, the
poured porosity (first stage), the packed porosity, the target, the friction scales and the
wall time.

Usage: ``python benchmarks/bench_dem_packing.py dr_pellet wood_12 [--fill 0.3]``
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

# run as a script, sys.path[0] is benchmarks/: make the repository's packages importable
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from rom.case.defaults import tube_case  # noqa: E402
from rom.engines.dem_tube import packed_tube  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("materials", nargs="+")
    ap.add_argument("--fill", type=float, default=0.3, help="lattice height [m]")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    for name in args.materials:
        t0 = time.perf_counter()
        setup, res = packed_tube(tube_case(name, 0.1), fill_height_m=args.fill, seed=args.seed)
        row = {"material": name, "n_particles": setup.simulation.n_particles,
               "fill_m": args.fill, "seed": args.seed, "wall_s": time.perf_counter() - t0,
               "packing": None if res is None else res.as_dict()}  # fmt: skip
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
