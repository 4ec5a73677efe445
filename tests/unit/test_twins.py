"""Compiled twins equal their numpy oracles, and the one copy of each piece of eq. (1) math is consistent."""

from __future__ import annotations

import math

import numpy as np

from quad_formation_env import dynamics
from quad_formation_env.params import Limits
from quad_formation_env.rewards import violation_count, violation_count_nb
from quad_formation_env.state import STATE_DIM, wrap_angle, wrap_angle_nb


def test_thrust_direction_twin_is_bit_identical(rng):
    att = rng.uniform(-1.4, 1.4, (200, 3)) * np.array([1.0, 1.0, 2.0])
    want = dynamics.thrust_direction(att)
    got = np.array([dynamics.thrust_direction_nb(*row) for row in att])
    np.testing.assert_array_equal(got, want)
    np.testing.assert_allclose(np.linalg.norm(want, axis=-1), 1.0, rtol=0, atol=1e-12)  # a unit vector


def test_eq1_inverse_and_vertical_input_invert_the_forward_map(rng):
    att = np.column_stack([rng.uniform(-1.2, 1.2, 300), rng.uniform(-1.2, 1.2, 300), rng.uniform(-3, 3, 300)])
    u = dynamics.thrust_direction(att)
    phi, theta = dynamics.tilt_from_translational(u[:, 0], u[:, 1], att[:, 2])
    np.testing.assert_allclose(np.column_stack([phi, theta]), att[:, :2], atol=1e-9)
    np.testing.assert_allclose(dynamics.vertical_input(u[:, 0], u[:, 1]), u[:, 2], atol=1e-12)
    assert dynamics.vertical_input(0.6, 0.0) == math.sqrt(1 - 0.36)  # the scalar path
    assert dynamics.vertical_input(1.0, 1.0) == 0.0  # beyond the disc: clamped, not NaN


def test_translational_inputs_is_eq1_read_backwards(rng):
    f = rng.normal(size=(100, 3)) + np.array([0.0, 0.0, 5.0])
    u = dynamics.translational_inputs(f)
    np.testing.assert_allclose(u[:, 0], np.linalg.norm(f, axis=-1), rtol=1e-15)
    np.testing.assert_allclose(u[:, 1:] * u[:, :1], f[:, :2], rtol=1e-12)
    np.testing.assert_allclose(dynamics.vertical_input(u[:, 1], u[:, 2]) * u[:, 0], f[:, 2], rtol=1e-12)


def test_wrap_angle_twin_and_range(rng):
    a = rng.uniform(-20, 20, 500)
    w = wrap_angle(a)
    np.testing.assert_array_equal(np.array([wrap_angle_nb(x) for x in a]), w)
    assert np.all((w >= -math.pi) & (w < math.pi))
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-12)
    assert wrap_angle(math.pi) == -math.pi


def test_violation_count_twin_matches(rng):
    limits = Limits(roll_pitch_rad=0.5, yaw_rad=2.0, rate_radps=1.0)
    states = rng.normal(scale=1.2, size=(400, STATE_DIM))
    want = violation_count(states, limits)
    got = np.array([violation_count_nb(s, 0.5, 2.0, 1.0) for s in states])
    np.testing.assert_array_equal(got, want)
    assert want.min() == 0 and want.max() >= 4  # the draw exercises the range
    assert violation_count(np.zeros(STATE_DIM), limits) == 0


def test_team_reward_is_a_plain_sum_in_agent_order():
    from quad_formation_env.rewards import team_reward

    r = [1e16, 1.0, -1e16, 1.0]
    want = ((1e16 + 1.0) + -1e16) + 1.0  # left to right, no compensation (math.fsum would give 2.0)
    assert team_reward(r) == want
    batch = np.array([r, r[::-1]])
    np.testing.assert_array_equal(team_reward(batch), [team_reward(r), team_reward(r[::-1])])
