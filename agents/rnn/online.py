"""Online adaptation of W1, W2 by the Lyapunov law (eq. 27), discretized, bounded and noise-aware
(see ``agents.rnn`` and ``OnlineAdapter``)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quad_formation_env.disturbances import white_noise_rms

from .core import (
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
    input_map_np,
    rnn_rollout_np,
)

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

    Noise: the one-step error here is mostly white noise, which Theorem 1 leaves out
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
        xn = np.where(OUT_MASK > 0, OUTPUT_OFFSET, x_prev / w.x_scale)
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
