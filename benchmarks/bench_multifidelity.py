"""Multi-fidelity correction: a cheap model (low) corrected by a few FEM samples (high).

Usage::

    .venv/bin/python benchmarks/bench_multifidelity.py [--work DIR] [--n-high 16] [--test-n 16]
        [--cv-members 5] [--low kinematic|fem_coarse] [--output NAME ...] [--results FILE]

1. Low fidelity (``--low``): a kinematic (Nedderman-Tuzun) sweep of the demonstrator over slide
   opening and discharge (64 Sobol samples, a box enclosing the FEM one), or the default FEM
   sweep on a coarse mesh (48 Sobol samples, another seed, ``--coarse-mesh``), and a surrogate
   trained on it (:func:`rom.surrogate.train`, default settings): the low-fidelity model.
2. High fidelity: the first ``--n-high`` samples of the default FEM sweep (Sobol, the five
   parameters of ``datasets/specs/default_fem.toml``) and ``--test-n`` fresh Latin-hypercube
   FEM points in the same box, held out from everything.
3. :func:`rom.surrogate.multifidelity.fit_multifidelity` with default settings (``--cv-members``
   networks per fold): cross-validated median / p95 relative L2 error of ``lo_only``,
   ``hi_only`` and ``correction`` per shared output, the choice and whether the correction
   pays.
4. The held-out FEM points: the errors of every candidate (fitted on all ``--n-high``
   samples), of the project's network surrogate trained on the same FEM samples alone
   (:func:`rom.surrogate.train`), and the coverage of the chosen model's 90 % intervals.

The dataset files resume when they exist (re-running costs only the fits). Results are
printed, written to ``WORK/bench_multifidelity_<low>.json`` and to ``--results`` (default
``benchmarks/results/multifidelity.md``) with machine, cores, date and load.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from rom.provenance import REPO_ROOT, file_sha256, git_commit
from rom.surrogate import (
    CANDIDATES,
    MFConfig,
    MultiFidelityModel,
    Surrogate,
    SurrogateLow,
    TrainConfig,
    dataset_inputs,
    fit_multifidelity,
    rel_l2,
    score_table,
    train,
)
from rom.sweeps.runner import generate
from rom.sweeps.spec import Parameter, load_spec, parse_spec
from rom.sweeps.store import OK, Dataset

FEM_SPEC = REPO_ROOT / "datasets" / "specs" / "default_fem.toml"
LOW_SPEC = """
name = "bench_mf_kinematic"
description = "kinematic profiles over a box enclosing the default FEM sweep's operating point"
solver = "kinematic"
case = "demonstrator"
samples = 64
seed = 7
sampler = "sobol"
[parameters.slide_opening_m]
range = [0.075, 0.165]
[parameters.discharge_rate_m3_s]
range = [0.0023, 0.0047]
[numerics]
nx = 25
"""
RESULTS = REPO_ROOT / "benchmarks" / "results" / "multifidelity.md"


def _log(msg: str) -> None:
    print(msg, flush=True)


def low_model(work: Path, low: str, coarse_mesh_m: float, outputs: tuple[str, ...] | None) -> Path:
    """The low-fidelity sweep and its surrogate (trained once, reused)."""
    folder = work / f"low_model_{low}"
    if (folder / "model.json").is_file():
        return folder
    if low == "kinematic":
        spec = parse_spec(LOW_SPEC)
    else:
        base = load_spec(FEM_SPEC)
        spec = replace(
            base,
            name="bench_mf_fem_coarse",
            samples=48,
            seed=17,
            numerics=(("mesh_size_m", coarse_mesh_m),),
        )
        spec = replace(spec, source_text=spec.to_toml())
    path = work / f"{low}.h5"
    ds = generate(spec, path, workers=0, progress=False, log=_log)
    t0 = time.perf_counter()
    model = train(ds, outputs=outputs, dataset_hash=file_sha256(path), progress=_log)
    _log(f"low-fidelity surrogate trained in {time.perf_counter() - t0:.0f} s")
    model.save(folder)
    return folder


def fem_sets(work: Path, n_high: int, test_n: int) -> list[Dataset]:
    spec = load_spec(FEM_SPEC)
    train_spec = replace(spec, name="bench_mf_fem", samples=n_high)
    test_spec = replace(
        spec,
        name="bench_mf_fem_test",
        samples=test_n,
        sampler="lhs",
        seed=5151,
        parameters=tuple(Parameter(p.name, p.low, p.high, p.log) for p in spec.parameters),
    )
    out = []
    for sp, name in ((train_spec, "fem_train.h5"), (test_spec, "fem_test.h5")):
        t0 = time.perf_counter()
        ds = generate(sp, work / name, workers=0, progress=False, log=_log)
        _log(f"{name}: {int((ds.status == OK).sum())} ok in {time.perf_counter() - t0:.0f} s")
        out.append(ds)
    return out


def held_out(
    model: MultiFidelityModel, hi_net_model: Surrogate, test: Dataset
) -> dict[str, dict[str, object]]:
    rows = np.flatnonzero(test.status == OK)
    inp = dataset_inputs(test, rows)
    res: dict[str, dict[str, object]] = {}
    preds = {c: model.predict(inp, candidate=c, warn=False) for c in CANDIDATES}
    sur = hi_net_model.predict(inp, warn=False)
    chosen = model.predict(inp, warn=False)
    for k in model.outputs:
        y = test.outputs[k][rows]
        r: dict[str, object] = {}
        for c, p in preds.items():
            if p.candidate[k].split(" ")[0] == c:
                e = rel_l2(p.mean[k], y)
                r[c] = [float(np.median(e)), float(np.quantile(e, 0.95))]
        e = rel_l2(sur.mean[k], y)
        r["surrogate.train on high"] = [float(np.median(e)), float(np.quantile(e, 0.95))]
        ok = np.isfinite(y) & np.isfinite(chosen.lower[k])
        inside = (y >= chosen.lower[k]) & (y <= chosen.upper[k])
        r["chosen"] = chosen.candidate[k]
        r["coverage_90"] = float(inside[ok].mean())
        r["n_test"] = int(len(rows))
        res[k] = r
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default=str(REPO_ROOT / "benchmarks" / "_work" / "multifidelity"))
    ap.add_argument("--n-high", type=int, default=16)
    ap.add_argument("--test-n", type=int, default=8)
    ap.add_argument("--cv-members", type=int, default=5, help="networks per CV fold")
    ap.add_argument(
        "--low",
        choices=("kinematic", "fem_coarse"),
        default="kinematic",
        help="low fidelity: the kinematic model, or the FEM on a coarse mesh",
    )
    ap.add_argument("--coarse-mesh", type=float, default=0.14, help="mesh size of fem_coarse [m]")
    ap.add_argument(
        "--output",
        dest="outputs",
        action="append",
        help="output to model (repeat; default all shared)",
    )
    ap.add_argument("--results", default=str(RESULTS), help="markdown results file")
    ap.add_argument("--no-results", action="store_true", help="do not write the results file")
    args = ap.parse_args()
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    t_all = time.perf_counter()
    load0 = os.getloadavg()
    outputs = tuple(args.outputs) if args.outputs else None
    low_dir = low_model(work, args.low, args.coarse_mesh, outputs)
    train_ds, test_ds = fem_sets(work, args.n_high, args.test_n)
    low = SurrogateLow.from_folder(low_dir)
    t0 = time.perf_counter()
    cfg = MFConfig(cv_members=args.cv_members)
    model = fit_multifidelity(
        low,
        train_ds,
        outputs=outputs,
        config=cfg,
        progress=_log,
        dataset_hash=file_sha256(work / "fem_train.h5"),
    )
    fit_s = time.perf_counter() - t0
    model.save(work / "mf_model")
    table = score_table(model)
    _log(table)
    outputs = model.outputs
    t0 = time.perf_counter()
    ref = train(train_ds, outputs=outputs, config=TrainConfig(), progress=_log)
    ref_s = time.perf_counter() - t0
    test = held_out(model, ref, test_ds)
    load1 = os.getloadavg()
    payload = {
        "date_utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "host": platform.node(),
        "cores": os.cpu_count(),
        "git_commit": git_commit(),
        "command": f"benchmarks/bench_multifidelity.py --n-high {args.n_high} "
        f"--test-n {args.test_n} --cv-members {args.cv_members} --low {args.low}"
        + "".join(f" --output {o}" for o in outputs or ()),
        "low": args.low,
        "coarse_mesh_m": args.coarse_mesh if args.low == "fem_coarse" else None,
        "load_average_start": load0,
        "load_average_end": load1,
        "n_high": int((train_ds.status == OK).sum()),
        "fit_s": fit_s,
        "surrogate_train_s": ref_s,
        "total_s": time.perf_counter() - t_all,
        "cv": model.meta["scores"],
        "held_out": test,
        "fem_wall_s_per_sample": float(np.nanmean(train_ds.wall_s)),
    }
    (work / f"bench_multifidelity_{args.low}.json").write_text(json.dumps(payload, indent=2) + "\n")
    lines = [f"{k}: " + ", ".join(f"{c} {v}" for c, v in r.items()) for k, r in test.items()]
    _log("\n".join(lines))
    if not args.no_results:
        write_results(payload, table, Path(args.results))
    _log(f"total {payload['total_s']:.0f} s")


def write_results(p: dict[str, Any], table: str, path: Path = RESULTS) -> None:
    def cell(v: object) -> str:
        return f"{v[0]:.3g} / {v[1]:.3g}" if isinstance(v, list) else "-"

    rows = []
    for k, r in p["held_out"].items():
        rows.append(
            f"| {k} | "
            + " | ".join(cell(r.get(c)) for c in CANDIDATES)
            + f" | {cell(r['surrogate.train on high'])} | {r['chosen']} "
            f"| {r['coverage_90']:.2f} |"
        )
    notes = [f"- {k}: {sc['note']}" for k, sc in p["cv"].items()]
    notes += [
        f"- {k} by route (CV median): "
        + "; ".join(
            f"{c} " + ", ".join(f"{r} {v:.3g}" for r, v in rv.items())
            for c, rv in sc["routes"].items()
        )
        + f"; rho {sc['rho']:.4g}"
        for k, sc in p["cv"].items()
    ]
    text = "\n".join(
        [
            f"# Multi-fidelity correction: {p.get('low', 'kinematic')} (low) -> FEM (high)",
            "",
            f"- date {p['date_utc']}, host {p['host']}, {p['cores']} cores, commit {p['git_commit']}",
            f"- load average at start {p['load_average_start'][0]:.1f}, at end "
            f"{p['load_average_end'][0]:.1f} (machine shared by several helpers: timings are "
            f"under load)",
            f"- command: `.venv/bin/python {p['command']}`",
            f"- {p['n_high']} FEM samples for the fit ({p['fem_wall_s_per_sample']:.1f} s each), "
            f"fit {p['fit_s']:.0f} s, total {p['total_s']:.0f} s",
            "",
            "## Outer cross-validation on the FEM samples (median / p95 relative L2)",
            "",
            "```",
            table,
            "```",
            "",
            *notes,
            "",
            "## Held-out FEM points (median / p95 relative L2; every candidate fitted on all the "
            "FEM samples)",
            "",
            "| output | lo_only | hi_only | correction | surrogate.train on FEM only | chosen "
            "| 90 % coverage |",
            "|---|---|---|---|---|---|---|",
            *rows,
            "",
        ]
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    _log(f"wrote {path}")


if __name__ == "__main__":
    main()
