"""``python -m quad_formation_env warmup`` fills numba's cache: afterwards a fresh process compiles nothing.

Each test points ``NUMBA_CACHE_DIR`` at an empty folder, so it sees a first run on a new machine.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

COUNT = """
import json, sys
import numba.core.event as ev
compiled = []
class Count(ev.Listener):
    def on_start(self, event):
        pass
    def on_end(self, event):
        compiled.append(event.data["dispatcher"].py_func.__qualname__)
ev.register("numba:compile", Count())
{body}
print(json.dumps(compiled))
"""

ENV_STEP = """
import quad_formation_env as qf
env = qf.parallel_env("paper")
env.reset(seed=0)
env.step({a: env.action_space(a).sample() for a in env.agents})
"""

FLIGHTS = """
from agents.lab.evaluation import evaluate
for policy in sys.argv[1:]:
    evaluate(policy, seeds=[0], overrides={"duration_s": 0.5})
"""


def _python(cache: Path, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)


def _compiles(cache: Path, body: str, *argv: str) -> tuple[list[str], str]:
    """The kernels a fresh process compiles running ``body``, and its stderr."""
    run = _python(cache, "-c", COUNT.format(body=body), *argv)
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout.strip().splitlines()[-1]), run.stderr


def test_first_env_step_announces_then_warmup_leaves_nothing_to_compile(tmp_path):
    compiled, err = _compiles(tmp_path, ENV_STEP)
    assert "core_kernel" in compiled
    assert err.count("quad-formation: compiling the simulator's kernels (first run only") == 1, err
    run = _python(tmp_path, "-m", "quad_formation_env", "warmup", "--groups", "env", "--workers", "1")
    assert run.returncode == 0, run.stderr
    assert "env: the simulator's kernels" in run.stdout and "compiled 1 groups (env)" in run.stdout
    compiled, err = _compiles(tmp_path, ENV_STEP)
    assert compiled == [] and "compiling" not in err, (compiled, err)
    cold = _python(tmp_path, "-c", "from quad_formation_env import warmup; print(warmup.cold(['env', 'vector']))")
    assert cold.stdout.strip() == "['vector']"


def test_warmup_rejects_unknown_groups(tmp_path):
    run = _python(tmp_path, "-m", "quad_formation_env", "warmup", "--groups", "nope")
    assert run.returncode == 2 and "unknown group" in run.stderr


@pytest.mark.slow
def test_warmup_of_the_controllers_leaves_their_flights_nothing_to_compile(tmp_path):
    """The groups' example arguments have the types real flights pass: after ``warmup`` nothing compiles."""
    run = _python(tmp_path, "-m", "quad_formation_env", "warmup", "--groups", "env,translational,mpc,rnn,pid,rl",
                  "--workers", "2")
    assert run.returncode == 0, run.stderr
    policies = ("pid", "pid/fast", "mpc", "mpc/fast", "rnn_mpc", "rnn_mpc/fast", "ppo")
    compiled, err = _compiles(tmp_path, FLIGHTS, *policies)
    assert compiled == [] and "quad-formation: compiling" not in err, compiled


def test_a_run_warms_up_the_groups_of_its_policies_keeping_dependent_groups_together(tmp_path):
    import json

    from agents.kernels import groups_for
    from quad_formation_env.warmup import balance

    assert groups_for(["pid"]) == ["translational", "pid"]  # the PID over the built-in attitude loop
    assert groups_for(["mpc/fast"]) == ["env", "mpc"]
    assert groups_for(["rnn_mpc"]) == ["translational", "rnn"]
    assert set(groups_for(["package.module:attr"])) >= {"env", "translational", "mpc", "rnn", "pid", "rl"}
    tuned = tmp_path / "rnn_mpc@paper_tuned.json"  # a tuned preset compiles its base preset's groups only
    tuned.write_text(json.dumps({"format": "quad-formation-tuned/1", "base": "rnn_mpc", "kwargs": {}}))
    assert groups_for([str(tuned)]) == groups_for([f"tuned:{tuned}"]) == ["translational", "rnn"]
    bins = balance(["env", "translational", "vector", "mpc", "rnn", "pid", "rl"], 2)
    assert len(bins) == 2 and any(b[:1] == ["env"] and {"translational", "vector"} <= set(b) for b in bins)


CALLEES = """
import json, numba
import quad_formation_env as qf
from quad_formation_env.step_kernels import callee_specs
missing = []
for mode in ("thrust_torque", "translational"):
    env = qf.parallel_env(action_mode=mode)
    env.reset(seed=0)
    missing += [f"{mode}: {d.py_func.__name__}" for d, a in callee_specs(mode)
                if tuple(numba.typeof(x) for x in a) not in d.overloads]
print(json.dumps(missing))
"""

DIGEST = """
import hashlib
import numpy as np
import quad_formation_env as qf
env = qf.parallel_env("paper")
obs, _ = env.reset(seed=3)
h = hashlib.sha256()
for t in range(3):
    acts = {a: env.action_space(a).low + (0.2 + 0.1 * t) * (env.action_space(a).high - env.action_space(a).low)
            for a in env.agents}
    obs, rew, *_ = env.step(acts)
    for a in sorted(obs):
        h.update(np.asarray(obs[a]).tobytes() + np.float64(rew[a]).tobytes())
print(h.hexdigest())
"""


def test_the_callee_specs_are_the_specializations_the_core_kernel_compiles(tmp_path):
    """The background helper compiles exactly what the kernel's compile then loads (a different signature
    would be wasted work, and two processes writing different entries of one index could lose one)."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path), "PYTHONPATH": str(ROOT),
           "QUAD_FORMATION_BACKGROUND_COMPILE": "0"}
    run = subprocess.run([sys.executable, "-c", CALLEES], cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout.strip().splitlines()[-1]) == []


@pytest.mark.slow
def test_a_cold_start_with_the_background_helper_steps_the_same_bits(tmp_path):
    """Cold with the callees compiled by the helper process (the default), cold without, and warm from the
    helper's cache: the same observations and rewards."""
    digests = []
    for sub, background in (("helper", "1"), ("alone", "0"), ("helper", "0")):
        env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / sub), "PYTHONPATH": str(ROOT),
               "QUAD_FORMATION_BACKGROUND_COMPILE": background}
        run = subprocess.run([sys.executable, "-c", DIGEST], cwd=ROOT, env=env, capture_output=True, text=True,
                             timeout=600)
        assert run.returncode == 0, run.stderr
        digests.append(run.stdout.strip().splitlines()[-1])
    assert digests[0] == digests[1] == digests[2]
