"""The packages' imports point one way: core <- records <- studies <- server (docs/architecture.md).

Read from the source with :mod:`ast` (nothing is imported): every ``import`` and ``from ...
import`` of every module, at any depth (a function's lazy import is an arrow too), resolved to
project modules. A rule broken or a cycle between files fails with the import that does it.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("core", "records", "studies", "server")
#: Third-party modules each package may use besides the standard library.
THIRD_PARTY = {
    "core": {"numpy", "scipy", "numba"},
    "records": {"numpy", "psycopg", "psycopg_pool"},
    "studies": {"numpy", "scipy", "pingouin", "pandas", "matplotlib"},
}
#: Project packages each package may import (server: anything below it).
MAY_IMPORT = {"core": set(), "records": {"core"}, "studies": {"core", "records"},
              "server": {"core", "records", "studies"}}
#: Standard-library modules the sans-I/O core must not touch (GUIDE: the server owns time and I/O).
CORE_FORBIDDEN = {"asyncio", "sqlite3", "socket", "time", "threading", "fastapi", "starlette"}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules() -> dict[str, Path]:
    found = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            found[module_name(path)] = path
    return found


def imports_of(name: str, path: Path) -> list[tuple[str, int]]:
    """(absolute module name, line) of every import in the file; relative ones resolved."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            out.append((target, node.lineno))
            out += [(f"{target}.{a.name}", node.lineno) for a in node.names]  # `from pkg import module`
    return out


MODULES = modules()


def project_target(target: str) -> str | None:
    """The project module an import names (the longest known prefix), or None if external."""
    parts = target.split(".")
    for n in range(len(parts), 0, -1):
        candidate = ".".join(parts[:n])
        if candidate in MODULES:
            return candidate
    return None


def edges() -> dict[str, dict[str, int]]:
    graph: dict[str, dict[str, int]] = {m: {} for m in MODULES}
    for name, path in MODULES.items():
        for target, line in imports_of(name, path):
            hit = project_target(target)
            if hit is not None and hit != name and not name.startswith(hit + "."):
                graph[name].setdefault(hit, line)
    return graph


GRAPH = edges()


def violations(pkg: str, where: str, imports: list[tuple[str, int]]) -> list[str]:
    """The imports of one file of ``pkg`` that break the layering, as readable lines."""
    wrong = []
    for target, line in imports:
        top = target.split(".")[0]
        if top in PACKAGES:
            if top != pkg and top not in MAY_IMPORT[pkg]:
                wrong.append(f"{where}:{line} imports {target} ({pkg} may import "
                             f"{sorted(MAY_IMPORT[pkg]) or 'no project package'})")
        elif pkg in THIRD_PARTY and top not in sys.stdlib_module_names and top not in THIRD_PARTY[pkg]:
            wrong.append(f"{where}:{line} imports {target}: not the standard library nor one of "
                         f"{sorted(THIRD_PARTY[pkg])}")
        elif pkg == "core" and top in CORE_FORBIDDEN:
            wrong.append(f"{where}:{line} imports {target}: core/ is sans-I/O")
    return wrong


@pytest.mark.parametrize("pkg", PACKAGES)
def test_imports_point_down(pkg):
    wrong = []
    for name, path in MODULES.items():
        if name.split(".")[0] == pkg:
            wrong += violations(pkg, str(path.relative_to(ROOT)), imports_of(name, path))
    assert not wrong, "imports that run back up or out:\n" + "\n".join(wrong)


def test_only_server_bench_and_tests_import_server():
    others = [p for p in ROOT.rglob("*.py")
              if p.relative_to(ROOT).parts[0] not in ("server", "bench", "tests", ".venv", "build")
              and not any(part.startswith(".") for part in p.relative_to(ROOT).parts)]
    wrong = []
    for path in others:
        for target, line in imports_of(module_name(path), path):
            if target.split(".")[0] == "server":
                wrong.append(f"{path.relative_to(ROOT)}:{line} imports {target}")
    assert not wrong, "\n".join(wrong)


def test_bench_does_not_import_tests():
    """The benches run from a clean clone without the test suite: what they share with the tests
    (loopback ports, a served app, a throwaway PostgreSQL cluster, Chromium) is server.devtools."""
    wrong = []
    for path in sorted((ROOT / "bench").rglob("*.py")):
        for target, line in imports_of(module_name(path), path):
            if target.split(".")[0] == "tests":
                wrong.append(f"{path.relative_to(ROOT)}:{line} imports {target}")
    assert not wrong, "\n".join(wrong)


def find_cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """Every cycle a depth-first walk meets (each as its modules, first repeated at the end)."""
    colour: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(m: str) -> None:
        colour[m] = 1
        stack.append(m)
        for n in graph[m]:
            if colour.get(n) == 1:
                cycles.append(stack[stack.index(n):] + [n])
            elif n not in colour:
                visit(n)
        stack.pop()
        colour[m] = 2

    for m in sorted(graph):
        if m not in colour:
            visit(m)
    return cycles


def test_no_import_cycle_between_files():
    cycles = find_cycles(GRAPH)
    shown = [" -> ".join(f"{a} (line {GRAPH[a][b]})" for a, b in zip(c, c[1:])) + f" -> {c[-1]}" for c in cycles]
    assert not cycles, "import cycles:\n" + "\n".join(shown)


def test_the_walk_sees_real_arrows():
    """The graph is not empty by accident: known arrows of the tree are in it."""
    assert "core.plant" in GRAPH["core.trial"]
    assert "records.backends" in GRAPH["server.runtime"]
    assert "server.session.protocol" in GRAPH["server.session.adapter"]  # a relative import
    assert "server.monitor.live" in GRAPH["server.runtime"]  # a lazy one, inside a function


def test_the_checks_catch_a_back_arrow_and_a_cycle(tmp_path):
    planted = tmp_path / "planted.py"
    planted.write_text("from studies import plan\nfrom .store import Store\nimport fastapi\n")
    wrong = violations("records", "records/planted.py", imports_of("records.planted", planted))
    assert [w.split(" imports ")[1].split(" ")[0] for w in wrong] == ["studies", "studies.plan", "fastapi:"]
    assert find_cycles({"a": {"b": 1}, "b": {"c": 1}, "c": {"a": 1}, "d": {"a": 1}}) == [["a", "b", "c", "a"]]
    assert find_cycles({"a": {"b": 1}, "b": {}, "c": {"a": 1, "b": 1}}) == []
