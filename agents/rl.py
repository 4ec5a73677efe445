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
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.sac.policies import SACPolicy
from torch import nn

from quad_formation_env.config import ActionMode, PublicConfig
from quad_formation_env.core import action_bounds
from quad_formation_env.dynamics import translational_inputs
from quad_formation_env.observations import ObservationLayout
from quad_formation_env.state import ATTITUDE, RATES, VELOCITY, wrap_angle

from .base import PolicyBase
from .dense import Actor, DenseNet, dense_layers_from_state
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
    if meta["algorithm"] == "ppo":
        return ActorCriticPolicy(obs_space, act_space, lr, ortho_init=False, **common)
    if meta["algorithm"] == "sac":
        return SACPolicy(obs_space, act_space, lr, n_critics=int(net["n_critics"]) or 2, **common)
    raise ValueError(f"unknown algorithm {meta['algorithm']!r} in RL policy metadata; valid: ppo, sac")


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

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        lay = self.layout
        obs = np.asarray(obs, dtype=np.float32)
        state = lay.get(obs, "state")
        err = lay.get(obs, "position_error")
        att_ref = lay.get(obs, "attitude_ref")
        att = state[..., ATTITUDE].copy()
        att[..., 2] = wrap_angle(att[..., 2] - att_ref[..., 2])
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


# ---------------------------------------------------------------- any SB3 model zip

SB3_VIEWS = ("features", "agent", "team")
"""What an SB3 model zip was trained on, told by its space sizes: ``"features"`` (the swarm adapter,
``agents.lab.sb3_adapter``: ``ObservationFeatures`` in, ``ActionScaling`` out, per quad), ``"agent"``
(one quad's raw observation in, its normalized action out: ``QuadTracking-v0``) or ``"team"`` (the
concatenated observations in, all quads' normalized actions out: ``QuadFormation-v0``)."""


@dataclass(frozen=True)
class SB3Zip:
    """A stable-baselines3 model zip read without unpickling: the actor's weights from ``policy.pth``
    (``torch.load(weights_only=True)``), the space sizes and the activation from the readable fields
    of its ``data`` JSON (never its pickled ones). VecNormalize statistics are a pickle: not read;
    models trained behind ``VecNormalize`` are not supported.

    ``view``, ``n_quads``, ``action_dim``: what it was trained on (``SB3_VIEWS``), for scenarios with
    the default preview of 3 steps."""

    path: str
    actor: Actor
    view: str
    n_quads: int
    action_dim: int
    obs_dim: int

    @classmethod
    def read(cls, path: str | Path) -> SB3Zip:
        import io
        import json
        import zipfile

        import torch

        try:
            with zipfile.ZipFile(path) as z:
                data = json.loads(z.read("data"))
                state = torch.load(io.BytesIO(z.read("policy.pth")), map_location="cpu", weights_only=True)
        except (OSError, KeyError, ValueError, zipfile.BadZipFile, RuntimeError) as e:
            raise ValueError(f"{path} is not a readable stable-baselines3 model zip: {type(e).__name__}: {e}") from None
        try:
            obs_dim = int(math.prod(data["observation_space"]["_shape"]))
            act_dim = int(math.prod(data["action_space"]["_shape"]))
        except (KeyError, TypeError) as e:
            raise ValueError(f"{path}: its data has no readable observation / action space shape ({e})") from None
        if data.get("use_sde"):
            raise ValueError(f"{path}: models trained with gSDE (use_sde=True) are not supported")
        activation = str((data.get("policy_kwargs") or {}).get("activation_fn", ""))
        actor = _actor_from_state(state, activation, path)
        view, n_quads, a = _view(obs_dim, act_dim, path)
        return cls(str(path), actor, view, n_quads, a, obs_dim)

    @property
    def action_mode(self) -> str:
        return "translational" if self.action_dim == 3 else "thrust_torque"


def _actor_from_state(state: dict, activation: str, path) -> Actor:
    """The ``Actor`` of an SB3 policy state dict (PPO / A2C, SAC or TD3, flat observations)."""
    names = {"ReLU": "relu", "Tanh": "tanh"}
    act = next((v for k, v in names.items() if k in activation), None)
    if activation and act is None:
        raise ValueError(f"{path}: activation {activation} is not supported; valid: ReLU, Tanh")
    arrays = {k: v.detach().double().numpy() for k, v in state.items()}
    if any(k.startswith(("features_extractor.", "pi_features_extractor.", "actor.features_extractor."))
           for k in arrays):
        raise ValueError(f"{path}: only flat observations (FlattenExtractor) are supported")
    if "action_net.weight" in arrays:  # PPO, A2C
        trunk = dense_layers_from_state(arrays, "mlp_extractor.policy_net.", act or "tanh")
        head = (arrays["action_net.weight"], arrays["action_net.bias"], "identity")
        return Actor(DenseNet.from_layers([*trunk, head]), arrays["log_std"], squash=False)
    if "actor.mu.weight" in arrays:  # SAC
        trunk = dense_layers_from_state(arrays, "actor.latent_pi.", act or "relu")
        mean = DenseNet.from_layers([*trunk, (arrays["actor.mu.weight"], arrays["actor.mu.bias"], "identity")])
        log_std = DenseNet.from_layers([*trunk, (arrays["actor.log_std.weight"], arrays["actor.log_std.bias"],
                                                 "identity")])
        return Actor(mean, log_std, squash=True)
    if any(k.startswith("actor.mu.") for k in arrays):  # TD3: mu = hidden layers, last Linear, Tanh
        layers = dense_layers_from_state(arrays, "actor.mu.", act or "relu")
        w, b, _ = layers[-1]
        return Actor(DenseNet.from_layers([*layers[:-1], (w, b, "identity")]), None, squash=True)
    raise ValueError(f"{path}: not a PPO, A2C, SAC or TD3 MlpPolicy (no action_net / actor.mu weights)")


def _view(obs_dim: int, act_dim: int, path) -> tuple[str, int, int]:
    """``(view, n_quads, per-quad action size)`` whose sizes are ``obs_dim, act_dim`` (``SB3_VIEWS``)."""
    for n in range(1, 65):
        layout = ObservationLayout(n, 3)
        features = ObservationFeatures(layout, 1.0).size
        for a in (3, 4):
            if (obs_dim, act_dim) == (features, a):
                return "features", n, a
            if (obs_dim, act_dim) == (layout.size, a):
                return "agent", n, a
            if (obs_dim, act_dim) == (n * layout.size, n * a):
                return "team", n, a
    raise ValueError(f"{path}: observation size {obs_dim} and action size {act_dim} fit none of this project's "
                     f"views (swarm adapter features, one quad's observation, the team observation) for 1-64 quads")


class SB3ZipPolicy(PolicyBase):
    """A stable-baselines3 model zip as a ``Policy`` (``sb3:PATH.zip``; see ``SB3Zip``).

    Args:
        config: the env's ``public_config``: the zip's number of quads, the preview of 3 steps and the
            action mode its action size implies (``env_overrides``).
        model: an ``SB3Zip`` (``from_zip`` builds the factory from a path).
        deterministic: the mode (default) or a sample seeded by ``reset(seed)``.
    """

    name = "sb3"

    def __init__(self, config: PublicConfig, model: SB3Zip, deterministic: bool = True) -> None:
        super().__init__(config)
        self.model = model
        if (config.n_quads, config.preview_steps, config.action_mode) != (model.n_quads, 3, model.action_mode):
            raise ValueError(f"sb3:{model.path} was trained for {model.n_quads} quads, preview 3 and action_mode="
                             f"{model.action_mode!r} ({model.view} view); the env has {config.n_quads} quads, preview "
                             f"{config.preview_steps}, {config.action_mode!r}")
        self.features = ObservationFeatures.for_config(config)
        self.scaling = ActionScaling.for_config(config)
        low, high, _ = action_bounds(config)
        self._mid, self._half = (high + low) / 2, (high - low) / 2
        self.deterministic = bool(deterministic)
        self.reset()

    @classmethod
    def from_zip(cls, path: str | Path):
        """A factory ``(public_config, **kwargs) -> SB3ZipPolicy`` with ``env_overrides`` and ``loops``."""
        return _zip_factory(str(path), Path(path).stat().st_mtime_ns)

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        obs, live = self.stack_observations(observations, self.config.agents)
        if not live:
            return {}
        m = self.model
        if m.view == "team":
            if len(live) != self.config.n_quads:  # a crashed quad ends the team episode
                full = np.zeros((self.config.n_quads, obs.shape[1]))
                full[[self.config.agents.index(a) for a in live]] = obs
                obs = full
            x = obs.reshape(1, -1).astype(np.float32)
        else:
            x = self.features(obs) if m.view == "features" else obs.astype(np.float32)
        noise = None if self.deterministic else self.rng.standard_normal((x.shape[0], m.actor.mean.dims[-1]))
        a = np.clip(m.actor(x, noise), -1.0, 1.0).reshape(-1, m.action_dim)
        if m.view == "team":
            a = a[[self.config.agents.index(n) for n in live]]
        phys = self.scaling.to_physical(a) if m.view == "features" else self._mid + self._half * a
        return dict(zip(live, phys.astype(np.float32), strict=True))


class _ZipFactory:
    """Builds ``SB3ZipPolicy`` for one zip; declares its env needs like a policy class."""

    def __init__(self, model: SB3Zip) -> None:
        self.model = model
        self.name = f"sb3:{Path(model.path).name}"

    def __call__(self, config: PublicConfig, **kwargs: Any) -> SB3ZipPolicy:
        return SB3ZipPolicy(config, self.model, **kwargs)

    def env_overrides(self, **kwargs: Any) -> dict[str, Any]:
        return {"action_mode": self.model.action_mode, "n_quads": self.model.n_quads, "preview_steps": 3}

    def loops(self, **kwargs: Any) -> str:
        inner = "built-in attitude PD 100 Hz" if self.model.action_mode == "translational" else "[U1..U4]"
        return f"SB3 policy ({self.model.view} view) at the control rate / {inner}"


@functools.lru_cache(maxsize=16)
def _zip_factory(path: str, mtime_ns: int) -> _ZipFactory:
    del mtime_ns  # part of the cache key: a rewritten zip is read again
    return _ZipFactory(SB3Zip.read(path))
