"""A two-node Ray cluster on this machine loses a node mid-study: ``quad-formation evaluate --ray-address``
still finishes every episode, with the serial run's results.

Each node is ``ray start --block`` (one CPU) in a temp dir and a session of its own; the driver connects
to the head (Ray prefers the head among the nodes of one host), so the second node can die under it. It
dies as a machine would: every process of its session SIGKILLed, once an episode is written and the node
has just started one (the ``:task_name:fly`` line its worker logs at each task's start).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from agents.lab.episodes import is_timing

pytest.importorskip("ray")
pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="finds a node's processes in /proc")

ROOT = Path(__file__).resolve().parents[2]
SEEDS, N = "0-11", 12  # enough for the second node to take episodes even when its worker starts slowly
DURATION_S = "300"  # a PID episode of 300 s flies in ~1 s here: long enough to be caught in flight
ENV = {**{k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"},
       "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ray_start(temp_dir: str, *args: str) -> subprocess.Popen:
    """``ray start --block --num-cpus 1 ARGS`` in ``temp_dir`` and a session of its own (its pid is the sid)."""
    log = open(Path(temp_dir) / "ray_start.log", "w")
    return subprocess.Popen([sys.executable, "-m", "ray.scripts.scripts", "start", "--block", "--num-cpus", "1",
                             "--disable-usage-stats", "--temp-dir", temp_dir, *args],
                            env=ENV, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)


def _alive_nodes(address: str) -> int:
    """How many nodes ``ray.nodes()`` says are alive (0 while the head does not answer)."""
    probe = (f"import ray; ray.init(address='{address}', logging_level='ERROR'); "
             "print(sum(n['Alive'] for n in ray.nodes()))")
    res = subprocess.run([sys.executable, "-c", probe], env=ENV, capture_output=True, text=True, timeout=120)
    return int(res.stdout.split()[-1]) if res.returncode == 0 and res.stdout.split() else 0


def _wait_for(address: str, n: int, node: subprocess.Popen, temp_dir: str, deadline: float) -> None:
    """Until ``n`` nodes are alive; fails with the node's log if it exits or ``deadline`` passes."""
    while _alive_nodes(address) < n:
        assert node.poll() is None and time.monotonic() < deadline, (Path(temp_dir) / "ray_start.log").read_text()
        time.sleep(1.0)


def _session(sid: int) -> list[int]:
    """The pids of the processes in session ``sid`` (a node's ``ray start`` and everything it started)."""
    pids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                if os.getsid(int(entry)) == sid:
                    pids.append(int(entry))
            except OSError:
                pass
    return pids


def _kill_session(sid: int) -> None:
    for pid in _session(sid):
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass


def _fly_starts(temp_dir: str) -> int:
    """How many ``fly`` tasks the node in ``temp_dir`` has started (its workers' ``:task_name:`` lines)."""
    return sum(f.read_text(errors="replace").count(":task_name:fly\n")
               for session in Path(temp_dir).glob("session_*") if not session.is_symlink()  # not session_latest
               for f in session.glob("logs/worker-*.out"))


def _evaluate(out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "agents.cli", "evaluate", "--policy", "pid", "--duration", DURATION_S,
            "--seeds", SEEDS, "--out", str(out), "--no-plots", "--quiet", *extra]


@pytest.fixture
def serial(tmp_path):
    """The study on one process, into ``tmp_path / "serial"``, flown while the cluster starts."""
    proc = subprocess.Popen(_evaluate(tmp_path / "serial", "--workers", "1"), env=ENV, cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    yield proc
    if proc.poll() is None:
        proc.kill()
        proc.communicate()


@pytest.fixture
def cluster():
    """``(address, head temp dir, second node's Popen, its temp dir)``; every process of both nodes is
    gone afterwards, whatever happened."""
    dirs = [tempfile.mkdtemp(prefix="qfh"), tempfile.mkdtemp(prefix="qfw")]  # short: Ray's sockets live there
    port = _free_port()
    address = f"127.0.0.1:{port}"
    nodes = [_ray_start(dirs[0], "--head", "--port", str(port), "--include-dashboard", "false")]
    try:
        deadline = time.monotonic() + 180
        _wait_for(address, 1, nodes[0], dirs[0], deadline)
        nodes.append(_ray_start(dirs[1], "--address", address))
        _wait_for(address, 2, nodes[1], dirs[1], deadline)
        yield address, dirs[0], nodes[1], dirs[1]
    finally:
        for node in nodes:  # SIGTERM: `ray start --block` stops its node's processes, and only those
            if node.poll() is None:
                node.terminate()
        for node in nodes:
            try:
                node.wait(timeout=60)
            except subprocess.TimeoutExpired:
                pass
            _kill_session(node.pid)  # what did not stop (workers live in the node's session too)
            node.wait()
        for d in dirs:
            shutil.rmtree(d, ignore_errors=True)


def _results(out: Path) -> dict:
    """The summary's episodes and statistics without the measured ``ms_*`` times, and each seed's record."""
    data = json.loads((out / "pid@paper_summary.json").read_text())
    for e in data["episodes"]:
        e["metrics"] = {k: v for k, v in e["metrics"].items() if not is_timing(k)}
    records = {}
    for f in sorted(out.glob("pid@paper_seed*.npz")):
        with np.load(f) as z:
            records[f.name] = {k: z[k].tobytes() for k in ("states", "actions", "ref_positions", "rewards")}
    return {k: data[k] for k in ("episodes", "seeds", "failed")} | {
        "summary": {k: v for k, v in data["summary"].items() if not is_timing(k)}, "records": records}


def _run(cmd: list[str]) -> tuple[subprocess.CompletedProcess, float]:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=ENV, capture_output=True, text=True, cwd=ROOT, timeout=300)
    return proc, time.perf_counter() - t0


@pytest.mark.slow  # timing-sensitive (the kill must catch the node mid-episode): .ci/run runs it alone
def test_a_study_survives_a_lost_node(serial, cluster, tmp_path):
    address, head_dir, node, node_dir = cluster
    _, err = serial.communicate(timeout=300)
    assert serial.returncode == 0, err
    whole, whole_s = _run(_evaluate(tmp_path / "whole", "--ray-address", address))
    assert whole.returncode == 0, whole.stderr
    assert _results(tmp_path / "whole") == _results(tmp_path / "serial")

    out, log = tmp_path / "lost", tmp_path / "lost.log"
    head_before, node_before = _fly_starts(head_dir), _fly_starts(node_dir)
    seen = node_before
    t0 = time.perf_counter()
    with open(log, "w") as f:
        study = subprocess.Popen(_evaluate(out, "--ray-address", address), env=ENV, cwd=ROOT, stdout=f,
                                 stderr=subprocess.STDOUT)
    try:
        done_at_kill, kill_s = None, float("nan")
        while study.poll() is None:
            done, now = len(list(out.glob("episodes/*.json"))), _fly_starts(node_dir)
            if now > seen and done < N:  # an episode just started on the node, mid-study: kill the node
                _kill_session(node.pid)
                done_at_kill, node_flown, kill_s = done, now - node_before, time.perf_counter() - t0
                break
            seen = now
            time.sleep(0.05)
        study.wait(timeout=300)
    finally:
        study.kill()
    lost_s = time.perf_counter() - t0
    text = log.read_text()
    assert done_at_kill is not None and done_at_kill < N, (
        f"the node was never caught flying an episode: it started {_fly_starts(node_dir) - node_before}")
    assert study.returncode == 0, text[-3000:]
    assert f"completed episodes: {N}/{N}" in text
    flown = {k: json.loads((tmp_path / k / "pid@paper_summary.json").read_text())["wall_s"] for k in ("whole", "lost")}
    print(f"\n{N} episodes on 2 nodes: {whole_s:.1f} s whole, {lost_s:.1f} s losing one (killed {kill_s:.1f} s in, "
          f"after {done_at_kill} episodes); of which flying {flown['whole']:.1f} s and {flown['lost']:.1f} s")
    assert _results(out) == _results(tmp_path / "serial")
    assert _fly_starts(head_dir) - head_before + node_flown > N  # the lost node's episode was flown again
