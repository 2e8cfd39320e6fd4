"""Detection rates of the measured-data loop on synthetic data with hidden effects, over seeds.

The default tests run one seed per case at small size; this benchmark runs every case of the
tests over ``--seeds`` seeds (and ``--size`` times more materials), plus descent profiles made by
the FEM (no-slip against free-slip walls, ``rom.loop.synthetic.write_fem_profile_folder``), and
counts, per case: how often exactly the hidden categories were added (control: nothing added),
and the median ratio of the held-out error after to before. Writes
``benchmarks/results/loop.md``.

    .venv/bin/python benchmarks/bench_loop.py [--seeds 10] [--size 1.5] [--fem-seeds 3]
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from rom.loop import run_measured
from rom.loop.synthetic import (
    write_discharge_folder,
    write_fem_profile_folder,
    write_pressure_drop_folder,
    write_profile_folder,
)
from rom.measured import load_measured
from rom.provenance import git_commit

OUT = Path(__file__).resolve().parent / "results" / "loop.md"
CASES = {
    "pressure_drop": (
        write_pressure_drop_folder,
        [
            (),
            ("wall_channelling",),
            ("size_distribution",),
            ("particle_shape",),
            ("particle_wear",),
            ("wall_channelling", "size_distribution"),
        ],
        8,
    ),
    "discharge": (
        write_discharge_folder,
        [(), ("gas_counterflow",), ("particle_shape",), ("gas_counterflow", "particle_wear")],
        10,
    ),
    "descent_profile": (
        write_profile_folder,
        [
            (),
            ("wall_friction",),
            ("size_distribution",),
            ("front_back_friction",),
            ("wall_friction", "size_distribution"),
        ],
        4,
    ),
}


def _one(
    writer: Callable[..., object],
    effects: tuple[str, ...],
    seed: int,
    n_materials: int | None,
    quantity: str,
) -> tuple[set[str], float]:
    with tempfile.TemporaryDirectory() as tmp:
        if n_materials is None:
            writer(tmp, effects, seed=seed)
        else:
            writer(tmp, effects, seed=seed, n_materials=n_materials)
        res = run_measured(load_measured(tmp), [quantity])[quantity]
    found = {e.category for e in res.added}
    return found, res.cv_error_after / res.cv_error_before


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--size", type=float, default=1.0, help="factor on the test's material count")
    ap.add_argument("--fem-seeds", type=int, default=3)
    args = ap.parse_args()
    rows = []
    for quantity, (writer, cases, n_mat) in CASES.items():
        for effects in cases:
            hits, ratios = 0, []
            for seed in range(args.seeds):
                found, ratio = _one(
                    writer, effects, seed, max(2, round(n_mat * args.size)), quantity
                )
                ok = found == set(effects) and (not effects or ratio <= 0.5)
                hits += ok
                ratios.append(ratio)
            rows.append(
                (
                    quantity,
                    "+".join(effects) or "control",
                    hits,
                    args.seeds,
                    float(np.median(ratios)),
                )
            )
            print(rows[-1], flush=True)
    # FEM-made profiles: wall friction found, and what the free-slip FEM gives
    for effects, label in (
        (("wall_friction",), "FEM, no-slip walls"),
        ((), "FEM, free-slip walls"),
    ):
        hits, ratios, founds = 0, [], []
        for seed in range(args.fem_seeds):
            found, ratio = _one(
                lambda f, e, seed: write_fem_profile_folder(f, e, seed=seed),
                effects,
                seed,
                None,
                "descent_profile",
            )
            hits += found == {"wall_friction"} and ratio <= 0.5
            ratios.append(ratio)
            founds.append("+".join(sorted(found)) or "none")
        rows.append(
            (
                "descent_profile",
                f"{label} (added: {', '.join(founds)})",
                hits,
                args.fem_seeds,
                float(np.median(ratios)),
            )
        )
        print(rows[-1], flush=True)
    lines = [
        "# Measured-data loop: detection of hidden effects over seeds",
        "",
        f"{dt.datetime.now(dt.UTC).isoformat(timespec='seconds')}, {platform.node()}, "
        f"{os.cpu_count()} cores, git {git_commit()[:12]}; `.venv/bin/python "
        f"benchmarks/bench_loop.py --seeds {args.seeds} --size {args.size:g} "
        f"--fem-seeds {args.fem_seeds}`",
        "",
        "A hit: exactly the hidden categories added (control: none) and, with an effect, the "
        "held-out error at most half of the baseline's. For FEM profiles a hit is wall friction "
        "added with the error halved.",
        "",
        "| quantity | hidden effects | hits | median held-out error after / before |",
        "|---|---|---|---|",
    ]
    lines += [f"| {q} | {c} | {h} / {n} | {r:.2f} |" for q, c, h, n, r in rows]
    OUT.parent.mkdir(exist_ok=True)
    OUT.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
