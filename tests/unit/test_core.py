"""SwarmCore: the fused kernel against the reference functions, physics paths, batching and seeding."""

from __future__ import annotations

import numpy as np
import pytest

from quad_formation_env import attitude, dynamics, make_config
from quad_formation_env.core import SwarmCore
from quad_formation_env.disturbances import episode_key, realize, spec
from quad_formation_env.formation import attitude_reference, position_references
from quad_formation_env.observations import build_observations
from quad_formation_env.params import pack
from quad_formation_env.rewards import evaluate
from quad_formation_env.state import POSITION, XDOT, X


def random_actions(core, rng, shape=None):
    return rng.uniform(core.action_low, core.action_high, shape or (core.batch_size, core.n_quads, core.action_dim))


def reference_outputs(core, m=0):
    """References and observations of swarm m from the numpy reference functions."""
    cfg, k, h = core.config, int(core.step_count[m]), cfg_h(core)
    p, v, a = cfg.trajectory.evaluate(np.arange(k, k + h + 1) * core.dt_s)
    states = core.states[m]
    leader_pos = states[cfg.formation.leader, POSITION] if core.alive[m, cfg.formation.leader] else p[0]
    refs = position_references(cfg.formation, leader_pos, p[0], p)
    att = np.broadcast_to(attitude_reference(a[0], cfg.psi_ref_rad, cfg.params.gravity_mps2), (cfg.n_quads, 3))
    n = cfg.n_quads
    obs = build_observations(
        core.layout, states[None], refs[None, :, 0], np.broadcast_to(v[0], (1, n, 3)), np.broadcast_to(a[0], (1, n, 3)),
        refs[None, :, 1:], att[None], cfg.formation.offsets_m, cfg.formation.leader, cfg.d_com_m,
        np.array([max(core.n_steps - k, 0) / core.n_steps]),
    )[0]
    return refs, att, v[0], obs


def cfg_h(core):
    return core.config.preview_steps


@pytest.mark.parametrize("scenario, overrides", [("paper", {}), ("v", {"n_quads": 4, "d_com_m": 6.0,
                                                                                "allow_disconnected_start": True}),
                                                 ("tracking", {"preview_steps": 5})])
def test_kernel_matches_reference_functions(scenario, overrides):
    core = SwarmCore(make_config(scenario, **overrides), 1)
    rng = np.random.default_rng(0)
    out = core.reset([np.random.default_rng(1)])
    compared = 0
    for step in range(12):
        refs, att, vel, obs = reference_outputs(core)
        np.testing.assert_array_equal(out["ref_position"][0], refs[:, 0])
        np.testing.assert_array_equal(out["attitude_ref"][0], att)
        assert np.array_equal(out["obs"][0], obs), f"observation differs from build_observations at step {step}"
        prev = core.prev_actions.copy()
        alive = core.alive.copy()
        if step == 5 and core.n_quads > 1:
            core.states[0, -1, X] = 1e7  # a blown-up quad: identical observations and rewards still
        out = core.step(random_actions(core, rng) * 0.05 + core._hover * 0.95)
        if not out["stepped"].any():
            break
        refs, att, vel, _ = reference_outputs(core)
        want = evaluate(core.config, core.states[0], refs[:, 0], np.broadcast_to(vel, refs[:, 0].shape), att,
                        np.clip(core.prev_actions[0], core.action_low, core.action_high), prev[0], core.action_low,
                        core.action_high, alive[0])
        if not core.alive[0, core.config.formation.leader]:
            break  # the reference rule switches to the trajectory; checked in test_leader_done_trajectory_trace
        np.testing.assert_array_equal(out["reward_terms"][0], want["reward_terms"])
        np.testing.assert_array_equal(out["crash_reason"][0], want["crash_reason"])
        compared += 1
    assert compared >= 6


def test_leader_done_followers_trace_the_trajectory(quiet_config):
    core = SwarmCore(quiet_config, 1)
    core.reset([np.random.default_rng(0)])
    core.alive[0, quiet_config.formation.leader] = False
    out = core.observe()
    np.testing.assert_allclose(out["ref_position"][0], out["path_position"][0])


@pytest.mark.parametrize("mode", ["thrust_torque", "translational"])
def test_physics_equals_public_front_ends(mode):
    cfg = make_config("paper", action_mode=mode)
    core = SwarmCore(cfg, 1)
    core.reset([np.random.default_rng(4)])
    twin_rng = np.random.default_rng(4)
    twin_rng.standard_normal((5, 3))
    key = episode_key(twin_rng)
    assert core.keys[0] == key
    dist, gust = spec(cfg.disturbance, cfg.effects, 1.0 / cfg.physics_hz), None
    rng = np.random.default_rng(9)
    for k in range(6):
        before = core.states[0].copy()
        act = random_actions(core, rng)[0] * 0.2 + core._hover * 0.8
        out = core.step(act[None])
        wind, noise, gust = realize(key, dist, 5, k * cfg.n_substeps, cfg.n_substeps, gust)
        wind = np.broadcast_to(wind, (5, cfg.n_substeps, 3))
        live = out["stepped"][0]
        if mode == "thrust_torque":
            want = dynamics.step(before, act, cfg.params, cfg.control_dt_s, cfg.n_substeps, cfg.effects,
                                 wind_mps=wind, noise=noise)
            np.testing.assert_array_equal(out["applied"][0][live], act[live])
        else:
            want, applied = attitude.step_translational(
                before, act, cfg.psi_ref_rad, pack(cfg.params, cfg.effects), cfg.params, cfg.limits, cfg.control_dt_s,
                cfg.n_substeps, cfg.attitude_gains, wind_mps=wind, noise=noise)
            np.testing.assert_array_equal(out["applied"][0][live], applied[live])
        np.testing.assert_array_equal(core.states[0][live], want[live])


def test_batch_equals_single_swarms_with_masked_resets():
    cfg = make_config("paper", duration_s=3.0)
    batch = SwarmCore(cfg, 3)
    singles = [SwarmCore(cfg, 1) for _ in range(3)]
    seeds = [10, 11, 12]
    batch.reset([np.random.default_rng(s) for s in seeds])
    for core, s in zip(singles, seeds, strict=True):
        core.reset([np.random.default_rng(s)])
    rng = np.random.default_rng(0)
    for step in range(30):
        acts = rng.uniform(batch.action_low, batch.action_high, (3, 5, 4)) * 0.3 + batch._hover * 0.7
        out = batch.step(acts)
        for m, core in enumerate(singles):
            if not core.alive.any():
                continue
            single = core.step(acts[m : m + 1])
            for key in ("obs", "rewards", "reward_terms", "terminated", "truncated", "applied", "counts"):
                assert np.array_equal(out[key][m], single[key][0]), (step, m, key)
            assert np.array_equal(batch.states[m], core.states[0])
        done = ~batch.alive.any(1)
        if done.any():  # reset only the finished swarms, each with a fresh generator
            new = [np.random.default_rng(100 + step + m) if done[m] else None for m in range(3)]
            obs = batch.reset(new, done)["obs"]
            for m in np.flatnonzero(done):
                assert np.array_equal(obs[m], singles[m].reset([np.random.default_rng(100 + step + m)])["obs"][0])


def test_done_quads_are_frozen_and_their_actions_ignored(quiet_config):
    core = SwarmCore(quiet_config, 1)
    core.reset([np.random.default_rng(0)])
    core.alive[0, 1] = False
    frozen = core.states[0, 1].copy()
    acts = np.tile(core._hover, (1, 5, 1))
    acts[0, 1] = np.nan  # ignored: the quad is done
    out = core.step(acts)
    assert np.array_equal(core.states[0, 1], frozen)
    assert out["rewards"][0, 1] == 0 and not out["terminated"][0, 1]
    assert np.all(np.isfinite(out["obs"]))


def test_bad_actions_raise_and_change_nothing(quiet_config):
    core = SwarmCore(quiet_config, 1)
    with pytest.raises(RuntimeError, match="reset"):
        core.step(np.zeros((1, 5, 4)))
    core.reset([np.random.default_rng(0)])
    before = core.states.copy()
    acts = np.tile(core._hover, (1, 5, 1))
    acts[0, 3, 2] = np.inf
    with pytest.raises(ValueError, match=r"quad_3.*component 2 \(U3\)"):
        core.step(acts)
    with pytest.raises(ValueError, match="shape"):
        core.step(np.zeros((1, 5, 3)))
    with pytest.raises(ValueError, match="numeric"):
        core.step([[["a"] * 4] * 5])
    assert np.array_equal(core.states, before) and core.step_count[0] == 0


def test_clipping_is_identical_to_stepping_the_clipped_action(paper_config):
    a, b = SwarmCore(paper_config, 1), SwarmCore(paper_config, 1)
    a.reset([np.random.default_rng(5)])
    b.reset([np.random.default_rng(5)])
    wild = np.tile([80.0, -70.0, 10.0, 30.0], (1, 5, 1))
    out_a = a.step(wild)
    out_b = b.step(np.clip(wild, a.action_low, a.action_high))
    assert out_a["clipped"].all() and not out_b["clipped"].any()
    assert np.array_equal(a.states, b.states) and np.array_equal(out_a["rewards"], out_b["rewards"])
    assert np.array_equal(out_a["applied"][0, 0], [60.0, -50.0, 10.0, 10.0])


def test_truncation_at_the_end_of_the_scenario(quiet_config):
    cfg = make_config("paper", duration_s=1.0, effects=quiet_config.effects, disturbance=quiet_config.disturbance)
    core = SwarmCore(cfg, 1)
    core.reset([np.random.default_rng(0)])
    hover = np.tile(core._hover, (1, 5, 1))
    for _ in range(3):
        out = core.step(hover)
        assert not out["truncated"].any() and not out["terminated"].any()
    out = core.step(hover)
    assert out["truncated"].all() and not out["terminated"].any() and not core.alive.any()
    assert out["time_s"][0] == pytest.approx(1.0)


def test_invalid_construction():
    with pytest.raises(ValueError, match="EnvConfig"):
        SwarmCore({"scenario": "paper"}, 1)
    with pytest.raises(ValueError, match="batch_size"):
        SwarmCore(make_config(), 0)
    import dataclasses

    with pytest.raises(TypeError, match="params must be a QuadParams, got str"):
        SwarmCore(dataclasses.replace(make_config(), params="heavy"), 1)
    assert XDOT == 1
