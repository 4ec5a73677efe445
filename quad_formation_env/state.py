"""Named layout of the 12-dim quadrotor state and the 4-dim input (paper order).

``state: (..., 12)`` = ``x^zeta = [x, xdot, y, ydot, z, zdot]`` (0-5) followed by
``x^eta = [phi, phidot, theta, thetadot, psi, psidot]`` (6-11) [m, m/s, rad, rad/s].
``u: (..., 4)`` = ``[U1, U2, U3, U4]`` [N, N m, N m, N m].
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

STATE_DIM = 12
INPUT_DIM = 4

X, XDOT, Y, YDOT, Z, ZDOT = range(6)
PHI, PHIDOT, THETA, THETADOT, PSI, PSIDOT = range(6, 12)

TRANSLATIONAL = slice(0, 6)
"""x^zeta within the full state."""
ROTATIONAL = slice(6, 12)
"""x^eta within the full state."""

POSITION = [X, Y, Z]
"""Indices of y^zeta = (x, y, z)."""
VELOCITY = [XDOT, YDOT, ZDOT]
ATTITUDE = [PHI, THETA, PSI]
"""Indices of y^eta = (phi, theta, psi)."""
RATES = [PHIDOT, THETADOT, PSIDOT]

SUB_OUTPUT = [0, 2, 4]
"""Output indices within one 6-dim subsystem state (C^zeta = C^eta selects them)."""

U1, U2, U3, U4 = range(4)

STATE_NAMES = ("x", "xdot", "y", "ydot", "z", "zdot", "phi", "phidot", "theta", "thetadot", "psi", "psidot")
INPUT_NAMES = ("U1", "U2", "U3", "U4")


def wrap_angle(angle_rad):
    """``angle`` wrapped into ``[-pi, pi)`` [rad], scalars or arrays (numpy; ``wrap_angle_nb`` is
    the same function compiled for numba kernels)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


wrap_angle_nb = njit(cache=True, nogil=True, error_model="numpy")(wrap_angle)


def pack_state(
    position_m: np.ndarray,
    velocity_mps: np.ndarray | None = None,
    attitude_rad: np.ndarray | None = None,
    rates_radps: np.ndarray | None = None,
) -> np.ndarray:
    """Assemble ``(..., 12)`` states from ``(..., 3)`` parts (missing parts are zero).

    A helper for tests and examples; the env and the controllers index with the constants above."""
    position_m = np.asarray(position_m, dtype=float)
    out = np.zeros(position_m.shape[:-1] + (STATE_DIM,))
    out[..., POSITION] = position_m
    for idx, part in ((VELOCITY, velocity_mps), (ATTITUDE, attitude_rad), (RATES, rates_radps)):
        if part is not None:
            out[..., idx] = part
    return out
