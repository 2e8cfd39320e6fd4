"""Replay the bad-input corpus of tests/test_bad_inputs.py once and count the outcomes by class.

Prints JSON: per class the items, how many ended in exit 0 and in exit 2, the failures of the
contract (traceback, hang, several lines, wrong outcome), and the wall time of the replay. The
figures of ``benchmarks/results/reliability.json`` come from this script::

    OMP_NUM_THREADS=1 nice .venv/bin/python benchmarks/reliability_corpus.py
"""

from __future__ import annotations

import collections
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]


def main() -> int:
    import _pytest.outcomes
    import test_bad_inputs as corpus

    from rom.provenance import file_sha256
    from rom.surrogate import TrainConfig, train
    from rom.sweeps import runner
    from rom.sweeps.spec import load_spec

    base = Path(tempfile.mkdtemp(prefix="shaftrom-corpus-"))
    t0 = time.perf_counter()
    ds = runner.generate(
        load_spec(corpus.SPECS / "closed_form.toml"),
        base / "d.h5",
        workers=0,
        progress=False,
        log=lambda m: None,
    )
    cfg = TrainConfig(
        members=2, width=8, depth=1, max_epochs=10, lbfgs_steps=1, patience=1, cv_folds=2
    )
    train(ds, config=cfg, design="direct", dataset_hash=file_sha256(base / "d.h5")).save(
        base / "model"
    )
    shared = {"dataset": base / "d.h5", "model": base / "model"}
    setup_s = time.perf_counter() - t0
    counts: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    failures = []
    slowest = (0.0, "")
    t0 = time.perf_counter()
    for k, item in enumerate(corpus.ITEMS):
        tmp = base / f"item{k}"
        tmp.mkdir()
        c = counts[item.cls]
        c["items"] += 1
        try:
            code, out, err, wall = corpus.replay(item, tmp, shared)
            corpus.check_outcome(item, code, out, err)
            c[f"exit {code}"] += 1
            slowest = max(slowest, (wall, item.id))
        except (AssertionError, _pytest.outcomes.Failed) as exc:
            c["contract broken"] += 1
            failures.append(f"{item.id}: {str(exc).splitlines()[0]}")
    replay_s = time.perf_counter() - t0
    doc = {
        "items": len(corpus.ITEMS),
        "classes": {k: dict(v) for k, v in sorted(counts.items())},
        "failures": failures,
        "setup_s": round(setup_s, 1),
        "replay_s": round(replay_s, 1),
        "slowest_item": {"id": slowest[1], "wall_s": round(slowest[0], 2)},
    }
    print(json.dumps(doc, indent=2))
    return 1 if failures else 0


if __name__ == "__main__":
    raise SystemExit(main())
