"""The packages of gpibot import one another without a cycle, and nothing imports a command.

Read from the source with `ast`, so an import inside a function counts as much as one at the
top: a cycle between packages is a design fault whether or not Python would trip on it.
"""

from __future__ import annotations

import ast
from graphlib import CycleError, TopologicalSorter
from pathlib import Path

import gpibot

ROOT = Path(gpibot.__file__).parent


def _imports(path: Path) -> set[str]:
    """The gpibot modules `path` imports (dotted names)."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{a.name}" for a in node.names)
    return {m for m in found if m.startswith("gpibot.")}


def _package_graph() -> dict[str, set[str]]:
    """Subpackage -> the other subpackages its modules import."""
    packages = {p.name for p in ROOT.iterdir() if (p / "__init__.py").is_file()}
    graph: dict[str, set[str]] = {name: set() for name in packages}
    for name in packages:
        for path in (ROOT / name).rglob("*.py"):
            for module in _imports(path):
                other = module.split(".")[1]
                if other in packages and other != name:
                    graph[name].add(other)
    return graph


def test_no_import_cycle_between_packages() -> None:
    graph = _package_graph()
    assert {"loop", "benchmark", "replay", "commands"} <= graph.keys()
    try:
        order = list(TopologicalSorter(graph).static_order())
    except CycleError as exc:
        raise AssertionError(f"import cycle between gpibot packages: {exc.args[1]}") from None
    assert len(order) == len(graph)


def test_only_the_command_line_imports_commands() -> None:
    allowed = {ROOT / "cli.py", *(ROOT / "commands").glob("*.py")}
    outside = [path for path in ROOT.rglob("*.py") if path not in allowed
               and any(m.startswith("gpibot.commands") for m in _imports(path))]
    assert outside == []


def test_the_loop_does_not_know_the_benchmark_replay_or_view() -> None:
    assert not _package_graph()["loop"] & {"benchmark", "replay", "view", "commands", "sims"}
