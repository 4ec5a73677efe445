"""The multi-rate MPC hierarchy: built-in inner loop, a 20 Hz rotational DE-MPC under the 4 Hz
translational one, and the scheduling between them."""

from __future__ import annotations

import numpy as np
import pytest

import agents.mpc as mpc_mod
import quad_formation_env as qfe
from agents import de
from agents.presets import resolve

ConventionalMPC, FastMPC = resolve("mpc"), resolve("mpc/fast")
RNNMPC, FastRNNMPC = resolve("rnn_mpc"), resolve("rnn_mpc/fast")


SMALL = {"pop_size": 12, "generations": 6, "rotational_pop_size": 8, "rotational_generations": 4}


def _env(cls, **kw):
    env = qfe.parallel_env(scenario="paper", **cls.env_overrides(**kw))
    obs, _ = env.reset(seed=0)
    return env, obs


def _spy(monkeypatch):
    calls = []
    real = de.minimize

    def spy(cost, low, high, rng, cfg, init=None, n_problems=None):
        calls.append((cost.subsystem, cfg.pop_size, cfg.generations))
        return real(cost, low, high, rng, cfg, init=init, n_problems=n_problems)

    monkeypatch.setattr(mpc_mod.de, "minimize", spy)  # the solver module shares agents.de
    return calls


def test_builtin_inner_loop_outputs_translational_commands(monkeypatch):
    env, obs = _env(ConventionalMPC)
    assert env.public_config.action_mode == "translational" and env.public_config.control_hz == 4.0
    pol = ConventionalMPC(env.public_config, **SMALL)
    calls = _spy(monkeypatch)
    for _ in range(3):
        act = pol.act(obs)
        obs, *_ = env.step(act)
    assert [c[0] for c in calls] == ["translational"] * 3  # one batched solve per step, no rotational MPC
    space = env.action_space("quad_0")
    for a in act.values():
        assert a.shape == (3,) and a.dtype == np.float32 and space.contains(a)
    assert np.hypot(*np.array(list(act.values()))[:, 1:].T).max() <= np.sin(pol.mpc.max_tilt_rad) + 1e-6
    assert set(pol.diagnostics["best_cost"]) == {"translational"}


def test_fast_hierarchy_schedules_both_loops(monkeypatch):
    """Translational solve every 5th env step (4 Hz at 20 Hz), rotational every step; U1 held over the
    translational period; the rotational reference switches to u(k+1) after t_{k+1}."""
    env, obs = _env(FastMPC)
    cfg = env.public_config
    assert (cfg.action_mode, cfg.control_hz, cfg.preview_steps) == ("thrust_torque", 20.0, 15)
    pol = FastMPC(cfg, **SMALL)
    assert pol.spp == 5 and pol.solvers["rotational"].period_s == pytest.approx(0.05)
    calls = _spy(monkeypatch)
    u1, refs = [], []
    for _ in range(10):
        act = pol.act(obs)
        u1.append(act["quad_0"][0])
        plan = pol.plan_z[0].copy()
        rot = pol.solvers["rotational"]
        refs.append((rot.last_problem[0].ref[0, :, 0].copy(), pol._attitude_reference(plan[None])[0]))
        obs, *_ = env.step(act)
    subs = [c[0] for c in calls]
    assert subs.count("translational") == 2 and subs.count("rotational") == 10
    assert [i for i, c in enumerate(c for c in subs if c == "translational")] == [0, 1]
    assert subs[0] == "translational" and subs[1] == "rotational" and subs[11] == "rotational"
    assert {c[1:] for c in calls if c[0] == "rotational"} == {(8, 4)}
    assert len(set(u1[:5])) == 1 and len(set(u1[5:])) == 1
    hp = pol.mpc.rotational_steps[0]
    for s in range(5):  # step s of the period: rotational steps j = 1..H_p end at s + j
        ref_phi, att = refs[s]
        expect = [att[0, 0] if s + j <= 5 else att[1, 0] for j in range(1, hp + 1)]
        np.testing.assert_allclose(ref_phi, expect)
    for a in act.values():
        assert a.shape == (4,) and env.action_space("quad_0").contains(a)


def test_nominal_predictor_runs_each_subsystem_at_its_period():
    env, _ = _env(FastMPC)
    pol = FastMPC(env.public_config, **SMALL)
    assert pol.predictor.periods == {"translational": 0.25, "rotational": 0.05}
    x0 = np.zeros((1, 6))
    x0[0, 1] = 1.0  # roll rate 1 rad/s, no torque: phi advances by rate x period
    out = pol.predictor.predict("rotational", x0, np.zeros((1, 1, 3)))
    assert out[0, 0, 0] == pytest.approx(0.05)


def test_rnn_mpc_hierarchies_use_the_rnn_at_each_period():
    env, obs = _env(RNNMPC)
    pol = RNNMPC(env.public_config, **SMALL)
    pol.reset(seed=1)
    assert all(np.all(np.isfinite(a)) for a in pol.act(obs).values())
    env, obs = _env(FastRNNMPC)
    pol = FastRNNMPC(env.public_config, **SMALL)
    assert pol.predictor.periods == {"translational": 0.25, "rotational": 0.05}
    pol.reset(seed=1)
    for _ in range(2):
        act = pol.act(obs)
        obs, *_ = env.step(act)
    assert all(a.shape == (4,) and np.all(np.isfinite(a)) for a in act.values())
