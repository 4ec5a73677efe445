"""Gymnasium single-agent views of the formation env.

- ``QuadFormation-v0`` (``QuadFormationTeamEnv``): one centralized agent controls the
  whole team.
- ``QuadTracking-v0`` (``QuadTrackingEnv``): one quadrotor tracking the paper's helix
  (scenario "tracking").

Both are thin shells over ``QuadFormationParallelEnv`` and share its physics,
rewards, seeding and checks.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .observations import OBS_BOUND
from .parallel_env import QuadFormationParallelEnv
from .rewards import INFO_REWARD_KEYS, team_reward


class QuadFormationTeamEnv(gym.Env):
    """The whole formation as one agent (centralized control).

    ## Action Space

    ``Box(-1, 1, (N * A,), float32)``: every quad's action, normalized, concatenated in
    agent order. ``a_phys = mid + half * clip(a, -1, 1)`` with the per-agent
    bounds of the parallel env (``thrust_torque``: A = 4, [U1..U4]; ``translational``:
    A = 3, [U1, u_x, u_y]); the parallel env's ``normalized_actions=True`` mode does the map.
    Values outside [-1, 1] are clipped (``info["action_clipped"]``); non-finite values
    (NaN, +-inf) raise ``ValueError``.

    ## Observation Space

    ``Box(-1e6, 1e6, (N * D,), float32)``: the per-agent observations of the parallel
    env concatenated in agent order (``env.unwrapped.layout`` names the parts of each block).

    ## Rewards

    The sum over quads of the per-agent rewards (``rewards.py``).

    ## Episode End

    ``terminated`` when any quad crashes; ``truncated`` at the scenario's end
    (``duration_s``). The registered ids also carry ``max_episode_steps`` = the preset's
    ``n_steps``; pass ``max_episode_steps`` to ``gymnasium.make`` when overriding
    ``duration_s`` or ``control_hz``.

    ## Arguments

    ``gymnasium.make("QuadFormation-v0", render_mode=None, **overrides)`` with any
    ``EnvConfig`` field (``make_config``); ``scenario`` picks the preset.

    ``info``: ``agents`` (the parallel env's per-agent infos, numeric leaves only),
    ``reward_position`` ... ``reward_crash`` (each term summed over quads), ``action_clipped``.
    Unknown keywords raise ``TypeError`` (so wrappers that probe with extra keywords, such as
    torchrl's ``GymEnv`` with ``frameskip``, fall back as they expect).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 4}

    def __init__(self, scenario: str = "paper", render_mode: str | None = None, **overrides: Any) -> None:
        self.par = QuadFormationParallelEnv(scenario, render_mode=render_mode, normalized_actions=True, **overrides)
        self.config = self.par.config
        self.public_config = self.par.public_config
        self.layout = self.par.layout
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "render_fps": self.config.control_hz}
        core = self.par._core
        n, a = core.n_quads, core.action_dim
        self._agents = self.par.possible_agents
        self._shape = (n * a,)
        self._n, self._a = n, a
        self.action_space = spaces.Box(-1.0, 1.0, self._shape, dtype=np.float32)
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (n * core.obs_dim,), dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.par.np_random = self.np_random
        _, infos = self.par.reset(options=options)
        return self.par.observation_array.reshape(-1), {"agents": infos}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        try:
            act = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise ValueError(f"action must be numeric with shape {self._shape}: {e}") from e
        if act.shape != self._shape:
            raise ValueError(f"action must have shape {self._shape} (N quads x A values in [-1, 1]), got {act.shape}")
        _, rewards, terms, truncs, infos = self.par.step(dict(zip(self._agents, act.reshape(self._n, self._a),
                                                                  strict=True)))
        terminated = any(terms.values())
        truncated = any(truncs.values()) and not terminated
        info: dict[str, Any] = {"agents": infos}
        for key in INFO_REWARD_KEYS:
            info[key] = float(team_reward([agent_info[key] for agent_info in infos.values()]))
        info["action_clipped"] = any(i["action_clipped"] for i in infos.values())
        reward = float(team_reward(list(rewards.values())))
        return self.par.observation_array.reshape(-1), reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        return self.par.render()

    def close(self) -> None:
        self.par.close()


class QuadTrackingEnv(QuadFormationTeamEnv):
    """One quadrotor tracking the paper's helix (scenario "tracking"): the team view with N = 1.

    Action ``Box(-1, 1, (4,))`` (normalized [U1..U4]), observation ``Box(-1e6, 1e6, (D,))``
    with the single-agent layout (no neighbour entries); see ``QuadFormationTeamEnv``.
    """

    def __init__(self, scenario: str = "tracking", render_mode: str | None = None, **overrides: Any) -> None:
        super().__init__(scenario, render_mode=render_mode, **overrides)
