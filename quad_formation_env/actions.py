"""The per-agent action box of each action mode, and normalized <-> physical actions."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .jit import JIT
from .state import INPUT_DIM, INPUT_NAMES

TRANSLATIONAL_NAMES = ("U1", "u_x", "u_y")


def action_bounds(config) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    """(low (A,), high (A,), component names) of the per-agent action box in physical units."""
    lim = config.limits
    if config.action_mode == "thrust_torque":
        return lim.u_low.astype(np.float64), lim.u_high.astype(np.float64), INPUT_NAMES
    low = np.array([lim.u1_n[0], -1.0, -1.0])
    high = np.array([lim.u1_n[1], 1.0, 1.0])
    return low, high, TRANSLATIONAL_NAMES


def from_normalized(a: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Normalized actions ``(..., A)`` in [-1, 1] -> physical ``mid + half * clip(a, -1, 1)``
    (``mid, half`` of the box ``[low, high]``), float64. Non-finite entries pass through
    unchanged, so the core's finiteness check names them instead of the clip hiding an inf."""
    a = np.asarray(a, dtype=np.float64)
    phys = (high + low) / 2 + (high - low) / 2 * np.clip(a, -1.0, 1.0)
    bad = ~np.isfinite(a)
    if bad.any():
        phys[bad] = a[bad]
    return phys


@njit(inline="always", **JIT)
def from_normalized_nb(x, low, high):
    """Compiled twin of ``from_normalized`` for one component ``x`` of the box ``[low, high]``."""
    if not math.isfinite(x):
        return x
    return (high + low) / 2 + (high - low) / 2 * min(max(x, -1.0), 1.0)


def hover_action(config) -> np.ndarray:
    """(A,) the nominal hover command (``U1 = m g``, no torque / no tilt): the 'previous action' at reset."""
    a = np.zeros(INPUT_DIM if config.action_mode == "thrust_torque" else 3)
    a[0] = config.params.hover_thrust_n
    return a
