"""The README, the examples and the package metadata say what the code does."""

from __future__ import annotations

import contextlib
import io
import py_compile
import re
import subprocess
import sys
from pathlib import Path

import pytest

import quad_formation_env as qf
from quad_formation_env.__main__ import main as env_main
from quad_formation_env.__main__ import observation_table, state_table
from quad_formation_env.observations import ObservationLayout

ROOT = Path(__file__).resolve().parents[2]
README = (ROOT / "README.md").read_text()


def _python_blocks(text: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4, 5])
def test_first_example_runs_whatever_crashes(seed):
    """The README's first example: random actions crash quads; it must not index a gone agent."""
    code = _python_blocks(README)[0]
    assert "env.reset(seed=0)" in code
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code.replace("seed=0", f"seed={seed}"), "README.md", "exec"), {})
    assert "quad_0" in out.getvalue()


def test_every_readme_python_block_compiles():
    blocks = _python_blocks(README)
    assert len(blocks) >= 2
    for i, code in enumerate(blocks):
        compile(code, f"README.md python block {i}", "exec")


def test_readme_tables_match_the_code():
    cfg = qf.make_config("paper")
    assert observation_table(ObservationLayout(cfg.n_quads, cfg.preview_steps)) in README
    assert state_table() in README
    for i, name in enumerate(qf.CRASH_REASONS):
        assert f"{i} {name or 'none'}" in README


def test_layout_command_prints_the_table():
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert env_main(["layout", "--scenario", "v", "--n-quads", "7"]) == 0
    cfg = qf.make_config("v", n_quads=7)
    assert observation_table(ObservationLayout(7, cfg.preview_steps)) in out.getvalue()


def test_examples_are_listed_linked_and_compile():
    listing = (ROOT / "examples" / "README.md").read_text()
    scripts = sorted((ROOT / "examples").glob("*.py"))
    assert len(scripts) >= 7
    ci = (ROOT / ".ci" / "run").read_text()
    for path in scripts:
        py_compile.compile(str(path), doraise=True)
        assert f"]({path.name})" in listing, path.name
        assert f"examples/{path.name}" in README, path.name
        assert path.stem in ci, f"{path.name} is not run by .ci/run"


def test_metadata_files_agree_with_the_version():
    assert (ROOT / "LICENSE").read_text().startswith("MIT License")
    assert f"version: {qf.__version__}" in (ROOT / "CITATION.cff").read_text()
    assert f"## {qf.__version__}" in (ROOT / "CHANGELOG.md").read_text()
    import agents

    assert agents.__version__ == qf.__version__


def test_gymnasium_id_needs_no_import():
    code = ("import sys, gymnasium; env = gymnasium.make('quad_formation_env:QuadFormation-v0'); "
            "env.reset(seed=0); print(type(env.unwrapped).__name__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "QuadFormationTeamEnv"
