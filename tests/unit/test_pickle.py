"""Envs survive pickle and cloudpickle (process pools, Ray, SuperSuit copy them) and step on identically."""
import pickle

import cloudpickle
import numpy as np
import pytest

import quad_formation_env as qfe
from quad_formation_env.vector_env import QuadFormationVectorEnv


@pytest.mark.parametrize("dumps", [pickle.dumps, cloudpickle.dumps], ids=["pickle", "cloudpickle"])
def test_parallel_env_round_trip_steps_identically(dumps):
    env = qfe.parallel_env(duration_s=2.0)
    env.reset(seed=3)
    copy = pickle.loads(dumps(env))
    for _ in range(3):
        actions = {a: env.action_space(a).sample() for a in env.agents}
        obs, rew, *_ = env.step(actions)
        obs_c, rew_c, *_ = copy.step(actions)
        for a in obs:
            np.testing.assert_array_equal(obs[a], obs_c[a])
            assert rew[a] == rew_c[a]


def test_vector_env_round_trip_steps_identically():
    env = QuadFormationVectorEnv(num_envs=2, duration_s=2.0)
    env.reset(seed=1)
    copy = pickle.loads(cloudpickle.dumps(env))
    act = env.action_space.sample()
    np.testing.assert_array_equal(env.step(act)[0], copy.step(act)[0])
