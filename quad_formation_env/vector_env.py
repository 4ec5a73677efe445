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
from numba import njit

from .actions import from_normalized_nb
from .config import EnvConfig, config_keywords, make_config, unexpected_keywords
from .core import SwarmCore
from .dynamics import writable
from .jit import LEAF
from .observations import OBS_BOUND
from .rewards import INFO_REWARD_KEYS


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
        zero_others: bool = True, into_step: bool = False,
    ) -> dict[str, np.ndarray]:
        """Reset the swarms in ``mask`` (default all); returns ``core.reset``'s dict: ``observe(mask,
        zero_others)`` (other rows zero, or undefined with ``zero_others=False``), or with
        ``into_step`` the last step's arrays with the masked rows overwritten (an autoreset).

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
        return self.core.reset(self.rngs, mask, zero_others, into_step)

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
        m, n = self.num_envs, self._n
        zeros = {"reward_terms": np.zeros((m, n, len(INFO_REWARD_KEYS))), "applied": np.zeros((m, n, 4)),
                 "clipped": np.zeros((m, n), bool), "counts": np.zeros((m, n, 3), np.int64),
                 "crash_reason": np.zeros((m, n), np.int64)}
        return self._obs.copy(), {"agents": self._agent_infos({**zeros, **out}, mask), "_agents": mask.copy()}

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step every sub-env with normalized actions ``(M, N A)``; NEXT_STEP autoreset."""
        if not self._was_reset:
            raise RuntimeError("step() called before reset(); call reset() first")
        m, n, a = self.num_envs, self._n, self._a
        try:
            act = np.asarray(actions, dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise ValueError(f"actions must be numeric with shape {(m, n * a)}: {e}") from e
        if act.shape != (m, n * a):
            raise ValueError(f"actions must have shape {(m, n * a)} (num_envs x N x A), got {act.shape}")
        core = self.batch.core
        resetting = self._autoreset
        phys, norm_clipped = np.empty((m, n, a)), np.empty((m, n), dtype=bool)
        _actions_nb(writable(act), core.action_low, core.action_high, resetting, core.prev_actions, phys, norm_clipped)
        any_reset = bool(resetting.any())
        if any_reset:
            self.batch.freeze(resetting)
        out = self.batch.step(phys)
        if any_reset:  # the reset observation, references and zero terms go into the step's rows
            out = self.batch.reset(None, resetting, into_step=True)
        rewards, terminated, truncated = np.empty(m), np.empty(m, dtype=bool), np.empty(m, dtype=bool)
        team, clipped_any = np.empty((m, len(INFO_REWARD_KEYS))), np.empty(m, dtype=bool)
        limit = -1 if self.max_episode_steps is None else self.max_episode_steps
        _outcome_nb(out["rewards"], out["reward_terms"], out["terminated"], out["truncated"], out["clipped"],
                    norm_clipped, resetting, self._elapsed, limit, rewards, terminated, truncated, team, clipped_any)
        obs = out["obs"].reshape(m, -1)  # fresh per step: returned without a copy
        every = np.ones(m, dtype=bool)  # each sub-env either stepped or reset: all have infos
        infos: dict[str, Any] = {"agents": self._agent_infos(out, every), "_agents": every}
        if not resetting.all():
            mask = _shared_mask(~resetting)
            for t, name in enumerate(INFO_REWARD_KEYS):
                infos[name], infos[f"_{name}"] = team[:, t], mask
            infos["action_clipped"], infos["_action_clipped"] = clipped_any, mask
        self._autoreset = terminated | truncated
        self._obs = obs
        return obs, rewards, terminated, truncated, infos

    def render(self) -> None:
        raise NotImplementedError("QuadFormationVectorEnv does not render; use single envs (gymnasium.make)")

    # ------------------------------------------------------------ infos

    def _agent_infos(self, out: dict, present: np.ndarray) -> dict:
        """Per-agent infos of the single env, batched as ``VectorEnv._add_info`` batches them, from the
        ``(M, N, ...)`` arrays of ``out`` (a step's, with reset rows written in, or a reset's with zero
        terms): rows where ``present``, zero with a False mask elsewhere. Values are views; the ``_key``
        masks are one read-only array."""
        absent = ~present
        if absent.any():  # rows of sub-envs not in this reset: zero, as _add_info leaves them
            out = {k: _zero_rows(out[k], absent) for k in _INFO_ARRAYS}
        terms, counts, refs = out["reward_terms"], out["counts"], [(k, out[k]) for k in _REF_KEYS]
        mask = _shared_mask(present)
        time_s = out["time_s"].astype(np.float64, copy=False)
        infos: dict[str, Any] = {}
        for i, agent in enumerate(self._agents):
            d: dict[str, Any] = {name: terms[:, i, t] for t, name in enumerate(INFO_REWARD_KEYS)}
            d["applied_action"] = out["applied"][:, i]
            d["action_clipped"] = out["clipped"][:, i]
            for c, key in enumerate(("collisions", "comm_losses", "violations")):
                d[key] = counts[:, i, c]
            d["crash_reason"] = out["crash_reason"][:, i]
            d["time_s"] = time_s
            for key, arr in refs:
                d[key] = arr[:, i]
            d.update(dict.fromkeys(_MASK_KEYS, mask))
            infos[agent] = d
            infos[f"_{agent}"] = mask
        return infos


_REF_KEYS = ("ref_position", "path_position", "attitude_ref")
_INFO_ARRAYS = ("reward_terms", "applied", "clipped", "counts", "crash_reason", "time_s", *_REF_KEYS)
"""The arrays of a step's (or reset's) dict the per-agent infos are views of."""
_AGENT_INFO_KEYS = (*INFO_REWARD_KEYS, "applied_action", "action_clipped", "collisions", "comm_losses", "violations",
                    "crash_reason", "time_s", *_REF_KEYS)
_MASK_KEYS = tuple(f"_{k}" for k in _AGENT_INFO_KEYS)


def _zero_rows(arr: np.ndarray, rows: np.ndarray) -> np.ndarray:
    arr = arr.copy()
    arr[rows] = 0
    return arr


@njit(**LEAF)
def _actions_nb(act, low, high, resetting, prev, phys, norm_clipped):
    """Normalized ``act (M, N A)`` -> physical ``phys (M, N, A)`` (``actions.from_normalized_nb``; non-finite
    values pass through), the previous actions for the sub-envs in ``resetting``; ``norm_clipped (M, N)``:
    a component outside [-1, 1]."""
    m_envs, n, a = phys.shape
    for m in range(m_envs):
        for i in range(n):
            flag = False
            for j in range(a):
                x = act[m, i * a + j]
                flag = flag or abs(x) > 1.0
                phys[m, i, j] = prev[m, i, j] if resetting[m] else from_normalized_nb(x, low[j], high[j])
            norm_clipped[m, i] = flag


@njit(**LEAF)
def _outcome_nb(agent_rewards, terms, agent_term, agent_trunc, clipped, norm_clipped, resetting, elapsed, limit,
                rewards, terminated, truncated, team, clipped_any):
    """The team outcome per sub-env: reward (``rewards.team_reward``: agent order), terminated (any quad
    crashed), truncated (the scenario's end or ``limit`` steps, not terminated), team reward terms
    ``team (M, T)`` and ``clipped_any``; zero / False for the sub-envs in ``resetting``. Advances
    ``elapsed``; ORs ``norm_clipped`` into the per-agent ``clipped`` of stepping sub-envs."""
    m_envs, n = agent_rewards.shape
    for m in range(m_envs):
        if resetting[m]:
            elapsed[m] = 0
            rewards[m] = 0.0
            terminated[m] = truncated[m] = clipped_any[m] = False
            for t in range(team.shape[1]):
                team[m, t] = 0.0
            continue
        total, term, trunc, any_clip = 0.0, False, False, False
        for i in range(n):
            total = total + agent_rewards[m, i]
            term = term or agent_term[m, i]
            trunc = trunc or agent_trunc[m, i]
            clipped[m, i] = clipped[m, i] or norm_clipped[m, i]
            any_clip = any_clip or clipped[m, i]
        elapsed[m] += 1
        rewards[m] = total
        terminated[m] = term
        truncated[m] = (trunc and not term) or (limit >= 0 and elapsed[m] >= limit)  # a time limit: always
        clipped_any[m] = any_clip
        for t in range(team.shape[1]):
            v = terms[m, 0, t]
            for i in range(1, n):
                v = v + terms[m, i, t]
            team[m, t] = v


def _shared_mask(mask: np.ndarray) -> np.ndarray:
    """A read-only copy of ``mask``, shared by every ``_key`` entry of one info dict."""
    out = mask.copy()
    out.flags.writeable = False
    return out


def warmup_specs() -> list[tuple]:
    """``warmup``'s ``vector`` group: the parallel step of a batch in each action mode and the vector env's
    action and outcome kernels (example arguments of the types ``step`` passes)."""
    from .config import ACTION_MODES
    from .threads import PARALLEL_MIN_QUADS

    specs = []
    for mode in ACTION_MODES:
        config = EnvConfig(action_mode=mode)
        core = SwarmCore(config, -(-PARALLEL_MIN_QUADS // config.n_quads), num_threads=1)
        specs += core.kernel_specs(parallel=True)[1:]
    m, n, a, f, b = 1, 1, 1, np.zeros((1, 1)), np.zeros((1, 1), dtype=bool)
    specs.append((_actions_nb, (np.zeros((m, n * a)), np.zeros(a), np.zeros(a), np.zeros(m, dtype=bool),
                                np.zeros((m, n, a)), np.zeros((m, n, a)), b)))
    specs.append((_outcome_nb, (f, np.zeros((m, n, len(INFO_REWARD_KEYS))), b, b, b, b, np.zeros(m, dtype=bool),
                                np.zeros(m, dtype=np.int64), -1, np.zeros(m), np.zeros(m, dtype=bool),
                                np.zeros(m, dtype=bool), np.zeros((m, len(INFO_REWARD_KEYS))),
                                np.zeros(m, dtype=bool))))
    return specs
