"""Cascaded PID: the array laws (saturation, anti-windup, pole placement) and the policy contract."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from agents.base import Policy
from agents.pid import (
    GAIN_SETS,
    AttitudePIDGains,
    CascadedPID,
    PositionGains,
    attitude_pid,
    position_pid,
    thrust_command,
)
from agents.presets import make_policy
from quad_formation_env import make_config
from quad_formation_env.dynamics import tilt_from_translational
from quad_formation_env.observations import OBS_BOUND, ObservationLayout
from quad_formation_env.state import ATTITUDE, POSITION


@pytest.fixture
def public():
    return make_config("paper").public()


def _cascaded(config, **kwargs):
    """The PID with its own attitude loop at the control rate (``[U1..U4]``)."""
    return CascadedPID(config, hierarchy="paper", **kwargs)


def _translational(config, **kwargs):
    """The position PID over the env's built-in attitude loop (``[U1, u_x, u_y]``)."""
    return CascadedPID(dataclasses.replace(config, action_mode="translational"), hierarchy="builtin", **kwargs)


def _obs(config, states, ref_pos, ref_vel=None, ref_acc=None, psi=math.pi / 6):
    """Observations with the given state and references, everything else zero."""
    layout = ObservationLayout(config.n_quads, config.preview_steps)
    n = len(states)
    obs = np.zeros((n, layout.size), dtype=np.float32)
    sl = layout.slices
    obs[:, sl["state"]] = states
    obs[:, sl["ref_position"]] = ref_pos
    obs[:, sl["ref_velocity"]] = 0.0 if ref_vel is None else ref_vel
    obs[:, sl["ref_acceleration"]] = 0.0 if ref_acc is None else ref_acc
    obs[:, sl["attitude_ref"]] = [0.0, 0.0, psi]
    return {f"quad_{i}": obs[i] for i in range(n)}


def _hover_states(config):
    s = np.zeros((config.n_quads, 12))
    s[:, POSITION] = config.formation.initial_positions_m
    s[:, ATTITUDE[2]] = math.pi / 6
    return s


def test_thrust_command_hover_and_saturation(public):
    m, g, gains = public.params.mass_kg, public.params.gravity_mps2, PositionGains(max_tilt_rad=0.5)
    u, achieved = thrust_command(np.zeros((1, 3)), m, g, 60.0, gains)
    np.testing.assert_allclose(u, [[m * g, 0.0, 0.0]])
    np.testing.assert_allclose(achieved, 0.0, atol=1e-12)
    # a huge sideways demand: tilt capped, magnitude capped, altitude kept
    demand = np.array([[100.0, 50.0, 0.0], [0.0, 0.0, 100.0], [0.0, 0.0, -100.0]])
    u, achieved = thrust_command(demand, m, g, 60.0, gains)
    assert np.all(u[:, 0] <= 60.0 + 1e-9) and np.all(u[:, 0] > 0)
    assert np.hypot(u[0, 1], u[0, 2]) == pytest.approx(math.sin(0.5))
    np.testing.assert_allclose(achieved[0, 2], 0.0, atol=1e-9)
    assert u[1, 1:].tolist() == [0.0, 0.0] and u[1, 0] == pytest.approx(60.0)
    assert u[2, 0] == pytest.approx(m * gains.min_lift_mps2)


def test_position_pid_feedforward_and_antiwindup(public):
    s = np.zeros((1, 12))
    gains = PositionGains(kp=(1.0, 1.0, 1.0), kd=(0.0, 0.0, 0.0), ki=(1.0, 1.0, 1.0),
                          integral_limit_mps2=(0.5, 0.5, 0.5), max_tilt_rad=0.5)
    # feed-forward only: commanded acceleration equals the reference acceleration
    acc = np.array([[1.0, -0.5, 0.2]])
    u, _ = position_pid(s, np.zeros((1, 3)), np.zeros((1, 3)), acc, np.zeros((1, 3)), gains, public)
    f = public.params.mass_kg * (acc[0] + [0, 0, public.params.gravity_mps2])
    np.testing.assert_allclose(u[0], [np.linalg.norm(f), f[0] / np.linalg.norm(f), f[1] / np.linalg.norm(f)])
    # small error: integrates and clamps at the bound
    integral = np.zeros((1, 3))
    for _ in range(100):
        _, integral = position_pid(s, np.array([[0.1, 0.0, 0.0]]), np.zeros((1, 3)), np.zeros((1, 3)), integral, gains,
                                   public)
    assert integral[0, 0] == pytest.approx(0.5) and integral[0, 1] == 0.0
    # saturated (error far beyond the tilt cap): no integration in the saturated direction
    _, integral = position_pid(s, np.array([[100.0, 0.0, 0.0]]), np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)),
                               gains, public)
    assert integral[0, 0] == 0.0


def test_attitude_pid_law_and_wrap(public):
    gains = AttitudePIDGains(kp=(4.0, 4.0, 2.0), kd=(1.0, 1.0, 1.0), ki=(1.0, 1.0, 1.0))
    s = np.zeros((1, 12))
    s[0, 7] = 0.2  # phidot
    cmd = np.array([[0.1, -0.05, 0.0]])
    integral = np.array([[0.3, 0.0, 0.0]])
    torques, new = attitude_pid(s, cmd, integral, gains, public)
    p = public.params
    alpha = np.array([4 * 0.1 + 0.3 - 0.2, 4 * -0.05, 0.0])
    np.testing.assert_allclose(torques[0], alpha * [p.ixx / p.arm_m, p.iyy / p.arm_m, p.izz], atol=1e-12)
    np.testing.assert_allclose(new[0], integral[0] + cmd[0] * public.control_dt_s)
    # yaw error is wrapped: psi = pi - 0.1 towards -pi + 0.1 is a +0.2 rad error
    s = np.zeros((1, 12))
    s[0, 10] = math.pi - 0.1
    torques, _ = attitude_pid(s, np.array([[0.0, 0.0, -math.pi + 0.1]]), np.zeros((1, 3)), gains, public)
    assert torques[0, 2] == pytest.approx(2.0 * 0.2 * p.izz)


def test_attitude_rate_clamp(public):
    gains = AttitudePIDGains(kp=(16.0, 16.0, 16.0), kd=(6.0, 6.0, 6.0), max_rate_radps=0.5)
    s = np.zeros((1, 12))
    big, _ = attitude_pid(s, np.array([[1.0, 0.0, 0.0]]), np.zeros((1, 3)), gains, public)
    p = public.params
    assert big[0, 0] == pytest.approx(6.0 * 0.5 * p.ixx / p.arm_m)  # kd * max_rate


@pytest.mark.parametrize("pole", [0.0, 0.3, 0.6])
def test_from_pole_places_the_sampled_poles(pole):
    dt = 0.25
    g = AttitudePIDGains.from_pole(pole, dt)
    a = np.array([[1.0, dt], [0.0, 1.0]])
    b = np.array([[dt * dt / 2], [dt]])
    k = np.array([[g.kp[0], g.kd[0]]])
    np.testing.assert_allclose(np.linalg.eigvals(a - b @ k), [pole, pole], atol=1e-6)


def test_tuned_attitude_defaults_are_the_pole_design():
    placed = AttitudePIDGains.from_pole(0.0, 0.25, yaw_pole=0.3)
    np.testing.assert_allclose(AttitudePIDGains().kp, placed.kp)
    np.testing.assert_allclose(AttitudePIDGains().kd, placed.kd)
    assert GAIN_SETS["tuned"].position == PositionGains() and GAIN_SETS["tuned"].attitude == AttitudePIDGains()


def test_gain_validation():
    with pytest.raises(ValueError, match="kp"):
        AttitudePIDGains(kp=(0.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="max_tilt"):
        PositionGains(max_tilt_rad=2.0)
    with pytest.raises(ValueError, match="pole"):
        AttitudePIDGains.from_pole(1.0, 0.25)


def test_policy_protocol_and_registry(public):
    pid = make_policy("pid/paper", public)
    assert isinstance(pid, Policy) and isinstance(pid, CascadedPID)
    assert make_policy("pid", dataclasses.replace(public, action_mode="translational")).hierarchy == "builtin"
    assert CascadedPID.env_overrides(hierarchy="paper") == {"action_mode": "thrust_torque"}
    assert CascadedPID.env_overrides() == {"action_mode": "translational"}
    with pytest.raises(ValueError, match="valid"):
        _cascaded(public, gains="nope")
    assert set(GAIN_SETS) >= {"tuned", "tuned_translational", "datagen"}
    with pytest.raises(TypeError):
        CascadedPID({"n_quads": 5})


def test_hover_at_reference_gives_hover_command(public):
    s = _hover_states(public)
    pid = _cascaded(public)
    act = pid.act(_obs(public, s, s[:, POSITION]))
    u = np.stack([act[f"quad_{i}"] for i in range(public.n_quads)])
    assert u.dtype == np.float32
    np.testing.assert_allclose(u[:, 0], public.params.hover_thrust_n, rtol=1e-6)
    np.testing.assert_allclose(u[:, 1:], 0.0, atol=1e-5)
    ut = _translational(public).act(_obs(public, s, s[:, POSITION]))
    np.testing.assert_allclose(ut["quad_0"], [public.params.hover_thrust_n, 0.0, 0.0], atol=1e-5)


def test_direction_of_response(public):
    """A target ahead in +x (and yaw = psi_r) tilts the thrust towards +x and pitches forward."""
    s = _hover_states(public)[:1]
    cfg = make_config("tracking").public()
    s[0, POSITION] = 0.0
    pid = _cascaded(cfg)
    pid.act(_obs(cfg, s, np.array([[2.0, 0.0, 0.0]])))
    u = pid.diagnostics["u_translational"][0]
    assert u[1] > 0 and abs(u[2]) < 1e-9
    phi, theta = tilt_from_translational(u[1], u[2], math.pi / 6)
    assert theta > 0


def test_nan_observation_raises(public):
    s = _hover_states(public)
    obs = _obs(public, s, s[:, POSITION])
    obs["quad_3"] = obs["quad_3"].copy()
    obs["quad_3"][5] = np.nan
    for build in (_cascaded, _translational):
        with pytest.raises(ValueError, match="quad_3"):
            build(public).act(obs)


def test_unknown_agent_and_subsets(public):
    s = _hover_states(public)
    obs = _obs(public, s, s[:, POSITION])
    pid = _cascaded(public)
    with pytest.raises(KeyError):
        pid.act({**obs, "quad_9": obs["quad_0"]})
    assert set(pid.act({"quad_1": obs["quad_1"], "quad_4": obs["quad_4"]})) == {"quad_1", "quad_4"}
    assert pid.act({}) == {}
    with pytest.raises(ValueError, match="layout"):
        pid.act({"quad_0": obs["quad_0"][:10]})


@pytest.mark.parametrize("cls", [_cascaded, _translational])
def test_outputs_finite_and_inside_action_space(public, cls):
    """Random and extreme observations (up to the observation bound) give finite in-range actions."""
    rng = np.random.default_rng(0)
    layout = ObservationLayout(public.n_quads, public.preview_steps)
    pid = cls(public)
    lim = public.limits
    low = lim.u_low if cls is _cascaded else np.array([lim.u1_n[0], -1, -1])
    high = lim.u_high if cls is _cascaded else np.array([lim.u1_n[1], 1, 1])
    for scale in (1.0, 100.0, OBS_BOUND):
        for _ in range(20):
            obs = (rng.standard_normal((public.n_quads, layout.size)) * scale).astype(np.float32)
            obs = np.clip(obs, -OBS_BOUND, OBS_BOUND)
            act = pid.act({f"quad_{i}": obs[i] for i in range(public.n_quads)})
            u = np.stack(list(act.values()))
            assert np.all(np.isfinite(u)) and u.dtype == np.float32
            assert np.all(u >= low.astype(np.float32)) and np.all(u <= high.astype(np.float32))
    assert np.all(np.isfinite(pid.position_integral))


def test_reset_clears_integrators(public):
    s = _hover_states(public)
    pid = _cascaded(public)
    for _ in range(5):
        pid.act(_obs(public, s, s[:, POSITION] + 0.5))
    assert np.any(pid.position_integral != 0)
    pid.reset(seed=3)
    assert np.all(pid.position_integral == 0) and np.all(pid.attitude_integral == 0)


def test_gain_sets_are_fixed_numbers():
    """The attitude gains are the 4 Hz deadbeat design at any control rate (at higher rates they
    act as a PD with natural frequency 4 rad/s; recomputing deadbeat gains there would saturate)."""
    slow = _cascaded(make_config("paper").public())
    fast = _cascaded(make_config("paper", control_hz=10.0).public())
    assert slow.attitude_gains == fast.attitude_gains
    assert slow.attitude_gains.kp[0] == pytest.approx(16.0) and slow.attitude_gains.kd[0] == pytest.approx(6.0)
