"""Benchmark section "vector": the vector env, make_vec, the SB3 adapter and PPO against a bare RK4.

Paper preset (5 quads, effects and noise on, 4 Hz control, 100 Hz RK4 = 25 substeps per
step). Every figure is the median of ``--repeats`` timed runs, the runs of all subjects
interleaved, in agent-steps (quads stepped) per second of process CPU time unless
marked wall; "/ bare" is the ratio to the bare RK4 (``bare_rk4.py``) measured in the same
repeats on the same ``(M N, 12)`` batch: the physics limit.

- ``bare_M{M}``: ``bare_rk4.bare_rk4`` (RK4 in registers, noise pre-drawn, nothing else).
- ``physics_M{M}``: ``dynamics.zoh_kernel`` (the package's RK4 zero-order hold, noise pre-drawn).
- ``core_M{M}``: ``SwarmCore.step`` on one thread: clipping, the in-kernel noise and gust
  streams, physics, crash checks, rewards and observations (swarms reset outside the timing
  every 6 steps, before the open-loop quads tip over).
- ``vec_M{M}_t{k}``: ``QuadFormationVectorEnv(M, num_threads=k)`` with normalized actions
  near hover (``thrust_torque``: quads tip over after ~2 s, so NEXT_STEP autoresets, their
  reset draws and the infos are part of it), k = 1 and all threads; ``..._wall`` wall clock.
  ``speedup_M{M}`` = wall rate with all threads / with one thread.
- ``make_vec_M256``: ``gymnasium.make_vec("QuadFormation-v0", num_envs=256)``, ratio to the native class.
- ``adapter_M{M}``: ``agents.lab.sb3_adapter.SwarmVecEnv`` (translational, features), ratio to ``vec``.
- ``ppo``: SB3 PPO ``learn`` through the adapter (M = 16, n_steps 64, 5 epochs, [64, 64] MLP,
  torch 1 thread): agent-steps per second and the share of its CPU time spent in the env.
The load average of the machine is recorded at the start and the end.
"""

from __future__ import annotations

import os
import statistics
import time

import numpy as np
from bare_rk4 import bare_rk4, cpu_seconds, problem

SIZES = (1, 16, 256, 1024)


def add_arguments(parser) -> None:
    parser.add_argument("--vector-min-s", type=float, default=0.3, help="minimum CPU seconds per timed repeat")


def _near_hover(env, rng, n: int) -> list[np.ndarray]:
    core = env.unwrapped.batch.core if hasattr(env, "unwrapped") else env.batch.core
    hover = 2 * (core._hover - core.action_low) / (core.action_high - core.action_low) - 1
    base = np.tile(hover, core.n_quads)
    return [(base + 0.02 * rng.standard_normal((core.batch_size, base.size))).astype(np.float32) for _ in range(n)]


def _timed(fn) -> tuple[float, float]:
    c0, t0 = time.process_time(), time.perf_counter()
    fn()
    return time.process_time() - c0, time.perf_counter() - t0


def _env_runner(env, n_steps: int, seed: int):
    env.reset(seed=seed)
    acts = _near_hover(env, np.random.default_rng(seed), n_steps)
    for a in acts[:3]:
        env.step(a)
    return lambda: [env.step(a) for a in acts]


def _core_runner(core, n_steps: int):
    """``n_steps`` core steps in blocks of 6 after a reset; returns the CPU and wall seconds of the steps only."""
    rng = np.random.default_rng(3)
    span = core.action_high - core.action_low
    acts = core._hover + 0.02 * span * rng.uniform(-1, 1, (6,) + core.prev_actions.shape)

    def run() -> tuple[float, float]:
        cpu = wall = 0.0
        for block in range(max(1, n_steps // 6)):
            core.reset([np.random.default_rng(block + m) for m in range(core.batch_size)])
            c, w = _timed(lambda: [core.step(a) for a in acts])
            cpu, wall = cpu + c, wall + w
        return cpu, wall

    return run


def _vector(m: int, repeats: int, min_s: float, top: int) -> dict[str, float]:
    from quad_formation_env import dynamics, make_config
    from quad_formation_env.core import SwarmCore
    from quad_formation_env.vector_env import QuadFormationVectorEnv

    cfg = make_config("paper")
    nq = m * cfg.n_quads
    states, u, p, wind, noise, h, n_sub = problem(cfg, nq)
    out = np.empty_like(states)
    wind_sub = np.ascontiguousarray(np.broadcast_to(wind[:, None], (nq, n_sub, 3)))
    bare = lambda: bare_rk4(states, u, p, wind, noise, h, n_sub, out)  # noqa: E731
    phys = lambda: dynamics.zoh_kernel(states, u, p, wind_sub, noise, h, n_sub, out)  # noqa: E731
    bare(), phys()
    per_call = max(cpu_seconds(bare, 3) / 3, 1e-6)
    n_steps = max(6, int(min_s / (2.0 * per_call)) // 6 * 6)
    threads = sorted({1, top})
    envs = {k: QuadFormationVectorEnv(m, "paper", num_threads=k) for k in threads}
    runs = {k: _env_runner(e, n_steps, seed=0) for k, e in envs.items()}
    core_run = _core_runner(SwarmCore(cfg, m, num_threads=1), n_steps)
    core_run()
    rec: dict[str, list[float]] = {}

    def add(key, cpu_wall):
        rec.setdefault(key, []).append(cpu_wall[0])
        rec.setdefault(key + "_wall", []).append(cpu_wall[1])

    for _ in range(repeats):
        add("bare", _timed(lambda: cpu_seconds(bare, n_steps)))
        add("physics", _timed(lambda: cpu_seconds(phys, n_steps)))
        add("core", core_run())
        for k in threads:
            add(f"vec_t{k}", _timed(runs[k]))
    work = n_steps * nq
    med = {k: statistics.median(v) for k, v in rec.items()}
    res = {f"{k}_M{m}_agent_steps_per_{'wall' if k.endswith('_wall') else 'cpu'}_s":
           work / med[k] for k in med}
    res = {k.replace("_wall_M", "_M"): v for k, v in res.items()}
    bare_rate = work / med["bare"]
    for k in ("physics", "core", *(f"vec_t{t}" for t in threads)):
        res[f"{k}_M{m}_over_bare"] = (work / med[k]) / bare_rate
    res[f"speedup_M{m}_t{top}"] = med["vec_t1_wall"] / med[f"vec_t{top}_wall"]
    return res


def _make_vec(m: int, repeats: int, min_s: float) -> dict[str, float]:
    import gymnasium

    import quad_formation_env  # noqa: F401 (registers the ids)
    from quad_formation_env.vector_env import QuadFormationVectorEnv

    made = gymnasium.make_vec("QuadFormation-v0", num_envs=m)
    native = QuadFormationVectorEnv(m, "paper", max_episode_steps=made.unwrapped.max_episode_steps)
    n_steps = 30 if min_s < 0.1 else 120
    runs = {"made": _env_runner(made, n_steps, 0), "native": _env_runner(native, n_steps, 0)}
    cpu = {k: [] for k in runs}
    for _ in range(repeats):
        for k, run in runs.items():
            cpu[k].append(_timed(run)[0])
    work = n_steps * m * native.batch.n_quads
    rate = {k: work / statistics.median(v) for k, v in cpu.items()}
    return {f"make_vec_M{m}_agent_steps_per_cpu_s": rate["made"],
            f"make_vec_M{m}_over_native": rate["made"] / rate["native"], "make_vec_class": type(made).__name__}


def _adapter(m: int, repeats: int, min_s: float) -> dict[str, float]:
    from agents.lab.sb3_adapter import SwarmVecEnv
    from quad_formation_env.vector_env import QuadFormationVectorEnv

    env = SwarmVecEnv(m, action_mode="translational")
    env.seed(0)
    env.reset()
    vec = QuadFormationVectorEnv(m, "paper", action_mode="translational")
    n_steps = 30 if min_s < 0.1 else 120
    rng = np.random.default_rng(1)
    acts = [(0.1 * rng.standard_normal((env.num_envs, 3))).astype(np.float32) for _ in range(n_steps)]
    vec_acts = [a.reshape(m, -1) for a in acts]
    vec.reset(seed=0)

    def run_adapter():
        for a in acts:
            env.step(a)

    def run_vec():
        for a in vec_acts:
            vec.step(a)

    cpu_a, cpu_v = [], []
    for _ in range(repeats):
        cpu_a.append(_timed(run_adapter)[0])
        cpu_v.append(_timed(run_vec)[0])
    work = n_steps * env.num_envs
    a, v = work / statistics.median(cpu_a), work / statistics.median(cpu_v)
    return {f"adapter_M{m}_agent_steps_per_cpu_s": a, f"adapter_M{m}_vec_translational_agent_steps_per_cpu_s": v,
            f"adapter_M{m}_over_vec": a / v}


def _ppo(steps: int) -> dict[str, float]:
    import torch
    from stable_baselines3 import PPO

    from agents.lab.sb3_adapter import SwarmVecEnv

    torch.set_num_threads(1)
    env = SwarmVecEnv(16, action_mode="translational", reward_transform="bounded")
    spent = [0.0]
    inner = env.step_wait

    def step_wait():
        c0 = time.process_time()
        r = inner()
        spent[0] += time.process_time() - c0
        return r

    env.step_wait = step_wait
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=1280, n_epochs=5, seed=0, device="cpu",
                policy_kwargs={"net_arch": [64, 64], "log_std_init": -1.6})
    model.learn(env.num_envs * 64)  # warm-up rollout + update
    spent[0] = 0.0
    c, w = _timed(lambda: model.learn(steps, reset_num_timesteps=False))
    return {"ppo_agent_steps_per_s": steps / w, "ppo_agent_steps_per_cpu_s": steps / c, "ppo_env_share": spent[0] / c}


def run(args) -> dict:
    import numba

    repeats = max(1, int(getattr(args, "repeats", 7)))
    quick = bool(getattr(args, "quick", False))
    min_s = 0.05 if quick else float(getattr(args, "vector_min_s", 0.3))
    sizes = SIZES[:2] if quick else SIZES
    top = int(numba.config.NUMBA_NUM_THREADS)
    out: dict = {"sizes": list(sizes), "repeats": repeats, "threads": top, "load_average_start": os.getloadavg()}
    for m in sizes:
        out.update(_vector(m, repeats if m < 1024 else max(3, repeats // 2), min_s, top))
    out.update(_make_vec(16 if quick else 256, repeats, min_s))
    for m in (16,) if quick else (16, 256):
        out.update(_adapter(m, repeats, min_s))
    out.update(_ppo(80 * 64 if quick else 80 * 64 * 4))
    out["load_average_end"] = os.getloadavg()
    return out


def rows(result: dict) -> list[tuple[str, str]]:
    top = result["threads"]
    out = [("threads (all) / load average start, end",
            f"{top} / {result['load_average_start'][0]:.1f}, {result['load_average_end'][0]:.1f}")]
    for m in result["sizes"]:
        def r(k, m=m):
            return result[f"{k}_M{m}_agent_steps_per_cpu_s"]

        def b(k, m=m):
            return result[f"{k}_M{m}_over_bare"]

        out.append((f"M={m}: bare RK4 agent-steps/CPU-s", f"{r('bare'):,.0f}"))
        out.append((f"M={m}: dynamics kernel (/ bare)", f"{r('physics'):,.0f} ({b('physics'):.2f})"))
        out.append((f"M={m}: SwarmCore.step, 1 thread (/ bare)", f"{r('core'):,.0f} ({b('core'):.2f})"))
        out.append((f"M={m}: vector env, 1 thread (/ bare)", f"{r('vec_t1'):,.0f} ({b('vec_t1'):.2f})"))
        if top > 1:
            vt = f"vec_t{top}"
            out.append((f"M={m}: vector env, {top} threads, CPU (/ bare)", f"{r(vt):,.0f} ({b(vt):.2f})"))
            wall = (result[f"vec_t1_M{m}_agent_steps_per_wall_s"], result[f"{vt}_M{m}_agent_steps_per_wall_s"])
            out.append((f"M={m}: vector env wall, 1 / {top} threads (speedup)",
                        f"{wall[0]:,.0f} / {wall[1]:,.0f} ({result[f'speedup_M{m}_t{top}']:.2f}x)"))
    for key in (k for k in result if k.startswith("make_vec_M") and k.endswith("_cpu_s")):
        m = key.split("_")[2]
        out.append((f"gymnasium.make_vec {m}, {result['make_vec_class']} (/ native class)",
                    f"{result[key]:,.0f} ({result[f'make_vec_{m}_over_native']:.2f})"))
    for key in sorted(k for k in result if k.startswith("adapter_") and k.endswith("_over_vec")):
        m = key.split("_")[1]
        out.append((f"SB3 adapter {m}, translational (/ vector env)",
                    f"{result[f'adapter_{m}_agent_steps_per_cpu_s']:,.0f} ({result[key]:.2f})"))
    out.append(("PPO through the adapter: agent-steps/s wall; CPU; env share of CPU",
                f"{result['ppo_agent_steps_per_s']:,.0f}; {result['ppo_agent_steps_per_cpu_s']:,.0f}; "
                f"{result['ppo_env_share']:.0%}"))
    return out
