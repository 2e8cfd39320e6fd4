"""Detection and false-attribution rates of the measured-data loop over seeds, per case class.

Synthetic folders (``benchmarks/loop_synthetic.py``, functional forms of their own) with hidden
effects, offsets, drifts, a non-bed loss and a model-form error are run through the loop
(``rom.loop.run_measured``, outer cross-validation with the selection nested) for ``--seeds``
seeds. Per case class it counts:

- **detected**: every hidden physical effect found (a category it may be found as, see
  :data:`ACCEPTED`);
- **false attribution**: a physical category added that the data do not contain;
- **non-physical added**: calibration or non-bed-loss terms added;
- the median outer held-out error after the loop over the noise of the data (pressure drop)
  and after over before.

Results are merged by (quantity, case) into ``benchmarks/results/loop-detection.json`` (raw
output, no figure record) and printed as a table; ``benchmarks/results/loop.json`` is the
figure record written from it by hand.

    nice .venv/bin/python benchmarks/bench_loop.py --quantity pressure_drop --seeds 10 \
        [--cases control,offset] [--n-materials 6]
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from loop_synthetic import (  # noqa: E402
    write_discharge_folder,
    write_pressure_drop_folder,
    write_profile_folder,
)

from rom.loop import NON_PHYSICAL, run_measured  # noqa: E402
from rom.measured import load_measured  # noqa: E402
from rom.provenance import git_commit  # noqa: E402

OUT = Path(__file__).resolve().parent / "results" / "loop-detection.json"

#: Categories in which a hidden effect of the generator counts as found.
ACCEPTED = {
    "wall_channelling": {"wall_channelling"},
    "wall_correction": {"wall_channelling", "wall_friction"},
    "size_distribution": {"size_distribution"},
    "particle_shape": {"particle_shape"},
    "particle_wear": {"particle_wear"},
    "gas_counterflow": {"gas_counterflow"},
    "wall_friction": {"wall_friction"},
    "front_back_friction": {"front_back_friction"},
}
#: Generator effects that are not physics of the bed: nothing physical may be added for them.
NOT_PHYSICAL = ("offset", "drift", "non_bed_loss", "ergun_form")

CASES: dict[str, tuple[Callable[..., object], list[tuple[str, ...]]]] = {
    "pressure_drop": (
        write_pressure_drop_folder,
        [
            (),
            ("offset",),
            ("drift",),
            ("non_bed_loss",),
            ("ergun_form",),
            ("wall_correction",),
            ("wall_correction", "particle_shape"),
            ("size_distribution", "particle_shape"),
            ("size_distribution",),
            ("particle_shape",),
            ("wall_channelling",),
            ("particle_wear",),
        ],
    ),
    "discharge": (
        write_discharge_folder,
        [(), ("gas_counterflow",), ("particle_shape",), ("gas_counterflow", "particle_wear")],
    ),
    "descent_profile": (
        write_profile_folder,
        [(), ("wall_friction",), ("front_back_friction",), ("wall_friction", "size_distribution")],
    ),
}


def classify(hidden: tuple[str, ...], added: list[tuple[str, str]]) -> dict[str, object]:
    """Detection and false attribution of one run: ``added`` is (name, category) pairs."""
    physical = [c for _, c in added if c not in NON_PHYSICAL]
    wanted = [h for h in hidden if h not in NOT_PHYSICAL]
    allowed = set().union(*(ACCEPTED[h] for h in wanted)) if wanted else set()
    found = all(any(c in ACCEPTED[h] for c in physical) for h in wanted)
    false = [c for c in physical if c not in allowed]
    return {
        "detected": bool(found),
        "false_attribution": bool(false),
        "non_physical_added": any(c in NON_PHYSICAL for _, c in added),
    }


def _num(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def one(quantity: str, hidden: tuple[str, ...], seed: int, n_materials: int | None) -> dict:
    """Run the loop on one synthetic folder; the outcome as a dict."""
    writer = CASES[quantity][0]
    with tempfile.TemporaryDirectory() as tmp:
        kw = {} if n_materials is None else {"n_materials": n_materials}
        truth = writer(tmp, hidden, seed=seed, **kw)
        t0 = time.perf_counter()
        res = run_measured(load_measured(tmp), [quantity])[quantity]
        wall = time.perf_counter() - t0
    added = [(e.name, e.category) for e in res.added]
    out = classify(hidden, added)
    out.update(
        seed=seed,
        added=[n for n, _ in added],
        cv_before=_num(res.cv_error_before),
        cv_after=_num(res.cv_error_after),
        noise=float(truth.noise),  # type: ignore[attr-defined]
        unexplained=[u.descriptor for u in res.unexplained if u.significant],
        seconds=wall,
    )
    return out


def summarise(runs: list[dict]) -> dict[str, object]:
    """Rates and medians over the seeds of one case class."""
    n = len(runs)
    after = np.array([np.nan if r["cv_after"] is None else r["cv_after"] for r in runs])
    before = np.array([np.nan if r["cv_before"] is None else r["cv_before"] for r in runs])
    noise = np.array([r["noise"] for r in runs], dtype=float)
    return {
        "seeds": n,
        "detected": sum(r["detected"] for r in runs),
        "false_attributions": sum(r["false_attribution"] for r in runs),
        "non_physical_added": sum(r["non_physical_added"] for r in runs),
        "median_after_over_noise": float(np.median(after / noise)),
        "max_after_over_noise": float(np.max(after / noise)),
        "median_after_over_before": float(np.median(after / before)),
        "median_seconds": float(np.median([r["seconds"] for r in runs])),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quantity", choices=tuple(CASES), default="pressure_drop")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--cases", default="", help="comma-separated case labels (default: all)")
    ap.add_argument("--n-materials", type=int, default=None)
    ap.add_argument("--tag", default="", help="suffix of the row key (e.g. another size)")
    args = ap.parse_args()
    cases = CASES[args.quantity][1]
    if args.cases:
        wanted = set(args.cases.split(","))
        cases = [c for c in cases if ("+".join(c) or "control") in wanted]
    for hidden in cases:
        label = "+".join(hidden) or "control"
        runs = [one(args.quantity, hidden, s, args.n_materials) for s in range(args.seeds)]
        row = summarise(runs)
        row.update(
            quantity=args.quantity,
            case=label,
            n_materials=args.n_materials,
            date=dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
            machine=f"{platform.node()}, {os.cpu_count()} cores",
            load=f"load average {os.getloadavg()[0]:.1f} at the end",
            git=git_commit()[:12],
            runs=runs,
        )
        # read just before writing: several runs (one per quantity) may share the file
        store = json.loads(OUT.read_text()) if OUT.exists() else {"rows": {}}
        store["rows"][f"{args.quantity}:{label}{args.tag}"] = row
        OUT.write_text(json.dumps(store, indent=1, allow_nan=False) + "\n")
        print(
            f"{args.quantity:15s} {label:36s} detected {row['detected']}/{row['seeds']} "
            f"false {row['false_attributions']} non-physical {row['non_physical_added']} "
            f"after/noise {row['median_after_over_noise']:.2f} "
            f"(max {row['max_after_over_noise']:.2f}) after/before "
            f"{row['median_after_over_before']:.2f} {row['median_seconds']:.0f} s/run",
            flush=True,
        )


if __name__ == "__main__":
    main()
