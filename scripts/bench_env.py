"""Benchmark section "env": the ParallelEnv's step rate on the paper preset.

Figures (medians of ``--repeats`` timed runs after a warm-up, on this machine):

- ``env_steps_per_s``: ``env.step`` calls per second with uniformly random actions
  (pre-drawn, so the policy costs nothing); episodes that end are reset and the reset
  time counts. ``agent_steps_per_s``: live quads stepped per second in the same runs.
- ``hover_env_steps_per_s``: the same with small random actions around hover, so all
  five quads stay alive for most of the run (the typical controller workload).
- ``bare_rk4_cpu_us``: the bare RK4 reference (``bare_rk4.py``: the same model in scalar
  locals, noise pre-drawn, nothing else) on the 5 quads per control step; ``..._over_bare``:
  its time / the package's physics kernel or the near-hover env step (1 = the physics limit).
- ``physics_share``: the package's compiled physics kernel (RK4 ZOH, 5 quads, 25 substeps,
  noise increments) per control step divided by the env step time, both measured in
  the same repeats (interleaved) in process CPU time, which the other jobs on a shared
  machine disturb far less than wall time (``physics_share_wall`` is the wall-clock
  ratio); the rest is noise generation, Python, rewards and observations.
- ``env_steps_per_cpu_s``: steps per second of process CPU time (what an idle machine
  would give in wall time).
- ``import_time_s``: ``import quad_formation_env`` in a fresh interpreter.
- ``first_step_latency_s``: build the env, reset and step once in a fresh interpreter
  (after the import). numba's on-disk cache makes this small from the second run on: what
  remains is numba's one-time target initialization (about 1 s here, most of it the
  scipy import numba does to find BLAS) and loading the cached kernels.
- ``mpe_simple_spread_steps_per_s``: PettingZoo MPE simple_spread_v3 (3 agents) with
  random actions, only when ``pettingzoo[mpe]`` is installed.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time

import numpy as np


def add_arguments(parser) -> None:
    parser.add_argument("--env-steps", type=int, default=2000, help="env steps per timed repeat")


def _env_run(env, action_dicts: list[dict]) -> tuple[float, float, int]:
    """Wall and CPU seconds for len(action_dicts) steps (resets included), and the agent-steps."""
    agent_steps = 0
    step = env.step
    c0 = time.process_time()
    t0 = time.perf_counter()
    for actions in action_dicts:
        if not env.agents:
            env.reset()
        agents = env.agents
        agent_steps += len(agents)
        step(actions if len(agents) == len(actions) else {a: actions[a] for a in agents})
    return time.perf_counter() - t0, time.process_time() - c0, agent_steps


def _kernel_run(core, n_calls: int, which: str = "physics") -> tuple[float, float]:
    """Wall and CPU seconds for n_calls of the package's physics kernel (``which="physics"``) or of
    the bare reference RK4 (``"bare"``, ``bare_rk4.py``) on the core's quads, noise pre-drawn."""
    from bare_rk4 import bare_rk4, problem

    from quad_formation_env.dynamics import zoh_kernel

    states, u, plant, wind, noise, h, n_sub = problem(core.config, core.n_quads)
    out = np.empty_like(states)
    if which == "bare":
        fn = lambda: bare_rk4(states, u, plant, wind, noise, h, n_sub, out)  # noqa: E731
    else:
        wind = np.ascontiguousarray(np.broadcast_to(wind[:, None], (core.n_quads, n_sub, 3)))
        fn = lambda: zoh_kernel(states, u, plant, wind, noise, h, n_sub, out)  # noqa: E731
    c0 = time.process_time()
    t0 = time.perf_counter()
    for _ in range(n_calls):
        fn()
    return time.perf_counter() - t0, time.process_time() - c0


def _subprocess_seconds(code: str) -> float:
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    return float(out.stdout.strip().splitlines()[-1])


IMPORT_CODE = "import time; t = time.perf_counter(); import quad_formation_env; print(time.perf_counter() - t)"
FIRST_STEP_CODE = (
    "import numpy as np, quad_formation_env as qf, time; t = time.perf_counter(); env = qf.parallel_env();"
    "env.reset(seed=0); env.step({a: env.action_space(a).sample() for a in env.agents});"
    "print(time.perf_counter() - t)"
)


def _mpe_rate(steps: int) -> float | None:
    try:
        from pettingzoo.mpe import simple_spread_v3
    except Exception:  # not installed (pettingzoo[mpe] / pygame): skip cleanly
        return None
    env = simple_spread_v3.parallel_env(max_cycles=10**9)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = [{a: int(rng.integers(env.action_space(a).n)) for a in env.possible_agents} for _ in range(steps)]
    t0 = time.perf_counter()
    for a in acts:
        env.step(a)
    return steps / (time.perf_counter() - t0)


def run(args) -> dict:
    import quad_formation_env as qf

    steps = 200 if args.quick else args.env_steps
    repeats = 2 if args.quick else args.repeats
    env = qf.parallel_env("paper")
    core = env._core
    rng = np.random.default_rng(0)
    space = env.action_space("quad_0")
    low, high = space.low.astype(float), space.high.astype(float)
    hover = core._hover
    uniform = [{a: rng.uniform(low, high) for a in env.possible_agents} for _ in range(steps)]
    near = [{a: hover + 0.05 * (rng.uniform(low, high) - hover) for a in env.possible_agents} for _ in range(steps)]
    env.reset(seed=0)
    _env_run(env, uniform[:300])  # warm-up (and numba cache load)
    _kernel_run(core, 50)
    _kernel_run(core, 50, "bare")
    env_t, env_c, agent_steps, hover_t, hover_c, kernel_t, kernel_c, bare_c = [], [], [], [], [], [], [], []
    for r in range(repeats):
        env.reset(seed=r)
        t, c, k = _env_run(env, uniform)
        env_t.append(t / steps)
        env_c.append(c / steps)
        agent_steps.append(k / t)
        env.reset(seed=r)
        t, c, _ = _env_run(env, near)
        hover_t.append(t / steps)
        hover_c.append(c / steps)
        t, c = _kernel_run(core, steps)
        kernel_t.append(t / steps)
        kernel_c.append(c / steps)
        bare_c.append(_kernel_run(core, steps, "bare")[1] / steps)
    med = statistics.median
    env_step_s, hover_step_s, kernel_s = med(env_t), med(hover_t), med(kernel_t)
    env_cpu_s, hover_cpu_s, kernel_cpu_s = med(env_c), med(hover_c), med(kernel_c)
    result = {
        "env_steps_per_s": 1.0 / env_step_s,
        "agent_steps_per_s": med(agent_steps),
        "hover_env_steps_per_s": 1.0 / hover_step_s,
        "env_steps_per_cpu_s": 1.0 / env_cpu_s,
        "hover_env_steps_per_cpu_s": 1.0 / hover_cpu_s,
        "env_step_us": env_step_s * 1e6,
        "hover_env_step_us": hover_step_s * 1e6,
        "env_step_cpu_us": env_cpu_s * 1e6,
        "hover_env_step_cpu_us": hover_cpu_s * 1e6,
        "physics_kernel_us": kernel_s * 1e6,
        "physics_kernel_cpu_us": kernel_cpu_s * 1e6,
        "bare_rk4_cpu_us": med(bare_c) * 1e6,
        "physics_kernel_over_bare": med(bare_c) / kernel_cpu_s,
        "hover_env_over_bare": med(bare_c) / hover_cpu_s,
        "physics_share": kernel_cpu_s / env_cpu_s,
        "hover_physics_share": kernel_cpu_s / hover_cpu_s,
        "physics_share_wall": kernel_s / env_step_s,
        "n_quads": core.n_quads,
        "control_hz": env.config.control_hz,
        "physics_hz": env.config.physics_hz,
        "steps_per_repeat": steps,
        "repeats": repeats,
    }
    n_sub = 1 if args.quick else 3
    result["import_time_s"] = statistics.median(_subprocess_seconds(IMPORT_CODE) for _ in range(n_sub))
    first = [_subprocess_seconds(FIRST_STEP_CODE) for _ in range(2)]
    result["first_step_latency_first_run_s"], result["first_step_latency_s"] = first
    mpe = _mpe_rate(steps)
    if mpe is not None:
        result["mpe_simple_spread_steps_per_s"] = mpe
        result["ratio_to_mpe"] = result["env_steps_per_s"] / mpe
    return result


def rows(result: dict) -> list[tuple[str, str]]:
    out = [
        ("env steps/s (paper, 5 quads, random actions)", f"{result['env_steps_per_s']:,.0f}"),
        ("agent steps/s (same runs)", f"{result['agent_steps_per_s']:,.0f}"),
        ("env steps/s (near-hover random actions)", f"{result['hover_env_steps_per_s']:,.0f}"),
        ("env steps per CPU-second (random / near-hover)",
         f"{result['env_steps_per_cpu_s']:,.0f} / {result['hover_env_steps_per_cpu_s']:,.0f}"),
        ("env step wall [us] (random / near-hover)",
         f"{result['env_step_us']:.1f} / {result['hover_env_step_us']:.1f}"),
        ("env step CPU [us] (random / near-hover)",
         f"{result['env_step_cpu_us']:.1f} / {result['hover_env_step_cpu_us']:.1f}"),
        ("bare RK4 reference per control step, CPU [us]", f"{result['bare_rk4_cpu_us']:.1f}"),
        ("physics kernel per control step, wall / CPU [us] (bare / kernel)",
         f"{result['physics_kernel_us']:.1f} / {result['physics_kernel_cpu_us']:.1f} "
         f"({result['physics_kernel_over_bare']:.2f})"),
        ("near-hover env step: bare RK4 / env step (CPU)", f"{result['hover_env_over_bare']:.2f}"),
        ("physics_share, CPU (random / near-hover)",
         f"{result['physics_share']:.2f} / {result['hover_physics_share']:.2f}"),
        ("physics_share, wall (random)", f"{result['physics_share_wall']:.2f}"),
        ("import quad_formation_env [s] (fresh process)", f"{result['import_time_s']:.2f}"),
        ("first-step latency [s] (fresh process, cached)", f"{result['first_step_latency_s']:.2f}"),
    ]
    if "mpe_simple_spread_steps_per_s" in result:
        out.append(("PettingZoo MPE simple_spread steps/s", f"{result['mpe_simple_spread_steps_per_s']:,.0f}"))
    else:
        out.append(("PettingZoo MPE simple_spread", "not installed (skipped)"))
    return out
