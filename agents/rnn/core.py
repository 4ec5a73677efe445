"""Constants, input map, the plain-numpy weight bundle and the compiled rollout of the RNN (eqs. 19-21).

See ``agents.rnn`` for the model and its design choices.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from quad_formation_env.dynamics import SUBSYSTEMS, readonly, vertical_input, writable
from quad_formation_env.jit import JIT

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
OUT_MASK = np.array([1.0, 0.0, 1.0, 0.0, 1.0, 0.0])
_PACKED = 6 + 36 + 3  # a, b_i W1_ij m1, b_i w2_i (rate neurons)


def check_subsystem(subsystem: str) -> None:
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
        check_subsystem(self.subsystem)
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

_JIT = {**JIT, "fastmath": {"contract", "nsz"}}
"""Fused multiply-add and signed zeros only: reassociation and approximate reciprocals would let the
vectorized loop body and its scalar remainder round differently, so a rollout's bits would depend on
how many rollouts share its weights."""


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


@njit(**_JIT, _nrt=False)  # a leaf (quad_formation_env.jit.LEAF): no reference counting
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
    _rollout_nb(*_rollout_args(weights, x0, u_seq, out))
    return out.reshape(batch + (horizon, 6))


def _rollout_args(weights: RNNWeights, x0: np.ndarray, u_seq: np.ndarray, out: np.ndarray) -> tuple:
    n, horizon = out.shape[:2]
    # the weights read-only whatever their origin (an unpickled copy is writable): one specialization
    return (writable(x0).reshape(n, 6), writable(u_seq).reshape(n, horizon, 3), readonly(weights.packed),
            readonly(weights.consts), out)


def rollout_specs() -> list[tuple]:
    """``[(dispatcher, args)]`` of ``rnn_rollout_np``'s kernel (``quad_formation_env.warmup``)."""
    one = np.ones(6)
    weights = RNNWeights("translational", -one, one, np.zeros((6, 6)), np.zeros(6), one, one[:3], 0 * one[:3])
    return [(_rollout_nb, _rollout_args(weights, np.zeros((1, 6)), np.zeros((1, 1, 3)), np.empty((1, 1, 6))))]
