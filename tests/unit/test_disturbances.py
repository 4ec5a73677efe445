"""Disturbances: statistics, the counter-based streams against a pure-Python oracle, and their
common-random-number properties (DESIGN section 4, fixed keys)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from quad_formation_env import disturbances as dist
from quad_formation_env.disturbances import episode_key, realize, spec
from quad_formation_env.params import Disturbance, PlantEffects

_U64 = (1 << 64) - 1
K, W, F, R = dist._ZK.tolist(), dist._ZW.tolist(), dist._ZF.tolist(), dist._ZR


def _mix(z: int) -> int:
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _U64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _U64
    return z ^ (z >> 31)


def _uniform(z: int) -> float:
    return ((z >> 11) + 0.5) / 2.0**53


def oracle_normal(key: int, n: int) -> float:
    """Plain-Python twin of ``normal_nb``: SplitMix64 position n of the stream, 256-layer ziggurat."""
    salt = 0xD1B54A32D192ED03
    z = _mix((key + (n + 1) * 0x9E3779B97F4A7C15) & _U64)
    first = True
    while True:
        if not first:
            z = _mix(z ^ salt)
        i, rabs = z & 0xFF, (z >> 9) & ((1 << 52) - 1)
        x = rabs * W[i] * (-1.0 if (z >> 8) & 1 else 1.0)
        if rabs < K[i]:
            return x
        first = False
        if i == 0:
            while True:
                z = _mix(z ^ salt)
                xx = -math.log(_uniform(z)) / R
                z = _mix(z ^ salt)
                if -2.0 * math.log(_uniform(z)) > xx * xx:
                    return R + xx if x > 0 else -(R + xx)
        z = _mix(z ^ salt)
        if F[i] + _uniform(z) * (F[i + 1] - F[i]) < math.exp(-0.5 * x * x):
            return x


@njit
def _draws(key, n0, n):
    out = np.empty(n)
    for j in range(n):
        out[j] = dist.normal_nb(key, n0 + j)
    return out


def test_compiled_normals_equal_the_python_oracle():
    key = 0x1234_5678_9ABC_DEF1
    got = _draws(np.uint64(key), 0, 20000)
    want = np.array([oracle_normal(key, n) for n in range(20000)])
    assert np.array_equal(got, want)
    # the wedge and tail paths (about 1 % of draws) are part of the comparison
    assert np.sum(np.abs(want) > R) >= 1 and len(np.unique(want)) == len(want)


def test_normals_are_standard_gaussian():
    from scipy import stats

    x = _draws(np.uint64(7), 0, 400_000)
    assert abs(x.mean()) < 0.01 and abs(x.std() - 1.0) < 0.01
    assert stats.kstest(x, "norm").pvalue > 1e-3
    for a in (1.0, 2.0, 3.0):  # tail frequencies within 5 standard errors
        p = 2 * stats.norm.sf(a)
        assert abs(np.mean(np.abs(x) > a) - p) < 5 * math.sqrt(p * (1 - p) / len(x))


def test_per_substep_std_scales_with_sqrt_h():
    d = Disturbance()
    s = dist.noise_scale(d, 0.01)
    np.testing.assert_allclose(s, [0.5 * 0.2] * 3 + [0.3 * 0.2] * 3)  # sqrt(0.01 / 0.25) = 0.2
    assert np.all(dist.noise_scale(Disturbance(enabled=False), 0.01) == 0)


@pytest.mark.parametrize("h", [0.01, 0.25])
def test_increment_per_period_has_the_specified_std(h):
    n_sub = round(0.25 / h)
    sp = spec(Disturbance(), PlantEffects(), h)
    draws = np.stack([realize(k, sp, 5, 0, n_sub)[1].sum(axis=1) for k in range(2000)])  # (2000, 5, 6)
    std = draws.reshape(-1, 6).std(axis=0)
    # 10,000 samples per component: the std estimate has a relative error ~ 1 / sqrt(2 * 1e4) = 0.7 %
    np.testing.assert_allclose(std, [0.5] * 3 + [0.3] * 3, rtol=0.03)
    assert np.all(np.abs(draws.reshape(-1, 6).mean(axis=0)) < 0.02)


def test_increments_are_independent_across_agents_substeps_and_keys():
    sp = spec(Disturbance(), PlantEffects(), 0.05)
    x = np.stack([realize(k, sp, 4, 0, 5)[1] for k in range(1500)])  # (keys, 4, 5, 6)
    flat = x.reshape(len(x), -1)  # every agent, substep and component
    corr = np.corrcoef(flat.T)
    assert np.max(np.abs(corr[~np.eye(len(corr), dtype=bool)])) < 0.12
    later = np.stack([realize(k, sp, 4, 5, 5, np.zeros(3))[1] for k in range(1500)]).reshape(1500, -1)
    cross = np.corrcoef(flat.T, later.T)[: flat.shape[1], flat.shape[1]:]
    assert np.max(np.abs(cross)) < 0.12


def test_gust_is_stationary_ou_with_the_specified_std():
    effects = PlantEffects(wind_mean_mps=(1.0, -2.0, 0.0), gust_std_mps=0.8, gust_tau_s=2.0)
    sp = spec(Disturbance(enabled=False), effects, 0.25)
    winds = np.stack([realize(k, sp, 3, 0, 60)[0] for k in range(400)])  # (400 keys, 60 substeps, 3)
    np.testing.assert_allclose(winds.mean(axis=(0, 1)), [1.0, -2.0, 0.0], atol=0.06)
    np.testing.assert_allclose(winds.std(axis=(0, 1)), 0.8, rtol=0.05)
    c = winds - winds.mean((0, 1))
    lag1 = np.mean(c[:, 1:] * c[:, :-1]) / winds.var((0, 1)).mean()
    assert lag1 == pytest.approx(math.exp(-0.25 / 2.0), abs=0.03)
    noise = realize(3, sp, 3, 0, 5)[1]
    assert noise.shape == (3, 5, 6) and not noise.any()  # disabled white noise


def test_same_key_same_realization_however_it_is_split():
    sp = spec(Disturbance(), PlantEffects.paper(), 0.01)
    wind, noise, gust = realize(99, sp, 5, 0, 100)
    pieces, g = [], None
    for t0, n in ((0, 25), (25, 5), (30, 45), (75, 25)):  # 4 Hz, 20 Hz, ... control periods
        w, nz, g = realize(99, sp, 5, t0, n, g)
        pieces.append((w, nz))
    assert np.array_equal(np.concatenate([p[0] for p in pieces]), wind)
    assert np.array_equal(np.concatenate([p[1] for p in pieces], axis=1), noise)
    assert np.array_equal(g, gust)
    assert np.array_equal(realize(99, sp, 3, 0, 100)[1], noise[:3])  # quad q's stream ignores N
    assert not np.array_equal(realize(100, sp, 5, 0, 100)[1], noise)
    with pytest.raises(ValueError, match="t0 must be 0"):
        realize(99, sp, 5, 10, 5)


@pytest.mark.parametrize("bit_generator", [np.random.PCG64, np.random.Philox, np.random.MT19937])
def test_episode_key_is_the_full_range_uint64_draw(bit_generator):
    """``episode_key``'s PCG64 shortcut draws what ``integers(0, 2**64, uint64)`` draws, after any
    earlier draws (32-bit ones included), and leaves the generator in the same state."""
    for seed in range(50):
        a, b = (np.random.Generator(bit_generator(seed)) for _ in range(2))
        for g in (a, b):
            g.standard_normal((5, 3))
            g.integers(0, 10, dtype=np.uint32)
        assert episode_key(a) == int(b.integers(0, 2**64, dtype=np.uint64))
        assert a.random() == b.random()
