"""The ParallelEnv's reliability contract (QUALITY.md section 2), one test per case."""

from __future__ import annotations

import numpy as np
import pytest

import quad_formation_env as qf
from quad_formation_env.rewards import CRASH_REASONS, INFO_REWARD_KEYS
from quad_formation_env.state import PHI, XDOT

INFO_KEYS = {*INFO_REWARD_KEYS, "applied_action", "action_clipped", "collisions", "comm_losses", "violations",
             "crash_reason", "time_s", "ref_position", "path_position", "attitude_ref"}


@pytest.fixture
def env():
    e = qf.parallel_env(duration_s=5.0)
    e.reset(seed=0)
    return e


def hover(env):
    return {a: np.array([env.config.params.hover_thrust_n, 0.0, 0.0, 0.0]) for a in env.agents}


def test_spaces_agents_and_attributes(env):
    assert env.possible_agents == [f"quad_{i}" for i in range(5)]
    space = env.action_space("quad_0")
    np.testing.assert_array_equal(space.low, [0, -50, -50, -10])
    np.testing.assert_array_equal(space.high, [60, 50, 50, 10])
    obs_space = env.observation_space("quad_3")
    assert obs_space.shape == (env.layout.size,) and obs_space.dtype == np.float32
    assert env.observation_space("quad_3") is obs_space and env.action_space("quad_0") is space
    assert env.physical_state.shape == (5, 12) and env.physical_state.dtype == np.float64
    assert env.state().shape == env.state_space.shape and env.state_space.contains(env.state())
    assert env.public_config.n_quads == 5 and not hasattr(env.public_config, "effects")
    with pytest.raises(KeyError, match="quad_9"):
        env.action_space("quad_9")
    env.physical_state[0, 0] = 1e9  # a copy: the env is unaffected
    assert env.physical_state[0, 0] != 1e9


def test_translational_action_space():
    env = qf.parallel_env(action_mode="translational")
    space = env.action_space("quad_0")
    np.testing.assert_array_equal(space.low, [0, -1, -1])
    np.testing.assert_array_equal(space.high, [60, 1, 1])
    env.reset(seed=0)
    _, _, _, _, infos = env.step({a: np.array([env.config.params.hover_thrust_n, 0.1, 0.0]) for a in env.agents})
    assert infos["quad_0"]["applied_action"].shape == (4,)


def test_infos_have_the_documented_keys(env):
    _, infos = env.reset(seed=1)
    assert all(set(i) == INFO_KEYS for i in infos.values())
    _, rewards, _, _, infos = env.step(hover(env))
    for a, info in infos.items():
        assert set(info) == INFO_KEYS
        assert sum(info[k] for k in INFO_REWARD_KEYS) == pytest.approx(rewards[a])
        for v in info.values():  # numeric leaves only: every RL library's info reader takes them
            assert np.asarray(v).dtype.kind in "biuf", v


def test_nan_action_raises_naming_agent_and_component(env):
    before = env.physical_state
    acts = hover(env)
    acts["quad_2"] = np.array([20.0, np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"quad_2.*component 1 \(U2\)"):
        env.step(acts)
    acts["quad_2"] = np.array([20.0, 0.0, 0.0, -np.inf])
    with pytest.raises(ValueError, match=r"quad_2.*component 3 \(U4\)"):
        env.step(acts)
    assert np.array_equal(env.physical_state, before)
    env.step(hover(env))  # the env still works


def test_out_of_range_is_clipped_identically_and_reported():
    a, b = qf.parallel_env(), qf.parallel_env()
    a.reset(seed=4)
    b.reset(seed=4)
    wild = {ag: np.array([100.0, -80.0, 0.5, 11.0]) for ag in a.agents}
    tame = {ag: np.clip(v, [0, -50, -50, -10], [60, 50, 50, 10]) for ag, v in wild.items()}
    out_a, out_b = a.step(wild), b.step(tame)
    assert np.array_equal(a.physical_state, b.physical_state)
    assert out_a[1] == out_b[1]
    assert all(i["action_clipped"] for i in out_a[4].values())
    assert not any(i["action_clipped"] for i in out_b[4].values())
    np.testing.assert_array_equal(out_a[4]["quad_0"]["applied_action"], [60, -50, 0.5, 10])


@pytest.mark.parametrize("bad, match", [
    (np.zeros(3), "shape"), (np.zeros((4, 1)), "shape"), (5.0, "shape"), ("abcd", "numeric"),
    (np.array(["a", "b", "c", "d"]), "numeric"), (None, "numeric"), (np.zeros(4, complex), "numeric"),
    ([1, 2, "x", 4], "numeric"), ({"U1": 1}, "numeric"),
])
def test_wrong_shape_or_non_numeric_raises(env, bad, match):
    acts = hover(env)
    acts["quad_1"] = bad
    with pytest.raises(ValueError, match=f"quad_1.*{match}|{match}.*quad_1"):
        env.step(acts)


def test_castable_inputs_are_accepted(env):
    acts = {a: [21.0, 0, 0, 0] for a in env.agents}
    acts["quad_0"] = np.array([21, 0, 0, 0], dtype=np.int64)
    acts["quad_1"] = np.array([21, 0, 0, 0], dtype=np.float32)
    acts["quad_2"] = (21.0, 0.0, 0.0, 0.0)
    env.step(acts)


def test_unknown_agent_and_missing_agent(env):
    acts = hover(env)
    acts["quad_7"] = np.zeros(4)
    with pytest.raises(KeyError, match="quad_7"):
        env.step(acts)
    acts = hover(env)
    del acts["quad_3"], acts["quad_4"]
    with pytest.raises(ValueError, match=r"quad_3.*quad_4"):
        env.step(acts)
    with pytest.raises(ValueError, match="dict"):
        env.step([np.zeros(4)] * 5)


def test_action_for_a_done_agent_is_ignored(env):
    env._core.states[0, 1, PHI] = 2.0  # tilted beyond pi/2: crashes on the next step
    _, _, terms, _, infos = env.step(hover(env))
    assert terms["quad_1"] and CRASH_REASONS[infos["quad_1"]["crash_reason"]] == "tilt"
    assert "quad_1" not in env.agents
    frozen = env.physical_state[1].copy()
    acts = hover(env)
    acts["quad_1"] = np.array([np.nan, 1e9, "x" == "y", 0])  # garbage for a done agent: ignored
    obs, rewards, *_ = env.step(acts)
    assert "quad_1" not in obs and "quad_1" not in rewards
    assert np.array_equal(env.physical_state[1], frozen)


def test_step_before_reset_and_after_all_done():
    env = qf.parallel_env(duration_s=0.5)
    with pytest.raises(RuntimeError, match=r"reset\(\)"):
        env.step({})
    env.reset(seed=0)
    while env.agents:
        env.step(hover(env))
    with pytest.raises(RuntimeError, match=r"reset\(\)"):
        env.step(hover(env) or {})
    env.reset()
    assert len(env.agents) == 5


def test_physics_blow_up_terminates_that_agent_with_finite_outputs():
    # absurdly small inertia: full torque blows the rates up within one period (noise off: only quad_4)
    env = qf.parallel_env(params=qf.QuadParams(ixx=1e-7, iyy=1e-7), effects=qf.PlantEffects(),
                          disturbance=qf.Disturbance(enabled=False), initial_position_std_m=0.0)
    env.reset(seed=0)
    acts = hover(env)
    acts["quad_4"] = np.array([20.0, 50.0, 50.0, 0.0])
    obs, rewards, terms, truncs, infos = env.step(acts)
    assert terms["quad_4"] and not truncs["quad_4"]
    assert CRASH_REASONS[infos["quad_4"]["crash_reason"]] == "non_finite"
    for a in obs:
        assert env.observation_space(a).contains(obs[a]) and np.all(np.isfinite(obs[a]))
        assert np.isfinite(rewards[a])
    assert "quad_4" not in env.agents
    # injected non-finite state too
    env._core.states[0, 3, XDOT] = np.inf
    obs, rewards, terms, _, infos = env.step(hover(env))
    assert terms["quad_3"] and CRASH_REASONS[infos["quad_3"]["crash_reason"]] == "non_finite"
    assert np.isfinite(rewards["quad_3"]) and env.observation_space("quad_3").contains(obs["quad_3"])
    assert env.state_space.contains(env.state())


def test_crash_is_terminated_and_time_limit_is_truncated_only():
    env = qf.parallel_env(duration_s=1.0, effects=qf.PlantEffects(), disturbance=qf.Disturbance(enabled=False))
    env.reset(seed=0)
    for _ in range(3):
        env.step(hover(env))
    _, _, terms, truncs, _ = env.step(hover(env))
    assert all(truncs.values()) and not any(terms.values()) and env.agents == []
    env.reset(seed=0)
    acts = {a: np.array([60.0, 50.0, 0.0, 0.0]) for a in env.agents}
    for _ in range(3):  # phiddot = l U2 / Ixx = 9.6 rad/s^2: beyond pi/2 within 0.75 s
        _, _, terms, truncs, infos = env.step(acts)
    assert all(terms.values()) and not any(truncs.values())
    assert {CRASH_REASONS[i["crash_reason"]] for i in infos.values()} == {"tilt"}


@pytest.mark.parametrize("overrides", [
    {"d_safe_m": 50.0},
    {"d_safe_m": 60.0, "d_com_m": 50.0},
    {"max_cycles": 0},
    {"render_mode": "ascii_art"},
])
def test_invalid_configuration_raises_at_construction(overrides):
    with pytest.raises(ValueError):
        qf.parallel_env(**overrides)


@pytest.mark.parametrize("overrides, match", [
    ({"params": "heavy"}, "params must be a QuadParams, got str"),
    ({"no_such_field": 1}, "unexpected keyword argument 'no_such_field'; valid: .*duration_s"),
    ({"max_cycles": 2.5}, "max_cycles must be an int, got float"),
    ({"normalized_actions": "yes"}, "normalized_actions must be a bool"),
])
def test_wrong_types_and_unknown_keywords_raise_type_error(overrides, match):
    with pytest.raises(TypeError, match=match):
        qf.parallel_env(**overrides)


def test_normalized_actions_equal_the_physical_map():
    """``normalized_actions=True``: Box(-1, 1) spaces, a_phys = mid + half * clip(a), clipping reported."""
    phys, norm = qf.parallel_env(duration_s=2.0), qf.parallel_env(duration_s=2.0, normalized_actions=True)
    space = norm.action_space("quad_0")
    assert np.all(space.low == -1) and np.all(space.high == 1)
    low, high = phys.action_space("quad_0").low.astype(float), phys.action_space("quad_0").high.astype(float)
    phys.reset(seed=3)
    norm.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(4):
        a = {ag: rng.uniform(-1.2, 1.2, 4) for ag in norm.agents}
        want = {ag: (high + low) / 2 + (high - low) / 2 * np.clip(x, -1, 1) for ag, x in a.items()}
        o1, r1, _, _, i1 = phys.step(want)
        o2, r2, _, _, i2 = norm.step(a)
        assert all(np.array_equal(o1[ag], o2[ag]) for ag in o1) and r1 == r2
        assert all(i2[ag]["action_clipped"] == bool(np.any(np.abs(a[ag]) > 1)) for ag in a)
    norm.reset(seed=3)
    with pytest.raises(ValueError, match="quad_0.*non-finite"):
        norm.step({ag: np.array([np.inf, 0, 0, 0]) if ag == "quad_0" else np.zeros(4) for ag in norm.agents})


def test_invalid_configuration_values_raise_value_error():
    with pytest.raises(ValueError, match="mass"):
        qf.parallel_env(params=qf.QuadParams(mass_kg=-2.0))
    with pytest.raises(ValueError, match="unknown scenario"):
        qf.parallel_env("mars")
    from quad_formation_env.formation import Formation

    with pytest.raises(ValueError, match="disconnected"):
        qf.parallel_env(formation=Formation(np.zeros((3, 3)), np.eye(3), 0, np.zeros((3, 3), bool)))


def test_max_cycles_sets_the_episode_length():
    env = qf.parallel_env(max_cycles=7)
    assert env.config.n_steps == 7


def test_rgb_render_returns_frames():
    env = qf.parallel_env(render_mode="rgb_array", duration_s=1.0)
    env.reset(seed=0)
    env.step(hover(env))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 0  # something was drawn
    env.close()
    assert qf.parallel_env().render() is None
