"""Surrogate accuracy, learning curve and speed on the default FEM sweep, and dataset throughput.

Usage::

    .venv/bin/python benchmarks/bench_surrogate.py [--work DIR] [--test-n 32] [--skip-workers]

1. Dataset throughput: the first 16 samples of the default FEM spec with 1 and 2 local Dask
   workers (samples per minute and the ratio), fresh files each.
2. The default FEM sweep (64 samples) and an independent held-out FEM set (``--test-n`` fresh
   Latin-hypercube points in the same box).
3. Surrogate trained on the sweep: held-out median / p95 relative L2 error of the profiles,
   median error of pressure drop and discharge, 90 % interval coverage; learning curve on
   16, 32, 48 and 64 training samples.
4. Speed: batched profile evaluations per second (1e5 points) and the speed-up per evaluation
   over the FEM solve.

Results are printed and appended to benchmarks/results/surrogate.md (raw log) with machine, cores
and date; the current figures are recorded in benchmarks/results/surrogate-accuracy.json.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from rom.provenance import REPO_ROOT, git_commit
from rom.surrogate import Surrogate, TrainConfig, dataset_inputs, train
from rom.surrogate.check import evaluate
from rom.sweeps.runner import generate
from rom.sweeps.spec import Parameter, SweepSpec, load_spec
from rom.sweeps.store import OK

SPEC = REPO_ROOT / "datasets" / "specs" / "default_fem.toml"
OUTPUTS = ("profiles_m_s", "discharge_m3_s", "dp_total_Pa", "rtd_mean_s", "rtd_cv")


def throughput(work: Path, samples: int | None) -> dict[str, float]:
    """Samples per minute of the default FEM spec (or its first ``samples``) on 1 and 2 workers."""
    spec = load_spec(SPEC)
    n = spec.samples if samples is None else samples
    small = replace(spec, name="bench_throughput", samples=n, sampler="lhs", seed=99)
    out = {}
    for workers in (1, 2):
        path = work / f"throughput_{workers}.h5"
        path.unlink(missing_ok=True)
        t0 = time.perf_counter()
        ds = generate(small, path, workers=workers, progress=False, log=lambda m: None)
        wall = time.perf_counter() - t0
        out[f"samples_per_min_{workers}w"] = 60.0 * int((ds.status == OK).sum()) / wall
    out["ratio_2w_1w"] = out["samples_per_min_2w"] / out["samples_per_min_1w"]
    out["samples"] = n
    return out


def held_out_spec(n: int) -> SweepSpec:
    spec = load_spec(SPEC)
    return replace(
        spec,
        name="bench_held_out",
        samples=n,
        sampler="lhs",
        seed=4242,
        parameters=tuple(Parameter(p.name, p.low, p.high, p.log) for p in spec.parameters),
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default=str(REPO_ROOT / "benchmarks" / "_work" / "surrogate"))
    ap.add_argument("--test-n", type=int, default=32)
    ap.add_argument("--skip-workers", action="store_true")
    ap.add_argument("--throughput-only", action="store_true")
    ap.add_argument(
        "--throughput-samples",
        type=int,
        default=None,
        help="samples of the throughput stage (default: the whole default spec)",
    )
    args = ap.parse_args()
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    res: dict[str, object] = {}
    if not args.skip_workers:
        res["dataset_throughput"] = throughput(work, args.throughput_samples)
        print(res["dataset_throughput"])
        if args.throughput_only:
            _append_throughput(res["dataset_throughput"])  # type: ignore[arg-type]
            return
    train_ds = generate(load_spec(SPEC), work / "default_fem.h5", workers=2, log=print)
    test_ds = generate(held_out_spec(args.test_n), work / "held_out.h5", workers=2, log=print)
    t0 = time.perf_counter()
    model = train(
        train_ds, outputs=OUTPUTS, config=TrainConfig(), dataset_hash="bench", progress=print
    )
    res["train_s"] = time.perf_counter() - t0
    rep = evaluate(model, test_ds)
    res["held_out"] = rep.to_json()
    res["scores"] = model.meta["scores"]
    # learning curve (same held-out set)
    ok = np.flatnonzero(train_ds.status == OK)
    curve = []
    for n in (16, 32, 48, len(ok)):
        m = train(
            train_ds,
            outputs=("profiles_m_s", "dp_total_Pa"),
            rows=ok[:n],
            config=TrainConfig(),
            dataset_hash="bench",
        )
        r = evaluate(m, test_ds).per_output
        curve.append(
            {
                "n_train_total": n,
                "n_fit": m.meta["training"]["n_fit"],
                "profiles_median_rel_l2": r["profiles_m_s"]["median_rel_l2"],
                "profiles_p95_rel_l2": r["profiles_m_s"]["p95_rel_l2"],
                "dp_median_rel_l2": r["dp_total_Pa"]["median_rel_l2"],
            }
        )
        print(curve[-1])
    res["learning_curve"] = curve
    # speed: 1e5 batched profile evaluations
    rows = np.flatnonzero(test_ds.status == OK)
    x = dataset_inputs(test_ds, rows)
    big = {k: np.resize(v, 100_000) for k, v in x.items()}
    t_batch = _best_of(3, lambda: model.predict(big, warn=False))
    profiles_only = Surrogate(
        model.space, {"profiles_m_s": model.heads["profiles_m_s"]}, model.meta
    )
    res["profile_evals_per_s"] = 100_000 / _best_of(
        3, lambda: profiles_only.predict(big, warn=False)
    )
    fem_s = float(np.median(test_ds.wall_s[rows]))
    res["evals_per_s"] = 100_000 / t_batch
    res["speedup_vs_fem"] = fem_s / (t_batch / 100_000)
    res["fem_s_per_solve"] = fem_s
    print(json.dumps(res, indent=1, default=float))
    _append(res)


def _append_throughput(t: dict[str, float]) -> None:
    lines = [
        "",
        f"## Dataset throughput, 1 vs 2 local Dask workers ({dt.date.today()}, {platform.node()}, "
        f"{os.cpu_count()} cores, git {git_commit()[:12]})",
        "",
        "Command: `.venv/bin/python benchmarks/bench_surrogate.py --throughput-only`: "
        f"{int(t['samples'])} samples of the default FEM spec, fresh files, 1 then 2 workers.",
        "",
        f"1 worker {t['samples_per_min_1w']:.3g} samples/min, 2 workers "
        f"{t['samples_per_min_2w']:.3g} samples/min: ratio {t['ratio_2w_1w']:.2f}.",
    ]
    with (REPO_ROOT / "benchmarks" / "results" / "surrogate.md").open("a", encoding="utf-8") as fh:
        fh.write("\n".join(lines) + "\n")


def _best_of(k: int, fn: Callable[[], object]) -> float:
    """Best wall time of k calls after one warm-up call [s]."""
    fn()
    best = float("inf")
    for _ in range(k):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _append(res: dict[str, object]) -> None:
    h = res["held_out"]
    o = h["outputs"]  # type: ignore[index]
    lines = [
        "",
        f"## Surrogate on the default FEM sweep ({dt.date.today()}, {platform.node()}, "
        f"{os.cpu_count()} cores, git {git_commit()[:12]})",
        "",
        "Command: `.venv/bin/python benchmarks/bench_surrogate.py`. Training: 64-sample default "
        "FEM sweep (80 % fit, 20 % conformal calibration); held-out: an independent "
        f"{h['n']}-point Latin hypercube in the same box, solved by the FEM.",  # type: ignore[index]
        "",
        "| quantity | median rel. L2 | p95 rel. L2 | 90 % interval coverage |",
        "|---|---|---|---|",
    ]
    for k, v in o.items():  # type: ignore[union-attr]
        lines.append(
            f"| {k} | {v['median_rel_l2']:.2%} | {v['p95_rel_l2']:.2%} | {v['coverage']:.0%} |"
        )
    lines += [
        "",
        "Learning curve (held-out profiles / pressure drop):",
        "",
        "| training samples | fit samples | profiles median | profiles p95 | dp median |",
        "|---|---|---|---|---|",
    ]
    for c in res["learning_curve"]:  # type: ignore[union-attr]
        lines.append(
            f"| {c['n_train_total']} | {c['n_fit']} | {c['profiles_median_rel_l2']:.2%} | "
            f"{c['profiles_p95_rel_l2']:.2%} | {c['dp_median_rel_l2']:.2%} |"
        )
    lines += [
        "",
        f"Speed: {res['profile_evals_per_s']:.3g} batched profile evaluations per second "
        f"(1e5 points, best of 3, 5-member ensemble, mean, spread and interval; {res['evals_per_s']:.3g}/s "
        f"with all five outputs); FEM solve {res['fem_s_per_solve']:.3g} s "
        f"median; speed-up per evaluation {res['speedup_vs_fem']:.3g}x. Training "
        f"{res['train_s']:.0f} s.",
    ]
    if "dataset_throughput" in res:
        t = res["dataset_throughput"]
        lines += [
            "",
            f"Dataset throughput ({t['samples']} default-FEM samples): 1 worker "
            f"{t['samples_per_min_1w']:.3g} samples/min, 2 workers {t['samples_per_min_2w']:.3g} "
            f"samples/min, ratio {t['ratio_2w_1w']:.2f}.",
        ]  # type: ignore[index]
    with (REPO_ROOT / "benchmarks" / "results" / "surrogate.md").open("a", encoding="utf-8") as fh:
        fh.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
