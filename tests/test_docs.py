"""Tests of the documentation: README shape, links, generated docs, CLI reference, code names."""

from __future__ import annotations

import copy
import importlib
import importlib.util
import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
DOCS = ROOT / "docs"
PAGES = [README, *sorted(DOCS.glob("*.md"))]

LINK = re.compile(r"(?<!!)\[[^\]]*\]\(([^)\s]+)\)")
FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.S | re.M)


def _validation_doc():
    """The docs generator, imported from its file (benchmarks/ is not a package)."""
    path = ROOT / "benchmarks" / "validation_doc.py"
    spec = importlib.util.spec_from_file_location("validation_doc", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _slug(heading: str) -> str:
    keep = "".join(c for c in heading.strip().lower() if c.isalnum() or c in " -_")
    return keep.replace(" ", "-")


def _anchors(page: Path) -> set[str]:
    text = FENCE.sub("", page.read_text(encoding="utf-8"))
    return {_slug(m.group(1)) for m in re.finditer(r"^#+\s+(.*)$", text, re.M)}


def test_readme_is_short_and_opens_with_the_two_commands() -> None:
    text = README.read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 150
    first = FENCE.search(text)
    assert first is not None
    block = first.group(2)
    assert re.search(r"^make demo\b", block, re.M) and re.search(r"^make test\b", block, re.M)
    makefile = (ROOT / "Makefile").read_text(encoding="utf-8")
    assert re.search(r"^demo:", makefile, re.M) and re.search(r"^test:", makefile, re.M)


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_relative_link_resolves(page: Path) -> None:
    text = FENCE.sub("", page.read_text(encoding="utf-8"))
    bad = []
    for target in LINK.findall(text):
        if re.match(r"[a-z]+:", target):
            continue
        path_part, _, anchor = target.partition("#")
        dest = (page.parent / path_part).resolve() if path_part else page
        if not dest.exists():
            bad.append(target)
        elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
            bad.append(target)
    assert not bad, f"{page.name}: links that do not resolve: {bad}"


def test_validation_and_cli_docs_match_their_sources() -> None:
    assert _validation_doc().main(["--check"]) == 0


def test_validation_check_fails_when_a_record_changes() -> None:
    vd = _validation_doc()
    records = vd.load_records()
    changed = copy.deepcopy(records)
    changed[0]["figures"][0]["value"] = "not the recorded value"
    current = (DOCS / "validation.md").read_text(encoding="utf-8")
    assert vd.render_validation(records) == current
    assert vd.render_validation(changed) != current


def test_validation_records_cover_the_topics_and_name_their_runs() -> None:
    vd = _validation_doc()
    records = vd.load_records()
    names = {r["_file"] for r in records}
    for topic in (
        "dem-lammps-speed",
        "dem-cost-flatness",
        "fem-mesh-convergence",
        "rtd-convergence",
        "surrogate-accuracy",
        "multifidelity",
        "loop",
        "measured-tube-pressure-drop",
        "measured-discharge",
        "measured-shaft",
        "fem-vs-dem",
    ):
        assert f"{topic}.json" in names
    for r in records:
        for run in r["runs"].values():
            assert run["command"] and run["date"] and run["machine"] and run["cores"] >= 1


def test_a_malformed_record_is_refused(tmp_path: Path) -> None:
    vd = _validation_doc()
    good = vd.load_records()[0]
    bad = {k: v for k, v in good.items() if k != "_file"}
    bad["figures"] = [{**bad["figures"][0], "run": "no-such-run"}]
    (tmp_path / "bad.json").write_text(json.dumps(bad), encoding="utf-8")
    with pytest.raises(vd.RecordError, match="unknown run"):
        vd.load_records(tmp_path)


def test_cli_reference_names_every_command_and_option() -> None:
    import click

    text = (DOCS / "cli.md").read_text(encoding="utf-8")
    sections = dict(re.findall(r"^## (shaftrom[^\n]*)\n(.*?)(?=^## |\Z)", text, re.S | re.M))
    missing = []
    for name, cmd in _validation_doc().command_tree():
        body = sections.get(name)
        if body is None:
            missing.append(name)
            continue
        for param in cmd.params:
            if isinstance(param, click.Option):
                missing += [f"{name} {o}" for o in param.opts if f"`{o}`" not in body]
    assert not missing, f"docs/cli.md lacks: {missing}"


def _python_blocks() -> list[str]:
    blocks = []
    for page in PAGES:
        text = page.read_text(encoding="utf-8")
        blocks += [m.group(2) for m in FENCE.finditer(text) if m.group(1) == "python"]
    return blocks


def test_names_used_in_the_python_examples_exist() -> None:
    import rom

    code = "\n".join(_python_blocks())
    missing = []
    for name in sorted(set(re.findall(r"\brom\.([A-Za-z_]\w*)", code))):
        if name not in rom.__all__ and importlib.util.find_spec(f"rom.{name}") is None:
            missing.append(f"rom.{name}")
    for module, names in re.findall(r"^from (rom[\w.]*) import ([\w, ]+)$", code, re.M):
        mod = importlib.import_module(module)
        missing += [
            f"{module}.{n.strip()}" for n in names.split(",") if not hasattr(mod, n.strip())
        ]
    assert not missing, f"the examples use names that do not exist: {missing}"
