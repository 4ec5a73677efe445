"""Seeded disturbances as common random numbers: white noise on the velocities and the wind gust.

White noise (the paper's section 7.2; see Physics and disturbances,
docs/environment/physics.md): over one reference period ``T`` each velocity component gets a
zero-mean Gaussian increment of std ``sigma``; a physics substep of length ``h`` gets std ``sigma * sqrt(h / T)``,
so statistics do not depend on the physics rate. Independent per agent.

Wind: the ``PlantEffects`` steady mean plus an Ornstein-Uhlenbeck gust of stationary
std ``gust_std_mps`` and correlation time ``gust_tau_s``, shared by the swarm (one air
mass), advanced exactly on the physics-substep grid and held over each substep.

Streams. Each episode of a swarm has one 64-bit ``key`` (drawn from the swarm's
``numpy.random.Generator`` at reset). Every Gaussian is a pure function of ``(key,
stream, n)``: stream ``q < N`` is quad q's white noise, component c of substep t at
``n = 8 t + c``; the gust stream draws its stationary start at ``n = 0, 1, 2`` and
the kick of substep t at ``n = 4 (t + 1) + c``. ``t`` counts physics substeps since
reset. The uniform bits are SplitMix64 (``mix64(stream_key + (n + 1) * GAMMA)``,
Steele et al. 2014), turned into a normal by a 256-layer ziggurat (Marsaglia and
Tsang 2000) whose rare rejections rehash the same bits. So a seed gives the same
realization at any control rate, any batch size, any thread count and in any order
of evaluation (tests check all four).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import int64, njit, uint64

from .jit import JIT, LEAF, inner
from .params import Disturbance, PlantEffects

GAMMA = np.uint64(0x9E3779B97F4A7C15)
_M1, _M2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)
_SALT = np.uint64(0xD1B54A32D192ED03)
_MASK52 = np.uint64((1 << 52) - 1)
GUST_STREAM = -1
"""Stream index of the swarm's gust (quads use 0 .. N-1)."""


def _ziggurat_tables() -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Layer x-edges of the 256-layer ziggurat: accept bound k (int), width w, density f."""
    r, v = 3.6541528853610088, 0.00492867323399
    f = lambda x: math.exp(-0.5 * x * x)  # noqa: E731
    x = [v / f(r), r] + [0.0] * 255
    for i in range(1, 255):
        x[i + 1] = math.sqrt(-2.0 * math.log(f(x[i]) + v / x[i]))
    k = np.array([int(2.0**52 * x[i + 1] / x[i]) for i in range(256)], dtype=np.int64)
    w = np.array([x[i] / 2.0**52 for i in range(256)])
    fx = np.array([0.0] + [f(x[i]) for i in range(1, 256)] + [1.0])
    return k, w, fx, r


_ZK, _ZW, _ZF, _ZR = _ziggurat_tables()


@inner
def mix64(z):
    """SplitMix64 finalizer of a uint64."""
    z = (z ^ (z >> uint64(30))) * _M1
    z = (z ^ (z >> uint64(27))) * _M2
    return z ^ (z >> uint64(31))


@inner
def _uniform(z):
    """(0, 1) double from the top 53 bits."""
    return (float(int64(z >> uint64(11))) + 0.5) * (1.0 / 9007199254740992.0)


@inner
def _layer_draw(z):
    """Ziggurat layer ``i`` (low 8 bits), 52-bit magnitude ``rabs`` and signed candidate ``x`` of ``z``."""
    i = int64(z & uint64(0xFF))
    rabs = int64((z >> uint64(9)) & _MASK52)
    x = float(rabs) * _ZW[i]
    if (z >> uint64(8)) & uint64(1):
        x = -x
    return i, rabs, x


@inner
def _normal_slow(z, i, x):
    """Ziggurat wedge / tail tests (about 1 % of draws); rehashes z for fresh bits."""
    while True:
        if i == 0:
            while True:
                z = mix64(z ^ _SALT)
                xx = -math.log(_uniform(z)) / _ZR
                z = mix64(z ^ _SALT)
                if -2.0 * math.log(_uniform(z)) > xx * xx:
                    return _ZR + xx if x > 0 else -(_ZR + xx)
        z = mix64(z ^ _SALT)
        if _ZF[i] + _uniform(z) * (_ZF[i + 1] - _ZF[i]) < math.exp(-0.5 * x * x):
            return x
        z = mix64(z ^ _SALT)
        i, rabs, x = _layer_draw(z)
        if rabs < _ZK[i]:
            return x


@njit(inline="always", **JIT)
def normal_nb(key, n):
    """Standard normal number n of the stream with key ``key`` (both uint64 / int)."""
    z = mix64(key + (uint64(n) + uint64(1)) * GAMMA)
    i, rabs, x = _layer_draw(z)
    if rabs < _ZK[i]:
        return x
    return _normal_slow(z, i, x)


@njit(inline="always", **JIT)
def stream_key_nb(key, stream):
    """Key of stream ``stream`` (quad index, or ``GUST_STREAM``) of an episode key."""
    return mix64(key ^ mix64(uint64(int64(stream) + int64(2)) * _SALT))


class DisturbanceSpec(NamedTuple):
    """What the compiled kernels need (``spec(...)``): noise std per substep (6,), wind
    mean (3,), gust std, per-substep decay ``a = exp(-h / tau)`` and kick std
    ``std sqrt(1 - a^2)``, and whether there is noise / gust at all. The kernels take these
    fields one by one (``realize_nb``), so any bundle with the same fields works (``core.Consts``)."""

    scale: np.ndarray
    wind_mean: np.ndarray
    gust_std: float
    gust_decay: float
    gust_kick: float
    noisy: bool
    gusty: bool


def noise_scale(disturbance: Disturbance, substep_s: float) -> np.ndarray:
    """(6,) per-substep std of the increments ``[xdot, ydot, zdot, phidot, thetadot, psidot]``."""
    if not disturbance.enabled:
        return np.zeros(6)
    root = math.sqrt(substep_s / disturbance.period_s)
    return np.repeat([disturbance.translational_mps * root, disturbance.rotational_radps * root], 3)


def white_noise_rms(sigma: float, period_s: float, dt_s: float, n_substeps: int, horizon: int) -> np.ndarray:
    """``(horizon, 2)`` RMS effect of the white noise ``j = 1 .. horizon`` control periods ahead:
    ``[:, 0]`` on the integrated output (position or angle), ``[:, 1]`` on the velocity.

    One increment of variance ``sigma^2 h / period_s`` is added to the velocity after each physics
    substep ``h = dt_s / n_substeps`` (``realize``); ``N = j n_substeps`` substeps ahead the
    velocity has variance ``sigma^2 N h / period_s`` and the output ``sigma^2 h^3 / period_s sum_{m<N} m^2``
    (``-> sigma^2 t^3 / (3 period_s)``). The floor under which no causal prediction of the plant can go.
    """
    h = dt_s / n_substeps
    n = n_substeps * np.arange(1, horizon + 1)
    var_rate = sigma**2 / period_s
    return np.column_stack([np.sqrt(var_rate * h**3 * (n - 1) * n * (2 * n - 1) / 6.0), np.sqrt(var_rate * h * n)])


def spec(disturbance: Disturbance, effects: PlantEffects, substep_s: float) -> DisturbanceSpec:
    """The ``DisturbanceSpec`` of a physics substep of ``substep_s`` seconds."""
    scale = noise_scale(disturbance, substep_s)
    decay = math.exp(-substep_s / effects.gust_tau_s)
    std = float(effects.gust_std_mps)
    return DisturbanceSpec(scale, np.array(effects.wind_mean_mps, dtype=np.float64), std, decay,
                           std * math.sqrt(1.0 - decay * decay), bool(np.any(scale > 0)), std > 0)


@inner
def initial_gust_nb(key, gust_std, gusty, gust):
    """Stationary gust start of an episode into gust (3,) (``DisturbanceSpec`` fields ``gust_std``, ``gusty``)."""
    g = stream_key_nb(key, GUST_STREAM)
    for c in range(3):
        gust[c] = gust_std * normal_nb(g, c) if gusty else 0.0


@inner
def realize_nb(key, t0, n_sub, n_quads, scale, wind_mean, gust_decay, gust_kick, noisy, gusty, gust, wind, noise):
    """Disturbances of substeps t0 .. t0 + n_sub - 1 of one swarm.

    Writes wind (n_sub, 3) [m/s] held over each substep and, when ``noisy``,
    noise (n_quads, n_sub, 6) velocity increments; advances gust (3,) in place. The other
    arguments are the ``DisturbanceSpec`` fields of the same names, passed one by one: a bundle
    argument (``core.Consts`` has ~30 fields) is flattened into one machine-code parameter per
    array field, which makes every caller's and this function's code larger to compile."""
    g = stream_key_nb(key, GUST_STREAM)
    for i in range(n_sub):
        for c in range(3):
            wind[i, c] = wind_mean[c] + gust[c]
            if gusty:
                gust[c] = gust_decay * gust[c] + gust_kick * normal_nb(g, 4 * (t0 + i + 1) + c)
    if noisy:
        for q in range(n_quads):
            qk = stream_key_nb(key, q)
            for i in range(n_sub):
                base = 8 * (t0 + i)
                for c in range(6):
                    noise[q, i, c] = scale[c] * normal_nb(qk, base + c)


def episode_key(rng: np.random.Generator) -> int:
    """Draw an episode's disturbance key (one 64-bit integer) from a generator.

    For PCG64 (``gymnasium.utils.seeding``'s) the raw 64-bit output is the same draw as
    ``rng.integers(0, 2**64, dtype=np.uint64)`` (numpy's full-range path), 6x cheaper."""
    if type(rng.bit_generator) is np.random.PCG64:
        return int(rng.bit_generator.random_raw())
    return int(rng.integers(0, 2**64, dtype=np.uint64))


def realize(key: int, dist: DisturbanceSpec, n_quads: int, t0: int, n_sub: int,
            gust: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The disturbances of substeps ``t0 .. t0 + n_sub - 1`` of an episode (numpy front end).

    Args:
        key: the episode key (``episode_key``); dist: ``spec(...)``; n_quads: N.
        gust: (3,) gust at substep t0; None: the episode's start (requires ``t0 == 0``).
    Returns:
        wind ``(n_sub, 3)`` [m/s], noise ``(n_quads, n_sub, 6)`` (zeros when disabled) and
        the gust (3,) after the last substep.
    """
    g = np.zeros(3)
    if gust is None and t0 != 0:
        raise ValueError(f"gust=None means the episode's start, so t0 must be 0, got {t0}")
    if gust is not None:
        g[:] = gust
    wind, noise = np.empty((n_sub, 3)), np.zeros((n_quads, n_sub, 6))
    _realize_kernel(np.uint64(key), gust is None, int(t0), int(n_sub), int(n_quads), dist, g, wind, noise)
    return wind, noise, g


@njit(**LEAF)
def _realize_kernel(key, start, t0, n_sub, n_quads, dist, gust, wind, noise):
    if start:
        initial_gust_nb(key, dist.gust_std, dist.gusty, gust)
    realize_nb(key, t0, n_sub, n_quads, dist.scale, dist.wind_mean, dist.gust_decay, dist.gust_kick, dist.noisy,
               dist.gusty, gust, wind, noise)
