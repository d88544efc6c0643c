"""The import graph of ``core/``, ``conf/``, ``cli/`` and ``env/``, built from the source with every
import counted (function-level and ``TYPE_CHECKING`` ones too), has no cycle; the command
registry names functions that exist; imports run core <- conf <- cli, never back."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {
    "core": "ackermann.core",
    "conf": "ackermann.conf",
    "cli": "ackermann.cli",
    "env": "ackermann.env",
}


def _module_name(path: Path) -> str:
    top, *inner = path.relative_to(ROOT).with_suffix("").parts
    parts = [PACKAGES[top], *inner]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, known: set[str]) -> set[str]:
    """The project modules ``path`` imports, anywhere in it."""
    name = _module_name(path)
    package = name if path.stem == "__init__" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                base = f"{parent}.{base}" if base else parent
            # `from . import x` imports module x; `from .m import f` imports module m
            targets = [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in known]
            targets = targets or [base]
        else:
            continue
        found.update(t for t in targets if t in known and t != name)
    return found


def import_graph() -> dict[str, set[str]]:
    files = [p for d in PACKAGES for p in sorted((ROOT / d).rglob("*.py"))]
    known = {_module_name(p) for p in files}
    return {_module_name(p): _imports(p, known) for p in files}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle as a path ``[a, b, ..., a]``, or None (depth-first search)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt) :] + [nxt]
            if nxt not in state and (cycle := visit(nxt)):
                return cycle
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (cycle := visit(node)):
            return cycle
    return None


def test_the_cycle_finder_finds_cycles():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"a"}}) == ["a", "a"]


def test_the_graph_sees_function_level_and_relative_imports():
    graph = import_graph()
    # app.py imports the runner inside its commands (start-up time): still an edge
    assert "ackermann.cli.runner" in graph["ackermann.cli.app"]
    assert "ackermann.core.plant" in graph["ackermann.core.closed_loop"]
    assert "ackermann.conf.errors" in graph["ackermann.conf.assembly"]
    assert "ackermann.conf.assembly" in graph["ackermann.cli.tasks"]
    # a sub-package's modules, and its relative imports of its own
    assert "ackermann.core.trackers.actuation" in graph["ackermann.core.trackers.flatness"]
    assert "ackermann.core.trackers.lqr" in graph["ackermann.core.trackers"]
    assert "ackermann.core.dynamics" in graph["ackermann.core.trackers.lqr"]


def test_no_import_cycle_in_core_and_cli():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


def test_imports_run_from_cli_to_conf_to_core_and_the_leaves_import_nothing_of_the_project():
    graph = import_graph()
    for module, deps in graph.items():
        if module.startswith("ackermann.core"):
            assert not {d for d in deps if not d.startswith("ackermann.core")}, module
        if module.startswith("ackermann.conf"):
            assert not {d for d in deps if d.startswith("ackermann.cli")}, module
        if not module.startswith("ackermann.env"):  # a front-end: nothing imports it
            assert not {d for d in deps if d.startswith("ackermann.env")}, module
    assert graph["ackermann.conf.errors"] == set()
    assert graph["ackermann.cli.errors"] == {"ackermann.conf.errors"}
    assert graph["ackermann.cli.files"] == set()


@pytest.mark.parametrize("command", ["simulate", "train-residual"])
def test_the_command_registry_names_functions_that_exist(command):
    from ackermann.cli import commands

    spec = commands.task(command)
    for ref in (spec.task_ref, spec.build_ref, spec.sweep_job_ref, spec.check_ref):
        assert callable(commands.resolve(ref)), ref
