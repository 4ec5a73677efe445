"""Benchmark section "policy": the cost of the RL policies' thread-independent inference.

Figures (medians of ``--repeats`` timed runs of ``--calls`` calls, after a warm-up, for the
shipped PPO actor on the paper scenario's 5 quads):

- ``compiled_us``: one forward pass of the compiled float64 actor (``agents.dense.Actor``,
  what ``RLPolicy`` acts with).
- ``torch_1_thread_us``, ``torch_2_threads_us``: the same network's SB3 float32 forward
  (``policy._predict``) with ``torch.set_num_threads`` 1 and 2, measured in the same run;
  ``compiled_over_torch_1`` and ``compiled_over_torch_2``: the ratios (below 1: the compiled pass
  is the cheaper one).
- ``act_us``: a whole ``RLPolicy.act`` (features, actor, action scaling) per control step.
- ``max_abs_diff``: the largest difference between the compiled and the torch actions over
  the timed inputs (float32 rounding of the torch pass).
"""

from __future__ import annotations

import statistics
import time

import numpy as np


def add_arguments(parser) -> None:
    parser.add_argument("--calls", type=int, default=2000, help="policy calls per timed repeat")


def _time(fn, calls: int, repeats: int) -> float:
    """Median microseconds per call of ``fn()`` over ``repeats`` runs of ``calls`` calls."""
    fn()
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        runs.append((time.perf_counter() - t0) / calls * 1e6)
    return statistics.median(runs)


def run(args) -> dict:
    import torch

    import quad_formation_env as qf
    from agents.rl import RLPolicy

    calls = 200 if args.quick else args.calls
    env = qf.parallel_env("paper", **RLPolicy.env_overrides())
    policy = RLPolicy(env.public_config)
    obs, _ = env.reset(seed=0)
    features = policy.features(np.stack([obs[a] for a in env.agents]))
    x = torch.as_tensor(features)

    def torch_forward():
        with torch.no_grad():
            return policy.policy._predict(x, deterministic=True).numpy()

    threads = torch.get_num_threads()
    out: dict = {"calls": calls}
    try:
        for n in (1, 2):
            torch.set_num_threads(n)
            out[f"torch_{n}_thread{'s' if n > 1 else ''}_us"] = _time(torch_forward, calls, args.repeats)
    finally:
        torch.set_num_threads(threads)
    out["compiled_us"] = _time(lambda: policy.actor(features), calls, args.repeats)
    out["act_us"] = _time(lambda: policy.act(obs), calls, args.repeats)
    out["compiled_over_torch_1"] = out["compiled_us"] / out["torch_1_thread_us"]
    out["compiled_over_torch_2"] = out["compiled_us"] / out["torch_2_threads_us"]
    out["max_abs_diff"] = float(np.abs(policy.act_normalized(features) - np.clip(torch_forward(), -1, 1)).max())
    return out


def rows(result: dict) -> list[tuple[str, str]]:
    return [
        ("compiled float64 actor [us/call]", f"{result['compiled_us']:.1f}"),
        ("torch float32, 1 thread [us/call]", f"{result['torch_1_thread_us']:.1f}"),
        ("torch float32, 2 threads [us/call]", f"{result['torch_2_threads_us']:.1f}"),
        ("compiled / torch 1 thread", f"{result['compiled_over_torch_1']:.2f}"),
        ("compiled / torch 2 threads", f"{result['compiled_over_torch_2']:.2f}"),
        ("RLPolicy.act per control step [us]", f"{result['act_us']:.1f}"),
        ("max |compiled - torch| action", f"{result['max_abs_diff']:.1e}"),
    ]
