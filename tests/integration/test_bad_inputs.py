"""The bad-input battery: every command and the Python API answer a bad input with one line.

CLI cases: exit code 2 (usage) or 1 (a missing extra), exactly one line on stderr that
names the problem, no traceback, and no file created in the working folder (every check
runs before any episode). API cases: the documented exception type with a one-line message.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import quad_formation_env as qf
from agents import cli

ROOT = Path(__file__).resolve().parents[2]
EXISTING_FILE = "existing.txt"
EXISTING_DIR = "existing_dir"

CLI_CASES = [
    # output paths, checked before any episode
    (["evaluate", "--out", "/proc/forbidden"], "cannot write"),
    (["evaluate", "--out", EXISTING_FILE], "is an existing file, not a folder"),
    (["compare", "--out", "/proc/forbidden", "--seeds", "0"], "cannot write"),
    (["compare", "--out", EXISTING_FILE], "is an existing file, not a folder"),
    (["sweep", "--out", EXISTING_FILE], "is an existing file, not a folder"),
    (["generalize", "--out", "/proc/x/y"], "cannot write"),
    (["render", "--out", "x.avi"], "must end in .gif or .mp4"),
    (["render", "--out", EXISTING_DIR], "is a folder; give a file name"),
    (["render", "--out", "/proc/x/e.gif"], "cannot write"),
    (["generate-data", "--out", "data.txt"], "must end in .npz"),
    (["generate-data", "--out", "/proc/x/d.npz"], "cannot write"),
    (["train-rnn", "--out", EXISTING_FILE], "is an existing file, not a folder"),
    (["train-rl", "--out", EXISTING_FILE], "is an existing file, not a folder"),
    (["predict-report", "--out", EXISTING_FILE], "is an existing file, not a folder"),
    # data files
    (["train-rnn", "--data", "missing.npz"], "does not exist; make it with 'quad-formation generate-data"),
    (["train-rnn", "--data", EXISTING_FILE], "--data must be a .npz file"),
    (["predict-report", "--data", "missing.npz"], "--generate-data"),
    # configuration, checked before any episode
    (["evaluate", "--policy-arg", "nosuch=1"], "policy 'pid' takes no --policy-arg nosuch; valid:"),
    (["evaluate", "--policy", "rnn_mpc/fast", "--policy-arg", "nosuch=1"], "valid: adapt, adapt_config, alpha,"),
    (["evaluate", "--policy", "mpc/fast", "--policy-arg", "tilt_lag=step_response"], "needs inner_loop='builtin'"),
    (["evaluate", "--set", "n_quads=7"], "fixed 5-quad formation"),
    (["evaluate", "--scenario", "line", "--set", "n_quads=200"], "disconnected at the start"),
    (["evaluate", "--scenario", "line", "--set", 'n_quads="5"'], "n_quads must be an int, got str"),
    (["evaluate", "--set", "no_such_field=1"], "unexpected keyword argument 'no_such_field'"),
    (["evaluate", "--duration", "0.1"], "shorter than one control period"),
    (["evaluate", "--policy", "nope"], "unknown policy 'nope'"),
    (["render", "--scenario", "mars"], "unknown scenario 'mars'"),
    (["evaluate", "--seeds", "0", "--plot-seed", "4"], "--plot-seed 4 is not among"),
    (["compare", "--seeds", "x"], "invalid seeds"),
    (["compare", "--policies", "nope"], "unknown policy"),
    (["compare", "--effects-scale", "-1"], "--effects-scale must be >= 0"),
    (["sweep", "--scales", "a,b"], "expected non-negative numbers"),
    (["generalize", "--duration", "-1"], "--duration must be > 0"),
    (["generate-data", "--hold", "9", "5"], "MIN <= MAX"),
    (["train-rl", "--algorithm", "dqn"], "invalid choice"),
    (["train-rnn", "--max-time", "0"], "must be > 0"),
    (["evaluate", "--workers", "0"], "--workers: must be > 0"),
    (["compare", "--resume", "--out", EXISTING_FILE], "is an existing file, not a folder"),
    (["train-rl", "--backend", "nope"], "invalid choice"),
    (["no-such-command"], "invalid choice"),
    ([], "required"),
]


def _tree(folder: Path) -> set[str]:
    return {p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file()}


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / EXISTING_FILE).write_text("not a folder\n")
    (tmp_path / EXISTING_DIR).mkdir()
    return tmp_path


def _run(argv, capsys) -> tuple[int, str]:
    try:
        code = cli.main(argv)
    except SystemExit as e:
        code = e.code
    return code, capsys.readouterr().err


@pytest.mark.parametrize("argv, expect", CLI_CASES, ids=[" ".join(a) or "(none)" for a, _ in CLI_CASES])
def test_cli_bad_input_one_line_exit_2_nothing_written(argv, expect, workdir, capsys):
    before = _tree(workdir)
    quiet = argv and argv[0] not in ("no-such-command", "predict-report")  # predict-report has no bars
    code, err = _run([*argv, "--quiet"] if quiet else argv, capsys)
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, err
    assert len(lines) == 1, err
    assert expect in lines[0] and lines[0].startswith("quad-formation")
    assert "Traceback" not in err
    assert _tree(workdir) == before, "a failed command must not leave files behind"


def test_missing_extra_names_the_pip_install(workdir, capsys, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "imageio" else real(name, *a))
    code, err = _run(["render", "--out", "e.gif", "--quiet"], capsys)
    assert code == 1 and err.count("\n") == 1
    assert "pip install 'quad-formation[video]'" in err
    assert _tree(workdir) == {EXISTING_FILE}


@pytest.mark.parametrize("argv, expect", [
    (["-m", "agents", "compare", "--out", "/proc/forbidden", "--seeds", "0"], "cannot write"),
    (["-m", "agents", "train-rnn", "--data", "/nonexistent.npz"], "does not exist"),
    (["-m", "quad_formation_env", "layout", "--n-quads", "7"], "fixed 5-quad formation"),
    (["-m", "quad_formation_env", "layout", "--scenario", "mars"], "invalid choice"),
])
def test_real_entry_points_one_line_no_traceback(argv, expect, tmp_path):
    """The console entry points themselves (``python -m agents`` is ``quad-formation``)."""
    proc = subprocess.run([sys.executable, *argv], capture_output=True, text=True, timeout=120, cwd=tmp_path,
                          env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and expect in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not list(tmp_path.iterdir())


API_CASES = [
    (lambda: qf.parallel_env(frameskip=4), TypeError, "unexpected keyword argument 'frameskip'; valid: "),
    (lambda: qf.parallel_env(n_quads="5", scenario="line"), TypeError, "n_quads must be an int, got str '5'"),
    (lambda: qf.parallel_env("paper", n_quads=6), ValueError, "scenarios that take any N: line, v, grid"),
    (lambda: qf.parallel_env("line", n_quads=200), ValueError, "disconnected at the start"),
    (lambda: qf.parallel_env(duration_s=0.1), ValueError, "shorter than one control period"),
    (lambda: qf.parallel_env(duration_s="10"), TypeError, "duration_s must be a number, got str"),
    (lambda: qf.parallel_env(params="heavy"), TypeError, "params must be a QuadParams, got str"),
    (lambda: qf.parallel_env(normalized_actions="yes"), TypeError, "normalized_actions must be a bool"),
    (lambda: qf.parallel_env(5), TypeError, "scenario must be a str, got int"),
    (lambda: qf.parallel_env("mars"), ValueError, "unknown scenario 'mars'"),
    (lambda: gym.make("QuadFormation-v0", frameskip=4), TypeError, "unexpected keyword argument 'frameskip'"),
    (lambda: qf.make_config("tracking", n_quads=3), ValueError, "fixed 1-quad formation"),
]


@pytest.mark.parametrize("make, exc, expect", API_CASES, ids=[c[2][:40] for c in API_CASES])
def test_api_bad_input_one_line(make, exc, expect):
    with pytest.raises(exc) as info:
        make()
    message = str(info.value)
    assert expect in message and "\n" not in message


def test_api_bad_actions_one_line():
    env = qf.parallel_env(duration_s=2.0, normalized_actions=True)
    env.reset(seed=0)
    for actions, exc, expect in [({a: np.array([np.nan, 0, 0, 0]) for a in env.agents}, ValueError, "non-finite"),
                                 ({"quad_9": np.zeros(4)}, KeyError, "unknown agent"),
                                 ({a: np.zeros(3) for a in env.agents}, ValueError, "shape")]:
        with pytest.raises(exc, match=expect) as info:
            env.step(actions)
        assert "\n" not in str(info.value)


def test_python_m_agents_is_the_console_script(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "agents", "--help"], capture_output=True, text=True, timeout=120,
                          cwd=tmp_path, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0 and "compare" in proc.stdout and "train-rnn" in proc.stdout
