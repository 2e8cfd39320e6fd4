"""The command line: every command has --help; bad input exits 2 with one line."""

from __future__ import annotations

import json

import pytest

from rom.cli import main

COMMANDS = [
    [], ["case"], ["case", "show"], ["measured"], ["measured", "check"], ["correlations"],
    ["demo"], ["dataset"], ["dataset", "generate"], ["dataset", "info"], ["train"], ["check"],
    ["optimise"], ["fem"], ["fem", "solve"], ["dem"], ["dem", "bench"], ["dem", "tube"],
    ["dem", "shaft"], ["coupling"], ["coupling", "tube"], ["coupling", "discharge"],
    ["compare"], ["train-mf"], ["loop"],
]  # fmt: skip


@pytest.mark.parametrize("cmd", COMMANDS)
def test_help_everywhere(cmd, capsys):
    assert main([*cmd, "--help"]) == 0
    assert "Usage:" in capsys.readouterr().out


def test_case_show_default_and_file(tmp_path, capsys):
    assert main(["case", "show", "--save", str(tmp_path / "c.toml")]) == 0
    out = capsys.readouterr().out
    assert "bfi_demonstrator_dr" in out and "level_4" in out and "arching limit" in out
    assert main(["case", "show", str(tmp_path / "c.toml")]) == 0


def test_bad_case_file_exits_2_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    from rom.case.defaults import demonstrator_case

    bad.write_text(demonstrator_case().to_toml().replace("d50_m = 0.0143", "d50_m = 0.025"))
    assert main(["case", "show", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("shaftrom: error:") and "below 20 mm" in err
    assert main(["case", "show", str(tmp_path / "missing.toml")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_measured_check_and_correlations_json(measured_dir, tmp_path, capsys):
    assert main(["measured", "check", str(measured_dir)]) == 0
    out = capsys.readouterr().out
    assert "tube_pressure_drop.csv" in out and "findings:" in out
    js = tmp_path / "c.json"
    assert main(["correlations", str(measured_dir), "--json", str(js)]) == 0
    payload = json.loads(js.read_text())
    assert len(payload["rows"]) == 30 and "pressure_gradient:ergun" in payload["mean_abs_rel_error"]


def test_bad_folder_and_bad_option_exit_2(tmp_path, capsys):
    assert main(["measured", "check", str(tmp_path)]) == 2
    assert "materials.csv is missing" in capsys.readouterr().err
    assert main(["correlations", "--bogus"]) == 2
