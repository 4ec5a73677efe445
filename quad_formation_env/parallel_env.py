"""The PettingZoo ``ParallelEnv``: a thin shell (API, RNG, dict <-> array, rendering) over ``SwarmCore``."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from .config import EnvConfig, config_keywords, make_config, unexpected_keywords
from .core import SwarmCore, from_normalized
from .observations import OBS_BOUND
from .rewards import INFO_REWARD_KEYS
from .state import STATE_DIM


class QuadFormationParallelEnv(ParallelEnv):
    """Leader-follower formation flight of N quadrotors as a PettingZoo ``ParallelEnv``.

    Build it with ``quad_formation_env.parallel_env(scenario, **overrides)``, whose docstring
    is the environment's specification (agents, action modes and spaces, observations,
    rewards, infos, episode end, arguments, version history). The constructor takes the
    same arguments: ``QuadFormationParallelEnv(scenario="paper", render_mode=None, *,
    config=None, max_cycles=None, normalized_actions=False, **overrides)``.

    Attributes for policies: ``env.public_config`` (``PublicConfig``: nominal ``QuadParams``,
    ``Limits``, rates, formation, trajectory), ``env.layout`` (the observation slices),
    ``env.state()`` and ``env.state_space`` (the global state for centralized critics).

    Attributes for the harness only, never for policies: ``env.config`` (the ``EnvConfig``,
    plant effects included), ``env.physical_state`` ((N, 12) float64 true states),
    ``env.references`` ((N, 3) references of every quad), ``env.time_s``.

    Randomness: every draw comes from ``env.np_random``, seeded by ``reset(seed)``: at reset
    the initial spread, then one 64-bit disturbance key; the white noise and the gust of the
    episode are counter-based streams of that key on the physics-substep grid, so a seed gives
    the same disturbances whatever the actions, the control rate or the batch size.
    """

    metadata = {"name": "quad_formation_v0", "render_modes": ["human", "rgb_array"], "render_fps": 4,
                "is_parallelizable": True}

    def __init__(self, scenario: str = "paper", render_mode: str | None = None, *, config: EnvConfig | None = None,
                 max_cycles: int | None = None, normalized_actions: bool = False, **overrides: Any) -> None:
        if config is None:
            config = make_config(scenario, **overrides)
        elif not isinstance(config, EnvConfig):
            raise TypeError(f"config must be an EnvConfig (see make_config), got {type(config).__name__}")
        elif overrides:
            valid = set(config_keywords()) - {"n_quads"}
            if set(overrides) - valid:
                raise unexpected_keywords(set(overrides) - valid, valid)
            config = dataclasses.replace(config, **overrides)
        if max_cycles is not None:
            if not isinstance(max_cycles, (int, np.integer)) or isinstance(max_cycles, bool):
                raise TypeError(f"max_cycles must be an int, got {type(max_cycles).__name__} {max_cycles!r:.60}")
            if max_cycles < 1:
                raise ValueError(f"max_cycles must be >= 1, got {max_cycles}")
            config = dataclasses.replace(config, duration_s=int(max_cycles) / config.control_hz)
        if not isinstance(normalized_actions, (bool, np.bool_)):
            raise TypeError(f"normalized_actions must be a bool, got {type(normalized_actions).__name__}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r}; valid: {self.metadata['render_modes']} or None")
        self.config = config
        self.public_config = config.public()
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "render_fps": config.control_hz}
        self._core = SwarmCore(config, 1)
        self.layout = self._core.layout
        self.possible_agents = config.agents
        self.agents: list[str] = []
        self._live_keys: set[str] = set()
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._n = config.n_quads
        self._act_shape = (self._core.action_dim,)
        self._act_buf = np.zeros((1, self._n, self._core.action_dim))
        low, high = self._core.action_low, self._core.action_high
        self.normalized_actions = bool(normalized_actions)
        if self.normalized_actions:
            low32, high32 = np.full(low.shape, -1.0, np.float32), np.full(high.shape, 1.0, np.float32)
        else:
            low32, high32 = low.astype(np.float32), high.astype(np.float32)
        self._action_spaces = {a: spaces.Box(low32, high32, dtype=np.float32) for a in self.possible_agents}
        self._obs_spaces = {
            a: spaces.Box(-OBS_BOUND, OBS_BOUND, (self.layout.size,), dtype=np.float32) for a in self.possible_agents
        }
        self.state_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (self._n * (STATE_DIM + 3) + 1,), dtype=np.float32)
        self._np_random: np.random.Generator | None = None
        self._np_random_seed: int | None = None
        self._last: dict[str, np.ndarray] | None = None
        self._renderer = None

    # ------------------------------------------------------------ spaces, RNG

    def observation_space(self, agent: str) -> spaces.Box:
        """The (cached) observation space of ``agent``."""
        try:
            return self._obs_spaces[agent]
        except KeyError:
            raise KeyError(f"unknown agent {agent!r}; valid: {self.possible_agents}") from None

    def action_space(self, agent: str) -> spaces.Box:
        """The (cached) action space of ``agent``, physical units."""
        try:
            return self._action_spaces[agent]
        except KeyError:
            raise KeyError(f"unknown agent {agent!r}; valid: {self.possible_agents}") from None

    @property
    def np_random(self) -> np.random.Generator:
        """The env's generator (seeded by ``reset(seed=...)``); every random draw comes from it."""
        if self._np_random is None:
            self._np_random, self._np_random_seed = seeding.np_random()
        return self._np_random

    @np_random.setter
    def np_random(self, value: np.random.Generator) -> None:
        if not isinstance(value, np.random.Generator):
            raise ValueError(f"np_random must be a numpy.random.Generator, got {type(value).__name__}")
        self._np_random = value
        self._np_random_seed = -1

    # ------------------------------------------------------------ API

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """Start an episode; ``seed`` reseeds the env's generator (otherwise it continues)."""
        if seed is not None:
            self._np_random, self._np_random_seed = seeding.np_random(seed)
        out = self._core.reset([self.np_random])
        self.agents = self.possible_agents[:]
        self._live_keys = set(self.agents)
        self._last = out
        obs = out["obs"][0]
        refp, path, att = out["ref_position"][0], out["path_position"][0], out["attitude_ref"][0]
        infos = {}
        for i, a in enumerate(self.agents):  # the keys in step's order, reward terms zero
            infos[a] = info = {
                "applied_action": np.zeros(4), "action_clipped": False, "collisions": 0, "comm_losses": 0,
                "violations": 0, "crash_reason": 0, "time_s": 0.0, "ref_position": refp[i], "path_position": path[i],
                "attitude_ref": att[i],
            }
            for key in INFO_REWARD_KEYS:
                info[key] = 0.0
        if self.render_mode is not None:
            self._get_renderer().reset(self._core.states[0][:, [0, 2, 4]], 0.0)
            if self.render_mode == "human":
                self.render()
        return dict(zip(self.agents, obs, strict=True)), infos

    def step(self, actions: Mapping[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Step every live agent; see the class docstring for the action rules."""
        if not self.agents:
            if self._last is None:
                raise RuntimeError("step() called before reset(); call reset() first")
            raise RuntimeError("all agents are done (terminated or truncated); call reset() to start a new episode")
        live = self.agents
        if type(actions) is not dict and not isinstance(actions, Mapping):
            raise ValueError(f"actions must be a dict {{agent: action}}, got {type(actions).__name__}")
        if actions.keys() != self._live_keys:
            unknown = [a for a in actions if a not in self._index]
            if unknown:
                raise KeyError(f"unknown agent(s) {unknown}; valid: {self.possible_agents}")
            missing = [a for a in live if a not in actions]
            if missing:
                raise ValueError(f"missing action(s) for live agent(s) {missing}; every agent in env.agents needs one")
        n_live = len(live)
        try:  # fast path: one array for all live agents; anything odd falls to the per-agent checks
            arr = np.array([actions[a] for a in live])
            ok = arr.dtype.kind in "biuf" and arr.shape == (n_live, *self._act_shape)
        except (ValueError, TypeError):
            ok = False
        if not ok:
            arr = np.stack([self._parse_action(a, actions[a]) for a in live])
        norm_clipped = None
        if self.normalized_actions:
            norm_clipped = (np.abs(arr) > 1).any(-1).tolist()
            arr = from_normalized(arr, self._core.action_low, self._core.action_high)
        index = self._index
        if n_live == self._n:
            buf, idx = arr[None], range(self._n)
        else:
            buf, idx = self._act_buf, [index[a] for a in live]
            buf[0, idx] = arr
        out = self._core.step(buf)
        self._last = out
        obs = out["obs"][0]
        rew = out["rewards"][0].tolist()
        term = out["terminated"][0].tolist()
        trunc = out["truncated"][0].tolist()
        terms = out["reward_terms"][0].tolist()
        counts = out["counts"][0].tolist()
        clipped = out["clipped"][0].tolist()
        reasons = out["crash_reason"][0].tolist()
        applied, refp = out["applied"][0], out["ref_position"][0]
        path, att = out["path_position"][0], out["attitude_ref"][0]
        t = float(out["time_s"][0])
        infos = {}
        for k, (a, i) in enumerate(zip(live, idx, strict=True)):
            c = counts[i]
            infos[a] = info = {
                "applied_action": applied[i], "action_clipped": clipped[i] or (norm_clipped is not None
                                                                               and norm_clipped[k]),
                "collisions": c[0], "comm_losses": c[1], "violations": c[2], "crash_reason": reasons[i],
                "time_s": t, "ref_position": refp[i], "path_position": path[i], "attitude_ref": att[i],
            }
            for key, value in zip(INFO_REWARD_KEYS, terms[i], strict=True):
                info[key] = value
        if n_live == self._n:
            observations = dict(zip(live, obs, strict=True))
            rewards = dict(zip(live, rew, strict=True))
            terminations = dict(zip(live, term, strict=True))
            truncations = dict(zip(live, trunc, strict=True))
        else:
            observations = {a: obs[i] for a, i in zip(live, idx, strict=True)}
            rewards = {a: rew[i] for a, i in zip(live, idx, strict=True)}
            terminations = {a: term[i] for a, i in zip(live, idx, strict=True)}
            truncations = {a: trunc[i] for a, i in zip(live, idx, strict=True)}
        if any(term) or any(trunc):
            self.agents = [a for a, i in zip(live, idx, strict=True) if not (term[i] or trunc[i])]
            self._live_keys = set(self.agents)
        if self.render_mode is not None:
            self._get_renderer().record(self._core.states[0][:, [0, 2, 4]], t)
            if self.render_mode == "human":
                self.render()
        return observations, rewards, terminations, truncations, infos

    def _parse_action(self, agent: str, x: Any) -> np.ndarray:
        arr = x if type(x) is np.ndarray else np.asarray(x) if not isinstance(x, dict) else np.asarray(x, dtype=object)
        if arr.dtype.kind not in "biuf" or arr.shape != self._act_shape:
            self._bad_action(agent, arr)
        return arr

    def _bad_action(self, agent: str, arr: np.ndarray) -> None:
        names = ", ".join(self._core.action_names)
        if arr.dtype.kind not in "biuf":
            raise ValueError(f"action of {agent} must be numeric ({self._act_shape} [{names}]), got dtype {arr.dtype}")
        raise ValueError(f"action of {agent} must have shape {self._act_shape} [{names}], got shape {arr.shape}")

    def state(self) -> np.ndarray:
        """Global state for centralized critics, ``(N * 15 + 1,)`` float32: every quad's
        state (N, 12), every quad's reference position (N, 3), fraction of the scenario left."""
        if self._last is None:
            raise RuntimeError("state() called before reset(); call reset() first")
        core = self._core
        left = max(core.n_steps - int(core.step_count[0]), 0) / core.n_steps
        flat = np.concatenate([core.states[0].ravel(), self._last["ref_position"][0].ravel(), [left]])
        flat = np.nan_to_num(flat, nan=0.0, posinf=OBS_BOUND, neginf=-OBS_BOUND)
        return np.clip(flat, -OBS_BOUND, OBS_BOUND).astype(np.float32)

    @property
    def physical_state(self) -> np.ndarray:
        """(N, 12) float64 copy of the true states [m, m/s, rad, rad/s] (harness only, never for policies)."""
        return self._core.states[0].copy()

    @property
    def observation_array(self) -> np.ndarray:
        """(N, D) float32 observations of every quad from the last reset / step (rows in agent order)."""
        if self._last is None:
            raise RuntimeError("no observation yet; call reset() first")
        return self._last["obs"][0]

    @property
    def references(self) -> dict[str, np.ndarray]:
        """(N, 3) float64 copies of every quad's ``ref_position``, ``path_position`` and
        ``attitude_ref`` at the current time (done quads included; for recording)."""
        if self._last is None:
            raise RuntimeError("no references yet; call reset() first")
        return {k: self._last[k][0].copy() for k in ("ref_position", "path_position", "attitude_ref")}

    @property
    def time_s(self) -> float:
        """Scenario time of the current state [s]."""
        return float(self._core.step_count[0] * self._core.dt_s)

    @property
    def n_quads(self) -> int:
        return self._n

    # ------------------------------------------------------------ rendering

    def _get_renderer(self):
        if self._renderer is None:
            from .render import FormationRenderer

            f = self.config.formation
            self._renderer = FormationRenderer(self.render_mode, self._core.path_table(), f.adjacency, f.leader,
                                               self.config.control_hz)
        return self._renderer

    def render(self) -> np.ndarray | None:
        """rgb_array: ``(H, W, 3)`` uint8 frame; human: draws into a window (None)."""
        if self.render_mode is None:
            return None
        if self._last is None:
            raise RuntimeError("render() called before reset(); call reset() first")
        return self._get_renderer().render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
