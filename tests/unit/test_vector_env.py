"""The vector env equals M independent single envs, bit for bit (arrays and infos)."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import quad_formation_env as qf
from quad_formation_env.vector_env import QuadFormationVectorEnv, SwarmBatch


def assert_same(a, b, path="") -> None:
    """Nested dicts of arrays equal in keys, dtypes, shapes and bytes."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), (path, set(a) ^ set(b))
        for key in a:
            assert_same(a[key], b[key], f"{path}/{key}")
        return
    a, b = np.asarray(a), np.asarray(b)
    assert (a.dtype, a.shape) == (b.dtype, b.shape), (path, a.dtype, b.dtype, a.shape, b.shape)
    if a.dtype == object:
        assert list(a.ravel()) == list(b.ravel()), path
    else:
        assert a.tobytes() == b.tobytes(), (path, a, b)


def run_both(env_id: str, num_envs: int, n_steps: int, action_fn, max_episode_steps: int, seed: int = 7, **kw) -> list:
    """Step gymnasium's sync vectorizer (M single envs) and ours with the same actions; compare everything."""
    ref = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="sync", max_episode_steps=max_episode_steps, **kw)
    vec = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point",
                       max_episode_steps=max_episode_steps, **kw)
    assert isinstance(vec.unwrapped, QuadFormationVectorEnv)
    assert vec.metadata["autoreset_mode"] == ref.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert vec.single_action_space == ref.single_action_space
    assert vec.single_observation_space == ref.single_observation_space
    for x, y in zip(ref.reset(seed=seed), vec.reset(seed=seed), strict=True):
        assert_same(x, y)
    flags = []
    for k in range(n_steps):
        a = action_fn(k).astype(np.float32)
        got_ref, got_vec = ref.step(a), vec.step(a)
        for x, y in zip(got_ref, got_vec, strict=True):
            assert_same(x, y, f"step {k}")
        flags.append((got_ref[2].copy(), got_ref[3].copy()))
    ref.close()
    vec.close()
    return flags


def test_equals_single_envs_with_crashes_and_time_limit():
    """thrust_torque with random actions: crashes (terminated), autoresets and TimeLimit truncation."""
    m = 3
    rng = np.random.default_rng(0)
    dim = 5 * 4

    def actions(k):
        a = rng.uniform(-1.3, 1.3, size=(m, dim))
        a[1] = np.tile([-0.3, 0.0, 0.0, 0.0], 5)  # sub-env 1 hovers and reaches the time limit
        return a

    flags = run_both("QuadFormation-v0", m, 30, actions, max_episode_steps=5, duration_s=5.0)
    term = np.array([f[0] for f in flags])
    trunc = np.array([f[1] for f in flags])
    assert term.any() and trunc.any(), "the run must exercise both episode ends"


def test_equals_single_envs_translational_scenario_end():
    """translational mode, the scenario's own end (truncated by the core) and a partial reset."""
    m = 2
    rng = np.random.default_rng(1)

    def actions(k):
        a = np.zeros((m, 5 * 3))
        a[:, 0::3] = -0.23 + 0.05 * rng.standard_normal((m, 5))  # near hover thrust
        a[:, 1::3] = 0.05 * rng.standard_normal((m, 5))
        return a

    flags = run_both("QuadFormation-v0", m, 12, actions, max_episode_steps=200, action_mode="translational",
                     duration_s=2.5)
    assert np.array([f[1] for f in flags]).any()


def test_tracking_id_and_reset_mask():
    m = 4
    rng = np.random.default_rng(2)
    ref = gym.make_vec("QuadTracking-v0", num_envs=m, vectorization_mode="sync")
    vec = gym.make_vec("QuadTracking-v0", num_envs=m)
    assert isinstance(vec.unwrapped, QuadFormationVectorEnv)
    for x, y in zip(ref.reset(seed=[3, None, 5, 9]), vec.reset(seed=[3, None, 5, 9]), strict=True):
        if isinstance(x, np.ndarray):
            assert_same(x[[0, 2, 3]], y[[0, 2, 3]])  # env 1 random
    ref.reset(seed=11)
    vec.reset(seed=11)
    for _ in range(3):
        a = rng.uniform(-0.3, 0.3, size=(m, 4)).astype(np.float32)
        for x, y in zip(ref.step(a), vec.step(a), strict=True):
            assert_same(x, y)
    mask = np.array([False, True, False, True])
    got_ref = ref.reset(seed=20, options={"reset_mask": mask.copy()})
    got_vec = vec.reset(seed=20, options={"reset_mask": mask.copy()})
    for x, y in zip(got_ref, got_vec, strict=True):
        assert_same(x, y)
    for _ in range(2):
        a = rng.uniform(-0.3, 0.3, size=(m, 4)).astype(np.float32)
        for x, y in zip(ref.step(a), vec.step(a), strict=True):
            assert_same(x, y)


def test_swarm_m_is_single_env_seeded_s_plus_m():
    batch = SwarmBatch(qf.make_config("paper"), 3)
    out = batch.reset(seed=40)
    for m in range(3):
        env = qf.parallel_env("paper")
        obs, _ = env.reset(seed=40 + m)
        assert env.observation_array.tobytes() == out["obs"][m].tobytes()


def test_errors_and_spaces():
    vec = QuadFormationVectorEnv(2)
    with pytest.raises(RuntimeError, match="reset"):
        vec.step(np.zeros((2, 20)))
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        vec.step(np.zeros((2, 19)))
    bad = np.zeros((2, 20))
    bad[1, 3] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        vec.step(bad)
    with pytest.raises(ValueError, match="render"):
        QuadFormationVectorEnv(2, render_mode="rgb_array")
    with pytest.raises(TypeError, match="unexpected keyword argument 'not_a_field'; valid: .*duration_s"):
        QuadFormationVectorEnv(2, not_a_field=1)
    obs, *_ = vec.step(np.zeros((2, 20)))
    assert vec.observation_space.contains(obs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym.make_vec("QuadFormation-v0", num_envs=2).close()
