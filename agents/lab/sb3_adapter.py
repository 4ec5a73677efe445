"""The project's stable-baselines3 VecEnv adapter: every quad of every swarm is one slot.

``SwarmVecEnv`` runs M swarms of N quads on one ``SwarmCore`` (through
``quad_formation_env.vector_env.SwarmBatch``) and shows SB3 ``num_envs = M * N``
independent slots, slot ``m * N + i`` = quad i of swarm m, so one policy is shared by
all quads (parameter sharing). SB3's conventions (``stable_baselines3.common.vec_env.
base_vec_env.VecEnv``, as ``DummyVecEnv`` implements them) hold:

- ``seed(s)`` makes the next ``reset()`` seed swarm m with ``s + m`` (exactly the single
  env ``reset(seed=s + m)``); ``seed(None)`` draws a fresh seed from OS entropy.
- ``step`` returns ``obs (M N, F)`` float32, ``rewards (M N,)`` float32 (the per-agent env
  reward times ``reward_scale``), ``dones (M N,)`` bool and one info dict per slot.
- **Episode end, same step**: a swarm ends when any of its quads is terminated (crash)
  or truncated (scenario end); then all N of its slots are done, ``infos[j]
  ["terminal_observation"]`` holds the slot's last observation, ``infos[j]
  ["TimeLimit.truncated"]`` is True for every quad that did not crash itself (time limit,
  or a teammate's crash cut its episode short: SB3 then bootstraps its value), and the
  returned observation is the first of the swarm's next episode. Resetting the whole
  swarm keeps every slot always live (no "dead" slots in the rollout buffer).
- ``infos[j]["crash_reason"]`` names the crash of a terminated quad.

**Observations** (``agents.rl.ObservationFeatures``, default): a fixed, documented normalization
of the per-agent observation into ``F`` features in ``[-FEATURE_CLIP, FEATURE_CLIP]``
(relative quantities only, so the policy does not depend on where in the arena it
flies). ``features=False`` passes the raw observation.

**Actions** (``agents.rl.ActionScaling``): normalized ``a in [-1, 1]^A`` -> physical units inside
the env's action box; in the ``translational`` mode ``a`` is a desired acceleration
(thrust vector through eq. 1), otherwise a linear map.
"""

from __future__ import annotations

import secrets
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from agents.rl import FEATURE_CLIP, ActionScaling, ObservationFeatures
from quad_formation_env.config import EnvConfig
from quad_formation_env.observations import OBS_BOUND
from quad_formation_env.rewards import CRASH_REASONS
from quad_formation_env.vector_env import SwarmBatch, make_env_config

REWARD_TRANSFORMS = ("linear", "log", "bounded")


def training_reward(reward: np.ndarray, transform: str, cost_cap: float) -> tuple[np.ndarray, np.ndarray | None]:
    """``(transformed reward, capped)`` from the env's per-agent rewards ``(...,)`` (see ``SwarmVecEnv``):
    ``capped`` (bool, same shape) marks costs beyond ``cost_cap`` for "bounded", else ``None``."""
    if transform == "log":
        return -np.log1p(np.maximum(-reward, 0.0)), None
    if transform == "bounded":
        cost = -reward
        return np.maximum(1.0 - cost / cost_cap, -1.0), cost > cost_cap
    return reward, None


class SwarmVecEnv(VecEnv):
    """SB3 VecEnv over M swarms x N quads, one slot per quad (see the module docstring).

    Args:
        num_swarms: M swarms; ``num_envs = M * N``.
        scenario: preset name; ``config`` a ready ``EnvConfig`` instead; ``**overrides`` any
            ``EnvConfig`` field (e.g. ``action_mode="translational"``).
        features: normalized ``ObservationFeatures`` (default) or raw observations.
        reward_transform: "linear" (the env's per-agent reward r) or "log" (``-log(1 + |r|)``:
            equal to r for small costs, only logarithmic for large ones, which keeps value
            targets bounded while a quad is far off; the env's rewards are all <= 0).
            "bounded": ``1 - cost / cost_cap`` with ``cost = -r``, and a quad whose cost exceeds
            ``cost_cap`` ends its swarm's episode as terminated (``crash_reason`` "cost_cap"):
            a training aid that keeps samples near the reference, where losing the remaining
            positive rewards is the penalty (no incentive to end episodes early); linear in
            the cost, like IAE.
        reward_scale: multiplies the (transformed) reward.
        cost_cap: see "bounded" (default 50, e.g. a 7 m position error).
    """

    def __init__(self, num_swarms: int = 16, scenario: str = "paper", *, config: EnvConfig | None = None,
                 features: bool = True, reward_transform: str = "linear", reward_scale: float = 1.0,
                 cost_cap: float = 50.0, **overrides: Any) -> None:
        if not cost_cap > 0:
            raise ValueError(f"cost_cap must be > 0, got {cost_cap}")
        self.cost_cap = float(cost_cap)
        if reward_transform not in REWARD_TRANSFORMS:
            raise ValueError(f"unknown reward_transform {reward_transform!r}; valid: {list(REWARD_TRANSFORMS)}")
        self.reward_transform = reward_transform
        self.config = make_env_config(scenario, config, **overrides)
        self.public_config = self.config.public()
        self.batch = SwarmBatch(self.config, num_swarms)
        self.num_swarms, self.n_quads = self.batch.num_envs, self.batch.n_quads
        self.features = ObservationFeatures.for_config(self.public_config) if features else None
        self.scaling = ActionScaling.for_config(self.public_config)
        self.reward_scale = float(reward_scale)
        self.render_mode = None
        dim = self.features.size if self.features else self.batch.core.obs_dim
        bound = FEATURE_CLIP if self.features else OBS_BOUND
        obs_space = spaces.Box(-bound, bound, (dim,), dtype=np.float32)
        act_space = spaces.Box(-1.0, 1.0, (self.batch.core.action_dim,), dtype=np.float32)
        super().__init__(self.num_swarms * self.n_quads, obs_space, act_space)
        self.metadata = {"render_modes": [], "autoreset_mode": "same_step"}
        self._pending_seed: int | None = None
        self._actions: np.ndarray | None = None
        self._was_reset = False

    # ------------------------------------------------------------ SB3 API

    def seed(self, seed: int | None = None) -> list[int | None]:
        """Seeds for the next ``reset()``: swarm m gets ``seed + m``; returns the seed of every slot."""
        if seed is None:
            seed = secrets.randbits(31)
        self._pending_seed = int(seed)
        return [int(seed) + j // self.n_quads for j in range(self.num_envs)]

    def reset(self) -> np.ndarray:
        out = self.batch.reset(self._pending_seed)
        self._pending_seed = None
        self._reset_options()
        self._was_reset = True
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return self._observe(out["obs"])

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        if not self._was_reset:
            raise RuntimeError("step() called before reset(); call reset() first")
        m, n = self.num_swarms, self.n_quads
        act = self._actions.reshape(m, n, -1)
        out = self.batch.step(self.scaling.to_physical(act))
        rewards = out["rewards"].reshape(-1)
        term, trunc = out["terminated"], out["truncated"]
        rewards, capped = training_reward(rewards, self.reward_transform, self.cost_cap)
        if capped is not None:
            capped = capped.reshape(m, n) & ~term & ~trunc
            term = term | capped
        rewards = (rewards * self.reward_scale).astype(np.float32)
        ended = (term | trunc).any(-1)
        dones = np.repeat(ended, n)
        obs = self._observe(out["obs"])
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if ended.any():
            reasons = out["crash_reason"]
            for e in np.flatnonzero(ended):
                for i in range(n):
                    j = e * n + i
                    infos[j]["terminal_observation"] = obs[j].copy()
                    infos[j]["TimeLimit.truncated"] = not bool(term[e, i])
                    if capped is not None and capped[e, i]:
                        infos[j]["crash_reason"] = "cost_cap"
                    elif term[e, i]:
                        infos[j]["crash_reason"] = CRASH_REASONS[int(reasons[e, i])]
            fresh = self.batch.reset(None, ended, zero_others=False)  # only the ended swarms' rows are read
            obs[dones] = self._observe(fresh["obs"][ended])
        return obs, rewards, dones, infos

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The adapter's own attribute, once per slot (all slots share one env)."""
        value = getattr(self, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        """Calls the adapter's method once and returns its result for every slot asked for."""
        result = getattr(self, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    # ------------------------------------------------------------ helpers

    def _observe(self, obs: np.ndarray) -> np.ndarray:
        """Slot observations ``(k * N, F)`` of swarm observations ``(k, N, D)``."""
        flat = obs.reshape(-1, obs.shape[-1])
        return self.features(flat) if self.features else flat.copy()


# ---------------------------------------------------------------- training callbacks


class ProgressBarCallback(BaseCallback):
    """A tqdm bar over agent-steps (SB3's own bar needs ``rich``)."""

    def __init__(self, total_steps: int, desc: str = "train") -> None:
        super().__init__()
        self.total_steps, self.desc = int(total_steps), desc
        self.bar = None

    def _on_training_start(self) -> None:
        from tqdm.auto import tqdm

        self.bar = tqdm(total=self.total_steps, desc=self.desc, unit="step", unit_scale=True, dynamic_ncols=True)

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)
        return True

    def _on_training_end(self) -> None:
        self.bar.close()


class EveryCallback(BaseCallback):
    """Calls ``fn(model, num_timesteps)`` every ``every`` agent-steps (and once at the end if
    ``at_end``); ``fn`` may return a dict of scalars, logged under ``prefix/``."""

    def __init__(self, every: int, fn, prefix: str = "eval", at_end: bool = False) -> None:
        super().__init__()
        self.every, self.fn, self.prefix, self.at_end = int(every), fn, prefix, at_end
        self._next = self.every
        self.history: list[tuple[int, dict]] = []

    def _call(self) -> None:
        result = self.fn(self.model, self.num_timesteps) or {}
        self.history.append((self.num_timesteps, result))
        for key, value in result.items():
            if isinstance(value, (int, float)) and np.isfinite(value):
                self.logger.record(f"{self.prefix}/{key}", float(value))

    def _on_step(self) -> bool:
        if self.every > 0 and self.num_timesteps >= self._next:
            self._next += self.every
            self._call()
        return True

    def _on_training_end(self) -> None:
        if self.at_end and (not self.history or self.history[-1][0] != self.num_timesteps):
            self._call()
