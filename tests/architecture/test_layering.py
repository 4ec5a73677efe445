"""Imports run downward only and form no cycle (DESIGN section 2).

Layers: ``quad_formation_env`` (0) <- ``agents`` controllers (1) <- ``agents.lab`` (2) <-
``agents.cli`` (3). The test reads every module of both packages with ``ast`` (imports at
any depth, including those inside functions), resolves each import to the module it
loads, and fails on an import of a higher layer or on a cycle among the modules.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("quad_formation_env", "agents")


def layer(module: str) -> int:
    if module.split(".")[0] == "quad_formation_env":
        return 0
    if module in ("agents.cli", "agents.__main__") or module.startswith("agents.cli."):
        return 3  # ``agents.__main__`` (``python -m agents``) is the console script's entry point
    if module == "agents.lab" or module.startswith("agents.lab."):
        return 2
    return 1


def modules() -> dict[str, Path]:
    """``{dotted name: file}`` of every module of the two packages (``__init__`` as the package)."""
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


def import_graph(mods: dict[str, Path]) -> dict[str, dict[str, int]]:
    """``{module: {imported project module: line}}``."""
    graph: dict[str, dict[str, int]] = {}
    for name, path in mods.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        edges: dict[str, int] = {}
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = package.split(".")
                    anchor = anchor[: len(anchor) - node.level + 1]
                    base = ".".join(anchor + ([base] if base else []))
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
            for t in targets:
                while t and t not in mods:  # ``import a.b.c`` of a name inside a module
                    t = t.rpartition(".")[0]
                if t and t != name:
                    edges.setdefault(t, node.lineno)
        graph[name] = edges
    return graph


def find_cycle(graph: dict[str, dict[str, int]]) -> list[str]:
    """One cycle as ``[a, b, ..., a]``, or ``[]``."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str]:
        state[m] = 1
        stack.append(m)
        for t in sorted(graph.get(m, {})):
            if state.get(t) == 1:
                return stack[stack.index(t):] + [t]
            if t not in state and (found := visit(t)):
                return found
        stack.pop()
        state[m] = 2
        return []

    for m in sorted(graph):
        if m not in state and (found := visit(m)):
            return found
    return []


def test_the_walk_sees_the_packages():
    graph = import_graph(modules())
    assert {"quad_formation_env.core", "agents.mpc", "agents.lab.evaluation", "agents.cli.options"} <= set(graph)
    assert "agents.base" in graph["agents.pid"]
    assert "quad_formation_env.dynamics" in graph["agents.mpc.policy"]


def test_no_upward_import():
    graph = import_graph(modules())
    bad = [f"{mods[m].relative_to(ROOT)}:{line} imports {t}" for mods in [modules()]
           for m, edges in graph.items() for t, line in edges.items() if layer(t) > layer(m)]
    assert not bad, "imports must run downward (env <- agents <- agents.lab <- agents.cli):\n" + "\n".join(bad)


def test_no_import_cycle():
    cycle = find_cycle(import_graph(modules()))
    assert not cycle, "import cycle: " + " -> ".join(cycle)


def test_the_checks_catch_what_they_look_for():
    assert find_cycle({"a": {"b": 1}, "b": {"c": 2}, "c": {"a": 3}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b": 1}, "b": {}}) == []
    assert layer("agents.lab.compare") > layer("agents.mpc") > layer("quad_formation_env.core")
    assert layer("agents.cli") > layer("agents.lab")


def private_imports(roots=("quad_formation_env", "agents", "scripts", "examples")) -> list[str]:
    """``path:line name`` for every ``from X import _name`` of a project module (or ``X._name``
    attribute imports) outside ``X``'s own file: private names stay in their module."""
    mods = modules()
    bad = []
    for root in roots:
        for path in sorted((ROOT / root).rglob("*.py")) if (ROOT / root).is_dir() else []:
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if not isinstance(node, ast.ImportFrom) or node.module == "__future__":
                    continue
                base = node.module or ""
                if node.level or base.split(".")[0] in PACKAGES:
                    for a in node.names:
                        if a.name.startswith("_") and not a.name.startswith("__"):
                            bad.append(f"{path.relative_to(ROOT)}:{node.lineno} {a.name}")
    del mods
    return bad


def test_no_private_name_is_imported_across_modules():
    bad = private_imports()
    assert not bad, "private names imported from another module:\n" + "\n".join(bad)
