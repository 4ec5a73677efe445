"""``wrappers.black_death``: every agent at every step until the episode ends."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import quad_formation_env as qf
from quad_formation_env.wrappers import black_death


def test_crashed_agents_are_padded_until_the_episode_ends():
    quiet = {"effects": qf.PlantEffects(), "disturbance": qf.Disturbance(enabled=False)}
    env = black_death(qf.parallel_env(duration_s=5.0, **quiet))
    env.reset(seed=0)
    inner = env.unwrapped
    inner._core.states[0, 1, 6] = 2.0  # quad_1 tilted beyond pi/2: crashes on the next step
    hover = np.array([inner.config.params.hover_thrust_n, 0, 0, 0])
    obs, rew, term, trunc, infos = env.step({a: hover for a in env.agents})
    assert "quad_1" not in inner.agents and env.agents == env.possible_agents
    assert not any(term.values()) and not any(trunc.values())
    assert rew["quad_1"] < -50  # the crash penalty arrives on the crash step
    steps = 1
    while env.agents:
        obs, rew, term, trunc, infos = env.step({a: hover for a in env.agents})
        steps += 1
        assert set(obs) == set(rew) == set(infos) == set(env.possible_agents)
        assert np.all(obs["quad_1"] == 0) and rew["quad_1"] == 0.0
        assert set(infos["quad_1"]) == set(infos["quad_0"]) and infos["quad_1"]["crash_reason"] == 0
    assert steps == inner.config.n_steps
    assert term["quad_1"] and not trunc["quad_1"]
    assert all(trunc[a] and not term[a] for a in env.possible_agents if a != "quad_1")
    with pytest.raises(RuntimeError, match=r"reset\(\)"):
        env.step({a: hover for a in env.possible_agents})
    env.reset(seed=1)
    assert env.agents == env.possible_agents


def test_everyone_crashing_ends_the_episode():
    env = black_death(qf.parallel_env(duration_s=5.0))
    env.reset(seed=0)
    tilt = {a: np.array([60.0, 50.0, 0.0, 0.0]) for a in env.possible_agents}
    for _ in range(20):
        _, _, term, _, _ = env.step(tilt)
        if not env.agents:
            break
    assert not env.agents and all(term.values())


def test_api():
    parallel_api_test(black_death(qf.parallel_env(max_cycles=30)), num_cycles=40)


def test_envs_pickle_and_the_copy_steps_identically():
    """SuperSuit's concat_vec_envs_v1 and multiprocessing copy an env by pickling it."""
    import pickle

    env = qf.parallel_env(duration_s=2.0)
    env.reset(seed=4)
    copy = pickle.loads(pickle.dumps(env))
    hover = np.array([env.config.params.hover_thrust_n, 0.5, 0, 0])
    for _ in range(3):
        a = env.step({ag: hover for ag in env.agents})
        b = copy.step({ag: hover for ag in copy.agents})
        assert all(np.array_equal(a[0][k], b[0][k]) for k in a[0]) and a[1] == b[1]
