"""Any stable-baselines3 model zip as a ``Policy`` (the policy spec ``sb3:PATH.zip``), read without unpickling.

``SB3Zip.read(path)`` takes the actor's weights from the zip's ``policy.pth`` (``torch.load(weights_only=True)``)
and the space sizes and the activation from the readable fields of its ``data`` JSON; it tells from the
sizes which of this project's views the model was trained on (``SB3_VIEWS``). ``SB3ZipPolicy`` acts with
the compiled float64 actor (``agents.dense``) and the view's observation and action maps.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from quad_formation_env.actions import action_bounds
from quad_formation_env.config import PublicConfig
from quad_formation_env.observations import ObservationLayout

from .base import PolicyBase
from .dense import Actor, DenseNet, dense_layers_from_state
from .rl import ActionScaling, ObservationFeatures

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


__all__ = ["SB3_VIEWS", "SB3Zip", "SB3ZipPolicy"]
