"""Excitation for identification data: ``DitheredPID``.

The cascaded PID with a random-telegraph dither, drawn from its own generator (never from the env's
noise stream), on thrust, tilt set points and torques, and open-loop segments whose inputs do not
react to the noise inside them. ``agents.lab.datagen`` flies it.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from agents.pid import GAIN_SETS, CascadedPID, attitude_pid
from quad_formation_env.dynamics import tilt_from_translational
from quad_formation_env.state import ATTITUDE, RATES

OPEN_START_TILT_RAD = 0.4
OPEN_START_RATE_RADPS = 0.8
"""An open-loop segment starts only if |phi|, |theta| and every rate are within these at its first sample."""
OPEN_ABORT_TILT_RAD = 0.9
"""A segment ends early (the PID takes over) once |phi| or |theta| exceeds this."""
ATTITUDE_RATE_IDX = [*ATTITUDE, *RATES]
"""State columns read by the open-loop rule: angles then rates."""


class DitheredPID(CascadedPID):
    """``CascadedPID`` (hierarchy "paper") plus noise-independent excitation, for identification data.

    Per control period a random-telegraph (PRBS-like) level ``+-1`` per channel, each held
    ``U{1..dither_max_hold}`` periods, scaled by ``amplitudes`` ``(6,)`` = ``[U1 N, phi_c rad,
    theta_c rad, U2, U3, U4 N m]``, is added to the thrust, to the tilt set points (clipped to the
    tilt cap) and to the torques. Every ``open_loop_every`` periods an open-loop segment of
    ``open_loop_periods`` starts if the attitude is calm (``OPEN_START_*``): the PID acts in its
    first period, then U1 is held, the torques are zero (integrators frozen) and only the dither
    varies; past ``OPEN_ABORT_TILT_RAD`` the PID takes over again. The dither comes from its own
    generator (``dither_seed``), never from the env's noise stream. ``log`` holds, per step,
    the dither applied ``(6,)`` and whether the step is inside an open-loop segment.
    """

    name = "pid_dithered"

    def __init__(self, config, data: Any, dither_seed: int) -> None:
        """``data``: the ``datagen.DataConfig`` (gains, tilt cap, dither and open-loop settings)."""
        pos = GAIN_SETS[data.gains].position
        if data.max_tilt_rad is not None:
            pos = dataclasses.replace(pos, max_tilt_rad=data.max_tilt_rad)
        self.data, self.dither_seed = data, int(dither_seed)
        f, lim, p = data.dither_fraction, config.limits, config.params
        inertia = np.array([p.ixx / p.arm_m, p.iyy / p.arm_m, p.izz])  # torque per unit angular acceleration
        self.amplitudes = f * np.array([0.5 * p.mass_kg * p.gravity_mps2, pos.max_tilt_rad, pos.max_tilt_rad,
                                        *(inertia * lim.rate_radps / config.control_dt_s)])
        if data.dither == "none":
            self.amplitudes[:] = 0.0
        super().__init__(config, hierarchy="paper", gains=data.gains, position_gains=pos)

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self._rng = np.random.default_rng(self.dither_seed)
        self._level, self._left = np.zeros(6), np.zeros(6, dtype=int)
        self._k, self._held_u1, self._open = 0, None, False
        self.log: dict[str, list] = {"dither": [], "open_loop": []}

    def _dither(self) -> np.ndarray:
        signs = self._rng.choice((-1.0, 1.0), 6)  # drawn every step: the stream does not depend on the holds
        holds = self._rng.integers(1, self.data.dither_max_hold + 1, 6)
        fresh = self._left <= 0
        self._level = np.where(fresh, signs, self._level)
        self._left = np.where(fresh, holds, self._left) - 1
        return self._level * self.amplitudes

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        d = self._dither()
        every, n_open = self.data.open_loop_every, self.data.open_loop_periods
        phase = self._k % every if every else -1
        self._k += 1
        obs, live = self.stack_observations(observations, self.config.agents)
        if not live:
            return {}
        att = obs[:, self._slices["state"]][:, ATTITUDE_RATE_IDX]
        if phase == 0 and self._k > every:  # start only from a calm state (a choice on x(k0): no bias)
            self._open = bool(np.all(np.abs(att[:, :2]) <= OPEN_START_TILT_RAD)
                              and np.all(np.abs(att[:, 3:]) <= OPEN_START_RATE_RADPS))
        elif phase < 0 or phase >= n_open or np.any(np.abs(att[:, :2]) > OPEN_ABORT_TILT_RAD):
            self._open = False
        if self._open and phase > 0:
            u1, torques = self._held_u1, np.zeros((len(live), 3))
        else:
            obs, u_trans, live, idx = self._outer(observations)
            state = self._part(obs, "state")
            psi_r = self._part(obs, "attitude_ref")[:, 2]
            cap = self.position_gains.max_tilt_rad
            phi_c, theta_c = tilt_from_translational(u_trans[:, 1], u_trans[:, 2], psi_r)
            cmd = np.column_stack([np.clip(phi_c + d[1], -cap, cap), np.clip(theta_c + d[2], -cap, cap), psi_r])
            torques, self.attitude_integral[idx] = attitude_pid(state, cmd, self.attitude_integral[idx],
                                                                self.attitude_gains, self.config)
            u1 = u_trans[:, 0]
            self._held_u1 = u1
        self.log["dither"].append(d.copy())
        self.log["open_loop"].append(self._open)
        return self._pack(live, np.column_stack([u1 + d[0], torques + d[3:]]))
