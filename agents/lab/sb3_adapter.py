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

**Observations** (``ObservationFeatures``, default): a fixed, documented normalization
of the per-agent observation into ``F`` features in ``[-FEATURE_CLIP, FEATURE_CLIP]``
(relative quantities only, so the policy does not depend on where in the arena it
flies). ``features=False`` passes the raw observation.

**Actions** (``ActionScaling``): normalized ``a in [-1, 1]^A`` -> physical units inside
the env's action box; in the ``translational`` mode ``a`` is a desired acceleration
(thrust vector through eq. 1), otherwise a linear map.
"""

from __future__ import annotations

import dataclasses
import math
import secrets
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from quad_formation_env.config import EnvConfig, PublicConfig
from quad_formation_env.core import action_bounds
from quad_formation_env.observations import OBS_BOUND, ObservationLayout
from quad_formation_env.rewards import CRASH_REASONS
from quad_formation_env.state import ATTITUDE, RATES, VELOCITY
from quad_formation_env.vector_env import SwarmBatch, make_env_config

FEATURE_CLIP = 5.0
"""Features are clipped to [-FEATURE_CLIP, FEATURE_CLIP]."""

FEATURES_VERSION = "features_v1"

REWARD_TRANSFORMS = ("linear", "log", "bounded")


class ObservationFeatures:
    """Normalized policy input ``(..., F)`` float32 from per-agent observations ``(..., D)``.

    Only the agent's own observation is used (what ``Policy.act`` gets). Parts, in order:

    ==================  ========  ==================================================  =======
    part                size      value                                               scale
    ==================  ========  ==================================================  =======
    position_error      3         r_i - p_i [m]                                       1/2 m
    velocity_error      3         v_ref - v_i [m/s]                                   1/2 m/s
    ref_acceleration    3         trajectory acceleration [m/s^2]                     1/4
    preview             3 H       r_i(k+j) - r_i(k), j = 1..H [m] (feed-forward)       1/2 m
    attitude            3         phi, theta, wrap(psi - psi_r) [rad]                 1/0.5
    rates               3         Euler rates [rad/s]                                 1/1
    attitude_ref        2         phi_r, theta_r of eq. (1) [rad]                     1/0.5
    velocity            3         own velocity [m/s] (drag depends on it)             1/5
    leader_flag         1         1 for the leader                                    1
    proximity           3 (N-1)   per neighbour: unit vector to it times              1
                                  max(0, 1 - d / (3 D_safe)); zero when far / masked
    ==================  ========  ==================================================  =======
    """

    def __init__(self, layout: ObservationLayout, d_safe_m: float) -> None:
        self.layout = layout
        self.d_safe_m = float(d_safe_m)
        self.n_neighbors = layout.n_quads - 1
        self.size = 3 + 3 + 3 + 3 * layout.preview_steps + 3 + 3 + 2 + 3 + 1 + 3 * self.n_neighbors

    @classmethod
    def for_config(cls, config: PublicConfig) -> ObservationFeatures:
        return cls(ObservationLayout(config.n_quads, config.preview_steps), config.d_safe_m)

    def spec(self) -> dict[str, Any]:
        """JSON-able description (rebuild with ``from_spec``)."""
        return {"kind": FEATURES_VERSION, "n_quads": self.layout.n_quads, "preview_steps": self.layout.preview_steps,
                "d_safe_m": self.d_safe_m, "size": self.size, "clip": FEATURE_CLIP}

    @classmethod
    def from_spec(cls, spec: dict[str, Any]) -> ObservationFeatures:
        if spec.get("kind") != FEATURES_VERSION:
            raise ValueError(f"unknown observation feature kind {spec.get('kind')!r}; "
                             f"this version reads {FEATURES_VERSION!r}")
        return cls(ObservationLayout(int(spec["n_quads"]), int(spec["preview_steps"])), float(spec["d_safe_m"]))

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        lay = self.layout
        obs = np.asarray(obs, dtype=np.float32)
        state = lay.get(obs, "state")
        err = lay.get(obs, "position_error")
        att_ref = lay.get(obs, "attitude_ref")
        att = state[..., ATTITUDE].copy()
        att[..., 2] = (att[..., 2] - att_ref[..., 2] + math.pi) % (2 * math.pi) - math.pi
        vel = state[..., VELOCITY]
        preview = lay.get(obs, "preview") - err[..., None, :]
        parts = [
            err / 2.0,
            (lay.get(obs, "ref_velocity") - vel) / 2.0,
            lay.get(obs, "ref_acceleration") / 4.0,
            preview.reshape(obs.shape[:-1] + (-1,)) / 2.0,
            att / 0.5,
            state[..., RATES],
            att_ref[..., :2] / 0.5,
            vel / 5.0,
            lay.get(obs, "leader_flag"),
        ]
        if self.n_neighbors:
            rel = lay.get(obs, "neighbor_rel_position")
            mask = lay.get(obs, "neighbor_mask")[..., None]
            dist = np.linalg.norm(rel, axis=-1, keepdims=True)
            close = np.maximum(0.0, 1.0 - dist / (3.0 * self.d_safe_m)) * mask
            parts.append((rel / np.maximum(dist, 1e-6) * close).reshape(obs.shape[:-1] + (-1,)))
        out = np.concatenate(parts, axis=-1).astype(np.float32)
        np.nan_to_num(out, copy=False, nan=0.0, posinf=FEATURE_CLIP, neginf=-FEATURE_CLIP)
        return np.clip(out, -FEATURE_CLIP, FEATURE_CLIP, out=out)


@dataclass(frozen=True)
class ActionScaling:
    """Normalized action ``a in [-1, 1]^A`` -> physical units, inside the env's action box.

    ``kind="acceleration"`` (default for ``translational`` ``[U1, u_x, u_y]``): ``a`` is a
    desired acceleration ``a_des = acc_scale * a`` [m/s^2] (earth frame, x, y, z), turned
    into the thrust vector ``f = m (a_des + g e_z)`` with the *nominal* mass and eq. (1):
    ``U1 = |f|``, ``u_x = f_x / |f|``, ``u_y = f_y / |f|`` (the PID's step 2; ``a = 0`` is the
    nominal hover). The policy then learns a feedback law in acceleration units instead of
    the nonlinear thrust geometry. Default ``acc_scale = 6 m/s^2`` per axis (tilt 0.55 rad,
    inside the attitude loop's 0.6 rad cap; U1 between 8 and 34 N).

    ``kind="linear"`` (default for ``thrust_torque`` ``[U1..U4]``): ``center + half_range * a``
    with U1 = m g (1 + a0) and U2, U3 = 10 a N m, U4 = 2 a N m (a fifth of Table 2's torque
    ranges: enough authority, a gentler exploration).
    """

    kind: str
    low: tuple[float, ...]
    high: tuple[float, ...]
    center: tuple[float, ...] = ()
    half_range: tuple[float, ...] = ()
    acc_scale_mps2: tuple[float, float, float] = (6.0, 6.0, 6.0)
    mass_kg: float = 0.0
    gravity_mps2: float = 9.81

    def __post_init__(self) -> None:
        if self.kind not in ("linear", "acceleration"):
            raise ValueError(f"unknown ActionScaling kind {self.kind!r}; valid: linear, acceleration")
        if self.kind == "acceleration" and len(self.low) != 3:
            raise ValueError("acceleration actions need the translational action mode ([U1, u_x, u_y])")

    @classmethod
    def for_config(cls, config: PublicConfig, kind: str | None = None) -> ActionScaling:
        low, high, _ = action_bounds(config)
        lo, hi = tuple(map(float, low)), tuple(map(float, high))
        hover = config.params.hover_thrust_n
        kind = kind or ("acceleration" if config.action_mode == "translational" else "linear")
        if kind == "acceleration":
            return cls("acceleration", lo, hi, mass_kg=config.params.mass_kg, gravity_mps2=config.params.gravity_mps2)
        if config.action_mode == "translational":
            tilt = math.sin(config.attitude_gains.max_tilt_rad)
            return cls("linear", lo, hi, (hover, 0.0, 0.0), (hover, tilt, tilt))
        return cls("linear", lo, hi, (hover, 0.0, 0.0, 0.0), (hover, 10.0, 10.0, 2.0))

    @property
    def dim(self) -> int:
        return len(self.low)

    def spec(self) -> dict[str, Any]:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_spec(cls, spec: dict[str, Any]) -> ActionScaling:
        kw = {k: (tuple(float(x) for x in v) if isinstance(v, list) else v) for k, v in spec.items()}
        return cls(**kw)

    def to_physical(self, action: np.ndarray) -> np.ndarray:
        """``(..., A)`` normalized -> ``(..., A)`` float64 physical units."""
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        if self.kind == "linear":
            return np.clip(np.asarray(self.center) + np.asarray(self.half_range) * a, self.low, self.high)
        f = self.mass_kg * (a * np.asarray(self.acc_scale_mps2))
        f[..., 2] += self.mass_kg * self.gravity_mps2
        u1 = np.linalg.norm(f, axis=-1)
        out = np.empty(a.shape)
        out[..., 0] = np.clip(u1, self.low[0], self.high[0])
        out[..., 1] = f[..., 0] / u1
        out[..., 2] = f[..., 1] / u1
        return out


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
        capped = None
        if self.reward_transform == "log":
            rewards = -np.log1p(np.maximum(-rewards, 0.0))
        elif self.reward_transform == "bounded":
            cost = -rewards
            rewards = np.maximum(1.0 - cost / self.cost_cap, -1.0)
            capped = (cost > self.cost_cap).reshape(m, n) & ~term & ~trunc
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
            fresh = self.batch.reset(None, ended)
            obs[dones] = self._observe(fresh["obs"])[dones]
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
        flat = obs.reshape(self.num_envs, -1)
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
