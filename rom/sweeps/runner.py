"""Dataset generation: run a sweep spec's samples on Dask workers into one HDF5 store.

The writer (this process) is the only one that touches the file; workers only solve and return
arrays. Re-running the same command on the same file resumes: only samples not yet computed
are submitted (failed ones too with ``retry_failed``). One failing sample is recorded with its
error and the sweep goes on. A solve that returns a non-finite or wrong-signed output is a failed
sample with that reason (:func:`check_outputs`), never an ok one. One writer per file: an
exclusive lock on the target (:func:`rom.sweeps.store.writer_lock`) refuses a second
``generate`` on the same ``--out``. See :mod:`rom.sweeps.store` for the schema and the crash-safety
argument.

Running on an existing Dask cluster (for example one started by dask-jobqueue on SLURM)::

    # on the login node
    python -c "from dask_jobqueue import SLURMCluster; c = SLURMCluster(cores=1, memory='2GB',
               processes=1, walltime='02:00:00'); c.scale(jobs=32); print(c.scheduler_address)
               ; input()"
    shaftrom dataset generate SPEC.toml --out FILE.h5 --scheduler tcp://HOST:PORT

The workers need the same shaftrom installation (same code version: it is recorded in the
file's provenance).
"""

from __future__ import annotations

import logging
import os
import platform
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rom.case import Case
from rom.errors import ClusterError
from rom.provenance import provenance
from rom.sweeps.solvers import get_solver
from rom.sweeps.spec import SweepSpec
from rom.sweeps.store import (
    FAILED,
    MISSING,
    OK,
    Dataset,
    StoreError,
    commit,
    load_dataset,
    new_dataset,
    record,
    remove_stale_temporaries,
    writer_lock,
)

#: Threads per worker process for BLAS/OpenMP/numba: one, so N workers use N cores.
_WORKER_THREAD_VARS = (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "NUMBA_NUM_THREADS",
)


#: Scalar outputs that are non-negative by their physics (names or name prefixes): a negative
#: value is a solver failure, not a result.
NON_NEGATIVE_OUTPUTS = (
    "discharge_",
    "mass_flow_",
    "rtd_",
    "dp_",
    "bed_reynolds",
    "stagnant_fraction",
    "continuity_error",
    "n_particles",
    "steady_time_s",
    "averaged_over_s",
    "wall_s_per_simulated_s",
)
#: Seconds to wait for an existing Dask scheduler before giving up.
SCHEDULER_TIMEOUT_S = 20


def check_outputs(values: dict[str, np.ndarray]) -> str:
    """Why a solve's outputs cannot be stored as ok ("" when they can).

    Scalars must be finite and, for the quantities of :data:`NON_NEGATIVE_OUTPUTS`, not
    negative; arrays must hold no infinity (NaN marks points outside a profile) and must not be
    all NaN.
    """
    for name, raw in values.items():
        v = np.asarray(raw, dtype=float)
        if v.ndim == 0:
            x = float(v)
            if not np.isfinite(x):
                return f"output {name} = {x} is not finite"
            if x < 0.0 and name.startswith(NON_NEGATIVE_OUTPUTS):
                return f"output {name} = {x:.6g} is negative (a non-negative quantity)"
        elif np.isinf(v).any():
            return f"output {name} holds {int(np.isinf(v).sum())} infinite value(s)"
        elif v.size and np.isnan(v).all():
            return f"output {name} is NaN everywhere"
    return ""


def sample_seed(spec_seed: int, index: int) -> int:
    """Per-sample seed, independent of the order in which samples run."""
    return int(np.random.SeedSequence([spec_seed, index]).generate_state(1, dtype=np.uint32)[0])


@dataclass(frozen=True)
class SampleResult:
    """What a worker returns for one sample."""

    index: int
    status: int
    values: dict[str, np.ndarray] | None
    error: str
    wall_s: float
    host: str
    case_hash: str
    provenance: dict[str, str]


def solve_sample(
    index: int, case: Case, solver_name: str, numerics: dict[str, object], seed: int
) -> SampleResult:
    """Solve one sample; any exception becomes a failed result carrying the error."""
    t0 = time.perf_counter()
    try:
        out = get_solver(solver_name).solve(case, numerics, seed)
        reason = check_outputs(out.values)
        if reason:
            return SampleResult(
                index,
                FAILED,
                None,
                f"rejected: {reason}",
                time.perf_counter() - t0,
                platform.node(),
                case.hash,
                out.provenance,
            )
        return SampleResult(
            index,
            OK,
            out.values,
            "",
            time.perf_counter() - t0,
            platform.node(),
            case.hash,
            out.provenance,
        )
    except Exception as exc:  # noqa: BLE001 - a failing sample must not stop the sweep
        tb = traceback.format_exception_only(type(exc), exc)[-1].strip()
        return SampleResult(
            index, FAILED, None, tb, time.perf_counter() - t0, platform.node(), case.hash, {}
        )


def open_or_create(spec: SweepSpec, path: Path) -> Dataset:
    """The dataset of ``spec`` at ``path``: resumed if the file exists, else laid out anew.

    Call it holding :func:`rom.sweeps.store.writer_lock`; temporaries of commits interrupted by
    a kill are removed (only those whose process is gone), the target itself is intact.
    """
    remove_stale_temporaries(path)
    if path.exists():
        ds = load_dataset(path)
        if ds.attrs.get("spec_hash") != spec.hash:
            raise StoreError(
                f"{path} was made by another spec (spec hash {ds.attrs.get('spec_hash')!s:.12}, "
                f"this spec {spec.hash:.12}); use a new --out file"
            )
        return ds
    solver = get_solver(spec.solver)
    numerics = dict(spec.numerics)
    outs = solver.outputs(spec.case, numerics)
    design = spec.design()
    attrs = {
        "spec_name": spec.name,
        "spec_hash": spec.hash,
        "spec_toml": spec.source_text,
        "solver": spec.solver,
        "numerics_json": dict(spec.numerics),
        "base_case_hash": spec.case.hash,
        "base_case_toml": spec.case.to_toml(),
        **{k: str(v) for k, v in provenance().items() if k != "inputs"},
    }
    ds = new_dataset(
        attrs=attrs,
        design=design,
        input_order=list(spec.parameter_names),
        output_specs=[(o.name, o.shape, o.unit, o.description) for o in outs],
        grids=solver.grids(spec.case, numerics),
        seeds=np.array([sample_seed(spec.seed, i) for i in range(len(design))], dtype=np.int64),
    )
    commit(ds, path)
    return ds


def _record(ds: Dataset, r: SampleResult) -> None:
    record(
        ds,
        r.index,
        status=r.status,
        values=r.values,
        error=r.error,
        wall_s=r.wall_s,
        host=r.host,
        case_hash=r.case_hash,
        provenance=r.provenance,
    )


def generate(
    spec: SweepSpec,
    out: str | Path,
    *,
    workers: int = 2,
    scheduler: str | None = None,
    retry_failed: bool = False,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> Dataset:
    """Run the missing samples of ``spec`` into ``out`` and return the dataset.

    Parameters
    ----------
    spec : SweepSpec
        Validated sweep.
    out : path
        HDF5 file; created, or resumed when it exists (it must come from the same spec).
    workers : int
        Local Dask worker processes (one thread each); 0 solves in this process.
    scheduler : str or None
        Address of an existing Dask scheduler; then ``workers`` is ignored.
    retry_failed : bool
        Also recompute samples recorded as failed.
    """
    if workers < 0:
        raise ValueError(f"workers = {workers}: 0 (in-process) or more worker processes")
    path = Path(out)
    if path.parent and not path.parent.exists():
        path.parent.mkdir(parents=True)
    with writer_lock(path):
        return _generate(spec, path, workers, scheduler, retry_failed, progress, log)


def _generate(
    spec: SweepSpec,
    path: Path,
    workers: int,
    scheduler: str | None,
    retry_failed: bool,
    progress: bool,
    log: Callable[[str], None],
) -> Dataset:
    ds = open_or_create(spec, path)
    todo = [int(i) for i in ds.indices(MISSING)]
    if retry_failed:
        todo += [int(i) for i in ds.indices(FAILED)]
    todo.sort()
    done_before = int((ds.status == OK).sum())
    log(
        f"{spec.name}: {ds.n_samples} samples, {done_before} done, {len(todo)} to compute "
        f"({spec.solver}) -> {path}"
    )
    if not todo:
        return ds
    cases = spec.cases()
    numerics = dict(spec.numerics)
    bar = _bar(len(todo), spec.name, progress)
    n_failed = 0

    def take(r: SampleResult) -> None:
        nonlocal n_failed
        _record(ds, r)
        n_failed += r.status == FAILED
        bar.update(1)
        bar.set_postfix(failed=n_failed)

    try:
        if workers == 0 and scheduler is None:
            for i in todo:
                take(solve_sample(i, cases[i], spec.solver, numerics, int(ds.seed[i])))
                commit(ds, path)
        else:
            _run_dask(ds, path, todo, cases, spec.solver, numerics, workers, scheduler, take)
    finally:
        bar.close()
    ok = int((ds.status == OK).sum())
    log(
        f"{spec.name}: {ok} ok, {int((ds.status == FAILED).sum())} failed, "
        f"{int((ds.status == MISSING).sum())} not computed"
    )
    return ds


def _run_dask(
    ds: Dataset,
    path: Path,
    todo: list[int],
    cases: list[Case],
    solver: str,
    numerics: dict[str, Any],
    workers: int,
    scheduler: str | None,
    take: Callable[[SampleResult], None],
) -> None:
    from dask.distributed import Client, LocalCluster, as_completed

    if scheduler is None:
        for var in _WORKER_THREAD_VARS:
            os.environ.setdefault(var, "1")
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            # any free port: the default 8787 clashes with a second job on the same host
            dashboard_address=":0",
            silence_logs=logging.ERROR,
        )
        client = Client(cluster)
    else:
        cluster = None
        try:
            client = Client(scheduler, timeout=f"{SCHEDULER_TIMEOUT_S}s")
        except (OSError, ValueError, TypeError) as exc:
            raise ClusterError(
                f"--scheduler {scheduler}: cannot connect ({type(exc).__name__}: {exc}); "
                f"give the address of a running Dask scheduler, e.g. tcp://HOST:8786"
            ) from exc
    try:
        futures = [
            client.submit(
                solve_sample,
                i,
                cases[i],
                solver,
                numerics,
                int(ds.seed[i]),
                key=f"sample-{i}-{ds.attrs['spec_hash'][:12]}",
                pure=False,
            )
            for i in todo
        ]
        pending = as_completed(futures)
        for fut in pending:
            take(fut.result())
            # drain whatever else has finished, then commit once: each finished sample is on
            # disk before we wait for the next one
            for extra in list(pending.next_batch(block=False)) if pending.has_ready() else []:
                take(extra.result())
            commit(ds, path)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def set_postfix(self, **kw: object) -> None:
        pass

    def close(self) -> None:
        pass


def _bar(total: int, name: str, enabled: bool) -> Any:
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, desc=name, unit="sample", dynamic_ncols=True)
