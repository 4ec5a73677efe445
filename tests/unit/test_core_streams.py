"""SwarmCore's common random numbers: results independent of control rate, batch size and threads."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from quad_formation_env import make_config
from quad_formation_env.core import PARALLEL_MIN_QUADS, THREADS_ENV, SwarmCore, resolve_threads

KEYS = ("obs", "rewards", "reward_terms", "terminated", "truncated", "applied", "counts", "crash_reason", "clipped")


@pytest.mark.parametrize("mode", ["thrust_torque", "translational"])
def test_same_seed_same_trajectory_at_4_and_20_hz(mode):
    """An open-loop schedule held over 0.25 s gives the same physical trajectory whether the env
    steps at 4 Hz (25 substeps per step) or at 20 Hz (5 substeps, each action held 5 steps)."""
    slow = SwarmCore(make_config("paper", action_mode=mode, control_hz=4.0), 1)
    fast = SwarmCore(make_config("paper", action_mode=mode, control_hz=20.0), 1)
    slow.reset([np.random.default_rng(21)])
    fast.reset([np.random.default_rng(21)])
    rng = np.random.default_rng(0)
    span = slow.action_high - slow.action_low
    for k in range(6):
        act = slow._hover + 0.02 * span * rng.uniform(-1, 1, (1, 5, slow.action_dim))
        a = slow.step(act)
        sub_means = [fast.step(act)["applied"] for _ in range(5)]
        assert slow.alive.all() and fast.alive.all(), "the schedule must keep every quad flying"
        assert np.array_equal(slow.states, fast.states), f"trajectories differ after {k + 1} periods"
        np.testing.assert_allclose(np.mean(sub_means, axis=0), a["applied"], rtol=1e-12, atol=1e-12)


def _run(core: SwarmCore, seeds: list[int], n_steps: int, rows: slice = slice(None), m_all: int = 0) -> list[dict]:
    """Step with fixed pseudo-random actions (rows ``rows`` of an ``(m_all, N, A)`` draw); reset
    finished swarms from seeds derived from the step."""
    core.reset([np.random.default_rng(s) for s in seeds])
    rng = np.random.default_rng(5)
    outs = []
    for step in range(n_steps):
        acts = core._hover + 0.1 * rng.uniform(-1, 1, (m_all or len(seeds), core.n_quads, core.action_dim))
        outs.append({k: v.copy() for k, v in core.step(acts[rows]).items()})
        outs[-1]["states"] = core.states.copy()
        done = ~core.alive.any(1)
        if done.any():
            fresh = [np.random.default_rng(1000 * step + s) if d else None for s, d in zip(seeds, done, strict=True)]
            core.reset(fresh, done)
    return outs


def test_results_do_not_depend_on_the_thread_count_or_the_batch_size():
    top = int(numba.config.NUMBA_NUM_THREADS)
    if top < 2:
        pytest.skip("needs NUMBA_NUM_THREADS >= 2")
    cfg = make_config("paper", duration_s=4.0)
    m = 2 * PARALLEL_MIN_QUADS // cfg.n_quads
    seeds = list(range(30, 30 + m))
    one = SwarmCore(cfg, m, num_threads=1)
    many = SwarmCore(cfg, m, num_threads=top)
    assert not one._parallel and many._parallel
    a, b = _run(one, seeds, 24), _run(many, seeds, 24)
    assert any(o["terminated"].any() for o in a), "the run should include crashes and resets"
    for step, (x, y) in enumerate(zip(a, b, strict=True)):
        for key in (*KEYS, "states"):
            assert np.array_equal(x[key], y[key]), (step, key)
    for m_single in (0, m - 1):  # swarm m of the batch == a batch of one seeded alike
        single = _run(SwarmCore(cfg, 1), [seeds[m_single]], 24, slice(m_single, m_single + 1), m)
        for step, (x, y) in enumerate(zip(b, single, strict=True)):
            for key in (*KEYS, "states"):
                assert np.array_equal(x[key][m_single], y[key][0]), (m_single, step, key)


def test_thread_knob(monkeypatch):
    monkeypatch.setenv(THREADS_ENV, "1")
    assert resolve_threads(None) == 1
    assert SwarmCore(make_config("paper"), 64).num_threads == 1
    monkeypatch.setenv(THREADS_ENV, "many")
    with pytest.raises(ValueError, match=THREADS_ENV):
        resolve_threads(None)
    monkeypatch.delenv(THREADS_ENV)
    assert resolve_threads(None) == numba.config.NUMBA_NUM_THREADS
    with pytest.raises(ValueError, match="num_threads"):
        resolve_threads(0)
