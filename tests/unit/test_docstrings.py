"""Docstrings say what a thing is, and every module path they name exists.

A docstring of the packages or the scripts may not point outside the repository (a design
file's sections, an issue tracker), may not narrate history ("first release"; how a thing came
to be belongs in the design notes, docs/design.md), and every dotted path it names under
``agents.`` or ``quad_formation_env.`` must resolve: a module that imports, or an attribute of one.
"""

from __future__ import annotations

import ast
import importlib
import re
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCANNED = ("quad_formation_env", "agents", "scripts")

FORBIDDEN = {
    "a design file's section": re.compile(r"\bDESIGN\s+section", re.I),
    "an issue number": re.compile(r"\bissues?[\s-]+#?[0-9]", re.I),
    "history ('first release')": re.compile(r"\bfirst\s+release", re.I),
}
DOTTED = re.compile(r"(?<![\w./])((?:agents|quad_formation_env)(?:\.[A-Za-z_]\w*)+)")


def _files() -> list[Path]:
    out = []
    for top in SCANNED:
        out += sorted(p for p in (ROOT / top).rglob("*.py") if "__pycache__" not in p.parts)
    return out


def _docstrings(path: Path) -> list[tuple[int, str]]:
    """(line, text) of every docstring: modules, classes, functions, and the string right after
    an assignment (an attribute docstring, as mkdocstrings reads it)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if not isinstance(body, list):
            continue
        for i, stmt in enumerate(body):
            if not (isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant)
                    and isinstance(stmt.value.value, str)):
                continue
            first = i == 0 and isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
            after_assign = i > 0 and isinstance(body[i - 1], (ast.Assign, ast.AnnAssign))
            if first or after_assign:
                found.append((stmt.lineno, stmt.value.value))
    return found


@cache
def _resolves(dotted: str) -> bool:
    """``a.b.c`` is a module that imports, or an attribute (chain) of the longest one that does.
    A module that needs an optional package which is not installed counts as resolving."""
    parts = dotted.split(".")
    for k in range(len(parts), 0, -1):
        name = ".".join(parts[:k])
        try:
            obj = importlib.import_module(name)
        except ModuleNotFoundError as err:
            missing = (err.name or "").split(".")[0]
            if missing not in ("agents", "quad_formation_env"):
                return True  # an optional extra (ray, torchrl...) this machine lacks
            continue
        for attr in parts[k:]:
            if not hasattr(obj, attr):
                return False
            obj = getattr(obj, attr)
        return True
    return False


def _findings(path: Path) -> list[str]:
    rel = path.relative_to(ROOT).as_posix()
    out = []
    for line, text in _docstrings(path):
        for what, pattern in FORBIDDEN.items():
            for m in pattern.finditer(text):
                out.append(f"{rel}:{line + text.count(chr(10), 0, m.start())}: {what}: {m.group(0)!r}")
        for m in DOTTED.finditer(text):
            if not _resolves(m.group(1)):
                out.append(f"{rel}:{line + text.count(chr(10), 0, m.start())}: {m.group(1)!r} names no module "
                           f"or attribute")
    return out


FILES = _files()


@pytest.mark.parametrize("path", FILES, ids=[p.relative_to(ROOT).as_posix() for p in FILES])
def test_docstrings_are_clean(path):
    findings = _findings(path)
    assert not findings, "\n".join(findings)


def test_the_checks_catch_what_they_should():
    assert _resolves("quad_formation_env.parallel_env")
    assert _resolves("agents.lab.evaluation.evaluate")
    assert not _resolves("agents.rnn_cli")
    assert not _resolves("quad_formation_env.no_such_thing")
    text = "See DESIGN section 4 and issue 12; the first release's RNN."
    assert all(p.search(text) for p in FORBIDDEN.values())
    wrapped = "See DESIGN\n    section 4 and issue\n    12; the first\n    release's RNN."
    assert all(p.search(wrapped) for p in FORBIDDEN.values())
    assert DOTTED.findall("(``agents.mpc.settings``), see quad_formation_env.params.") == [
        "agents.mpc.settings", "quad_formation_env.params"]
