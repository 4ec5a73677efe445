"""Short seeded episodes of every registered policy, shared by the regression test and its recorder.

``run(name)`` flies ``STEPS`` control steps of the paper scenario (seed ``SEED``) with the
policy registered under ``name`` and returns per step the rewards, the observations and the
actions of every agent (float lists, JSON-ready), and the episode's metrics (IAE, eq. 48, and
the rest of ``compute_metrics`` but the measured compute times). Only the public API is used:
``quad_formation_env`` and ``agents.base`` (registry), so the recorded values survive moves of
the harness.

``floating_point_signature()`` names what decides the last bits of a float result: the CPU
features numpy dispatches its SIMD loops on, the CPU LLVM compiles numba's kernels for, the C
library (libm) and the versions of the numerical packages. Same signature: bits are promised.
"""

from __future__ import annotations

import platform
from importlib.metadata import version

import numpy as np

SEED = 3
STEPS = 4
SCENARIO = "paper"


def floating_point_signature() -> dict[str, object]:
    """What the bits of a float result depend on besides the code (see the module docstring)."""
    import llvmlite.binding as llvm

    try:
        from numpy._core._multiarray_umath import __cpu_features__
    except ImportError:  # numpy < 2
        from numpy.core._multiarray_umath import __cpu_features__
    return {"numpy_cpu_features": sorted(k for k, v in __cpu_features__.items() if v),
            "llvm_host_cpu": llvm.get_host_cpu_name(), "libc": "-".join(platform.libc_ver()),
            "python": platform.python_version(), "machine": platform.machine(),
            "packages": {p: version(p) for p in ("numpy", "numba", "llvmlite", "torch")}}


def run(name: str) -> dict[str, object]:
    """``{"rewards", "observations", "actions"}`` (lists over steps of ``{agent: value}``) and
    ``"metrics"`` (``{name: value}``)."""
    from agents.presets import make_env, make_policy
    from quad_formation_env.metrics import EpisodeRecorder, compute_metrics

    env = make_env(name, SCENARIO)
    policy = make_policy(name, env.public_config)
    obs, _ = env.reset(seed=SEED)
    policy.reset(seed=SEED)
    recorder = EpisodeRecorder(env)
    recorder.start()
    out: dict[str, object] = {"rewards": [], "observations": [], "actions": []}
    for _ in range(STEPS):
        out["observations"].append({a: np.asarray(o, dtype=np.float64).tolist() for a, o in obs.items()})
        act = policy.act(obs)
        out["actions"].append({a: np.asarray(v, dtype=np.float64).tolist() for a, v in act.items()})
        obs, rewards, term, trunc, infos = env.step(act)
        recorder.add(rewards, term, infos, compute_time_s=0.0)
        out["rewards"].append({a: float(r) for a, r in rewards.items()})
        if not env.agents:
            break
    metrics = compute_metrics(recorder.finish(), grid_hz=env.config.control_hz)
    out["metrics"] = {k: float(v) for k, v in sorted(metrics.items()) if not k.startswith("ms_")}
    env.close()
    return out
