"""The speed reference of the benchmarks: a bare numba RK4 of the same quadrotor model.

Written independently of the package, as plainly as a compiled RK4 gets: the 12 states
in scalar locals, the model of ``quad_formation_env.dynamics`` with the plant effects
(drag on the air-relative velocity, rotor gyroscopic term, the wind held), the
velocity noise added after each substep from a pre-drawn array. It does not draw random
numbers, evaluate rewards or build observations: what is left when everything but the
physics is free. ``tests/unit/test_env_benchmark.py`` checks it matches ``dynamics.step``.
"""

from __future__ import annotations

import math
import time

import numpy as np
from numba import njit


@njit(inline="always", cache=True)
def _f(x1, x3, x5, x6, x7, x8, x9, x10, x11, u1, u2, u3, u4, p, wx, wy, wz, om):
    cph, sph, cth, sth, cps, sps = math.cos(x6), math.sin(x6), math.cos(x8), math.sin(x8), math.cos(x10), math.sin(x10)
    m = p[0]
    return (x1, ((cph * sth * cps + sph * sps) * u1 - p[8] * (x1 - wx)) / m,
            x3, ((cph * sth * sps - sph * cps) * u1 - p[9] * (x3 - wy)) / m,
            x5, ((cph * cth) * u1 - p[10] * (x5 - wz)) / m - p[7],
            x7, (x9 * x11 * (p[3] - p[4]) + p[1] * u2 - p[11] * x7 - p[14] * om * x9) / p[2],
            x9, (x7 * x11 * (p[4] - p[2]) + p[1] * u3 - p[12] * x9 + p[14] * om * x7) / p[3],
            x11, (x7 * x9 * (p[2] - p[3]) + u4 - p[13] * x11) / p[4])


@njit(cache=True)
def bare_rk4(states, u, p, wind, noise, h, n_sub, out):
    """states (B, 12), u (B, 4), packed p, wind (B, 3), noise (B, n_sub, 6) -> out (B, 12)."""
    for b in range(states.shape[0]):
        x = [states[b, j] for j in range(12)]
        x0, x1, x2, x3, x4, x5, x6, x7, x8, x9, x10, x11 = x
        u1, u2, u3, u4 = u[b, 0], u[b, 1], u[b, 2], u[b, 3]
        wx, wy, wz = wind[b, 0], wind[b, 1], wind[b, 2]
        s, e = u1 / p[5], u4 / p[6]
        w24, w13, d2, d3 = 0.25 * (s + e), 0.25 * (s - e), 0.5 * u2 / p[5], 0.5 * u3 / p[5]
        om = (math.sqrt(max(w24 - d2, 0.0)) + math.sqrt(max(w24 + d2, 0.0))
              - math.sqrt(max(w13 - d3, 0.0)) - math.sqrt(max(w13 + d3, 0.0)))
        a = 0.5 * h
        c = h / 6.0
        for i in range(n_sub):
            k1 = _f(x1, x3, x5, x6, x7, x8, x9, x10, x11, u1, u2, u3, u4, p, wx, wy, wz, om)
            k2 = _f(x1 + a * k1[1], x3 + a * k1[3], x5 + a * k1[5], x6 + a * k1[6], x7 + a * k1[7], x8 + a * k1[8],
                    x9 + a * k1[9], x10 + a * k1[10], x11 + a * k1[11], u1, u2, u3, u4, p, wx, wy, wz, om)
            k3 = _f(x1 + a * k2[1], x3 + a * k2[3], x5 + a * k2[5], x6 + a * k2[6], x7 + a * k2[7], x8 + a * k2[8],
                    x9 + a * k2[9], x10 + a * k2[10], x11 + a * k2[11], u1, u2, u3, u4, p, wx, wy, wz, om)
            k4 = _f(x1 + h * k3[1], x3 + h * k3[3], x5 + h * k3[5], x6 + h * k3[6], x7 + h * k3[7], x8 + h * k3[8],
                    x9 + h * k3[9], x10 + h * k3[10], x11 + h * k3[11], u1, u2, u3, u4, p, wx, wy, wz, om)
            x0 += c * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
            x1 += c * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]) + noise[b, i, 0]
            x2 += c * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
            x3 += c * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]) + noise[b, i, 1]
            x4 += c * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4])
            x5 += c * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5]) + noise[b, i, 2]
            x6 += c * (k1[6] + 2.0 * k2[6] + 2.0 * k3[6] + k4[6])
            x7 += c * (k1[7] + 2.0 * k2[7] + 2.0 * k3[7] + k4[7]) + noise[b, i, 3]
            x8 += c * (k1[8] + 2.0 * k2[8] + 2.0 * k3[8] + k4[8])
            x9 += c * (k1[9] + 2.0 * k2[9] + 2.0 * k3[9] + k4[9]) + noise[b, i, 4]
            x10 += c * (k1[10] + 2.0 * k2[10] + 2.0 * k3[10] + k4[10])
            x11 += c * (k1[11] + 2.0 * k2[11] + 2.0 * k3[11] + k4[11]) + noise[b, i, 5]
        out[b, 0], out[b, 1], out[b, 2], out[b, 3], out[b, 4], out[b, 5] = x0, x1, x2, x3, x4, x5
        out[b, 6], out[b, 7], out[b, 8], out[b, 9], out[b, 10], out[b, 11] = x6, x7, x8, x9, x10, x11


def problem(config, n_quads: int, seed: int = 0) -> tuple:
    """A batch near hover of the config's plant: (states, u, p, wind (B, 3), noise (B, n_sub, 6), h, n_sub)."""
    from quad_formation_env.params import pack

    rng = np.random.default_rng(seed)
    states = np.zeros((n_quads, 12))
    states[:, [0, 2, 4]] = rng.uniform(-5, 5, (n_quads, 3))
    states[:, [6, 8, 10]] = rng.uniform(-0.2, 0.2, (n_quads, 3))
    u = np.tile([config.params.hover_thrust_n, 0.0, 0.0, 0.0], (n_quads, 1)) + rng.normal(0, 0.05, (n_quads, 4))
    wind = rng.normal(0, 1, (n_quads, 3))
    noise = rng.normal(0, 0.02, (n_quads, config.n_substeps, 6))
    return states, u, pack(config.params, config.effects), wind, noise, 1.0 / config.physics_hz, config.n_substeps


def cpu_seconds(fn, n_calls: int) -> float:
    """Process CPU seconds of ``n_calls`` calls of ``fn``."""
    c0 = time.process_time()
    for _ in range(n_calls):
        fn()
    return time.process_time() - c0
