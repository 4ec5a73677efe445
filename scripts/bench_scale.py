"""Section ``scale`` of ``scripts/benchmark.py``: episodes across workers, RL sampling across env runners.

1. **compare** (``--scale-seeds``, default 0-9; ``--scale-policies``, default
   ``pid,mpc,rnn_mpc,ppo``): ``quad-formation compare ... --no-plots --quiet --no-resume`` in a
   subprocess, serial (``--workers 1``), on 2 local worker processes (``--workers 2``) and on a
   local Ray instance with 2 CPUs (``--ray --workers 2``: the run starts and stops it) and on an
   existing one (``ray start --head --num-cpus 2`` before, ``--ray-address``: what a cluster user
   runs), each into a fresh folder, in that order, the machine's 1-minute load average read before
   each run. Figures: wall time, speedup
   (serial wall / wall), ratio (wall / serial wall), per-episode overhead ``(W wall_W - wall_1)
   / episodes`` (the core-seconds an episode costs beyond its serial share: worker or Ray
   start-up, transfers, the unbalanced tail), and whether the three ``compare.json`` agree
   exactly (every metric but the measured ``ms_*`` times). Then the co-run slowdown: half the
   seeds serial alone, and both halves serial at once in two processes; 2 workers cannot beat
   half the slowdown (two processes on this VM's two vCPUs run slower than one alone).
2. **RL sampling** (agent-steps per second of wall time): RLlib's PPO env runners
   (``agents.lab.rllib_training``: the shared policy on ``ParallelPettingZooEnv``) with 1 and 2
   env runners, each runner sampling ``--scale-rl-steps`` agent-steps per round (median of
   ``--repeats`` rounds after a warm-up), against SB3's PPO policy stepping the project's
   adapter (``SwarmVecEnv``, 16 swarms: the forward pass and the env step of SB3's rollout
   collection) in this process. RLlib needs ``ray[rllib]`` (its own venv, it pins gymnasium);
   without it the rows say so.

These machines are shared: each figure comes with the load average it was measured under.
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def add_arguments(parser) -> None:
    parser.add_argument("--scale-seeds", default="0-9", help="compare seeds (default 0-9)")
    parser.add_argument("--scale-policies", default="pid,mpc,rnn_mpc,ppo", help="compare policies")
    parser.add_argument("--scale-duration", type=float, default=None, help="episode length [s] (default: 50)")
    parser.add_argument("--scale-rl-steps", type=int, default=4000, help="agent-steps per RLlib sampling round")
    parser.add_argument("--scale-only", choices=["compare", "rl"], default=None, help="run one part only")


def _load() -> float:
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")


def _strip_timing(x):
    if isinstance(x, dict):
        return {k: _strip_timing(v) for k, v in x.items() if not (k.startswith("ms_") or k.endswith("wall_s"))}
    if isinstance(x, list):
        return [_strip_timing(v) for v in x]
    return x


def _results(folder: Path) -> dict:
    """The per-policy summaries and episodes of ``folder/compare.json`` (no timing)."""
    data = json.loads((folder / "compare.json").read_text())
    return _strip_timing({"results": data["results"], "skipped": data["skipped"]})


def _compare(args) -> dict:
    seeds, policies = args.scale_seeds, args.scale_policies
    duration = args.scale_duration
    if getattr(args, "quick", False):
        seeds, policies, duration = "0-1", "pid,ppo", 2.0
    base = [sys.executable, "-m", "agents.cli", "compare", "--seeds", seeds, "--policies", policies,
            "--no-plots", "--quiet", "--no-resume"] + (["--duration", f"{duration:g}"] if duration else [])
    port = _free_port()
    runs = {"serial": ["--workers", "1"], "workers2": ["--workers", "2"], "ray2": ["--ray", "--workers", "2"],
            "ray_existing": ["--ray-address", f"127.0.0.1:{port}"]}
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    tmp = Path(tempfile.mkdtemp(prefix="bench_scale_"))
    out: dict = {"compare_command": " ".join(["quad-formation", *base[3:]]), "compare_seeds": seeds,
                 "compare_policies": policies}
    results = {}
    head = None
    try:
        for name, extra in runs.items():
            if name == "ray_existing":
                head = _start_ray_head(port, env, tmp)
            folder = tmp / name
            cmd = [*base, "--out", str(folder), *extra]
            out[f"{name}_load_before"] = _load()
            t0 = time.perf_counter()
            proc = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=ROOT)
            out[f"{name}_wall_s"] = time.perf_counter() - t0
            if proc.returncode != 0:
                raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}): {proc.stderr[-2000:]}")
            data = json.loads((folder / "compare.json").read_text())
            out[f"{name}_episodes_s"] = data["wall_s"]
            n = sum(len(r["episodes"]) for d in data["results"].values() for r in d.values())
            results[name] = _results(folder)
        out["episodes"] = n
        serial = out["serial_wall_s"]
        for name, workers in (("workers2", 2), ("ray2", 2), ("ray_existing", 2)):
            out[f"{name}_ratio"] = out[f"{name}_wall_s"] / serial
            out[f"{name}_speedup"] = serial / out[f"{name}_wall_s"]
            out[f"{name}_overhead_per_episode_s"] = (workers * out[f"{name}_wall_s"] - serial) / n
        out["identical_results"] = all(results[k] == results["serial"] for k in runs)
        _stop(head)
        head = None
        out.update(_co_run(base, seeds, env, tmp))
    finally:
        _stop(head)
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start_ray_head(port: int, env: dict, tmp: Path) -> subprocess.Popen:
    """A Ray head with 2 CPUs on ``port``, as ``ray start --head --block`` (terminating it stops its
    processes and nothing else, unlike ``ray stop``) in a temp dir of its own (so the address file it
    leaves behind never redirects another ``ray.init()`` on this machine to it); returns once a driver
    can connect."""
    log = open(tmp / "ray_head.log", "w")
    temp_dir = tempfile.mkdtemp(prefix="qfray")  # short: Ray's socket paths live under it
    head = subprocess.Popen([sys.executable, "-m", "ray.scripts.scripts", "start", "--head", "--block",
                             "--port", str(port), "--num-cpus", "2", "--include-dashboard", "false",
                             "--disable-usage-stats", "--temp-dir", temp_dir],
                            env=env, stdout=log, stderr=subprocess.STDOUT)
    head.temp_dir = temp_dir
    probe = [sys.executable, "-c", f"import ray; ray.init(address='127.0.0.1:{port}', logging_level='ERROR')"]
    deadline = time.monotonic() + 120
    while subprocess.run(probe, env=env, capture_output=True).returncode != 0:
        if head.poll() is not None or time.monotonic() > deadline:
            _stop(head)
            raise RuntimeError(f"the Ray head did not start: {(tmp / 'ray_head.log').read_text()[-2000:]}")
        time.sleep(1.0)
    return head


def _stop(head: subprocess.Popen | None) -> None:
    if head is None:
        return
    if head.poll() is None:
        head.terminate()
        try:
            head.wait(timeout=60)
        except subprocess.TimeoutExpired:
            head.kill()
            head.wait()
    shutil.rmtree(head.temp_dir, ignore_errors=True)


def _co_run(base: list[str], seeds: str, env: dict, tmp: Path) -> dict:
    """What two busy cores give this workload: the first half of the seeds serial alone, then both
    halves serial at the same time (two processes). ``co_run_slowdown`` = their mean wall / the lone
    one's; 2 workers cannot beat ``co_run_slowdown / 2`` of the serial wall, start-up aside."""
    from agents.cli.options import parse_seeds

    found = parse_seeds(seeds)
    if len(found) < 2:
        return {}
    half = len(found) // 2
    parts = [",".join(map(str, found[:half])), ",".join(map(str, found[half:2 * half]))]

    def cmd(part: str, name: str) -> list[str]:
        return [*base[:4], "--seeds", part, *base[6:], "--out", str(tmp / name), "--workers", "1"]

    t0 = time.perf_counter()
    subprocess.run(cmd(parts[0], "alone"), env=env, capture_output=True, check=True, cwd=ROOT)
    alone = time.perf_counter() - t0
    t0 = time.perf_counter()
    procs = [subprocess.Popen(cmd(part, f"together{k}"), env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, cwd=ROOT) for k, part in enumerate(parts)]
    walls = []
    for proc in procs:
        proc.wait()
        walls.append(time.perf_counter() - t0)
    return {"co_run_alone_s": alone, "co_run_together_s": walls, "co_run_slowdown": statistics.mean(walls) / alone}


def _rllib(steps: int, repeats: int) -> dict:
    try:
        import ray

        from agents.lab.rllib_training import RllibSettings, build_config
    except ImportError as e:
        return {"rllib": f"not measured: {e} (pip install 'quad-formation[rllib]' in its own venv)"}
    out: dict = {}
    ray.init(address="local", num_cpus=3, include_dashboard=False, logging_level="ERROR")
    try:
        for runners in (1, 2):
            algo = build_config(RllibSettings(num_env_runners=runners)).build_algo()

            def round_(algo=algo) -> int:
                eps = algo.env_runner_group.foreach_env_runner(
                    lambda r: r.sample(num_timesteps=steps, random_actions=False), local_env_runner=False)
                return sum(e.agent_steps() for batch in eps for e in batch)

            round_()  # warm-up
            rates, loads = [], []
            for _ in range(repeats):
                loads.append(_load())
                t0 = time.perf_counter()
                n = round_()
                rates.append(n / (time.perf_counter() - t0))
            algo.stop()
            out[f"rllib_{runners}_runners_agent_steps_per_s"] = statistics.median(rates)
            out[f"rllib_{runners}_runners_load"] = statistics.median(loads)
        out["rllib_2_over_1"] = out["rllib_2_runners_agent_steps_per_s"] / out["rllib_1_runners_agent_steps_per_s"]
    finally:
        ray.shutdown()
    return out


def _sb3(steps: int, repeats: int) -> dict:
    import numpy as np
    import torch
    from stable_baselines3 import PPO

    from agents.lab.sb3_adapter import SwarmVecEnv

    torch.set_num_threads(1)
    env = SwarmVecEnv(16, action_mode="translational", reward_transform="bounded")
    model = PPO("MlpPolicy", env, n_steps=64, seed=0, device="cpu", policy_kwargs={"net_arch": [64, 64]})
    env.seed(0)
    obs = env.reset()
    n_steps = max(2, steps // env.num_envs)

    def collect() -> None:
        nonlocal obs
        for _ in range(n_steps):
            with torch.no_grad():
                actions, _, _ = model.policy(torch.as_tensor(obs))
            obs, _, _, _ = env.step(np.clip(actions.numpy(), -1.0, 1.0))

    collect()
    rates, loads = [], []
    for _ in range(repeats):
        loads.append(_load())
        t0 = time.perf_counter()
        collect()
        rates.append(n_steps * env.num_envs / (time.perf_counter() - t0))
    return {"sb3_adapter_agent_steps_per_s": statistics.median(rates), "sb3_load": statistics.median(loads)}


def run(args) -> dict:
    quick = bool(getattr(args, "quick", False))
    repeats = 2 if quick else max(1, int(getattr(args, "repeats", 7)))
    only = getattr(args, "scale_only", None)
    out: dict = {"cpu_count": os.cpu_count()}
    if only in (None, "compare"):
        out.update(_compare(args))
    if only in (None, "rl"):
        steps = 500 if quick else int(getattr(args, "scale_rl_steps", 4000))
        out.update(_sb3(steps, repeats))
        out.update(_rllib(steps, repeats))
        if "rllib_1_runners_agent_steps_per_s" in out:
            out["rllib_1_over_sb3"] = out["rllib_1_runners_agent_steps_per_s"] / out["sb3_adapter_agent_steps_per_s"]
    return out


def rows(result: dict) -> list[tuple[str, str]]:
    r = []
    if "serial_wall_s" in result:
        r.append(("compare command", f"{result['compare_command']} (episodes: {result['episodes']})"))
        for name, label in (("serial", "serial (--workers 1)"), ("workers2", "2 local workers"),
                            ("ray2", "Ray, 2 CPUs"), ("ray_existing", "Ray, an existing 2-CPU instance")):
            if f"{name}_wall_s" not in result:
                continue
            text = f"{result[f'{name}_wall_s']:.1f} s wall (load {result[f'{name}_load_before']:.1f} before)"
            if name != "serial":
                text += (f", {result[f'{name}_ratio']:.2f}x serial wall (speedup {result[f'{name}_speedup']:.2f}), "
                         f"overhead {result[f'{name}_overhead_per_episode_s']:.2f} s per episode")
            r.append((f"compare {label}", text))
        r.append(("results identical (all but ms_* times)", str(result["identical_results"])))
        if "co_run_slowdown" in result:
            together = " and ".join(f"{w:.1f}" for w in result["co_run_together_s"])
            r.append(("half the seeds serial, alone / two halves at once",
                      f"{result['co_run_alone_s']:.1f} s / {together} s: co-run slowdown "
                      f"{result['co_run_slowdown']:.2f}, so 2 workers >= "
                      f"{result['co_run_slowdown'] / 2:.2f}x serial before any start-up"))
    if "sb3_adapter_agent_steps_per_s" in result:
        r.append(("SB3 PPO policy + SwarmVecEnv(16) sampling",
                  f"{result['sb3_adapter_agent_steps_per_s']:,.0f} agent-steps/s (load {result['sb3_load']:.1f})"))
    if "rllib" in result:
        r.append(("RLlib sampling", result["rllib"]))
    for n in (1, 2):
        key = f"rllib_{n}_runners_agent_steps_per_s"
        if key in result:
            r.append((f"RLlib PPO sampling, {n} env runner{'s' * (n > 1)}",
                      f"{result[key]:,.0f} agent-steps/s (load {result[f'rllib_{n}_runners_load']:.1f})"))
    if "rllib_2_over_1" in result:
        r.append(("RLlib 2 runners / 1 runner", f"{result['rllib_2_over_1']:.2f}x"))
        r.append(("RLlib 1 runner / SB3 adapter", f"{result['rllib_1_over_sb3']:.2f}x"))
    return r
