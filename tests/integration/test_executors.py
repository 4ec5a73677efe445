"""The executor seam: serial, local processes and Ray give bit-identical episodes; dying workers
are retried once then reported; a run killed with SIGKILL resumes to the uninterrupted summary."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from agents.lab.episodes import EpisodeStore, EpisodeTask, Failure, is_timing, run_episodes
from agents.lab.evaluation import evaluate
from agents.lab.executors import MissingExtraError, Outcome, ProcessExecutor, SerialExecutor, make_executor
from agents.pid import CascadedPID

ROOT = Path(__file__).resolve().parents[2]


def _same(a, b) -> None:
    assert [e.seed for e in a.episodes] == [e.seed for e in b.episodes]
    for x, y in zip(a.episodes, b.episodes, strict=True):
        assert {k: v for k, v in x.metrics.items() if not is_timing(k)} == \
               {k: v for k, v in y.metrics.items() if not is_timing(k)}
        assert (x.completed, x.steps) == (y.completed, y.steps)
        for name in ("states", "actions", "ref_positions", "rewards"):
            np.testing.assert_array_equal(getattr(x.record, name), getattr(y.record, name))


def _dies_once(task):
    """Kills its own process on the first attempt of a task (a marker file remembers it)."""
    marker, value = task
    if marker is not None and not os.path.exists(marker):
        Path(marker).write_text("died")
        os.kill(os.getpid(), signal.SIGKILL)
    return value * 10


def _always_dies(task):
    if task == 2:
        os.kill(os.getpid(), signal.SIGKILL)
    if task == 3:
        raise ValueError("bad task")
    return task


POLICIES_UNDER_TEST = [("pid", {"duration_s": 3.0}), ("ppo", {"duration_s": 3.0}), ("mpc", {"duration_s": 1.0})]


@pytest.fixture(scope="module")
def serial_results():
    return {p: evaluate(p, seeds=[0, 1, 2], overrides=o) for p, o in POLICIES_UNDER_TEST}


@pytest.mark.parametrize("workers", [2, 3])
def test_process_pool_is_bit_identical_to_serial(serial_results, workers):
    with ProcessExecutor(workers) as ex:
        for p, o in POLICIES_UNDER_TEST:
            _same(serial_results[p], evaluate(p, seeds=[0, 1, 2], overrides=o, executor=ex))


def _cli_study_is_the_same(tmp_path, extra):
    """``quad-formation sweep`` with ``extra`` executor options writes the serial run's results."""
    from agents import cli

    argv = ["sweep", "--policies", "pid,ppo", "--scales", "0,1", "--seeds", "0,1", "--duration", "2", "--quiet",
            "--no-plots"]
    runs = {}
    for name, opts in (("serial", ["--workers", "1"]), ("other", extra)):
        assert cli.main([*argv, *opts, "--out", str(tmp_path / name)]) == 0
        data = json.loads((tmp_path / name / "sweep.json").read_text())
        runs[name] = {lab: {p: [{k: v for k, v in e["metrics"].items() if not is_timing(k)} for e in r["episodes"]]
                            for p, r in d.items()} for lab, d in data["results"].items()}
    assert runs["other"] == runs["serial"] and len(runs["serial"]) == 2


def test_ray_is_bit_identical_to_serial(serial_results, tmp_path, monkeypatch):
    ray = pytest.importorskip("ray")
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # Ray workers cannot import tests/
    # --ray starts a local instance even where Ray would otherwise connect to another one (RAY_ADDRESS, or
    # the address file a `ray start` leaves behind): here a dead address
    monkeypatch.setenv("RAY_ADDRESS", "127.0.0.1:9")
    with make_executor(workers=2, ray=True) as ex:
        assert ex.name == "ray" and ex.workers == 2
        for p, o in POLICIES_UNDER_TEST:
            _same(serial_results[p], evaluate(p, seeds=[0, 1, 2], overrides=o, executor=ex))
        outs = sorted(ex.imap(_always_dies, [0, 1, 2, 3, 4]), key=lambda o: o.index)
        assert [o.error for o in outs][:2] == [None, None]
        _cli_study_is_the_same(tmp_path, ["--ray", "--workers", "2"])  # uses the Ray instance started above
        assert [o.value for o in outs if o.error is None] == [0, 1, 4]
        assert "died" in outs[2].error and outs[2].attempts == 2 and outs[3].error == "ValueError: bad task"


def test_missing_ray_names_the_extra(monkeypatch, tmp_path, capsys):
    from agents import cli

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(MissingExtraError, match=r"quad-formation\[ray\]"):
        make_executor(ray=True)
    assert cli.main(["evaluate", "--ray", "--duration", "1", "--seeds", "0", "--out", str(tmp_path / "e")]) == 1
    assert "pip install 'quad-formation[ray]'" in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "ray.rllib", None)
    assert cli.main(["train-rl", "--backend", "rllib", "--out", str(tmp_path / "r")]) == 1
    assert "pip install 'quad-formation[rllib]'" in capsys.readouterr().err
    assert not (tmp_path / "e" / "episodes").exists()


def test_a_dying_worker_is_retried_once_then_reported(tmp_path):
    tasks = [(str(tmp_path / f"m{i}") if i in (1, 4) else None, i) for i in range(6)]
    with ProcessExecutor(2) as ex:
        outs = sorted(ex.imap(_dies_once, tasks), key=lambda o: o.index)
        assert [o.value for o in outs] == [0, 10, 20, 30, 40, 50] and all(o.error is None for o in outs)
        assert [o.attempts for o in outs] == [1, 2, 1, 1, 2, 1]
        outs = sorted(ex.imap(_always_dies, range(6)), key=lambda o: o.index)
    assert [o.value for o in outs if o.error is None] == [0, 1, 4, 5]
    assert outs[2].error.startswith("worker died twice") and outs[2].attempts == 2
    assert outs[3].error == "ValueError: bad task" and outs[3].attempts == 1
    serial = list(SerialExecutor().imap(_always_dies, [3]))
    assert serial == [Outcome(0, None, "ValueError: bad task", 1)]


def _mark_pid(folder):
    """A warm-up: leaves a file named after this worker's pid; a folder named "die" kills it."""
    if Path(folder).name == "die":
        os.kill(os.getpid(), signal.SIGKILL)
    (Path(folder) / str(os.getpid())).write_text("warm")


def test_warm_up_runs_once_per_worker_before_its_tasks(tmp_path):
    with ProcessExecutor(2).start() as ex:  # warm is sent while the workers are still starting
        ex.warm(_mark_pid, str(tmp_path))
        outs = sorted(ex.imap(_dies_once, [(None, i) for i in range(6)]), key=lambda o: o.index)
        assert [o.value for o in outs] == [0, 10, 20, 30, 40, 50]
        assert sorted(int(f.name) for f in tmp_path.iterdir()) == sorted(w.process.pid for w in ex._pool)
    dead = tmp_path / "die"
    dead.mkdir()
    with ProcessExecutor(2) as ex:  # a worker that dies warming up is replaced; no task is lost
        ex.start()
        ex.warm(_mark_pid, str(dead))
        outs = sorted(ex.imap(_dies_once, [(None, i) for i in range(4)]), key=lambda o: o.index)
        assert [o.value for o in outs] == [0, 10, 20, 30] and all(o.attempts == 1 for o in outs)


class _FailsOnSeed1(CascadedPID):
    """A PID whose episode with seed 1 raises while it flies."""

    def reset(self, seed=None):
        if seed == 1:
            raise RuntimeError("no_such_gains on seed 1")
        super().reset(seed)


def test_failed_episodes_are_reported_and_the_rest_goes_on(tmp_path):
    tasks = [EpisodeTask(_FailsOnSeed1, "paper", s, {"duration_s": 1.0}) for s in range(3)]
    store = EpisodeStore(tmp_path)
    out = run_episodes(tasks, SerialExecutor(), store)
    assert isinstance(out[1], Failure) and out[1].seed == 1 and "no_such_gains" in out[1].reason
    assert out[0].steps == out[2].steps == 4
    assert len(list(tmp_path.glob("*.json"))) == 2 and not list(tmp_path.glob(".*"))


def test_store_resumes_only_matching_settings(tmp_path):
    store = EpisodeStore(tmp_path)
    task = EpisodeTask("pid", "paper", 0, {"duration_s": 1.0})
    first = run_episodes([task], store=store)[0]
    again = store.load(task)
    assert again.metrics == first.metrics and again.record is not None
    np.testing.assert_array_equal(again.record.states, first.record.states)
    assert store.load(EpisodeTask("pid", "paper", 0, {"duration_s": 2.0})) is None  # other settings
    assert store.load(EpisodeTask("pid", "paper", 1, {"duration_s": 1.0})) is None  # other seed
    js, _ = store.paths(task)
    data = json.loads(js.read_text())
    data["settings"]["policy_kwargs"] = {"gains": "datagen"}
    js.write_text(json.dumps(data))
    assert store.load(task) is None  # a file whose settings differ is not reused


def _evaluate_cmd(out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "agents.cli", "evaluate", "--policy", "pid", "--duration", "8", "--seeds", "0-7",
            "--out", str(out), "--no-plots", "--quiet", *extra]


def _summary(out: Path) -> dict:
    data = json.loads((out / "pid@paper_summary.json").read_text())
    for e in data["episodes"]:
        e["metrics"] = {k: v for k, v in e["metrics"].items() if not is_timing(k)}
    return {k: data[k] for k in ("episodes", "seeds", "failed")} | {
        "summary": {k: v for k, v in data["summary"].items() if not is_timing(k)}}


ORPHAN_MAKER = """
import os, sys, time
from pathlib import Path
from agents.lab.executors import ProcessExecutor
sys.path.insert(0, sys.argv[2])
from test_executors import _write_pid_then_sleep
with ProcessExecutor(1) as ex:
    list(ex.imap(_write_pid_then_sleep, [sys.argv[1]]))
"""


def _write_pid_then_sleep(path):
    Path(path).write_text(str(os.getpid()))
    time.sleep(120)


def test_a_worker_of_a_sigkilled_command_does_not_run_on(tmp_path):
    """SIGKILL stops the command only (its workers are in sessions of their own): they must exit by themselves."""
    marker = tmp_path / "worker.pid"
    proc = subprocess.Popen([sys.executable, "-c", ORPHAN_MAKER, str(marker), str(Path(__file__).parent)],
                            env={**os.environ, "PYTHONPATH": str(ROOT)}, start_new_session=True)
    try:
        for _ in range(600):
            if marker.exists() and marker.read_text():
                break
            time.sleep(0.1)
        worker = int(marker.read_text())
        proc.kill()
        proc.wait(10)
        for _ in range(100):
            if not _alive(worker):
                break
            time.sleep(0.1)
        assert not _alive(worker), "the worker ran on after its command was killed"
    finally:
        proc.kill()
        if marker.exists() and marker.read_text() and _alive(int(marker.read_text())):
            os.kill(int(marker.read_text()), signal.SIGKILL)


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_sigkill_mid_run_then_resume_gives_the_uninterrupted_summary(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    full, killed = tmp_path / "full", tmp_path / "killed"
    subprocess.run(_evaluate_cmd(full, "--workers", "1"), check=True, env=env, capture_output=True, timeout=600)
    killer = [sys.executable, str(Path(__file__).with_name("killed_run.py")), "3"]
    proc = subprocess.run(killer + _evaluate_cmd(killed, "--workers", "2")[3:], env=env, capture_output=True,
                          start_new_session=True, timeout=600)  # own process group: the kill spares pytest
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    done = len(list((killed / "episodes").glob("*.json")))
    assert done == 3, f"the run should be killed after its 3rd episode, it had {done} of 8"
    assert not (killed / "pid@paper_summary.json").exists()
    res = subprocess.run(_evaluate_cmd(killed, "--workers", "2", "--resume"), check=True, env=env,
                         capture_output=True, text=True, timeout=600)
    assert f"resuming: {done} of 8 episodes" in res.stdout
    assert _summary(killed) == _summary(full)


def test_generate_data_is_the_same_on_workers_and_resumes(tmp_path):
    from agents.lab.datagen import DataConfig, generate

    cfg = DataConfig(n_episodes=4, episode_s=5.0)
    serial, meta = generate(cfg, seed=3)
    with ProcessExecutor(2) as ex:
        pooled, meta2 = generate(cfg, seed=3, executor=ex, store_dir=tmp_path)
    assert meta2["content_sha256"] == meta["content_sha256"]
    assert meta2["rejected_episodes"] == meta["rejected_episodes"]
    files = sorted(tmp_path.glob("episode_*.npz"))
    assert len(files) == 4
    files[1].unlink()  # as if the run had been killed before episode 1 finished
    lines = []
    again, meta3 = generate(cfg, seed=3, store_dir=tmp_path, log=lines.append)
    assert lines == [f"resuming: 3 of 4 episodes read from {tmp_path}"]
    assert meta3["content_sha256"] == meta["content_sha256"]
    other, meta4 = generate(DataConfig(n_episodes=4, episode_s=5.0, max_step_m=3.0), seed=3, store_dir=tmp_path)
    assert meta4["content_sha256"] != meta["content_sha256"]  # other settings: nothing reused
    assert len(list(tmp_path.glob("episode_*.npz"))) == 8
