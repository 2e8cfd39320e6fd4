"""The layout's rules, read from the source: no import cycles, engines apart, modules that say their role.

Every import statement counts, at module level, inside functions and under ``TYPE_CHECKING``:
a cycle hidden in a function is still a cycle. Modules loaded by name through
``importlib.import_module`` count too (any string in such a module that names a module of the
tree is taken as an import).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("rom", "dem_core", "fem_core")
#: Modules longer than this state at the top of their docstring why they are not split.
MAX_LINES = 800
LONG_REASON = "Longer than 800 lines because"


def _modules() -> dict[str, Path]:
    out: dict[str, Path] = {}
    for pkg in PACKAGES:
        for path in sorted((REPO / pkg).rglob("*.py")):
            parts = list(path.relative_to(REPO).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """The longest module of the tree that ``name`` names (``a.b.c`` -> ``a.b`` if c is not one)."""
    while name:
        if name in MODULES:
            return name
        name = name.rpartition(".")[0]
    return None


def _imports(module: str, path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    is_pkg = path.name == "__init__.py"
    base = module.split(".") if is_pkg else module.split(".")[:-1]
    found: set[str] = set()
    dynamic = False
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                found.add(alias.name)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                anchor = base[: len(base) - node.level + 1]
                stem = ".".join([*anchor, node.module] if node.module else anchor)
            else:
                stem = node.module or ""
            for alias in node.names:
                found.add(f"{stem}.{alias.name}" if _resolve(f"{stem}.{alias.name}") else stem)
                if _resolve(f"{stem}.{alias.name}") != f"{stem}.{alias.name}":
                    found.add(stem)
        elif isinstance(node, ast.Call):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            if name in ("import_module", "importorskip"):
                dynamic = True
    if dynamic:
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                if node.value in MODULES:
                    found.add(node.value)
    edges = {r for r in map(_resolve, found) if r is not None}
    edges.discard(module)
    return edges


GRAPH = {m: _imports(m, p) for m, p in MODULES.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = 0
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on.add(root)
        while work:
            node, it = work[-1]
            for nxt in it:
                if nxt not in index:
                    index[nxt] = low[nxt] = counter
                    counter += 1
                    stack.append(nxt)
                    on.add(nxt)
                    work.append((nxt, iter(sorted(graph.get(nxt, ())))))
                    break
                if nxt in on:
                    low[node] = min(low[node], index[nxt])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    comp = []
                    while True:
                        m = stack.pop()
                        on.discard(m)
                        comp.append(m)
                        if m == node:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
    return out


def test_the_cycle_finder_finds_a_cycle_through_a_function_level_import(tmp_path):
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _cycles(graph) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []
    src = tmp_path / "m.py"
    src.write_text("def f():\n    from rom.case import model\n", encoding="utf-8")
    assert "rom.case.model" in _imports("x", src)


def test_no_import_cycles():
    cycles = _cycles(GRAPH)
    assert not cycles, "import cycles:\n" + "\n".join(" <-> ".join(c) for c in cycles)


@pytest.mark.parametrize("engine", ["dem_core", "fem_core"])
def test_engines_import_nothing_of_rom_or_each_other(engine):
    other = {"dem_core": "fem_core", "fem_core": "dem_core"}[engine]
    bad = {
        m: sorted(t for t in targets if t.split(".")[0] in ("rom", other))
        for m, targets in GRAPH.items()
        if m.split(".")[0] == engine
    }
    bad = {m: t for m, t in bad.items() if t}
    assert not bad, f"{engine} imports: {bad}"


def test_rom_uses_only_the_engines_public_api():
    bad = {}
    for m, targets in GRAPH.items():
        if not m.startswith("rom"):
            continue
        private = sorted(
            t for t in targets if t.split(".")[0] in ("dem_core", "fem_core") and "._" in t
        )
        if private:
            bad[m] = private
    assert not bad, f"rom reaches into private engine modules: {bad}"


def test_every_module_says_its_role_and_long_ones_say_why():
    missing, long_ = [], []
    for m, path in MODULES.items():
        text = path.read_text(encoding="utf-8")
        doc = ast.get_docstring(ast.parse(text))
        if not doc or not doc.strip().splitlines()[0].strip():
            missing.append(m)
        elif len(text.splitlines()) > MAX_LINES and LONG_REASON not in doc:
            long_.append(f"{m} ({len(text.splitlines())} lines)")
    assert not missing, f"modules without a docstring that says their role: {missing}"
    assert not long_, f"modules over {MAX_LINES} lines without '{LONG_REASON} ...': {long_}"


def test_rom_shows_its_stages():
    top = sorted(p.name for p in (REPO / "rom").glob("*.py"))
    assert len(top) <= 8, f"modules directly in rom/: {top}"
    stages = "case physics measured engines sweeps surrogate optimise validation loop reporting cli"
    for stage in stages.split():
        assert (REPO / "rom" / stage / "__init__.py").is_file(), stage
