"""Torch modules of the subsystem predictors: the dynamical RNN (eq. 19, midpoint rule) and the FNN
baseline of Fig. 9, sharing frame, scaling and rollout (see ``agents.rnn``)."""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from .core import (
    A_EPS_PER_S,
    DELTA1,
    KAPPA,
    M1,
    M2,
    OUT_MASK,
    OUTPUT_OFFSET,
    W1_UNIT,
    W2_UNIT,
    XI_MASK,
    RNNWeights,
    check_subsystem,
)

# ---------------------------------------------------------------- torch modules


class SequenceModel(nn.Module):
    """Shared frame, scaling and rollout loop of the subsystem predictors (physical units outside).

    ``x_scale (6,)``, ``v_scale (3,)``, ``v_mean (3,)``: normalization stats (module
    docstring; ``agents.lab.rnn_training.compute_scaling``), kept as buffers; ``dt_s``
    the control period [s], ``n_substeps`` integrator steps per period.
    """

    output_offset: float = 0.0

    def __init__(self, subsystem: str, x_scale, v_scale, v_mean, dt_s: float = 0.25, n_substeps: int = 1) -> None:
        super().__init__()
        check_subsystem(subsystem)
        x_scale = torch.tensor(np.asarray(x_scale, dtype=np.float64))
        v_scale = torch.tensor(np.asarray(v_scale, dtype=np.float64))
        v_mean = torch.tensor(np.asarray(v_mean, dtype=np.float64))
        if x_scale.shape != (6,) or v_scale.shape != (3,) or not (x_scale > 0).all() or not (v_scale > 0).all():
            raise ValueError(f"need positive x_scale (6,) and v_scale (3,), got {x_scale} and {v_scale}")
        if v_mean.shape != (3,) or not torch.isfinite(v_mean).all():
            raise ValueError(f"need finite v_mean (3,), got {v_mean}")
        if not dt_s > 0 or int(n_substeps) < 1:
            raise ValueError(f"need dt_s > 0 and n_substeps >= 1, got {dt_s}, {n_substeps}")
        self.subsystem, self.dt_s, self.n_substeps = subsystem, float(dt_s), int(n_substeps)
        out_mask = torch.tensor(OUT_MASK)
        self.register_buffer("x_scale", x_scale)
        self.register_buffer("v_scale", v_scale)
        self.register_buffer("v_mean", v_mean)
        self.register_buffer("out_mask", out_mask)
        self.register_buffer("offset", out_mask * self.output_offset)

    def input_map(self, u: torch.Tensor) -> torch.Tensor:
        """Normalized RNN input ``(v - v_mean) / v_scale (..., 3)`` from subsystem inputs ``u (..., 3)``."""
        if self.subsystem == "translational":
            uz = torch.sqrt(torch.clamp(1.0 - u[..., 1] ** 2 - u[..., 2] ** 2, min=0.0))
            u = u[..., :1] * torch.stack([u[..., 1], u[..., 2], uz], dim=-1)
        return (u - self.v_mean) / self.v_scale

    def step_normalized(self, xn: torch.Tensor, vn: torch.Tensor) -> torch.Tensor:
        """One control period in the normalized anchored frame: ``(B, 6), (B, 3) -> (B, 6)``."""
        raise NotImplementedError

    def forward(self, x0: torch.Tensor, u_seq: torch.Tensor) -> torch.Tensor:
        """Predicted states ``(B, H, 6)`` [physical] from ``x0 (B, 6)`` and ``u_seq (B, H, 3)`` held per period."""
        if x0.ndim != 2 or x0.shape[-1] != 6 or u_seq.ndim != 3 or u_seq.shape[-1] != 3 or len(u_seq) != len(x0):
            raise ValueError(f"need x0 (B, 6) and u_seq (B, H, 3), got {tuple(x0.shape)} and {tuple(u_seq.shape)}")
        x0 = x0.to(self.x_scale.dtype)
        anchor = x0 * self.out_mask
        xn = (x0 - anchor) / self.x_scale + self.offset
        vn = self.input_map(u_seq.to(self.x_scale.dtype))
        outs = []
        for t in range(u_seq.shape[1]):
            xn = self.step_normalized(xn, vn[:, t])
            outs.append(xn)
        if not outs:
            return x0.new_empty((len(x0), 0, 6))
        return (torch.stack(outs, dim=1) - self.offset) * self.x_scale + anchor[:, None]

    def step(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """State after one control period, ``(B, 6)``, from ``x (B, 6)`` and ``u (B, 3)``."""
        return self.forward(x, u[:, None])[:, 0]

    def predict_np(self, x0: np.ndarray, u_seq: np.ndarray) -> np.ndarray:
        """``forward`` on numpy arrays with any leading dims: ``(..., 6), (..., H, 3) -> (..., H, 6)``."""
        x0 = np.asarray(x0, dtype=np.float64)
        u_seq = np.asarray(u_seq, dtype=np.float64)
        batch = np.broadcast_shapes(x0.shape[:-1], u_seq.shape[:-2])
        h = u_seq.shape[-2]
        xb = torch.as_tensor(np.broadcast_to(x0, batch + (6,)).reshape(-1, 6).copy())
        ub = torch.as_tensor(np.broadcast_to(u_seq, batch + (h, 3)).reshape(-1, h, 3).copy())
        with torch.no_grad():
            return self.forward(xb, ub).numpy().reshape(batch + (h, 6))


class DynamicalRNN(SequenceModel):
    """Eqs. (19)-(21) for one subsystem, float64, discretized by the midpoint rule (module docstring).

    Parameters: ``raw_a (6,)``, ``log_b (6,)``, ``w1_raw (6, 6)``, ``w2_raw (6,)``; the
    paper's matrices are the properties ``a``, ``b``, ``w1``, ``w2``. Initialization
    (``generator`` for the random part): ``a ~ -0.02``, ``b = 1``, ``W1`` small random,
    ``w2_raw = 1`` on the velocity neurons (0 on the others, which get no input);
    ``agents.lab.rnn_training`` then fits a least-squares start.
    """

    output_offset = OUTPUT_OFFSET

    def __init__(self, subsystem: str, x_scale, v_scale, v_mean, dt_s: float = 0.25, n_substeps: int = 1,
                 generator: torch.Generator | None = None) -> None:
        super().__init__(subsystem, x_scale, v_scale, v_mean, dt_s, n_substeps)
        dd = torch.float64
        self.raw_a = nn.Parameter(torch.full((6,), -4.0, dtype=dd))
        self.log_b = nn.Parameter(torch.zeros(6, dtype=dd))
        self.w1_raw = nn.Parameter(0.01 * torch.randn(6, 6, dtype=dd, generator=generator))
        self.w2_raw = nn.Parameter(torch.as_tensor(XI_MASK.sum(axis=1)).clone())
        self.register_buffer("xi_mask", torch.as_tensor(XI_MASK.copy()))

    @property
    def a(self) -> torch.Tensor:
        """Diagonal of A, (6,) [1/s], every entry <= -A_EPS_PER_S."""
        return -(nn.functional.softplus(self.raw_a) + A_EPS_PER_S)

    @property
    def b(self) -> torch.Tensor:
        """Diagonal of B, (6,), positive."""
        return torch.exp(self.log_b)

    @property
    def w1(self) -> torch.Tensor:
        """W1 (6, 6)."""
        return W1_UNIT * self.w1_raw

    @property
    def w2(self) -> torch.Tensor:
        """Diagonal of W2, (6,)."""
        return W2_UNIT * self.w2_raw

    def derivative(self, xn: torch.Tensor, vn: torch.Tensor) -> torch.Tensor:
        """Right-hand side of eq. (19) in normalized units, ``(B, 6), (B, 3) -> (B, 6)`` [1/s]."""
        s = torch.sigmoid(DELTA1 * xn)
        b = self.b
        drive = vn @ self.xi_mask.T
        return self.a * xn + (M1 * s) @ (b[:, None] * self.w1).T + b * self.w2 * (M2 * s + KAPPA) * drive

    def step_normalized(self, xn: torch.Tensor, vn: torch.Tensor) -> torch.Tensor:
        h = self.dt_s / self.n_substeps
        for _ in range(self.n_substeps):
            xn = xn + h * self.derivative(xn + 0.5 * h * self.derivative(xn, vn), vn)
        return xn

    def to_weights(self) -> RNNWeights:
        """Detached numpy bundle for ``rnn_rollout_np`` and ``OnlineAdapter``."""
        with torch.no_grad():
            f = lambda t: t.detach().cpu().numpy().copy()  # noqa: E731
            return RNNWeights(self.subsystem, f(self.a), f(self.b), f(self.w1), f(self.w2), f(self.x_scale),
                              f(self.v_scale), f(self.v_mean), self.dt_s, self.n_substeps)

    @classmethod
    def from_weights(cls, weights: RNNWeights) -> DynamicalRNN:
        """Module with the (unbatched) parameters of ``weights``."""
        if weights.batch_shape != ():
            raise ValueError(f"from_weights needs unbatched weights, got batch {weights.batch_shape}")
        gap = -weights.a - A_EPS_PER_S
        if np.any(gap <= 0):
            raise ValueError(f"A must have entries < -{A_EPS_PER_S}, got {weights.a}")
        model = cls(weights.subsystem, weights.x_scale, weights.v_scale, weights.v_mean, weights.dt_s,
                    weights.n_substeps)
        with torch.no_grad():
            model.raw_a.copy_(torch.as_tensor(gap + np.log(-np.expm1(-gap))))  # softplus^-1
            model.log_b.copy_(torch.as_tensor(np.log(weights.b)))
            model.w1_raw.copy_(torch.as_tensor(weights.w1 / W1_UNIT))
            model.w2_raw.copy_(torch.as_tensor(weights.w2 / W2_UNIT))
        return model


class FNNPredictor(SequenceModel):
    """Feed-forward baseline of Fig. 9: ``x(k+1) = x(k) + MLP([x(k), v(k)])`` in the same frame and scaling.

    tanh MLP with ``hidden`` units per layer, float64, initialized from ``generator``
    (PyTorch's default uniform fan-in bounds, output layer scaled by 0.1) without
    touching torch's global RNG. Same rollout interface as ``DynamicalRNN``.
    """

    def __init__(self, subsystem: str, x_scale, v_scale, v_mean, dt_s: float = 0.25,
                 hidden: tuple[int, ...] = (64, 64), generator: torch.Generator | None = None) -> None:
        super().__init__(subsystem, x_scale, v_scale, v_mean, dt_s, 1)
        self.hidden = tuple(int(h) for h in hidden)
        if not self.hidden or min(self.hidden) < 1:
            raise ValueError(f"hidden must be a non-empty tuple of positive sizes, got {hidden}")
        sizes = (9,) + self.hidden + (6,)
        layers: list[nn.Module] = []
        for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
            lin = nn.utils.skip_init(nn.Linear, n_in, n_out, dtype=torch.float64)
            bound = (0.1 if i == len(sizes) - 2 else 1.0) / math.sqrt(n_in)
            with torch.no_grad():
                lin.weight.copy_((2 * torch.rand(n_out, n_in, dtype=torch.float64, generator=generator) - 1) * bound)
                lin.bias.copy_((2 * torch.rand(n_out, dtype=torch.float64, generator=generator) - 1) * bound)
            layers += [lin, nn.Tanh()]
        self.layers = nn.Sequential(*layers[:-1])

    def step_normalized(self, xn: torch.Tensor, vn: torch.Tensor) -> torch.Tensor:
        return xn + self.layers(torch.cat([xn, vn], dim=-1))
