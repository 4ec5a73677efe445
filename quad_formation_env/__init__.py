"""quad-formation: multi-quadrotor leader-follower formation flight environment.

Public API::

    import quad_formation_env as qf
    env = qf.parallel_env(scenario="paper")       # PettingZoo ParallelEnv
    aec = qf.env(scenario="paper")                # PettingZoo AEC (parallel_to_aec + OrderEnforcingWrapper)
    gymnasium.make("QuadFormation-v0")            # one agent controls the whole team
    gymnasium.make("QuadTracking-v0")             # one quad tracking the paper's helix
    gymnasium.make("quad_formation_env:QuadFormation-v0")   # the same, without importing the package first

Importing the package registers the Gymnasium ids; it does not import matplotlib,
torch or stable-baselines3. ``infos[agent]`` holds numbers only: the reward terms under
``INFO_REWARD_KEYS`` (``reward_position`` ...), ``crash_reason`` as an int code whose name is
``CRASH_REASONS[code]``. ``python -m quad_formation_env layout`` prints the observation layout.
"""

from __future__ import annotations

from typing import Any

from .numba_cache import invalidate_stale_caches

invalidate_stale_caches()  # before any kernel module is imported (see numba_cache)

from .config import ANY_N_SCENARIOS, SCENARIOS, EnvConfig, PublicConfig, RewardWeights, make_config  # noqa: E402
from .parallel_env import QuadFormationParallelEnv  # noqa: E402
from .params import Disturbance, Limits, PlantEffects, QuadParams  # noqa: E402
from .rewards import CRASH_REASONS, INFO_REWARD_KEYS  # noqa: E402

__version__ = "0.3.0"

__all__ = [
    "ANY_N_SCENARIOS", "CRASH_REASONS", "INFO_REWARD_KEYS", "SCENARIOS",
    "Disturbance", "EnvConfig", "Limits", "PlantEffects", "PublicConfig", "QuadFormationParallelEnv",
    "QuadParams", "RewardWeights", "env", "make_config", "parallel_env", "raw_env",
]


def parallel_env(scenario: str = "paper", render_mode: str | None = None, **overrides: Any) -> QuadFormationParallelEnv:
    """The PettingZoo ``ParallelEnv`` for a preset and ``EnvConfig`` overrides (see ``make_config``).

    ``max_cycles=K`` sets the episode to K control steps; ``normalized_actions=True`` gives every
    agent a ``Box(-1, 1)`` action space (as the Gymnasium ids). Unknown keywords raise ``TypeError``."""
    return QuadFormationParallelEnv(scenario, render_mode=render_mode, **overrides)


def raw_env(scenario: str = "paper", render_mode: str | None = None, **overrides: Any):
    """The AEC view without wrappers (``parallel_to_aec_wrapper`` over ``parallel_env``)."""
    from pettingzoo.utils.conversions import parallel_to_aec_wrapper

    return parallel_to_aec_wrapper(parallel_env(scenario, render_mode=render_mode, **overrides))


def env(scenario: str = "paper", render_mode: str | None = None, **overrides: Any):
    """The AEC view with PettingZoo's usual ``OrderEnforcingWrapper`` (what ``parallel_to_aec`` builds).

    Out-of-range actions are clipped and reported by the env itself, so no clipping wrapper is added."""
    from pettingzoo.utils.wrappers import OrderEnforcingWrapper

    return OrderEnforcingWrapper(raw_env(scenario, render_mode=render_mode, **overrides))


def _register() -> None:
    import gymnasium

    for env_id, cls, scenario in (
        ("QuadFormation-v0", "QuadFormationTeamEnv", "paper"),
        ("QuadTracking-v0", "QuadTrackingEnv", "tracking"),
    ):
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id,
                entry_point=f"quad_formation_env.gym_envs:{cls}",
                vector_entry_point="quad_formation_env.vector_env:QuadFormationVectorEnv",
                max_episode_steps=make_config(scenario).n_steps,
                kwargs={"scenario": scenario},
            )


_register()
