"""The ``dem`` command group (rom/cli/dem.py)."""

from __future__ import annotations

import json

from click.testing import CliRunner

from rom.cli.dem import dem


def test_bench_slab_silo_small(tmp_path):
    out = tmp_path / "b.json"
    res = CliRunner().invoke(
        dem,
        [
            "bench",
            "slab_silo",
            "--n",
            "300",
            "--steps",
            "50",
            "--cache",
            str(tmp_path / "c"),
            "--json",
            str(out),
        ],
    )
    assert res.exit_code == 0, res.output
    d = json.loads(out.read_text())
    for key in (
        "particle_steps_per_s",
        "n_particles",
        "steps",
        "mean_contacts",
        "discharged_kg",
        "wall_s",
    ):
        assert key in d
    assert d["n_particles"] == 300 and d["steps"] == 50
    assert d["mean_contacts"] > 1.0  # a settled bed
    assert d["particle_steps_per_s"] > 0


def test_bench_rejects_unknown_case(tmp_path):
    res = CliRunner().invoke(dem, ["bench", "nope", "--json", str(tmp_path / "x.json")])
    assert res.exit_code == 2


def test_tube_reports_missing_parameters_as_usage_error(tmp_path):
    res = CliRunner().invoke(
        dem, ["tube", "--material", "wood_15", "--orifice", "0.09", "--json", str(tmp_path / "t")]
    )
    assert res.exit_code == 2
    assert "no DEM contact parameters" in res.output
