"""Short seeded episodes of every registered policy, shared by the regression test and its recorder.

``run(name)`` flies ``STEPS`` control steps of the paper scenario (seed ``SEED``) with the
policy registered under ``name`` and returns per step the rewards, the observations and the
actions of every agent (float lists, JSON-ready). Only the public API is used:
``quad_formation_env.parallel_env`` and ``agents.base`` (registry), so the recorded values
survive moves of the harness.
"""

from __future__ import annotations

import numpy as np

SEED = 3
STEPS = 4
SCENARIO = "paper"


def run(name: str) -> dict[str, list]:
    """``{"rewards", "observations", "actions"}``: lists over steps of ``{agent: value}``."""
    import quad_formation_env as qf
    from agents.base import make_policy, policy_class

    overrides = dict(policy_class(name).env_overrides())
    env = qf.parallel_env(SCENARIO, **overrides)
    policy = make_policy(name, env.public_config)
    obs, _ = env.reset(seed=SEED)
    policy.reset(seed=SEED)
    out: dict[str, list] = {"rewards": [], "observations": [], "actions": []}
    for _ in range(STEPS):
        out["observations"].append({a: np.asarray(o, dtype=np.float64).tolist() for a, o in obs.items()})
        act = policy.act(obs)
        out["actions"].append({a: np.asarray(v, dtype=np.float64).tolist() for a, v in act.items()})
        obs, rewards, term, trunc, _ = env.step(act)
        out["rewards"].append({a: float(r) for a, r in rewards.items()})
        if not env.agents:
            break
    env.close()
    return out
