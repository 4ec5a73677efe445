"""Eq. (1) inverted, and the built-in attitude controller.

In the ``translational`` action mode the agent commands ``[U1, u_x, u_y]``; this
module closes the rotational loop at the physics rate: eq. (1) inverted with the
reference yaw ``psi_r`` gives ``phi_r, theta_r``, and a PD law on the Euler angles
gives ``U2..U4``, clipped to Table 2. The PID agent reuses ``attitude_torques``.

Eq. (1): ``u_x = cphi stheta cpsi + sphi spsi``, ``u_y = cphi stheta spsi - sphi cpsi``,
hence ``sphi = u_x spsi - u_y cpsi`` and ``cphi stheta = u_x cpsi + u_y spsi``, and
``cphi ctheta = sqrt(1 - u_x^2 - u_y^2)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from . import dynamics
from .params import P_ARM, P_IXX, P_IYY, P_IZZ, Limits, QuadParams, pack
from .state import INPUT_DIM, STATE_DIM

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}


@dataclass(frozen=True)
class AttitudeGains:
    """PD gains of the attitude loop (angular-acceleration units, scaled by the nominal
    inertia into torques): ``alpha = kp (ref - angle) - kd rate``.

    Defaults: natural frequency 10 rad/s, critically damped, for roll and pitch; 7.1 rad/s
    (damping 1.06) for yaw. Tuned with ``TranslationalPID`` on the paper scenario, seeds 100-102
    (never the evaluation seeds 0-9): natural frequencies 4-12 rad/s x damping 0.7 / 1 x outer
    gains; IAE falls from 14.7 (the first release's 4 rad/s) to 1.55 at 10 rad/s with 102 of
    3000 rate samples beyond Table 2; 12 rad/s gains < 0.1 IAE for ~25 % more violations, and
    damping 0.7 trades lower IAE for 2-3x the violations. The torques saturate at Table 2 for
    tilt errors above ~0.12 rad. ``max_tilt_rad`` caps the commanded tilt.
    """

    kp: tuple[float, float, float] = (100.0, 100.0, 50.0)
    kd: tuple[float, float, float] = (20.0, 20.0, 15.0)
    max_tilt_rad: float = 0.6
    max_rate_radps: float | None = None
    """If set, each angle error is clamped to ``max_rate kd / kp`` so the PD's implied rate setpoint
    ``(kp / kd) e`` stays within it (a P-angle / PD-rate cascade with a saturated rate setpoint)."""

    def __post_init__(self) -> None:
        if min(self.kp) < 0 or min(self.kd) < 0 or not 0 < self.max_tilt_rad < math.pi / 2:
            raise ValueError("AttitudeGains need kp, kd >= 0 and 0 < max_tilt_rad < pi/2")
        if self.max_rate_radps is not None and not self.max_rate_radps > 0:
            raise ValueError(f"AttitudeGains.max_rate_radps must be > 0 or None, got {self.max_rate_radps}")

    def vector(self) -> np.ndarray:
        """(10,) [kp_phi, kp_theta, kp_psi, kd_phi, kd_theta, kd_psi, max_tilt, error bound x 3 (inf: none)]."""
        kp, kd = np.asarray(self.kp, float), np.asarray(self.kd, float)
        if self.max_rate_radps is None:
            bound = np.full(3, np.inf)
        else:
            bound = np.where(kp > 0, self.max_rate_radps * kd / np.maximum(kp, 1e-300), np.inf)
        return np.array([*kp, *kd, self.max_tilt_rad, *bound])


@njit(**_JIT)
def tilt_from_translational(ux, uy, psi_r):
    """Eq. (1) inverted: ``(phi_r, theta_r)`` [rad] for intermediate inputs and yaw (scalars or arrays)."""
    sphi = np.minimum(np.maximum(ux * np.sin(psi_r) - uy * np.cos(psi_r), -1.0), 1.0)
    cphi_sth = ux * np.cos(psi_r) + uy * np.sin(psi_r)
    cphi_cth = np.sqrt(np.maximum(1.0 - ux * ux - uy * uy, 0.0))
    return np.arcsin(sphi), np.arctan2(cphi_sth, cphi_cth)


@njit(**_JIT)
def _wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(**_JIT)
def attitude_torques_nb(s, ref_phi, ref_theta, ref_psi, gains, pn, u_low, u_high, out):
    """PD torques for one quad: s (12,) state, pn packed nominal parameters; writes U2..U4 into out[1:4].

    The angle errors are clamped to ``gains[7:10]`` (``AttitudeGains.max_rate_radps``; inf: none)."""
    e_phi = min(max(ref_phi - s[6], -gains[7]), gains[7])
    e_theta = min(max(ref_theta - s[8], -gains[8]), gains[8])
    e_psi = min(max(_wrap(ref_psi - s[10]), -gains[9]), gains[9])
    a_phi = gains[0] * e_phi - gains[3] * s[7]
    a_theta = gains[1] * e_theta - gains[4] * s[9]
    a_psi = gains[2] * e_psi - gains[5] * s[11]
    out[1] = min(max(a_phi * pn[P_IXX] / pn[P_ARM], u_low[1]), u_high[1])
    out[2] = min(max(a_theta * pn[P_IYY] / pn[P_ARM], u_low[2]), u_high[2])
    out[3] = min(max(a_psi * pn[P_IZZ], u_low[3]), u_high[3])


@njit(**_JIT)
def cap_tilt_nb(ux, uy, max_tilt):
    """Scale (u_x, u_y) so the commanded tilt stays within max_tilt."""
    norm = math.sqrt(ux * ux + uy * uy)
    cap = math.sin(max_tilt)
    if norm > cap:
        return ux * cap / norm, uy * cap / norm
    return ux, uy


@njit(**_JIT)
def _torque_kernel(states, att_ref, gains, p, u_low, u_high, out):
    u = np.empty(INPUT_DIM)
    for b in range(states.shape[0]):
        attitude_torques_nb(states[b], att_ref[b, 0], att_ref[b, 1], att_ref[b, 2], gains, p, u_low, u_high, u)
        out[b] = u[1:4]


@njit(**_JIT)
def _closed_loop_kernel(states, u_trans, psi_ref, gains, p, pn, u_low, u_high, wind, noise, h, n_sub, out, u_mean):
    k = np.empty((5, STATE_DIM))
    s = np.empty(STATE_DIM)
    u = np.empty(INPUT_DIM)
    for b in range(states.shape[0]):
        s[:] = states[b]
        ux, uy = cap_tilt_nb(u_trans[b, 1], u_trans[b, 2], gains[6])
        ref_phi, ref_theta = tilt_from_translational(ux, uy, psi_ref[b])
        u[0] = u_trans[b, 0]
        u_mean[b] = 0.0
        for i in range(n_sub):
            attitude_torques_nb(s, ref_phi, ref_theta, psi_ref[b], gains, pn, u_low, u_high, u)
            dynamics.rk4_nb(s, u, p, wind[b], h, s, k)
            if noise.shape[1] > 0:
                dynamics.add_noise_nb(s, noise[b, i])
            for j in range(INPUT_DIM):
                u_mean[b, j] += u[j] / n_sub
        out[b] = s


def attitude_torques(
    state: np.ndarray,
    attitude_ref_rad: np.ndarray,
    params: QuadParams,
    limits: Limits,
    gains: AttitudeGains = AttitudeGains(),
) -> np.ndarray:
    """PD torques ``[U2, U3, U4] (..., 3)`` for ``state (..., 12)`` and ``(..., 3)`` references,
    scaled by the nominal inertia of ``params`` and clipped to ``limits``."""
    state = np.asarray(state, dtype=np.float64)
    batch = state.shape[:-1]
    ref = np.ascontiguousarray(np.broadcast_to(attitude_ref_rad, batch + (3,)), dtype=np.float64).reshape(-1, 3)
    out = np.empty((ref.shape[0], 3))
    _torque_kernel(state.reshape(-1, STATE_DIM), ref, gains.vector(), pack(params), limits.u_low, limits.u_high, out)
    return out.reshape(batch + (3,))


def step_translational(
    state: np.ndarray,
    u_translational: np.ndarray,
    psi_ref_rad: np.ndarray | float,
    plant: np.ndarray,
    nominal: QuadParams,
    limits: Limits,
    dt_s: float,
    n_substeps: int,
    gains: AttitudeGains = AttitudeGains(),
    wind_mps: np.ndarray | None = None,
    noise: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Advance ``state (..., 12)`` over ``dt_s`` with ``[U1, u_x, u_y] (..., 3)`` held and the
    attitude loop closed at every substep (same RK4 and noise as ``dynamics.step``).

    ``plant`` is the packed plant vector (``params.pack``); the controller scales its
    torques with the ``nominal`` parameters. Returns the new state and the mean applied
    ``[U1..U4] (..., 4)`` over the period.
    """
    state = np.asarray(state, dtype=np.float64)
    batch = state.shape[:-1]
    w, nz = dynamics.flat_disturbances(batch, n_substeps, wind_mps, noise)
    n = len(w)
    ut = dynamics._flat(u_translational, batch, 3)
    psi = np.ascontiguousarray(np.broadcast_to(psi_ref_rad, batch), dtype=np.float64).reshape(n)
    out = np.empty((n, STATE_DIM))
    u_mean = np.empty((n, INPUT_DIM))
    _closed_loop_kernel(
        dynamics._flat(state, batch, STATE_DIM), ut, psi, gains.vector(), plant, pack(nominal),
        limits.u_low, limits.u_high, w, nz, dt_s / n_substeps, n_substeps, out, u_mean,
    )
    return out.reshape(batch + (STATE_DIM,)), u_mean.reshape(batch + (INPUT_DIM,))
