"""slab_silo DEM benchmark (../shared/bench/slab_silo/SPEC.md v2) with dem_core.

Builds the case with the engine, settles it once (phase A, cached as an HDF5 checkpoint under
benchmarks/_work/), then times phase B (5000 discharge steps) from that state, best of
``--repeat``, and prints particle-steps/s, contacts per particle at the start of B and the
discharged mass at its end.

    .venv/bin/python benchmarks/bench_dem_slab_silo.py --n 20000 --threads 1 2 --repeat 3
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
# run as a script, sys.path[0] is benchmarks/: make the repository's packages importable
sys.path.insert(0, str(HERE.parent))
import dem_core as dc  # noqa: E402
from rom.validation import slab_silo  # noqa: E402

SPEC_DIR = HERE.parent.parent / "shared" / "bench" / "slab_silo"
WORK = HERE / "_work"


def settled(n: int, threads: int) -> Path:
    """Path of the settled (end of phase A) checkpoint, computed on first use."""
    WORK.mkdir(parents=True, exist_ok=True)
    path = WORK / f"slab_silo_N{n}_settled.h5"
    if path.exists():
        return path
    sim = slab_silo.build(n, threads)
    wall = slab_silo.settle(sim, n)
    et, er = sim.kinetic_energy()
    sim.save(path, provenance={"case": "slab_silo v2", "phase": "A", "wall_s": wall})
    print(f"# phase A: {wall:.1f} s wall, KE transl {et:.3g} J, rot {er:.3g} J", flush=True)
    return path


def phase_b_here(path: Path, threads: int, steps: int) -> dict:
    """One timed phase B from the settled state, in this process."""
    # compile (or load from cache) and start the thread pool outside the timed region
    dc.Simulation.load(path, threads=threads).run(2)
    sim = dc.Simulation.load(path, threads=threads)
    return slab_silo.phase_b(sim, steps).as_dict()


def phase_b(path: Path, threads: int, steps: int) -> dict:
    """One timed phase B in a fresh process, as LAMMPS runs: no thread pool (numba's OpenMP
    team, OpenBLAS's spinning workers) of an earlier run is left to compete for the cores."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    cmd = [sys.executable, __file__, "--worker", str(path), str(threads), str(steps)]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


LAMMPS_PY = WORK / "lammps-venv" / "bin" / "python"


def lammps_phase_b(n: int, ranks: int, steps: int) -> dict:
    """One LAMMPS phase B (SPEC deck, run_lammps.sh) with ``ranks`` MPI ranks.

    Phase A runs once per work folder (settled with the first call's rank count)."""
    env = dict(os.environ, PYTHON=str(LAMMPS_PY), WORKDIR=str(WORK / f"lammps_N{n}"),
               OMP_WAIT_POLICY="passive")  # fmt: skip
    cmd = ["bash", str(SPEC_DIR / "run_lammps.sh"), str(n), str(ranks), str(steps), "mpi"]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
    vals = dict(
        line.split("=", 1) for line in out.splitlines() if line.startswith("particle_steps_per_s=")
    )
    loop = [ln for ln in out.splitlines() if ln.startswith("Loop time")]
    return {
        "code": "lammps",
        "threads": ranks,
        "particle_steps_per_s": float(vals["particle_steps_per_s"]),
        "loop": loop[-1] if loop else "",
        "end_b": [ln for ln in out.splitlines() if ln.startswith("END_B")][-1:],
    }


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["--worker"]:  # one phase B for phase_b(): path, threads, steps
        res = phase_b_here(Path(argv[1]), int(argv[2]), int(argv[3]))
        print(json.dumps(res, default=float))
        return 0
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument(
        "--lammps",
        action="store_true",
        help="also run LAMMPS (benchmarks/_work/lammps-venv), interleaved, same cores",
    )
    a = ap.parse_args(argv)
    path = settled(a.n, max(a.threads))
    runs = []
    for r in range(a.repeat):  # interleave codes and thread counts: host drift hits all alike
        for t in a.threads:
            load0 = os.getloadavg()[0]
            res = phase_b(path, t, a.steps)
            res["code"] = "dem_core"
            res["loadavg_1min"] = (load0, os.getloadavg()[0])
            runs.append(res)
            print(
                f"run {r} dem_core threads {t}: {res['particle_steps_per_s'] / 1e6:.3f} M"
                f" particle-steps/s ({res['wall_s']:.2f} s), Z_pp {res['mean_contacts']:.4f},"
                f" discharged {res['discharged_particles']} ({res['discharged_kg']:.5f} kg),"
                f" rebuilds {res['rebuilds']}, load {load0:.1f}",
                flush=True,
            )
            if a.lammps:
                load0 = os.getloadavg()[0]
                lm = lammps_phase_b(a.n, t, a.steps)
                lm["loadavg_1min"] = (load0, os.getloadavg()[0])
                runs.append(lm)
                print(
                    f"run {r} lammps ranks {t}: {lm['particle_steps_per_s'] / 1e6:.3f} M"
                    f" particle-steps/s; {lm['loop']}; {' '.join(lm['end_b'])}; load {load0:.1f}",
                    flush=True,
                )
    codes = ["dem_core"] + (["lammps"] if a.lammps else [])
    best = {}
    for code in codes:
        for t in a.threads:
            sel = [x for x in runs if x["code"] == code and x["threads"] == t]
            best[f"{code}_{t}"] = max(sel, key=lambda x: x["particle_steps_per_s"])
            print(f"best {code} threads {t}: particle_steps_per_s="
                  f"{best[f'{code}_{t}']['particle_steps_per_s']:.6g}")  # fmt: skip
    if a.lammps:
        for t in a.threads:
            ratio = (best[f"dem_core_{t}"]["particle_steps_per_s"]
                     / best[f"lammps_{t}"]["particle_steps_per_s"])  # fmt: skip
            print(f"ratio dem_core/lammps on {t} core(s): {ratio:.3f}")
    if a.json:
        meta = {"machine": platform.machine(), "cpus": os.cpu_count(), "python": sys.version,
                "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}  # fmt: skip
        a.json.write_text(json.dumps({"meta": meta, "runs": runs, "best": best}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
