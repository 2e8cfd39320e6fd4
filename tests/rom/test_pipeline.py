"""The main job (rom.pipeline) end to end on a smoke-size FEM sweep."""

from __future__ import annotations

import json
from pathlib import Path

from rom.cli import main


def test_demo_main_job_end_to_end_smoke(measured_dir, tmp_path, capsys):
    spec = Path(__file__).resolve().parents[1] / "data" / "fem_smoke.toml"
    argv = ["demo", "--out", str(tmp_path), "--measured", str(measured_dir), "--spec", str(spec),
            "--workers", "2", "--check-n", "2", "--trials", "12", "--max-epochs", "100",
            "--rounds", "1"]  # fmt: skip
    assert main(argv) == 0
    (run,) = list(tmp_path.iterdir())
    for name in ("closed_form_vs_measured.png", "profiles.png", "rtd.png", "report.html",
                 "dataset.h5", "model/model.json", "check/parity.png", "optimise/optimise.json",
                 "loop/loop.md"):  # fmt: skip
        assert (run / name).exists(), name
    results = json.loads((run / "results.json").read_text())
    assert results["provenance"]["inputs"]["case_hash"] == results["case"]["hash"]
    assert results["dataset"]["ok"] >= 10
    optima = results["optimisation"]["optima"]
    # every optimum was solved by the FEM, or says why the FEM gave no result there
    assert all((o["solver"] is None) != (o["solver_error"] is None) for o in optima)
    assert any(o["solver"] is not None for o in optima)
    html = (run / "report.html").read_text()
    assert html.count("data:image/png;base64") >= 6
