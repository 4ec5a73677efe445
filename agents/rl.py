"""RL policies (stable-baselines3 PPO / SAC) with one policy shared by all quads: inference.

``RLPolicy(public_config, weights=None)`` wraps a trained policy as a ``Policy``; without
``weights`` it loads the shipped PPO policy ``agents/weights/ppo_paper``. Observations go
through ``ObservationFeatures`` (a fixed, documented normalization into ``[-FEATURE_CLIP,
FEATURE_CLIP]``), the network's normalized actions through ``ActionScaling`` (desired
accelerations in the translational mode) into the env's physical units. Training
(``quad-formation train-rl``) is ``agents.lab.rl_training``; the SB3 VecEnv adapter is
``agents.lab.sb3_adapter``.

Weights ship as ``<name>.safetensors`` + ``<name>.json`` (``agents.weights_io.save_policy``): the
policy's state dict and JSON metadata (algorithm, network, observation / action layout,
training steps, seed, package version, evaluation metrics, the file's SHA-256).
``load_policy`` rebuilds the SB3 policy network from the metadata and loads the tensors
with ``safetensors`` only: nothing is unpickled (no ``torch.load``, no SB3 ``.zip``).

"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from numba import njit
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.sac.policies import SACPolicy
from torch import nn

from quad_formation_env.config import ActionMode, PublicConfig
from quad_formation_env.core import action_bounds
from quad_formation_env.dynamics import translational_inputs
from quad_formation_env.jit import JIT
from quad_formation_env.observations import ObservationLayout
from quad_formation_env.state import ATTITUDE, RATES, VELOCITY

from .base import PolicyBase
from .dense import Actor
from .search import Param, space_dict
from .weights_io import RL_FORMAT, read_policy_metadata, read_policy_tensors

WEIGHTS_DIR = Path(__file__).parent / "weights"
DEFAULT_WEIGHTS = WEIGHTS_DIR / "ppo_paper"
"""The shipped PPO policy (``ppo_paper.safetensors`` + ``ppo_paper.json``)."""

FEATURE_CLIP = 5.0
"""Features are clipped to [-FEATURE_CLIP, FEATURE_CLIP]."""

FEATURES_VERSION = "features_v1"

FORMAT = RL_FORMAT
ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU}


# ---------------------------------------------------------------- weights files


def policy_metadata(algorithm: str, policy: nn.Module, features: ObservationFeatures, scaling: ActionScaling,
                    config: PublicConfig, net_arch: dict[str, list[int]] | list[int], activation: str,
                    **extra: Any) -> dict[str, Any]:
    """The JSON metadata that ``load_policy`` needs to rebuild ``policy`` (plus ``extra`` keys)."""
    import quad_formation_env

    return {
        "format": FORMAT,
        "algorithm": algorithm,
        "network": {"net_arch": net_arch, "activation": activation,
                    "n_critics": int(getattr(policy, "critic", None) and policy.critic.n_critics or 0)},
        "observation": {"features": features.spec(), "raw_obs_dim": features.layout.size,
                        "raw_layout": features.layout.sizes},
        "action": {"mode": config.action_mode, "dim": scaling.dim, "scaling": scaling.spec()},
        "scenario": config.scenario,
        "n_quads": config.n_quads,
        "package_version": quad_formation_env.__version__,
        **extra,
    }


class _NoOptimizer:
    """Stands in for the optimizer SB3 builds with every policy: inference never steps one, and a
    real ``torch.optim`` optimizer imports ``torch._dynamo`` (~2 s, in every worker process)."""

    def __init__(self, params: Any, lr: float = 0.0, **_: Any) -> None:
        del params, lr


def build_policy(meta: dict[str, Any]) -> nn.Module:
    """A fresh SB3 policy network of the architecture ``meta`` describes (random weights), for
    inference (no optimizer)."""
    feats = meta["observation"]["features"]
    obs_space = spaces.Box(-FEATURE_CLIP, FEATURE_CLIP, (int(feats["size"]),), dtype=np.float32)
    act_space = spaces.Box(-1.0, 1.0, (int(meta["action"]["dim"]),), dtype=np.float32)
    net = meta["network"]
    act_fn = ACTIVATIONS[net["activation"]]
    lr = lambda _: 0.0  # noqa: E731  (SB3 wants a schedule; nothing is optimized)
    common = {"net_arch": net["net_arch"], "activation_fn": act_fn, "optimizer_class": _NoOptimizer}
    algo = meta["algorithm"]
    if algo in ("ppo", "a2c"):
        return ActorCriticPolicy(obs_space, act_space, lr, ortho_init=False, **common)
    critics = {"n_critics": int(net.get("n_critics") or 2)}
    if algo == "sac":
        return SACPolicy(obs_space, act_space, lr, **critics, **common)
    if algo == "td3":
        from stable_baselines3.td3.policies import TD3Policy

        return TD3Policy(obs_space, act_space, lr, **critics, **common)
    if algo == "tqc":  # sb3-contrib (extra tqc); its weights say so
        from sb3_contrib.tqc.policies import TQCPolicy

        return TQCPolicy(obs_space, act_space, lr, n_quantiles=int(net.get("n_quantiles") or 25), **critics,
                         **common)
    raise ValueError(f"unknown algorithm {algo!r} in RL policy metadata; valid: ppo, a2c, sac, td3, tqc")


def load_policy(prefix: str | Path) -> tuple[nn.Module, dict[str, Any]]:
    """Rebuild the SB3 policy from ``<prefix>.json`` and load ``<prefix>.safetensors`` (no unpickling).

    Raises ``ValueError`` for a missing, corrupt (SHA-256 mismatch) or mismatching file."""
    meta = read_policy_metadata(prefix)
    state = read_policy_tensors(prefix, meta)
    policy = build_policy(meta)
    try:
        policy.load_state_dict(state, strict=True)
    except RuntimeError as e:
        raise ValueError(f"{prefix} does not fit the network described in its metadata: {e}") from e
    policy.set_training_mode(False)
    return policy, meta


# ---------------------------------------------------------------- observation and action maps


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

    @functools.cached_property
    def _offsets(self) -> np.ndarray:
        """Where the kernel reads each part: observation columns (see ``_features_nb``)."""
        sl = self.layout.slices
        st = sl["state"].start
        return np.array([*(st + i for i in VELOCITY), *(st + i for i in ATTITUDE), *(st + i for i in RATES),
                         sl["ref_velocity"].start, sl["ref_acceleration"].start, sl["position_error"].start,
                         sl["preview"].start, sl["attitude_ref"].start, sl["neighbor_rel_position"].start,
                         sl["neighbor_mask"].start, sl["leader_flag"].start, self.layout.preview_steps,
                         self.n_neighbors], dtype=np.int64)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float32)
        rows = np.ascontiguousarray(obs.reshape(-1, obs.shape[-1]))
        out = np.empty((rows.shape[0], self.size), dtype=np.float32)
        _features_nb(rows, self._offsets, np.float32(3.0 * self.d_safe_m), np.float32(FEATURE_CLIP), out)
        return out.reshape(obs.shape[:-1] + (self.size,))


@njit(**JIT)
def _features_nb(obs, at, reach, clip, out):
    """``ObservationFeatures`` of ``obs (R, D)`` float32 into ``out (R, F)`` float32, in float32 arithmetic
    (numpy's for a float32 array and Python-float scales: bit for bit what the table's formulas give
    evaluated with numpy; a NaN becomes 0 and a value beyond ``clip`` is clipped). ``at``: the columns of
    velocity (3), attitude (3), rates (3), then the first column of ref_velocity, ref_acceleration,
    position_error, preview, attitude_ref, neighbor_rel_position, neighbor_mask, leader_flag, then H and
    N-1. ``reach``: 3 D_safe [m] as float32. Compiled: numpy's two dozen small array operations cost
    ~150 us per SB3 step of 80 quads, 4-5 % of PPO's training CPU; this takes ~10 us."""
    two, four, half, five = np.float32(2.0), np.float32(4.0), np.float32(0.5), np.float32(5.0)
    one, zero, tiny = np.float32(1.0), np.float32(0.0), np.float32(1e-6)
    pi, two_pi = np.float32(math.pi), np.float32(2.0 * math.pi)
    vel, att, rate = at[0:3], at[3:6], at[6:9]
    ref_vel, ref_acc, err, prev, att_ref, rel, mask, lead, n_prev, n_nb = at[9:19]
    for r in range(obs.shape[0]):
        x, y = obs[r], out[r]
        for d in range(3):
            y[d] = x[err + d] / two
            y[3 + d] = (x[ref_vel + d] - x[vel[d]]) / two
            y[6 + d] = x[ref_acc + d] / four
        k = 9
        for j in range(n_prev):
            for d in range(3):
                y[k] = (x[prev + 3 * j + d] - x[err + d]) / two
                k += 1
        y[k] = x[att[0]] / half
        y[k + 1] = x[att[1]] / half
        y[k + 2] = ((x[att[2]] - x[att_ref + 2] + pi) % two_pi - pi) / half  # wrap_angle
        for d in range(3):
            y[k + 3 + d] = x[rate[d]]
        y[k + 6] = x[att_ref] / half
        y[k + 7] = x[att_ref + 1] / half
        for d in range(3):
            y[k + 8 + d] = x[vel[d]] / five
        y[k + 11] = x[lead]
        k += 12
        for m in range(n_nb):
            r0, r1, r2 = x[rel + 3 * m], x[rel + 3 * m + 1], x[rel + 3 * m + 2]
            dist = np.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
            close = one - dist / reach
            if close < zero:  # np.maximum(0, .): NaN stays NaN
                close = zero
            close = close * x[mask + m]
            den = tiny if dist < tiny else dist
            y[k], y[k + 1], y[k + 2] = r0 / den * close, r1 / den * close, r2 / den * close
            k += 3
        for i in range(y.shape[0]):
            if np.isnan(y[i]):
                y[i] = zero
            elif y[i] > clip:
                y[i] = clip
            elif y[i] < -clip:
                y[i] = -clip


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
        kind = kind or ("acceleration" if config.action_mode is ActionMode.TRANSLATIONAL else "linear")
        if kind == "acceleration":
            return cls("acceleration", lo, hi, mass_kg=config.params.mass_kg, gravity_mps2=config.params.gravity_mps2)
        if config.action_mode is ActionMode.TRANSLATIONAL:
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
        out = translational_inputs(f)
        out[..., 0] = np.clip(out[..., 0], self.low[0], self.high[0])
        return out


# ---------------------------------------------------------------- the Policy


class RLPolicy(PolicyBase):
    """A trained SB3 policy shared by all quads, as a ``Policy``.

    Args:
        config: the env's ``PublicConfig``; its formation size, preview length and action
            mode must be those the policy was trained with (``env_overrides`` sets the mode).
        weights: a weights prefix (``path/name`` of ``name.safetensors`` + ``name.json``);
            ``None`` loads the shipped PPO policy.
        deterministic: act with the distribution's mode (default) or sample from it
            (seeded by ``reset(seed)``).

    ``act`` maps each agent's observation through ``ObservationFeatures`` and the network
    to a normalized action, then ``ActionScaling`` to physical units (float32).
    """

    name = "ppo"
    tuning_algorithm = "ppo"
    """The ``train-rl`` algorithm whose hyperparameters ``search_space`` names: a tuning trial trains a policy."""
    tuning_steps = 500_000
    """RL agent-steps of one tuning trial's training (the reduced budget; ``quad-formation tune --train-steps``)."""

    @classmethod
    def search_space(cls, weights: str | Path | None = None, **kwargs: Any) -> dict[str, Param]:
        """PPO's main hyperparameters (keys of ``agents/hyperparams/ppo.yml``), each trial training a policy
        with them on the reduced budget ``tuning_steps``; the tuning layer fills in the file's values as the
        ``shipped`` point. ``weights`` is not tuned (a trial's training makes its own)."""
        return space_dict([Param("learning_rate", 5e-5, 2e-3, log=True), Param("gamma", 0.9, 0.995),
                           Param("gae_lambda", 0.8, 0.99), Param("clip_range", 0.1, 0.35),
                           Param("ent_coef", 0.0, 0.01), Param("log_std_init", -2.5, 0.0)])

    def __init__(self, config: PublicConfig, weights: str | Path | None = None, deterministic: bool = True,
                 *, _loaded: tuple[nn.Module, dict[str, Any]] | None = None) -> None:
        super().__init__(config)
        self.policy, self.metadata = _loaded if _loaded is not None else load_policy(weights or DEFAULT_WEIGHTS)
        meta = self.metadata
        self.name = meta["algorithm"]
        self.features = ObservationFeatures.from_spec(meta["observation"]["features"])
        self.scaling = ActionScaling.from_spec(meta["action"]["scaling"])
        if config.action_mode != meta["action"]["mode"]:
            raise ValueError(f"this policy was trained with action_mode={meta['action']['mode']!r}, the env has "
                             f"{config.action_mode!r}; build the env with RLPolicy.env_overrides()")
        if (config.n_quads, config.preview_steps) != (self.features.layout.n_quads, self.features.layout.preview_steps):
            raise ValueError(f"this policy was trained for n_quads={self.features.layout.n_quads}, preview_steps="
                             f"{self.features.layout.preview_steps}; the env has {config.n_quads}, "
                             f"{config.preview_steps}")
        self.actor = Actor.from_sb3(self.policy)
        self.deterministic = bool(deterministic)
        self.reset()

    @classmethod
    def from_network(cls, config: PublicConfig, policy: nn.Module, metadata: dict[str, Any],
                     deterministic: bool = True) -> RLPolicy:
        """A policy around an in-memory network and its metadata (e.g. during training)."""
        return cls(config, deterministic=deterministic, _loaded=(policy, metadata))

    @classmethod
    def env_overrides(cls, weights: str | Path | None = None, **kwargs: Any) -> dict[str, Any]:
        """The action mode the policy was trained with."""
        return {"action_mode": read_policy_metadata(weights or DEFAULT_WEIGHTS)["action"]["mode"]}

    def act_normalized(self, features: np.ndarray) -> np.ndarray:
        """``(B, F)`` features -> ``(B, A)`` normalized actions in [-1, 1] (float64; the compiled
        ``agents.dense.Actor``, so no torch thread count changes a bit). Sampling draws its
        standard-normal noise from the policy's generator (``reset(seed)``)."""
        features = np.asarray(features, dtype=np.float32)
        noise = None if self.deterministic else self.rng.standard_normal((features.shape[0], self.scaling.dim))
        return np.clip(self.actor(features, noise), -1.0, 1.0)

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        obs, live = self.stack_observations(observations, self.config.agents)
        if not live:
            return {}
        phys = self.scaling.to_physical(self.act_normalized(self.features(obs))).astype(np.float32)
        return dict(zip(live, phys, strict=True))
