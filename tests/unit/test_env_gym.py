"""Gymnasium views: registration, checkers without warnings, action scaling."""

from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

import quad_formation_env as qf  # noqa: F401  (registers the ids)
from quad_formation_env.gym_envs import QuadFormationTeamEnv
from quad_formation_env.rewards import INFO_REWARD_KEYS

IDS = ["QuadFormation-v0", "QuadTracking-v0"]


@pytest.fixture
def headless_warning_seen(monkeypatch):
    """The headless "human" warning is expected here (no display) and tested in test_env_render."""
    from quad_formation_env import render

    monkeypatch.setattr(render, "_HEADLESS_WARNED", True)


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_check_env_without_warnings(env_id, headless_warning_seen):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id, duration_s=3.0, max_episode_steps=12)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=False)
        obs, _ = env.reset(seed=0)
        for _ in range(20):  # through the passive checker of gym.make
            obs, reward, term, trunc, info = env.step(env.action_space.sample())
            assert env.observation_space.contains(obs) and np.isfinite(reward)
            if term or trunc:
                obs, _ = env.reset()
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_sb3_check_env_without_warnings(env_id):
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = gym.make(env_id, duration_s=3.0, max_episode_steps=12)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_checker.check_env(env, warn=True)
    env.close()


def test_registered_max_episode_steps_match_the_config():
    for env_id, scenario in zip(IDS, ["paper", "tracking"], strict=True):
        assert gym.spec(env_id).max_episode_steps == qf.make_config(scenario).n_steps == 200


def test_spaces_and_scaling():
    env = QuadFormationTeamEnv(duration_s=2.0, effects=qf.PlantEffects(), disturbance=qf.Disturbance(enabled=False))
    assert env.action_space.shape == (20,) and env.observation_space.shape == (5 * env.layout.size,)
    env.reset(seed=0)
    hover = env.config.params.hover_thrust_n
    a = np.tile([hover / 30 - 1, 0, 0, 0], 5).astype(np.float32)
    _, reward, term, trunc, info = env.step(a)
    np.testing.assert_allclose(info["agents"]["quad_0"]["applied_action"], [hover, 0, 0, 0], rtol=1e-6)
    assert reward == pytest.approx(sum(i[k] for i in info["agents"].values() for k in INFO_REWARD_KEYS))
    assert reward == pytest.approx(sum(info[k] for k in INFO_REWARD_KEYS))
    assert not info["action_clipped"]
    _, _, _, _, info = env.step(np.full(20, 3.0))
    assert info["action_clipped"]
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(19))
    bad = np.zeros(20)
    bad[5] = np.nan
    with pytest.raises(ValueError, match="quad_1"):
        env.step(bad)
    bad[5] = np.inf  # an inf is not clipped to 1: it is an error as in the parallel env
    with pytest.raises(ValueError, match="quad_1"):
        env.step(bad)


def test_tracking_is_one_quad():
    env = gym.make("QuadTracking-v0")
    assert env.action_space.shape == (4,)
    assert env.unwrapped.config.n_quads == 1
    env.close()


def test_same_seed_same_episode():
    a, b = gym.make("QuadFormation-v0"), gym.make("QuadFormation-v0")
    oa, _ = a.reset(seed=3)
    ob, _ = b.reset(seed=3)
    a.action_space.seed(1)
    b.action_space.seed(1)
    for _ in range(10):
        act = a.action_space.sample()
        assert np.array_equal(act, b.action_space.sample())
        ra, rb = a.step(act), b.step(act)
        assert np.array_equal(ra[0], rb[0]) and ra[1:4] == rb[1:4]
        if ra[2] or ra[3]:
            break


def test_import_is_light_and_registers():
    code = (
        "import sys, quad_formation_env, gymnasium;"
        "heavy = [m for m in ('torch', 'matplotlib', 'stable_baselines3') if m in sys.modules];"
        "assert not heavy, heavy;"
        "assert 'QuadFormation-v0' in gymnasium.registry and 'QuadTracking-v0' in gymnasium.registry"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
