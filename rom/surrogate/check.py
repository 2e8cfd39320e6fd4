"""Model versus full solver: fresh points in the training domain, solved both ways.

The points are a new Latin-hypercube design inside the surrogate's training box (categorical
inputs from their training levels), run as a real dataset job (same solver, same numerics, same
base case as the training data), so the check is itself a dataset file with provenance.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from rom.surrogate.ensemble import Surrogate, dataset_inputs, rel_l2
from rom.sweeps.runner import generate
from rom.sweeps.spec import Parameter, SweepSpec, spec_of_dataset
from rom.sweeps.store import OK, Dataset


def training_spec(model: Surrogate) -> SweepSpec:
    """The sweep spec of the model's training data."""
    return spec_of_dataset(model.meta["training"])  # type: ignore[arg-type]


def domain_spec(model: Surrogate, n: int, seed: int, name_suffix: str = "check") -> SweepSpec:
    """A Latin-hypercube spec of ``n`` points inside the model's training domain."""
    base = training_spec(model)
    sp = model.space
    params = [
        Parameter(name, low=lo, high=hi)
        for name, lo, hi in zip(sp.numeric, sp.low, sp.high, strict=True)
    ]
    params += [Parameter(name, values=levels) for name, levels in sp.categorical]
    spec = replace(
        base,
        name=f"{base.name}_{name_suffix}",
        parameters=tuple(params),
        samples=n,
        seed=seed,
        sampler="lhs",
        description=f"{n} LHS points in the training box of a surrogate",
    )
    spec = replace(spec, source_text=spec.to_toml())
    spec.cases()  # every point must still be a valid case
    return spec


@dataclass(frozen=True)
class CheckReport:
    """Errors of the surrogate against the solver on fresh points, per output."""

    per_output: dict[str, dict[str, float]]
    primary: str
    n_ok: int
    speedup: float
    solver_s_per_sample: float
    surrogate_s_per_sample: float

    def to_json(self) -> dict[str, object]:
        p = self.per_output[self.primary]
        return {
            "primary_output": self.primary,
            "median_rel_l2": p["median_rel_l2"],
            "p95_rel_l2": p["p95_rel_l2"],
            "coverage_90": p["coverage"],
            "speedup": self.speedup,
            "n": self.n_ok,
            "solver_s_per_sample": self.solver_s_per_sample,
            "surrogate_s_per_sample": self.surrogate_s_per_sample,
            "outputs": self.per_output,
        }


def primary_output(model: Surrogate) -> str:
    """The descent profiles if the model has them, else its first output."""
    arrays = [n for n, h in model.heads.items() if int(np.prod(h.codec.shape)) > 1]
    return arrays[0] if arrays else model.outputs[0]


def evaluate(model: Surrogate, ds: Dataset) -> CheckReport:
    """Compare the model with the solver's ok samples of ``ds``."""
    rows = np.flatnonzero(ds.status == OK)
    x = dataset_inputs(ds, rows)
    t0 = time.perf_counter()
    pred = model.predict(x, warn=False)
    t_model = (time.perf_counter() - t0) / max(len(rows), 1)
    per = {}
    for name in model.outputs:
        truth = ds.outputs[name][rows]
        err = rel_l2(pred.mean[name], truth)
        ok = np.isfinite(truth)
        inside = (truth >= pred.lower[name]) & (truth <= pred.upper[name])
        per[name] = {
            "median_rel_l2": float(np.median(err)),
            "p95_rel_l2": float(np.quantile(err, 0.95)),
            "max_rel_l2": float(np.max(err)),
            "coverage": float(inside[ok].mean()),
        }
    t_solver = float(np.median(ds.wall_s[rows]))
    return CheckReport(
        per,
        primary_output(model),
        int(len(rows)),
        t_solver / max(t_model, 1e-12),
        t_solver,
        t_model,
    )


def parity_plot(model: Surrogate, ds: Dataset, path: Path) -> Path:
    """Surrogate against solver for every output (one panel each), with 90 % intervals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = np.flatnonzero(ds.status == OK)
    pred = model.predict(dataset_inputs(ds, rows), warn=False)
    names = model.outputs
    fig, axes = plt.subplots(1, len(names), figsize=(4.5 * len(names), 4.2), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        t = ds.outputs[name][rows].ravel()
        m = pred.mean[name].ravel()
        half = 0.5 * (pred.upper[name] - pred.lower[name]).ravel()
        ok = np.isfinite(t) & np.isfinite(m)
        ax.errorbar(t[ok], m[ok], yerr=half[ok], fmt=".", ms=3, alpha=0.5, elinewidth=0.5)
        lo, hi = float(np.min(t[ok])), float(np.max(t[ok]))
        ax.plot([lo, hi], [lo, hi], "k-", lw=0.8)
        unit = ds.output_attrs[name].get("unit", "")
        ax.set_xlabel(f"solver {name} [{unit}]")
        ax.set_ylabel("surrogate (90 % interval)")
        ax.set_title(name, fontsize=9)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def run_check(
    model_dir: str | Path,
    n: int,
    out: str | Path,
    *,
    seed: int = 12345,
    workers: int = 2,
    log: Callable[[str], None] = print,
) -> CheckReport:
    """Draw ``n`` fresh points, solve them, compare; write check.h5, check.json, parity.png."""
    model = Surrogate.load(model_dir)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    spec = domain_spec(model, n, seed)
    ds = generate(spec, out / "check.h5", workers=workers, log=log)
    report = evaluate(model, ds)
    parity_plot(model, ds, out / "parity.png")
    (out / "check.json").write_text(json.dumps(report.to_json(), indent=2) + "\n", encoding="utf-8")
    return report
