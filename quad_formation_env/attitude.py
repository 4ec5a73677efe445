"""The built-in attitude controller of the ``translational`` action mode.

In the ``translational`` action mode the agent commands ``[U1, u_x, u_y]``; this
module closes the rotational loop at the physics rate: eq. (1) inverted with the
reference yaw ``psi_r`` (``dynamics.tilt_from_translational``) gives ``phi_r, theta_r``, and a
PD law on the Euler angles gives ``U2..U4``, clipped to Table 2. The PID agent reuses
``attitude_torques``. The gains are ``params.AttitudeGains``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import dynamics
from .jit import JIT, LEAF, inner
from .params import P_ARM, P_IXX, P_IYY, P_IZZ, AttitudeGains, Limits, QuadParams, pack
from .state import INPUT_DIM, PHI, PHIDOT, PSI, PSIDOT, STATE_DIM, THETA, THETADOT, wrap_angle_nb

DEFAULT_GAINS = AttitudeGains()
"""The env's default attitude-loop gains (``EnvConfig.attitude_gains``)."""


@njit(inline="always", **JIT)
def attitude_torques3_nb(s, ref_phi, ref_theta, ref_psi, gains, pn, u_low, u_high):
    """PD torques (U2, U3, U4) [N m] for one quad: s a (12,) state or 12-tuple, pn packed nominal parameters.

    The angle errors are clamped to ``gains[7:10]`` (``AttitudeGains.max_rate_radps``; inf: none)."""
    e_phi = min(max(ref_phi - s[PHI], -gains[7]), gains[7])
    e_theta = min(max(ref_theta - s[THETA], -gains[8]), gains[8])
    e_psi = min(max(wrap_angle_nb(ref_psi - s[PSI]), -gains[9]), gains[9])
    a_phi = gains[0] * e_phi - gains[3] * s[PHIDOT]
    a_theta = gains[1] * e_theta - gains[4] * s[THETADOT]
    a_psi = gains[2] * e_psi - gains[5] * s[PSIDOT]
    return (min(max(a_phi * pn[P_IXX] / pn[P_ARM], u_low[1]), u_high[1]),
            min(max(a_theta * pn[P_IYY] / pn[P_ARM], u_low[2]), u_high[2]),
            min(max(a_psi * pn[P_IZZ], u_low[3]), u_high[3]))


@inner
def attitude_torques_nb(s, ref_phi, ref_theta, ref_psi, gains, pn, u_low, u_high, out):
    """PD torques for one quad: s (12,) state, pn packed nominal parameters; writes U2..U4 into out[1:4]."""
    out[1], out[2], out[3] = attitude_torques3_nb(s, ref_phi, ref_theta, ref_psi, gains, pn, u_low, u_high)


@inner
def cap_tilt_nb(ux, uy, max_tilt):
    """Scale (u_x, u_y) so the commanded tilt stays within max_tilt."""
    norm = math.sqrt(ux * ux + uy * uy)
    cap = math.sin(max_tilt)
    if norm > cap:
        return ux * cap / norm, uy * cap / norm
    return ux, uy


@njit(**JIT)
def _torque_kernel(states, att_ref, gains, p, u_low, u_high, out):
    u = np.empty(INPUT_DIM)
    for b in range(states.shape[0]):
        attitude_torques_nb(states[b], att_ref[b, 0], att_ref[b, 1], att_ref[b, 2], gains, p, u_low, u_high, u)
        for j in range(3):  # not out[b] = u[1:4]: a slice assignment compiles numba's shape-error formatting
            out[b, j] = u[1 + j]


@njit(**LEAF)
def closed_loop_quad_nb(x, u_trans, psi_ref, gains, p, pn, u_low, u_high, wind, noise, h, n_sub, out, u_mean):
    """One quad over one control period in translational mode: x (12,) -> out (12,); [U1, u_x, u_y]
    held, the attitude loop closed at every substep; wind (n_sub, 3), noise (n_sub, 6) or (0, 6)
    as ``dynamics.zoh_quad_nb``; u_mean (4,) gets the mean applied [U1..U4]."""
    s = dynamics.load12_nb(x)
    ux, uy = cap_tilt_nb(u_trans[1], u_trans[2], gains[6])
    ref_phi, ref_theta = dynamics.tilt_from_translational_nb(ux, uy, psi_ref)
    u1 = u_trans[0]
    noisy = noise.shape[0] > 0
    m1 = m2 = m3 = m4 = 0.0
    for i in range(n_sub):
        u2, u3, u4 = attitude_torques3_nb(s, ref_phi, ref_theta, psi_ref, gains, pn, u_low, u_high)
        om = dynamics.gyro_speed_nb(u1, u2, u3, u4, p)
        s = dynamics.rk4_12_nb(s, u1, u2, u3, u4, om, p, wind[i, 0], wind[i, 1], wind[i, 2], h)
        if noisy:
            s = dynamics.add_noise12_nb(s, noise, i)
        m1 += u1 / n_sub
        m2 += u2 / n_sub
        m3 += u3 / n_sub
        m4 += u4 / n_sub
    dynamics.store12_nb(s, out)
    u_mean[0], u_mean[1], u_mean[2], u_mean[3] = m1, m2, m3, m4


@njit(**JIT)
def _closed_loop_kernel(states, u_trans, psi_ref, gains, p, pn, u_low, u_high, wind, noise, h, n_sub, out, u_mean):
    for b in range(states.shape[0]):
        closed_loop_quad_nb(states[b], u_trans[b], psi_ref[b], gains, p, pn, u_low, u_high, wind[b], noise[b], h,
                            n_sub, out[b], u_mean[b])


def attitude_torques(
    state: np.ndarray,
    attitude_ref_rad: np.ndarray,
    params: QuadParams,
    limits: Limits,
    gains: AttitudeGains = DEFAULT_GAINS,
) -> np.ndarray:
    """PD torques ``[U2, U3, U4] (..., 3)`` for ``state (..., 12)`` and ``(..., 3)`` references,
    scaled by the nominal inertia of ``params`` and clipped to ``limits``."""
    batch = np.shape(state)[:-1]
    args = _torque_args(state, attitude_ref_rad, params, limits, gains)
    _torque_kernel(*args)
    return args[-1].reshape(batch + (3,))


def _torque_args(state, attitude_ref_rad, params: QuadParams, limits: Limits, gains: AttitudeGains) -> tuple:
    batch = np.shape(state)[:-1]
    ref = dynamics.flat_batch(attitude_ref_rad, batch, 3)
    return (dynamics.flat_batch(state, batch, STATE_DIM), ref, gains.vector(), pack(params),
            dynamics.writable(limits.u_low), dynamics.writable(limits.u_high), np.empty((ref.shape[0], 3)))


def torque_specs() -> list[tuple]:
    """``[(dispatcher, args)]`` of ``attitude_torques``' kernel (``quad_formation_env.warmup``)."""
    return [(_torque_kernel, _torque_args(np.zeros(STATE_DIM), np.zeros(3), QuadParams(), Limits(), DEFAULT_GAINS))]


def step_translational(
    state: np.ndarray,
    u_translational: np.ndarray,
    psi_ref_rad: np.ndarray | float,
    plant: np.ndarray,
    nominal: QuadParams,
    limits: Limits,
    dt_s: float,
    n_substeps: int,
    gains: AttitudeGains = DEFAULT_GAINS,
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
    ut = dynamics.flat_batch(u_translational, batch, 3)
    psi = dynamics.writable(psi_ref_rad, batch).reshape(n)
    out = np.empty((n, STATE_DIM))
    u_mean = np.empty((n, INPUT_DIM))
    _closed_loop_kernel(
        dynamics.flat_batch(state, batch, STATE_DIM), ut, psi, gains.vector(), plant, pack(nominal),
        dynamics.writable(limits.u_low), dynamics.writable(limits.u_high), w, nz, dt_s / n_substeps, n_substeps, out,
        u_mean,
    )
    return out.reshape(batch + (STATE_DIM,)), u_mean.reshape(batch + (INPUT_DIM,))
