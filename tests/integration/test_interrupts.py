"""Ctrl-C (SIGINT to the command or to its whole process group) and SIGTERM at any moment of a run:
exit code 130 / 143, one line on stderr naming the episodes kept and the resume command, no traceback,
only complete episode files, no process left behind; the printed command resumes from them."""

from __future__ import annotations

import json
import os
import re
import shlex
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from agents.lab import interrupts
from agents.lab.episodes import EpisodeStore, EpisodeTask, run_episodes
from agents.lab.executors import ProcessExecutor

ROOT = Path(__file__).resolve().parents[2]
TOKEN = "QUAD_FORMATION_TEST_RUN"
"""Environment variable marking every process a run starts (its descendants inherit it)."""
SEEDS = 6
STUDY = ["compare", "--policies", "pid", "--seeds", f"0-{SEEDS - 1}", "--duration", "4", "--workers", "2", "--quiet"]
LINE = re.compile(r"quad-formation compare: interrupted; (?:(\d+) finished episodes? kept in (\S+); resume with: (.+)"
                  r"|no finished episodes kept; run again with: (.+))")


def _tagged(token: str) -> list[int]:
    """The processes whose environment holds ``TOKEN=token``."""
    entry, pids = f"{TOKEN}={token}".encode(), []
    for env in Path("/proc").glob("[0-9]*/environ"):
        try:
            if entry in env.read_bytes().split(b"\0"):
                pids.append(int(env.parent.name))
        except OSError:
            continue
    return pids


class Run:
    """``python -m agents.cli <argv>`` in a session of its own (so that a group signal spares pytest)."""

    def __init__(self, argv: list[str]) -> None:
        self.token = uuid.uuid4().hex
        env = {**os.environ, "PYTHONPATH": str(ROOT), TOKEN: self.token}
        self.proc = subprocess.Popen([sys.executable, "-m", "agents.cli", *argv], env=env, start_new_session=True,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def wait_for(self, ready: Callable[[], bool], what: str, timeout: float = 120.0) -> None:
        deadline = time.monotonic() + timeout
        while not ready():
            if self.proc.poll() is not None:
                pytest.fail(f"the run ended before {what}: {self.proc.communicate()}")
            if time.monotonic() > deadline:
                self.proc.kill()
                pytest.fail(f"no {what} after {timeout} s")
            time.sleep(0.01)

    def send(self, sig: int, group: bool) -> None:
        (os.killpg if group else os.kill)(self.proc.pid, sig)

    def finish(self) -> tuple[int, str, str]:
        out, err = self.proc.communicate(timeout=120)
        return self.proc.returncode, out, err

    def leftovers(self) -> list[int]:
        """Processes of this run still alive a moment after it ended (none expected)."""
        deadline = time.monotonic() + 3.0
        while (pids := _tagged(self.token)) and time.monotonic() < deadline:
            time.sleep(0.05)
        return pids


def _moment(run: Run, out: Path, moment: str) -> None:
    if moment == "workers starting":  # the forkserver and the resource tracker are up, the workers coming
        run.wait_for(lambda: any(p != run.proc.pid for p in _tagged(run.token)), "child process")
    elif moment == "mid-study":
        run.wait_for(lambda: any((out / "episodes").glob("*.json")), "stored episode")
    else:
        run.wait_for(lambda: any(out.glob("*.png")), "figure")


def _stored(out: Path) -> int:
    """Number of stored episodes, each checked complete; no temporary file left anywhere in ``out``."""
    assert not [p for p in out.rglob(".*") if ".tmp" in p.name], "a half-written file was left"
    files = sorted((out / "episodes").glob("*.json")) if (out / "episodes").exists() else []
    for js in files:
        data = json.loads(js.read_text())
        assert data["code"]["source_sha256"] and data["settings"]["seed"] == data["seed"]
        with np.load(js.with_suffix(".npz")) as record:
            assert record.files
    return len(files)


def _interrupted(run: Run, out: Path, code: int) -> tuple[int, str]:
    """Checks an interrupted run; returns (episodes kept, resume command)."""
    rc, stdout, stderr = run.finish()
    assert rc == code, (rc, stderr)
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    m = LINE.fullmatch(lines[0])
    assert m, lines[0]
    kept = int(m[1] or 0)
    assert kept == _stored(out)
    if m[1] is not None:
        assert Path(m[2]) == out / "episodes"
    assert run.leftovers() == []
    return kept, m[3] or m[4]


def _resume(command: str, kept: int) -> None:
    words = shlex.split(command)
    assert words[0] == "quad-formation"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    res = subprocess.run([sys.executable, "-m", "agents.cli", *words[1:]], env=env, capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr
    if kept:
        assert f"resuming: {kept} of {SEEDS} episodes read from" in res.stdout
    assert "made by other code" not in res.stdout


@pytest.mark.parametrize("moment, sig, group, resume", [
    ("workers starting", signal.SIGINT, True, False),
    ("mid-study", signal.SIGINT, False, True),
    ("mid-study", signal.SIGTERM, False, False),
    ("figures", signal.SIGINT, True, False),
], ids=["group-ctrl-c-while-workers-start", "ctrl-c-mid-study", "sigterm-mid-study", "group-ctrl-c-in-figures"])
def test_interrupt_keeps_finished_episodes_and_resumes(tmp_path, moment, sig, group, resume):
    out = tmp_path / "study"
    argv = [*STUDY, "--out", str(out), *([] if moment == "figures" else ["--no-plots"])]
    run = Run(argv)
    _moment(run, out, moment)
    run.send(sig, group)
    kept, command = _interrupted(run, out, 128 + sig)
    assert shlex.split(command)[1:] == argv
    if moment == "figures":
        assert kept == SEEDS
    if resume:
        _resume(command, kept)


def test_a_second_ctrl_c_exits_at_once(tmp_path):
    out = tmp_path / "study"
    run = Run([*STUDY, "--out", str(out), "--no-plots", "--no-resume"])
    _moment(run, out, "mid-study")
    run.send(signal.SIGINT, group=True)
    run.send(signal.SIGINT, group=True)
    t0 = time.monotonic()
    _, command = _interrupted(run, out, 130)
    assert time.monotonic() - t0 < 10
    assert "--no-resume" not in command  # resuming is what the printed command does


def _nap(task: tuple[float, str]) -> str:
    seconds, value = task
    time.sleep(seconds)
    return value


def test_results_sent_before_the_signal_are_handed_over(capsys):
    """A result a worker sent while the parent was busy writing the one before is handled, not lost."""
    handled = []

    def handle(outcome) -> None:
        handled.append(outcome.value)
        if len(handled) == 1:
            os.kill(os.getpid(), signal.SIGINT)  # deferred: this outcome is being handled
            time.sleep(2.0)  # meanwhile the second task finishes and its result waits in the pipe

    def run() -> int:
        with ProcessExecutor(2) as ex:
            interrupts.run_tasks(ex, _nap, [(0.0, "a"), (0.5, "b"), (60.0, "c"), (60.0, "d")], handle)
        return 0

    assert interrupts.guard("quad-formation test", "quad-formation test --no-resume", run) == 130
    assert handled == ["a", "b"]
    assert capsys.readouterr().err == ("quad-formation test: interrupted; no finished episodes kept; "
                                       "run again with: quad-formation test --no-resume\n")


def test_ctrl_c_during_the_resume_read_counts_the_store(tmp_path, monkeypatch, capsys):
    tasks = [EpisodeTask("pid", "paper", s, {"duration_s": 1.0}, record=False) for s in range(3)]
    store = EpisodeStore(tmp_path)
    run_episodes(tasks, store=store)
    read, lookup = [], EpisodeStore.lookup

    def interrupted_lookup(self, task):
        read.append(task.seed)
        if len(read) == 2:
            os.kill(os.getpid(), signal.SIGINT)
        return lookup(self, task)

    monkeypatch.setattr(EpisodeStore, "lookup", interrupted_lookup)
    code = interrupts.guard("quad-formation evaluate", "quad-formation evaluate --seeds 0-2",
                            lambda: len(run_episodes(tasks, store=store)))
    assert code == 130 and read == [0, 1]
    assert capsys.readouterr().err == (f"quad-formation evaluate: interrupted; 3 finished episodes kept in {tmp_path}; "
                                       "resume with: quad-formation evaluate --seeds 0-2\n")
