"""Compiled float64 inference of small dense networks (the RL policies' actors).

Torch's float32 CPU kernels split a matrix product differently with 1 and with several
intra-op threads, and differently again on CPUs with other vector units, so a torch forward
pass gives thread-dependent last bits. ``DenseNet`` runs the same network as one serial
numba kernel in float64: every sum runs in index order (no reassociation, no fused
multiply-add), so its output depends on nothing but the weights and the input — not on
torch's, numba's or BLAS's thread counts, the executor or the batch size.

``Actor.from_sb3(policy)`` reads the actor of a stable-baselines3 policy: PPO / A2C
(``ActorCriticPolicy``: ``mlp_extractor.policy_net`` then ``action_net``, the Gaussian mean,
and the state-independent ``log_std``), SAC (``actor.latent_pi`` then ``actor.mu`` and
``actor.log_std``, squashed by tanh) and TD3 (``actor.mu``). Layers are ``Linear`` with
the activations of ``ACTIVATION_CODES``; any other module is a ``ValueError`` naming it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from quad_formation_env.jit import JIT

ACTIVATION_CODES = {"identity": 0, "tanh": 1, "relu": 2}
"""Activation name -> the kernel's code."""


@njit(**JIT)
def _dense_forward_nb(x, params, dims, acts, out):
    """``out (B, dims[-1]) = f_L(... f_1(x W_1^T + b_1) ...)`` for ``x (B, dims[0])``.

    ``params``: each layer's ``W (dims[l+1], dims[l])`` row-major, then its ``b``; ``acts``
    one ``ACTIVATION_CODES`` value per layer."""
    width = 0
    for d in dims:
        width = max(width, d)
    a = np.empty(width)
    z = np.empty(width)
    for row in range(x.shape[0]):
        for i in range(dims[0]):
            a[i] = x[row, i]
        at = 0
        for layer in range(dims.shape[0] - 1):
            n_in, n_out = dims[layer], dims[layer + 1]
            bias = at + n_in * n_out
            for j in range(n_out):
                s = params[bias + j]
                w = at + j * n_in
                for i in range(n_in):
                    s += params[w + i] * a[i]
                code = acts[layer]
                if code == 1:
                    s = math.tanh(s)
                elif code == 2:
                    s = max(s, 0.0)
                z[j] = s
            at = bias + n_out
            for j in range(n_out):
                a[j] = z[j]
        for j in range(dims[-1]):
            out[row, j] = a[j]
    return out


@dataclass(frozen=True)
class DenseNet:
    """A dense network ``(B, F) -> (B, A)`` in float64 (see the module docstring).

    ``dims``: the layer widths ``(F, h_1, ..., A)``; ``acts``: one activation code per layer;
    ``params``: the flat float64 weights the kernel reads."""

    params: np.ndarray
    dims: np.ndarray
    acts: np.ndarray

    @classmethod
    def from_layers(cls, layers: list[tuple[np.ndarray, np.ndarray, str]]) -> DenseNet:
        """From ``[(W (out, in), b (out,), activation name), ...]``, first layer first."""
        if not layers:
            raise ValueError("a DenseNet needs at least one layer")
        dims = [int(np.shape(layers[0][0])[1])]
        flat, acts = [], []
        for k, (w, b, act) in enumerate(layers):
            w, b = np.asarray(w, dtype=np.float64), np.asarray(b, dtype=np.float64)
            if w.ndim != 2 or w.shape[1] != dims[-1] or b.shape != (w.shape[0],):
                raise ValueError(f"layer {k}: weight {w.shape} and bias {b.shape} do not follow width {dims[-1]}")
            if act not in ACTIVATION_CODES:
                raise ValueError(f"layer {k}: unknown activation {act!r}; valid: {', '.join(ACTIVATION_CODES)}")
            flat += [w.ravel(), b]
            acts.append(ACTIVATION_CODES[act])
            dims.append(w.shape[0])
        params = np.ascontiguousarray(np.concatenate(flat))
        params.setflags(write=False)
        return cls(params, np.asarray(dims, dtype=np.int64), np.asarray(acts, dtype=np.int64))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """``(B, F)`` -> ``(B, A)`` float64."""
        x = np.ascontiguousarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.dims[0]:
            raise ValueError(f"need inputs (B, {int(self.dims[0])}), got {x.shape}")
        return _dense_forward_nb(x, self.params, self.dims, self.acts, np.empty((x.shape[0], int(self.dims[-1]))))


def _dense_layers(modules) -> list[tuple[np.ndarray, np.ndarray, str]]:
    """``[Linear, activation?, Linear, activation?, ...]`` (torch modules) -> ``(W, b, activation)`` per Linear."""
    from torch import nn

    names = {nn.Tanh: "tanh", nn.ReLU: "relu", nn.Identity: None}
    layers: list[list] = []
    for m in modules:
        if isinstance(m, nn.Linear):
            bias = m.bias.detach().double().numpy() if m.bias is not None else np.zeros(m.out_features)
            layers.append([m.weight.detach().double().numpy(), bias, "identity"])
        elif type(m) in names and layers and layers[-1][2] == "identity":
            layers[-1][2] = names[type(m)] or "identity"
        else:
            raise ValueError(f"cannot compile {type(m).__name__} here; supported: Linear, each followed by at most "
                             f"one Tanh or ReLU")
    if not layers:
        raise ValueError("the policy has no Linear layer")
    return [tuple(layer) for layer in layers]


def dense_layers_from_state(arrays: dict[str, np.ndarray], prefix: str, activation: str
                            ) -> list[tuple[np.ndarray, np.ndarray, str]]:
    """The ``(W, b, activation)`` layers of an ``nn.Sequential`` of Linear layers (each followed by
    ``activation``) from a state dict's ``{prefix}{i}.weight`` / ``.bias`` arrays, in index order."""
    index = sorted({int(k[len(prefix):].split(".")[0]) for k in arrays if k.startswith(prefix)})
    return [(arrays[f"{prefix}{i}.weight"], arrays[f"{prefix}{i}.bias"], activation) for i in index]


LOG_STD_RANGE = (-20.0, 2.0)
"""SAC's clamp of its state-dependent log standard deviation (SB3's ``LOG_STD_MIN``, ``LOG_STD_MAX``)."""


@dataclass(frozen=True)
class Actor:
    """The actor of a stable-baselines3 policy on flat observations, in float64.

    ``mean``: the Gaussian's mean before any squashing; ``log_std``: state-independent
    ``(A,)`` (PPO, A2C), a network on the same input (SAC, clamped to ``LOG_STD_RANGE``), or
    ``None`` (TD3: deterministic); ``squash``: ``tanh`` of the sample (SAC, TD3)."""

    mean: DenseNet
    log_std: np.ndarray | DenseNet | None
    squash: bool

    @classmethod
    def from_sb3(cls, policy) -> Actor:
        """From an SB3 ``ActorCriticPolicy`` (PPO, A2C), ``SACPolicy`` or ``TD3Policy``."""
        from stable_baselines3.common.torch_layers import FlattenExtractor

        actor = getattr(policy, "actor", None)
        if actor is None:  # PPO, A2C
            extractor, trunk = policy.features_extractor, [*policy.mlp_extractor.policy_net]
            mean, log_std, squash = [*trunk, policy.action_net], policy.log_std.detach().double().numpy(), False
        elif hasattr(actor, "latent_pi"):  # SAC
            extractor, trunk = actor.features_extractor, [*actor.latent_pi]
            mean, squash = [*trunk, actor.mu], True
            log_std = DenseNet.from_layers(_dense_layers([*trunk, actor.log_std]))
        else:  # TD3: mu ends in a Tanh, which becomes the squash
            extractor, modules = actor.features_extractor, [*actor.mu]
            mean, log_std, squash = modules[:-1], None, True
        if not isinstance(extractor, FlattenExtractor):
            raise ValueError(f"only flat observations are supported, the policy has {type(extractor).__name__}")
        return cls(DenseNet.from_layers(_dense_layers(mean)), log_std, squash)

    def __call__(self, x: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
        """``(B, F)`` inputs -> ``(B, A)`` actions: the mode, or with standard-normal ``noise (B, A)``
        a sample ``mean + exp(log_std) noise`` (squashed by tanh where the policy squashes)."""
        a = self.mean(x)
        if noise is not None and self.log_std is not None:
            log_std = self.log_std(x) if isinstance(self.log_std, DenseNet) else self.log_std
            if isinstance(self.log_std, DenseNet):
                log_std = np.clip(log_std, *LOG_STD_RANGE)
            a = a + np.exp(log_std) * noise
        return np.tanh(a) if self.squash else a


__all__ = ["ACTIVATION_CODES", "Actor", "DenseNet", "LOG_STD_RANGE", "dense_layers_from_state"]
