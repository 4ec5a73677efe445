"""Benchmark section "vector": the vector env and the SB3 adapter against the bare physics kernel.

Figures (medians of ``--repeats`` timed runs after a warm-up; paper preset, 5 quads,
4 Hz control, 100 Hz RK4 = 25 substeps per control step; one process, one thread):

- ``vec_M{M}_agent_steps_per_cpu_s`` for M = 1, 16, 256, 1024: quads stepped per second of
  process CPU time by ``QuadFormationVectorEnv`` (team view, normalized actions, NEXT_STEP
  autoreset, infos) with small random actions around hover (``thrust_torque``, the paper's mode:
  without attitude feedback the disturbances tip quads over within about 2 s, so autoresets
  are part of the measurement); ``..._wall`` the wall-clock rate.
- ``kernel_M{M}_agent_steps_per_cpu_s``: the bare compiled physics (``dynamics.step``: RK4
  zero-order hold, 25 substeps, noise increments given) on the same ``(M N, 12)`` batch,
  timed interleaved with the env in the same repeats; ``vec_M{M}_kernel_share`` = env rate /
  kernel rate (1 = no overhead beyond the physics).
- ``adapter_M{M}_agent_steps_per_cpu_s`` (M = 16, 256): ``agents.lab.sb3_adapter.SwarmVecEnv``
  (translational mode, features, same-step reset) with pre-drawn actions.
- ``ppo_train_agent_steps_per_s``: SB3 PPO ``learn`` through the adapter (M = 16, 80 slots,
  n_steps 64, 5 epochs, [64, 64] MLP, torch 1 thread), wall and CPU.
- ``peak_mem_M1024_mb``: tracemalloc peak of building, resetting and stepping the vector env
  at M = 1024 (numpy buffers included); ``max_rss_mb`` the process's peak resident size.
"""

from __future__ import annotations

import resource
import statistics
import time
import tracemalloc

import numpy as np

SIZES = (1, 16, 256, 1024)


def add_arguments(parser) -> None:
    parser.add_argument("--vector-min-s", type=float, default=0.3, help="minimum CPU seconds per timed repeat")


def _hover_actions(env, rng, n: int) -> list[np.ndarray]:
    """Normalized team actions near hover (thrust_torque: U1 = m g, small torques)."""
    core = env.batch.core
    hover = (core._hover - env._mid) / env._half
    base = np.tile(hover, env._n)
    return [(base + 0.02 * rng.standard_normal((env.num_envs, base.size))).astype(np.float32) for _ in range(n)]


def _time(fn) -> tuple[float, float]:
    c0, t0 = time.process_time(), time.perf_counter()
    fn()
    return time.process_time() - c0, time.perf_counter() - t0


def _vector(m: int, repeats: int, min_s: float) -> dict[str, float]:
    from quad_formation_env import dynamics
    from quad_formation_env.vector_env import QuadFormationVectorEnv

    env = QuadFormationVectorEnv(m, "paper")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    core = env.batch.core
    n_quads = m * core.n_quads
    states = core.states.reshape(n_quads, 12).copy()
    u = np.tile(core._hover, (n_quads, 1))
    wind = np.zeros((n_quads, 3))
    noise = 0.01 * rng.standard_normal((n_quads, core.n_substeps, 6))
    plant = core._plant
    dynamics.step(states, u, plant, core.dt_s, core.n_substeps, wind_mps=wind, noise=noise)  # compile / warm
    acts = _hover_actions(env, rng, 3)
    for a in acts:
        env.step(a)
    cpu_one, _ = _time(lambda: env.step(acts[0]))
    n_steps = max(3, int(min_s / max(cpu_one, 1e-6)))
    acts = _hover_actions(env, rng, n_steps)
    env_cpu, env_wall, k_cpu, k_wall = [], [], [], []

    def run_env():
        for a in acts:
            env.step(a)

    def run_kernel():
        for _ in range(n_steps):
            dynamics.step(states, u, plant, core.dt_s, core.n_substeps, wind_mps=wind, noise=noise)

    for _ in range(repeats):
        c, w = _time(run_env)
        env_cpu.append(c)
        env_wall.append(w)
        c, w = _time(run_kernel)
        k_cpu.append(c)
        k_wall.append(w)
    work = n_steps * n_quads
    vec = work / statistics.median(env_cpu)
    kern = work / statistics.median(k_cpu)
    return {
        f"vec_M{m}_agent_steps_per_cpu_s": vec, f"vec_M{m}_agent_steps_per_wall_s": work / statistics.median(env_wall),
        f"kernel_M{m}_agent_steps_per_cpu_s": kern, f"vec_M{m}_kernel_share": vec / kern,
        f"vec_M{m}_kernel_share_wall": statistics.median(k_wall) / statistics.median(env_wall),
    }


def _adapter(m: int, repeats: int, min_s: float) -> dict[str, float]:
    from agents.lab.sb3_adapter import SwarmVecEnv

    env = SwarmVecEnv(m, action_mode="translational")
    env.seed(0)
    env.reset()
    rng = np.random.default_rng(1)
    env.step(np.zeros((env.num_envs, 3), np.float32))
    cpu_one, _ = _time(lambda: env.step(np.zeros((env.num_envs, 3), np.float32)))
    n_steps = max(3, int(min_s / max(cpu_one, 1e-6)))
    acts = [(0.1 * rng.standard_normal((env.num_envs, 3))).astype(np.float32) for _ in range(n_steps)]

    def run():
        for a in acts:
            env.step(a)

    cpu = statistics.median(_time(run)[0] for _ in range(repeats))
    return {f"adapter_M{m}_agent_steps_per_cpu_s": n_steps * env.num_envs / cpu}


def _ppo(steps: int) -> dict[str, float]:
    import torch
    from stable_baselines3 import PPO

    from agents.lab.sb3_adapter import SwarmVecEnv

    torch.set_num_threads(1)
    env = SwarmVecEnv(16, action_mode="translational", reward_transform="bounded")
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=1024, n_epochs=5, seed=0, device="cpu",
                policy_kwargs={"net_arch": [64, 64], "log_std_init": -1.6})
    model.learn(env.num_envs * 64)  # warm-up rollout + update
    c, w = _time(lambda: model.learn(steps, reset_num_timesteps=False))
    return {"ppo_train_agent_steps_per_s": steps / w, "ppo_train_agent_steps_per_cpu_s": steps / c}


def _memory(m: int = 1024, n_steps: int = 3) -> dict[str, float]:
    from quad_formation_env.vector_env import QuadFormationVectorEnv

    tracemalloc.start()
    env = QuadFormationVectorEnv(m, "paper")
    env.reset(seed=0)
    acts = _hover_actions(env, np.random.default_rng(2), n_steps)
    for a in acts:
        env.step(a)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return {f"peak_mem_M{m}_mb": peak / 2**20, "max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def run(args) -> dict:
    repeats = max(1, int(getattr(args, "repeats", 7)))
    quick = bool(getattr(args, "quick", False))
    min_s = 0.05 if quick else float(getattr(args, "vector_min_s", 0.3))
    sizes = SIZES[:2] if quick else SIZES
    out: dict = {"sizes": list(sizes), "repeats": repeats}
    for m in sizes:
        out.update(_vector(m, repeats if m < 1024 else max(3, repeats // 2), min_s))
    for m in (16,) if quick else (16, 256):
        out.update(_adapter(m, repeats, min_s))
    out.update(_ppo(80 * 64 if quick else 80 * 64 * 4))
    out.update(_memory(64 if quick else 1024))
    return out


def rows(result: dict) -> list[tuple[str, str]]:
    out = []
    for m in result["sizes"]:
        cpu, wall = result[f"vec_M{m}_agent_steps_per_cpu_s"], result[f"vec_M{m}_agent_steps_per_wall_s"]
        out.append((f"vector env M={m}: agent-steps/s (CPU; wall)", f"{cpu:,.0f}; {wall:,.0f}"))
        out.append((f"bare kernel M={m}: agent-steps/s (CPU)", f"{result[f'kernel_M{m}_agent_steps_per_cpu_s']:,.0f}"))
        out.append((f"vector env / kernel M={m} (CPU; wall)",
                    f"{result[f'vec_M{m}_kernel_share']:.2f}; {result[f'vec_M{m}_kernel_share_wall']:.2f}"))
    for key in sorted(k for k in result if k.startswith("adapter_")):
        out.append((f"SB3 adapter {key.split('_')[1]}: agent-steps/s (CPU)", f"{result[key]:,.0f}"))
    out.append(("PPO training through the adapter: agent-steps/s (wall; CPU)",
                f"{result['ppo_train_agent_steps_per_s']:,.0f}; {result['ppo_train_agent_steps_per_cpu_s']:,.0f}"))
    for key in (k for k in result if k.startswith("peak_mem")):
        out.append((f"peak traced memory {key.split('_')[2]} [MB]", f"{result[key]:.1f}"))
    out.append(("process max RSS [MB]", f"{result['max_rss_mb']:.0f}"))
    return out
