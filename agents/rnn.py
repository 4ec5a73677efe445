"""The dynamical RNN of the paper (eqs. 19-21), its compiled predictor and the online update (eq. 27).

One network per subsystem (translational ``x^zeta`` or rotational ``x^eta``), six
dynamical neurons, one per state, in the layout ``[pos, vel, pos, vel, pos, vel]``::

    d/dt xh = A xh + B W1 Phi(xh) + B W2 Xi(xh) v,      y = C xh          (19), (20)
    phi(s) = m1 / (1 + exp(-delta1 s)),  xi(s) = m2 / (1 + exp(-delta2 s)) + kappa   (21)

with ``m1 = 0.5, m2 = 1.3, delta1 = delta2 = 0.1, kappa = 0.4``; ``A = diag(a)``,
``a_i = -(softplus(raw_i) + A_EPS_PER_S) < 0`` by construction; ``B = diag(b)``,
``b_i = exp(log_b_i) > 0``; ``W1`` 6x6; ``W2 = diag(w2)``.

Design choices the paper leaves open (DESIGN section 7):

* **Input map and Xi coupling.** Eq. (17) asks for a system affine in its input.
  The rotational subsystem is (``v = [U2, U3, U4]``); the translational one is
  affine in the thrust vector, not in ``[U1, u_x, u_y]``, so the RNN input is the
  fixed map ``v = U1 [u_x, u_y, u_z]``, ``u_z = sqrt(1 - u_x^2 - u_y^2)`` (eq. 1).
  ``Xi`` (6x3) has ``xi(xh_i)`` where input ``j`` physically drives neuron ``i``:
  ``Xi[2j+1, j] = xi(xh_{2j+1})`` (each force / torque gates the velocity neuron
  of its own axis), zeros elsewhere. Position neurons get no input.
* **Frame and scaling.** Neither subsystem's dynamics depends on its outputs
  (translation invariance; the Euler-rate attitude model), so every rollout runs
  in a frame anchored at its initial outputs: ``xh = (x - anchor) / x_scale + o``,
  ``anchor = x0 * [1, 0, 1, 0, 1, 0]``. Velocities are scaled by their RMS in the
  training data, positions by ``velocity scale * 1 s``; inputs are centred and
  scaled, ``(v - mean) / std`` (centring decouples the thrust gain from the bias
  at hover); the stats are stored with the weights. ``o = OUTPUT_OFFSET = 60`` on the
  output neurons (zero on the velocity neurons) puts their sigmoids in saturation
  (``phi ~ m1``), so the W1 columns of the output neurons act as the bias that
  eq. (19) otherwise lacks (gravity; cancelling the ``m1 / 2`` offset of the
  velocity sigmoids), while the velocity neurons stay in the near-linear range.
* **Discretization.** Explicit midpoint rule (RK2) with ``n_substeps`` (default 1)
  steps over the control period ``T = 0.25 s``, ``v`` held. It is exact for the
  double integrator under a constant force, so inputs reach positions within one
  period, and costs half of RK4 inside the MPC.
* **Parametrization for training.** The torch module stores ``W1 = W1_UNIT *
  w1_raw`` and ``W2 = W2_UNIT * w2_raw``, units chosen so that raw entries of
  order one mean couplings of order one per second; the saved weights are the
  paper's ``A, B, W1, W2`` themselves.
* **Online update.** ``OnlineAdapter``: eq. (27) with ``C = I`` on the measured
  6-dim state and ``P`` from ``P A + A^T P = -I``, discretized per control step
  with a normalized, clipped rate (see its docstring).

Pieces: ``DynamicalRNN`` (torch, float64, for training; ``forward(x0 (B, 6),
u_seq (B, H, 3)) -> (B, H, 6)``), ``RNNWeights`` (plain numpy bundle) and
``rnn_rollout_np`` (numba kernel, vectorized over rollouts, for the MPC),
``FNNPredictor`` (the Fig. 9 feed-forward baseline with the same interface),
``OnlineAdapter``. Training, evaluation and weights I/O live in
``agents.lab.rnn_training``; the weights files are ``agents.weights_io``.

Shapes: states ``(..., 6)`` in physical units [m, m/s] or [rad, rad/s]; inputs
``(..., 3)``: ``[U1 N, u_x, u_y]`` or ``[U2, U3, U4]`` N m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch
from numba import njit
from torch import nn

from quad_formation_env.disturbances import white_noise_rms
from quad_formation_env.dynamics import SUBSYSTEMS, vertical_input

M1, M2, DELTA1, DELTA2, KAPPA = 0.5, 1.3, 0.1, 0.1, 0.4
"""Sigmoid constants of eq. (21), paper section 4.1."""
N_NEURONS, N_INPUTS = 6, 3
RATE_IDX = (1, 3, 5)
OUTPUT_OFFSET = 60.0
"""Offset o of the output neurons in the anchored frame (normalized units)."""
A_EPS_PER_S = 1e-3
"""a_i <= -A_EPS_PER_S [1/s]."""
W1_UNIT = 4.0 / (M1 * DELTA1)
"""1 / phi'(0): W1 = W1_UNIT * w1_raw."""
W2_UNIT = 1.0 / (0.5 * M2 + KAPPA)
"""1 / xi(0): W2 = W2_UNIT * w2_raw."""
POSITION_TIME_S = 1.0
"""Position scale = velocity scale * POSITION_TIME_S."""

if DELTA1 != DELTA2:  # pragma: no cover - the kernels share one sigmoid per neuron
    raise ImportError("agents.rnn assumes delta1 == delta2")

XI_MASK = np.zeros((N_NEURONS, N_INPUTS))
XI_MASK[RATE_IDX, range(N_INPUTS)] = 1.0
XI_MASK.setflags(write=False)
"""(6, 3) coupling pattern of Xi: input j drives velocity neuron 2j+1."""
_OUT_MASK = np.array([1.0, 0.0, 1.0, 0.0, 1.0, 0.0])
_PACKED = 6 + 36 + 3  # a, b_i W1_ij m1, b_i w2_i (rate neurons)


def _check_subsystem(subsystem: str) -> None:
    if subsystem not in SUBSYSTEMS:
        raise ValueError(f"subsystem must be one of {SUBSYSTEMS}, got {subsystem!r}")


def input_map_np(subsystem: str, u: np.ndarray) -> np.ndarray:
    """RNN input ``v (..., 3)`` from subsystem inputs ``u (..., 3)`` (see module docstring)."""
    u = np.asarray(u, dtype=np.float64)
    if subsystem == "rotational":
        return u
    uz = vertical_input(u[..., 1], u[..., 2])
    return u[..., :1] * np.stack([u[..., 1], u[..., 2], uz], axis=-1)


# ---------------------------------------------------------------- plain-numpy bundle


@dataclass(frozen=True, eq=False)
class RNNWeights:
    """Plain-numpy parameters of one subsystem RNN, for ``rnn_rollout_np`` and ``OnlineAdapter``.

    ``w1 (*wb, 6, 6)`` and ``w2 (*wb, 6)`` may carry batch dims ``wb`` (e.g. one
    adapted copy per quad); ``a, b (6,)`` [1/s, -], ``x_scale (6,)`` physical units
    per normalized unit, ``v_scale, v_mean (3,)`` [N or N m] (RNN input ``(v - v_mean) / v_scale``).
    Arrays are copied read-only.
    """

    subsystem: str
    a: np.ndarray
    b: np.ndarray
    w1: np.ndarray
    w2: np.ndarray
    x_scale: np.ndarray
    v_scale: np.ndarray
    v_mean: np.ndarray
    dt_s: float = 0.25
    n_substeps: int = 1
    packed: np.ndarray = field(init=False, repr=False)
    consts: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        _check_subsystem(self.subsystem)
        arrays = {}
        for name, shape in (("a", (6,)), ("b", (6,)), ("x_scale", (6,)), ("v_scale", (3,)),
                            ("v_mean", (3,))):
            v = np.array(getattr(self, name), dtype=np.float64)
            if v.shape != shape or not np.all(np.isfinite(v)):
                raise ValueError(f"RNNWeights.{name} must be finite with shape {shape}, got {v.shape}")
            arrays[name] = v
        w1 = np.array(self.w1, dtype=np.float64)
        w2 = np.array(self.w2, dtype=np.float64)
        if w1.shape[-2:] != (6, 6) or w2.shape[-1:] != (6,) or w1.shape[:-2] != w2.shape[:-1]:
            raise ValueError(f"need w1 (*wb, 6, 6) and w2 (*wb, 6), got {w1.shape} and {w2.shape}")
        if not (np.all(np.isfinite(w1)) and np.all(np.isfinite(w2))):
            raise ValueError("RNNWeights.w1 / w2 must be finite")
        if np.any(arrays["a"] >= 0) or min(arrays["b"].min(), arrays["x_scale"].min(), arrays["v_scale"].min()) <= 0:
            raise ValueError("RNNWeights needs a < 0 and b, x_scale, v_scale > 0")
        if not self.dt_s > 0 or int(self.n_substeps) < 1:
            raise ValueError(f"need dt_s > 0 and n_substeps >= 1, got {self.dt_s}, {self.n_substeps}")
        arrays.update(w1=w1, w2=w2)
        for name, v in arrays.items():
            v.setflags(write=False)
            object.__setattr__(self, name, v)
        object.__setattr__(self, "n_substeps", int(self.n_substeps))
        consts = np.concatenate([self.x_scale, self.v_scale, self.v_mean,
                                 [float(self.subsystem == "translational"), self.dt_s / self.n_substeps,
                                  self.n_substeps]])
        consts.setflags(write=False)
        object.__setattr__(self, "consts", consts)
        self._pack()

    def _pack(self) -> None:
        """``packed (n_w, 45)`` for the kernel: ``a``, ``b_i W1_ij m1``, ``b_i w2_i`` of the rate neurons."""
        packed = np.empty((math.prod(self.batch_shape), _PACKED))
        packed[:, :6] = self.a
        packed[:, 6:42] = (self.b[:, None] * M1 * self.w1).reshape(-1, 36)
        packed[:, 42:] = (self.b * self.w2).reshape(-1, 6)[:, RATE_IDX]
        packed.setflags(write=False)
        object.__setattr__(self, "packed", packed)

    @property
    def batch_shape(self) -> tuple[int, ...]:
        """Batch dims ``wb`` of ``w1``/``w2``; they must lead the rollout batch dims."""
        return self.w2.shape[:-1]

    def with_w(self, w1: np.ndarray, w2: np.ndarray, *, trusted: bool = False) -> RNNWeights:
        """Same network with other ``W1 (*wb, 6, 6)`` and ``W2`` diagonals ``(*wb, 6)``.

        ``trusted=True`` skips the validation (for arrays known finite and well
        shaped, e.g. inside ``OnlineAdapter.update``); the arrays are still copied.
        """
        if not trusted:
            return RNNWeights(self.subsystem, self.a, self.b, w1, w2, self.x_scale, self.v_scale, self.v_mean,
                              self.dt_s, self.n_substeps)
        new = object.__new__(RNNWeights)
        new.__dict__.update(self.__dict__)
        for name, v in (("w1", w1), ("w2", w2)):
            v = np.array(v, dtype=np.float64)
            v.setflags(write=False)
            new.__dict__[name] = v
        new._pack()
        return new


# ---------------------------------------------------------------- compiled predictor

_JIT = {"cache": True, "nogil": True, "error_model": "numpy", "fastmath": {"contract", "reassoc", "nsz", "arcp"}}


@njit(inline="always", **_JIT)
def _sigmoid_nb(s):
    """1 / (1 + exp(-delta s)) with a vectorizable exp: e^z = (e^(z/128))^128, Taylor degree 12.

    Relative error below 1e-13 for |z| <= 50 and absolute error below 1e-14; z is
    clipped there (the sigmoid is then within 2e-22 of 0 or 1). LLVM cannot
    vectorize libm's exp (numba has no SVML here). delta1 = delta2, so one sigmoid
    per neuron serves both phi and xi.
    """
    z = min(max(-DELTA1 * s, -50.0), 50.0) * 0.0078125
    p = 1.0 + z * (1.0 + z * (1 / 2 + z * (1 / 6 + z * (1 / 24 + z * (1 / 120 + z * (1 / 720 + z * (
        1 / 5040 + z * (1 / 40320 + z * (1 / 362880 + z * (1 / 3628800 + z * (1 / 39916800 + z / 479001600)))))))))))
    for _ in range(7):
        p = p * p
    return 1.0 / (1.0 + p)


@njit(**_JIT)
def _stage_nb(xi, x, v, a, w, g, c, xo):
    """``xo = xi + c f(x)``, ``f`` the right-hand side of eq. (19) in normalized units.

    SoA blocks ``xi, x, xo (6, m)``, ``v (3, m)``; ``a`` (6-tuple), ``w = b_i W1_ij m1``
    (36-tuple), ``g = b_i w2_i`` of the rate neurons (3-tuple). The loop starts at
    0 (numba then drops the negative-index wraparound) and the stores are plain,
    so LLVM vectorizes it over the rollouts.
    """
    for b in range(x.shape[1]):
        x0, x1, x2, x3, x4, x5 = x[0, b], x[1, b], x[2, b], x[3, b], x[4, b], x[5, b]
        s0, s1, s2 = _sigmoid_nb(x0), _sigmoid_nb(x1), _sigmoid_nb(x2)
        s3, s4, s5 = _sigmoid_nb(x3), _sigmoid_nb(x4), _sigmoid_nb(x5)
        k0 = a[0] * x0 + w[0] * s0 + w[1] * s1 + w[2] * s2 + w[3] * s3 + w[4] * s4 + w[5] * s5
        k1 = a[1] * x1 + w[6] * s0 + w[7] * s1 + w[8] * s2 + w[9] * s3 + w[10] * s4 + w[11] * s5
        k2 = a[2] * x2 + w[12] * s0 + w[13] * s1 + w[14] * s2 + w[15] * s3 + w[16] * s4 + w[17] * s5
        k3 = a[3] * x3 + w[18] * s0 + w[19] * s1 + w[20] * s2 + w[21] * s3 + w[22] * s4 + w[23] * s5
        k4 = a[4] * x4 + w[24] * s0 + w[25] * s1 + w[26] * s2 + w[27] * s3 + w[28] * s4 + w[29] * s5
        k5 = a[5] * x5 + w[30] * s0 + w[31] * s1 + w[32] * s2 + w[33] * s3 + w[34] * s4 + w[35] * s5
        k1 += g[0] * (M2 * s1 + KAPPA) * v[0, b]
        k3 += g[1] * (M2 * s3 + KAPPA) * v[1, b]
        k5 += g[2] * (M2 * s5 + KAPPA) * v[2, b]
        xo[0, b] = xi[0, b] + c * k0
        xo[1, b] = xi[1, b] + c * k1
        xo[2, b] = xi[2, b] + c * k2
        xo[3, b] = xi[3, b] + c * k3
        xo[4, b] = xi[4, b] + c * k4
        xo[5, b] = xi[5, b] + c * k5


@njit(**_JIT)
def _rollout_nb(x0, u, packed, consts, out):
    """x0 (n, 6), u (n, H, 3) physical; packed (n_w, 45), rollout b uses row b // (n / n_w); out (n, H, 6).

    ``consts = [x_scale (6), v_scale (3), v_mean (3), translational, h, n_sub]``.
    """
    n, horizon = u.shape[0], u.shape[1]
    per = n // packed.shape[0]
    translational, h, n_sub = consts[12] > 0.0, consts[13], int(consts[14])
    xa, xb, xm = np.empty((6, per)), np.empty((6, per)), np.empty((6, per))
    v = np.empty((3, per))
    for grp in range(packed.shape[0]):
        p = packed[grp]
        a = (p[0], p[1], p[2], p[3], p[4], p[5])
        w = (p[6], p[7], p[8], p[9], p[10], p[11], p[12], p[13], p[14], p[15], p[16], p[17],
             p[18], p[19], p[20], p[21], p[22], p[23], p[24], p[25], p[26], p[27], p[28], p[29],
             p[30], p[31], p[32], p[33], p[34], p[35], p[36], p[37], p[38], p[39], p[40], p[41])
        g = (p[42], p[43], p[44])
        lo = grp * per
        for j in range(per):
            for i in range(6):
                xa[i, j] = x0[lo + j, i] / consts[i] if i % 2 == 1 else OUTPUT_OFFSET
        for t in range(horizon):
            for j in range(per):
                u0, u1, u2 = u[lo + j, t, 0], u[lo + j, t, 1], u[lo + j, t, 2]
                if translational:
                    uz = math.sqrt(max(1.0 - u1 * u1 - u2 * u2, 0.0))
                    u0, u1, u2 = u0 * u1, u0 * u2, u0 * uz
                v[0, j] = (u0 - consts[9]) / consts[6]
                v[1, j] = (u1 - consts[10]) / consts[7]
                v[2, j] = (u2 - consts[11]) / consts[8]
            for _ in range(n_sub):  # explicit midpoint rule
                _stage_nb(xa, xa, v, a, w, g, 0.5 * h, xm)
                _stage_nb(xa, xm, v, a, w, g, h, xb)
                xa, xb = xb, xa
            for j in range(per):
                for i in range(6):
                    if i % 2 == 1:
                        out[lo + j, t, i] = xa[i, j] * consts[i]
                    else:
                        out[lo + j, t, i] = (xa[i, j] - OUTPUT_OFFSET) * consts[i] + x0[lo + j, i]
    return out


def rnn_rollout_np(weights: RNNWeights, x0: np.ndarray, u_seq: np.ndarray) -> np.ndarray:
    """Fast RNN prediction: ``x0 (..., 6)``, ``u_seq (..., H, 3)`` physical -> ``(..., H, 6)``.

    Compiled (numba, vectorized over rollouts); agrees with ``DynamicalRNN.forward``
    to 1e-6. ``x0`` and ``u_seq`` broadcast like numpy; the weights' batch dims
    (``weights.batch_shape``) must be the leading dims of that batch, e.g.
    per-quad weights ``(n_quads,)`` with ``x0 (n_quads, NP, 6)``. Non-finite inputs
    give non-finite outputs (no check on this hot path).
    """
    x0 = np.asarray(x0, dtype=np.float64)
    u_seq = np.asarray(u_seq, dtype=np.float64)
    if x0.shape[-1:] != (6,) or u_seq.ndim < 2 or u_seq.shape[-1] != 3:
        raise ValueError(f"need x0 (..., 6) and u_seq (..., H, 3), got {x0.shape} and {u_seq.shape}")
    batch = x0.shape[:-1]
    horizon = u_seq.shape[-2]
    if u_seq.shape[:-2] != batch:
        batch = np.broadcast_shapes(batch, u_seq.shape[:-2])
        x0 = np.broadcast_to(x0, batch + (6,))
        u_seq = np.broadcast_to(u_seq, batch + (horizon, 3))
    wb = weights.batch_shape
    if batch[: len(wb)] != wb:
        raise ValueError(f"weights batch {wb} must lead the rollout batch {batch}")
    n = math.prod(batch)
    out = np.empty((n, horizon, 6))
    if n == 0 or horizon == 0:
        return out.reshape(batch + (horizon, 6))
    _rollout_nb(np.ascontiguousarray(x0).reshape(n, 6), np.ascontiguousarray(u_seq).reshape(n, horizon, 3),
                weights.packed, weights.consts, out)
    return out.reshape(batch + (horizon, 6))


# ---------------------------------------------------------------- torch modules


class _SequenceModel(nn.Module):
    """Shared frame, scaling and rollout loop of the subsystem predictors (physical units outside).

    ``x_scale (6,)``, ``v_scale (3,)``, ``v_mean (3,)``: normalization stats (module
    docstring; ``agents.lab.rnn_training.compute_scaling``), kept as buffers; ``dt_s``
    the control period [s], ``n_substeps`` integrator steps per period.
    """

    output_offset: float = 0.0

    def __init__(self, subsystem: str, x_scale, v_scale, v_mean, dt_s: float = 0.25, n_substeps: int = 1) -> None:
        super().__init__()
        _check_subsystem(subsystem)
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
        out_mask = torch.tensor(_OUT_MASK)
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


class DynamicalRNN(_SequenceModel):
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


class FNNPredictor(_SequenceModel):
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


# ---------------------------------------------------------------- online adaptation (eq. 27)


@dataclass(frozen=True)
class AdaptConfig:
    """Discretized, bounded version of the update law (27); see ``OnlineAdapter``."""

    gain: float = 0.1
    """gamma in (0, 1]: fraction of the (P-weighted) one-step error a single update would remove."""
    max_step: float = 0.02
    """Per-step cap on each |Delta W1_ij| (in units of W1_UNIT) and |Delta W2_ii| (units of W2_UNIT)."""
    max_deviation: float = 1.0
    """Cap on |W - W_offline| per entry, same units (keeps the weights bounded, as Theorem 1 assumes)."""
    leakage: float = 1e-3
    """sigma-modification per step: W <- W - leakage (W - W_offline); robustness against noise drift."""
    a_ref_per_s: float = 4.0
    """P_i = a_ref / max(|a_i|, a_ref) in (0, 1]: the Lyapunov P of A, normalized (default 1 / T)."""
    average_periods: float = 8.0
    """The law learns from the exponential average of the one-step errors over about this many periods
    (1: the latest error alone). White noise averages out by ``sqrt(2 n - 1)``; a model error does not."""
    dead_zone: float = 2.0
    """No update on the part of each averaged error within ``dead_zone`` x its white-noise std
    (``noise_mps`` / ``noise_radps`` through ``disturbances.white_noise_rms``, then the averaging)."""
    noise_mps: float = 0.5
    """Design white-noise intensity of the translational velocities [m/s per period] (paper section 7.2)."""
    noise_radps: float = 0.3
    """Design white-noise intensity of the rotational rates [rad/s per period]."""

    def __post_init__(self) -> None:
        if not 0 < self.gain <= 1:
            raise ValueError(f"AdaptConfig.gain must be in (0, 1], got {self.gain}")
        if not (self.average_periods >= 1 and self.dead_zone >= 0 and self.noise_mps >= 0 and self.noise_radps >= 0):
            raise ValueError("AdaptConfig needs average_periods >= 1, dead_zone >= 0 and noise intensities >= 0")
        if not (self.max_step > 0 and self.max_deviation > 0 and 0 <= self.leakage < 1 and self.a_ref_per_s > 0):
            raise ValueError("AdaptConfig needs max_step > 0, max_deviation > 0, 0 <= leakage < 1, a_ref_per_s > 0")


class OnlineAdapter:
    """Online update of W1, W2 (eq. 27) for ``n_quads`` copies of one subsystem RNN, once per control step.

    Well-posed reading of eqs. (24)-(27): the env measures the full subsystem state,
    so we take ``C = I`` on the 6-dim state (all neurons measured) and
    ``e = xh - x`` in the normalized frame. Then ``P A + A^T P = -I`` has the
    diagonal solution ``P_i = 1 / (2 |a_i|)``; it is normalized as
    ``P_i = a_ref / max(|a_i|, a_ref)`` (near-integrator neurons with tiny |a_i|
    would otherwise get unbounded gains). With ``z = B P e`` eq. (27) gives
    ``dW1/dt = -z Phi(x)^T`` and ``dw2_i/dt = -z_i (Xi(x) v)_i``.

    Discretization per step (Remark 3: after measuring ``x(k)``, using the
    previous measured state ``x(k-1)`` and input ``u(k-1)``): ``e`` is the one-step
    prediction error, ``Phi, Xi`` are taken at ``x(k-1)``, and the rate is the
    normalized (NLMS) ``Gamma_i = gain / (T^2 b_i^2 (|Phi|^2 + (Xi v)_i^2) + 1e-9)``,
    so one update moves the prediction by ``gain * P_i * e_i`` at most. Each entry's
    step is clipped to ``max_step``, leaked towards the offline weights and kept
    within ``max_deviation`` of them. Each quad adapts its own copy.

    Noise (issue 12): the one-step error here is mostly white noise, which Theorem 1 leaves out
    (it assumes no disturbance) and which makes the plain law random-walk the weights. So ``e`` is
    the exponential average of the errors (``average_periods``) with a dead-zone of ``dead_zone``
    times its white-noise std; ``average_periods = 1, dead_zone = 0`` is the plain discretized law.
    """

    def __init__(self, weights: RNNWeights, n_quads: int, config: AdaptConfig | None = None,
                 enabled: bool = True) -> None:
        if weights.batch_shape != ():
            raise ValueError(f"OnlineAdapter needs unbatched offline weights, got batch {weights.batch_shape}")
        if int(n_quads) < 1:
            raise ValueError(f"n_quads must be >= 1, got {n_quads}")
        self.base, self.n_quads, self.config, self.enabled = weights, int(n_quads), config or AdaptConfig(), enabled
        a_ref = self.config.a_ref_per_s
        self.p_diag = a_ref / np.maximum(-weights.a, a_ref)
        cfg = self.config
        sigma = cfg.noise_mps if weights.subsystem == "translational" else cfg.noise_radps
        one_step = np.tile(white_noise_rms(sigma, weights.dt_s, weights.dt_s, 100, 1)[0], 3)
        self.beta = 1.0 / cfg.average_periods
        self.dead_zone = cfg.dead_zone * one_step * math.sqrt(self.beta / (2.0 - self.beta))
        """(6,) dead-zone of the averaged error [physical units]."""
        self.reset()

    def reset(self) -> None:
        """Every quad back to the offline weights."""
        self.weights = self.base.with_w(np.broadcast_to(self.base.w1, (self.n_quads, 6, 6)),
                                        np.broadcast_to(self.base.w2, (self.n_quads, 6)), trusted=True)
        self.mean_error = np.zeros((self.n_quads, 6))
        """(n_quads, 6) exponential average of the one-step errors [physical units]."""

    def predict_one_step(self, x_prev: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """One-step prediction ``(n_quads, 6)`` with each quad's current weights."""
        return rnn_rollout_np(self.weights, x_prev, np.asarray(u_prev, dtype=np.float64)[:, None, :])[:, 0]

    def update(self, x_prev: np.ndarray, u_prev: np.ndarray, x_measured: np.ndarray) -> np.ndarray:
        """Adapt from one measured transition; returns the prediction error ``xh - x (n_quads, 6)`` [physical].

        ``x_prev, x_measured (n_quads, 6)``, ``u_prev (n_quads, 3)``. When ``enabled`` is
        False only the error is computed. Non-finite data raise ``ValueError``.
        """
        x_prev, u_prev, x_meas = (np.asarray(v, dtype=np.float64) for v in (x_prev, u_prev, x_measured))
        q = self.n_quads
        if x_prev.shape != (q, 6) or x_meas.shape != (q, 6) or u_prev.shape != (q, 3):
            raise ValueError(f"need x_prev, x_measured ({q}, 6) and u_prev ({q}, 3), got "
                             f"{x_prev.shape}, {x_meas.shape}, {u_prev.shape}")
        if not (np.all(np.isfinite(x_prev)) and np.all(np.isfinite(u_prev)) and np.all(np.isfinite(x_meas))):
            raise ValueError("OnlineAdapter.update got non-finite states or inputs")
        err = self.predict_one_step(x_prev, u_prev) - x_meas
        if not self.enabled:
            return err
        self.mean_error = (1.0 - self.beta) * self.mean_error + self.beta * err
        used = np.sign(self.mean_error) * np.maximum(np.abs(self.mean_error) - self.dead_zone, 0.0)
        if not used.any():
            return err
        w, cfg, dt = self.weights, self.config, self.base.dt_s
        xn = np.where(_OUT_MASK > 0, OUTPUT_OFFSET, x_prev / w.x_scale)
        sig = 1.0 / (1.0 + np.exp(-DELTA1 * xn))
        phi = M1 * sig  # (q, 6)
        vn = (input_map_np(w.subsystem, u_prev) - w.v_mean) / w.v_scale
        xiv = (M2 * sig + KAPPA) * (vn @ XI_MASK.T)  # (q, 6)
        z = w.b * self.p_diag * (used / w.x_scale)
        rate = cfg.gain / (dt**2 * w.b**2 * ((phi**2).sum(-1, keepdims=True) + xiv**2) + 1e-9)
        d1 = np.clip(-(rate * dt * z)[:, :, None] * phi[:, None, :], -cfg.max_step * W1_UNIT, cfg.max_step * W1_UNIT)
        d2 = np.clip(-rate * dt * z * xiv, -cfg.max_step * W2_UNIT, cfg.max_step * W2_UNIT)
        w1 = w.w1 + d1 - cfg.leakage * (w.w1 - self.base.w1)
        w2 = w.w2 + d2 - cfg.leakage * (w.w2 - self.base.w2)
        lim1, lim2 = cfg.max_deviation * W1_UNIT, cfg.max_deviation * W2_UNIT
        w1 = self.base.w1 + np.clip(w1 - self.base.w1, -lim1, lim1)
        w2 = self.base.w2 + np.clip(w2 - self.base.w2, -lim2, lim2)
        self.weights = w.with_w(w1, w2, trusted=True)
        return err
