"""Many envs x N quads, batched on one ``SwarmCore``: the Gymnasium vector env and its building block.

``SwarmBatch`` holds M independent swarms on one ``SwarmCore(config, M)`` with one
``numpy.random.Generator`` per swarm, seeded exactly as a single env is: swarm m
reset with ``seed=s`` gets ``gymnasium.utils.seeding.np_random(s + m)`` (a list of
seeds gives each swarm its own); ``seed=None`` keeps the swarm's generator (or
draws a fresh random one the first time). The core consumes each generator in the
same order as the single env, and its physics loops quad by quad, so swarm m of a
batch is bit for bit the single env seeded with ``s + m``. Both the Gymnasium
vector env below and the stable-baselines3 adapter (``agents.lab.sb3_adapter``) drive it.

``QuadFormationVectorEnv`` is the vector version of the Gymnasium ids
``QuadFormation-v0`` and ``QuadTracking-v0`` (their ``vector_entry_point``): M copies
of the centralized team view ``gym_envs.QuadFormationTeamEnv``.

========================  ===========================================================
shape                     meaning [units]
========================  ===========================================================
observation (M, N D)      each sub-env's team observation: the N per-agent
                          observations (``layout``) concatenated, float32
action (M, N A)           normalized to [-1, 1]: ``a_phys = mid + half * a`` with the
                          per-agent box of the action mode (A = 4 ``thrust_torque``,
                          A = 3 ``translational``); outside [-1, 1] is clipped
reward (M,)               the sum over quads of the per-agent rewards, float64
terminated (M,)           any quad of that sub-env crashed
truncated (M,)            the scenario's end or ``max_episode_steps``, and not terminated
                          (``max_episode_steps`` truncates like ``TimeLimit``: always)
========================  ===========================================================

**Autoreset: ``AutoresetMode.NEXT_STEP``** (``metadata["autoreset_mode"]``), the
Gymnasium default, so this env and ``gymnasium.make_vec(id, vectorization_mode="sync")``
are interchangeable and produce identical arrays and infos (tested): the step after a
sub-env ends resets it (its action is ignored, reward 0, both flags False, its info the
reset info). ``reset(options={"reset_mask": mask})`` resets only the masked sub-envs.

Infos are Gymnasium's vector dict-of-arrays (``VectorEnv._add_info``): ``info["agents"]
["quad_i"]["time_s"]`` is an ``(M,)`` array with its ``"_time_s"`` mask, and so on for
every key of the single env's info.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .config import EnvConfig, config_keywords, make_config, unexpected_keywords
from .core import SwarmCore, from_normalized
from .observations import OBS_BOUND
from .rewards import INFO_REWARD_KEYS, team_reward


def make_env_config(scenario: str = "paper", config: EnvConfig | None = None, **overrides: Any) -> EnvConfig:
    """The ``EnvConfig`` a preset name and overrides (or a ready ``config`` plus overrides) describe."""
    if config is None:
        return make_config(scenario, **overrides)
    if not isinstance(config, EnvConfig):
        raise TypeError(f"config must be an EnvConfig (see make_config), got {type(config).__name__}")
    valid = set(config_keywords()) - {"n_quads"}
    if set(overrides) - valid:
        raise unexpected_keywords(set(overrides) - valid, valid)
    return dataclasses.replace(config, **overrides) if overrides else config


class SwarmBatch:
    """M swarms of N quads on one ``SwarmCore``, one generator per swarm (see the module docstring).

    Attributes: ``core`` (the ``SwarmCore``; ``core.states (M, N, 12)``...), ``rngs`` (M
    generators, ``None`` before the first reset), ``num_envs`` M, ``n_quads`` N.
    """

    def __init__(self, config: EnvConfig, num_envs: int, num_threads: int | None = None) -> None:
        self.core = SwarmCore(config, num_envs, num_threads)
        self.config = config
        self.num_envs = self.core.batch_size
        self.n_quads = self.core.n_quads
        self.rngs: list[np.random.Generator | None] = [None] * self.num_envs
        self.seeds: list[int | None] = [None] * self.num_envs
        """The seed each swarm's current generator was made from (None: random or unset)."""

    def _seed_list(self, seed: int | Sequence[int | None] | None) -> list[int | None]:
        m = self.num_envs
        if seed is None:
            return [None] * m
        if isinstance(seed, (int, np.integer)):
            return [int(seed) + i for i in range(m)]
        seeds = list(seed)
        if len(seeds) != m:
            raise ValueError(f"a list of seeds must have num_envs={m} entries, got {len(seeds)}")
        return seeds

    def reset(
        self, seed: int | Sequence[int | None] | None = None, mask: np.ndarray | None = None,
        zero_others: bool = True,
    ) -> dict[str, np.ndarray]:
        """Reset the swarms in ``mask`` (default all); returns ``core.observe(mask, zero_others)``
        (other rows zero, or undefined with ``zero_others=False``).

        ``seed``: int s (swarm m gets s + m), a list of M seeds, or None (keep generators)."""
        m = self.num_envs
        mask = np.ones(m, bool) if mask is None else np.asarray(mask, dtype=bool).reshape(m)
        seeds = self._seed_list(seed)
        for i in np.flatnonzero(mask).tolist():
            s = seeds[i]
            if s is not None:
                self.rngs[i], _ = seeding.np_random(int(s))
                self.seeds[i] = int(s)
            elif self.rngs[i] is None:
                self.rngs[i], _ = seeding.np_random()
        return self.core.reset(self.rngs, mask, zero_others)

    def freeze(self, mask: np.ndarray) -> None:
        """Mark every quad of the swarms in ``mask (M,)`` done, so the next ``core.step`` leaves
        them untouched (no random draw, state and step count frozen) until they are reset."""
        self.core.alive[np.asarray(mask, dtype=bool)] = False

    def step(self, actions: np.ndarray) -> dict[str, np.ndarray]:
        """``core.step`` with physical actions ``(M, N, A)``."""
        return self.core.step(actions)


class QuadFormationVectorEnv(VectorEnv):
    """M copies of the centralized team view (``QuadFormation-v0`` / ``QuadTracking-v0``) on one core.

    Args:
        num_envs: M sub-envs.
        scenario: preset name (``config.SCENARIOS``); ``"paper"`` for ``QuadFormation-v0``,
            ``"tracking"`` for ``QuadTracking-v0``.
        render_mode: only ``None`` (render single envs instead).
        max_episode_steps: ``TimeLimit`` truncation after that many steps (``None``: none;
            ``gymnasium.make_vec`` passes the id's value).
        config: a ready ``EnvConfig`` instead of ``scenario`` (overrides still apply).
        num_threads: threads of the batched step (``quad_formation_env.threads``; default
            ``$QUAD_FORMATION_THREADS`` or all cores); results do not depend on it.
        **overrides: any ``EnvConfig`` field (``make_config``).

    See the module docstring for spaces, autoreset and infos.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, scenario: str = "paper", render_mode: str | None = None, *,
                 max_episode_steps: int | None = None, config: EnvConfig | None = None, num_threads: int | None = None,
                 **overrides: Any) -> None:
        if render_mode is not None:
            raise ValueError(f"QuadFormationVectorEnv does not render (render_mode={render_mode!r}); use single envs")
        if max_episode_steps is not None and (int(max_episode_steps) != max_episode_steps or max_episode_steps < 1):
            raise ValueError(f"max_episode_steps must be a positive integer or None, got {max_episode_steps}")
        self.config = make_env_config(scenario, config, **overrides)
        self.public_config = self.config.public()
        self.batch = SwarmBatch(self.config, num_envs, num_threads)
        core = self.batch.core
        self.layout = core.layout
        self.num_envs = core.batch_size
        self.render_mode = None
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        n, a, d = core.n_quads, core.action_dim, core.obs_dim
        self._n, self._a = n, a
        self._agents = self.config.agents
        self.single_action_space = spaces.Box(-1.0, 1.0, (n * a,), dtype=np.float32)
        self.single_observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (n * d,), dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._elapsed = np.zeros(self.num_envs, dtype=np.int64)
        self._obs = np.zeros((self.num_envs, n * d), dtype=np.float32)
        self._was_reset = False

    # ------------------------------------------------------------ API

    def reset(self, *, seed: int | Sequence[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset all sub-envs (or ``options["reset_mask"]``); ``seed`` as ``SwarmBatch.reset``."""
        super().reset(seed=seed if isinstance(seed, (int, np.integer)) else None)
        mask = np.ones(self.num_envs, dtype=bool)
        if options is not None and "reset_mask" in options:
            mask = options["reset_mask"]
            if not (isinstance(mask, np.ndarray) and mask.dtype == np.bool_ and mask.shape == (self.num_envs,)):
                raise ValueError(f"options['reset_mask'] must be a bool numpy array of shape ({self.num_envs},)")
            if not mask.any():
                raise ValueError("options['reset_mask'] must contain at least one True value")
        out = self.batch.reset(seed, mask)
        self._autoreset[mask] = False
        self._elapsed[mask] = 0
        self._obs = self._obs.copy()  # the array a previous step returned stays the user's
        self._obs[mask] = out["obs"].reshape(self.num_envs, -1)[mask]
        self._was_reset = True
        return self._obs.copy(), {"agents": self._agent_infos(None, None, out, mask), "_agents": mask.copy()}

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step every sub-env with normalized actions ``(M, N A)``; NEXT_STEP autoreset."""
        if not self._was_reset:
            raise RuntimeError("step() called before reset(); call reset() first")
        m = self.num_envs
        try:
            act = np.asarray(actions, dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise ValueError(f"actions must be numeric with shape {(m, self._n * self._a)}: {e}") from e
        if act.shape != (m, self._n * self._a):
            raise ValueError(f"actions must have shape {(m, self._n * self._a)} (num_envs x N x A), got {act.shape}")
        resetting = self._autoreset.copy()
        stepping = ~resetting
        act3 = act.reshape(m, self._n, self._a)
        norm_clipped = (np.abs(act3) > 1.0).any(-1)
        phys = from_normalized(act3, self.batch.core.action_low, self.batch.core.action_high)
        if resetting.any():
            self.batch.freeze(resetting)
            phys[resetting] = self.batch.core.prev_actions[resetting]
        out = self.batch.step(phys)
        out["clipped"] = out["clipped"] | norm_clipped  # as the single env's per-agent flag
        rewards = np.zeros(m)
        terminated = np.zeros(m, dtype=bool)
        truncated = np.zeros(m, dtype=bool)
        rewards[stepping] = team_reward(out["rewards"])[stepping]  # as the team env's total
        term = out["terminated"].any(-1)
        trunc = out["truncated"].any(-1) & ~term
        self._elapsed[stepping] += 1
        if self.max_episode_steps is not None:
            trunc = trunc | (self._elapsed >= self.max_episode_steps)
        terminated[stepping] = term[stepping]
        truncated[stepping] = trunc[stepping]
        obs = out["obs"].reshape(m, -1)  # fresh per step: returned without a copy
        infos: dict[str, Any] = {}
        rout = None
        if resetting.any():
            rout = self.batch.reset(None, resetting, zero_others=False)  # only its resetting rows are read
            self._elapsed[resetting] = 0
            obs[resetting] = rout["obs"].reshape(m, -1)[resetting]
        infos["agents"] = self._agent_infos(out if stepping.any() else None, stepping, rout, resetting)
        infos["_agents"] = np.ones(m, dtype=bool)
        if stepping.any():
            team = out["reward_terms"][:, 0].copy()
            for i in range(1, self._n):  # agent order, as team_reward
                team = team + out["reward_terms"][:, i]
            team[resetting] = 0.0
            mask = _shared_mask(stepping)
            for t, name in enumerate(INFO_REWARD_KEYS):
                infos[name], infos[f"_{name}"] = team[:, t], mask
            infos["action_clipped"], infos["_action_clipped"] = out["clipped"].any(-1) & stepping, mask
        self._autoreset = terminated | truncated
        self._obs = obs
        return obs, rewards, terminated, truncated, infos

    def render(self) -> None:
        raise NotImplementedError("QuadFormationVectorEnv does not render; use single envs (gymnasium.make)")

    # ------------------------------------------------------------ infos

    def _agent_infos(self, step_out: dict | None, step_mask: np.ndarray | None, reset_out: dict | None,
                     reset_mask: np.ndarray | None) -> dict:
        """Per-agent infos of the single env, batched as ``VectorEnv._add_info`` batches them:
        step infos where ``step_mask``, reset infos (zero terms, no crash) where ``reset_mask``,
        zero with a False mask elsewhere. Values are views of per-step ``(M, N, ...)`` arrays;
        the ``_key`` masks are one read-only array."""
        m, n = self.num_envs, self._n
        none = np.zeros(m, dtype=bool)
        step_mask = none if step_out is None else step_mask
        reset_mask = none if reset_out is None else reset_mask
        all_step = bool(step_mask.all())
        idle = ~step_mask

        def merged(key, shape, dtype, from_reset=False) -> np.ndarray:
            """(M, ...) step values where step_mask, reset values where reset_mask, zeros elsewhere
            (in place in the step's fresh output array)."""
            if all_step:
                return step_out[key]
            if step_out is None:
                arr = np.zeros(shape, dtype=dtype)
            else:
                arr = step_out[key]
                arr[idle] = 0
            if from_reset and reset_mask.any():
                arr[reset_mask] = reset_out[key][reset_mask]
            return arr

        terms = merged("reward_terms", (m, n, len(INFO_REWARD_KEYS)), np.float64)
        applied = merged("applied", (m, n, 4), np.float64)
        clipped = merged("clipped", (m, n), np.bool_)
        counts = merged("counts", (m, n, 3), np.int64)
        crash = merged("crash_reason", (m, n), np.int64)
        time_s = merged("time_s", (m,), np.float64, True).astype(np.float64, copy=False)
        refs = {k: merged(k, (m, n, 3), np.float64, True) for k in ("ref_position", "path_position", "attitude_ref")}
        present = _shared_mask(step_mask | reset_mask)
        infos: dict[str, Any] = {}
        for i, agent in enumerate(self._agents):
            d: dict[str, Any] = {name: terms[:, i, t] for t, name in enumerate(INFO_REWARD_KEYS)}
            d["applied_action"] = applied[:, i]
            d["action_clipped"] = clipped[:, i]
            for c, key in enumerate(("collisions", "comm_losses", "violations")):
                d[key] = counts[:, i, c]
            d["crash_reason"] = crash[:, i]
            d["time_s"] = time_s
            for key, arr in refs.items():
                d[key] = arr[:, i]
            d.update({f"_{key}": present for key in list(d)})
            infos[agent] = d
            infos[f"_{agent}"] = present
        return infos


def _shared_mask(mask: np.ndarray) -> np.ndarray:
    """A read-only copy of ``mask``, shared by every ``_key`` entry of one info dict."""
    out = mask.copy()
    out.flags.writeable = False
    return out
