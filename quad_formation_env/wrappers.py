"""PettingZoo wrappers for libraries that need a fixed set of agents.

``black_death(env)``: agents that crash stay in ``env.agents`` until the episode ends,
with zero observations, zero reward and zero-valued infos of the same keys, so
SuperSuit's ``pettingzoo_env_to_vec_env_v1`` (one vector slot per agent) and
anything else that wants every agent at every step can take the env. It replaces
SuperSuit 3.11's ``black_death_v3``, which decides the episode is over with
``(terminations & truncations).all()``: that is never true when agents crash
(terminated, not truncated) or time out (truncated, not terminated), so it keeps
stepping a finished episode and the env raises "all agents are done".
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pettingzoo.utils.wrappers import BaseParallelWrapper


class BlackDeath(BaseParallelWrapper):
    """Done agents padded until every agent is done (see the module docstring).

    While the episode runs, every agent of ``possible_agents`` gets an observation,
    a reward and infos each step, and ``terminated = truncated = False``. On the last
    step (the wrapped env has no agents left) each agent gets ``terminated`` if it
    crashed at any point of the episode, otherwise ``truncated``; then ``agents`` is
    empty and ``reset()`` starts the next episode. Actions of done agents are dropped.
    """

    def __init__(self, env) -> None:
        super().__init__(env)
        self.metadata = env.metadata
        self._zero_obs = {a: np.zeros(env.observation_space(a).shape, env.observation_space(a).dtype)
                          for a in env.possible_agents}
        self._zero_info: dict[str, Any] = {}
        self._crashed: set[str] = set()
        self.agents: list[str] = []

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        obs, infos = self.env.reset(seed=seed, options=options)
        self.agents = self.env.possible_agents[:]
        self._crashed = set()
        first = next(iter(infos.values()), {})
        self._zero_info = {k: np.zeros_like(v) if isinstance(v, np.ndarray) else type(v)(0) for k, v in first.items()}
        return {**self._zero_obs, **obs}, infos

    def step(self, actions: dict) -> tuple[dict, dict, dict, dict, dict]:
        if not self.agents:
            raise RuntimeError("all agents are done; call reset() to start a new episode")
        obs, rewards, terms, truncs, infos = self.env.step({a: actions[a] for a in self.env.agents})
        self._crashed.update(a for a, t in terms.items() if t)
        done = not self.env.agents
        out_obs, out_rew, out_term, out_trunc, out_info = {}, {}, {}, {}, {}
        for a in self.agents:
            out_obs[a] = obs[a] if a in obs else self._zero_obs[a]
            out_rew[a] = rewards.get(a, 0.0)
            out_info[a] = infos[a] if a in infos else dict(self._zero_info)
            out_term[a] = done and a in self._crashed
            out_trunc[a] = done and a not in self._crashed
        if done:
            self.agents = []
        return out_obs, out_rew, out_term, out_trunc, out_info


def black_death(env) -> BlackDeath:
    """``BlackDeath(env)``: a fixed agent set for SuperSuit and similar (see the module docstring)."""
    return BlackDeath(env)
