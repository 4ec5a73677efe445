"""The multi-rate MPC hierarchy: built-in inner loop, a 20 Hz rotational DE-MPC under the 4 Hz
translational one, the scheduling between them, and the names of the per-subsystem settings."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import agents.mpc as mpc_mod
import quad_formation_env as qfe
from agents import de
from agents.mpc import FLAT_ALIASES, HIERARCHIES, MPC_SETTINGS, HierarchicalMPC, MPCConfig, SubsystemSettings
from agents.mpc.settings import hierarchy_config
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
    hp = pol.mpc.rotational.horizon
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


def test_flat_and_dotted_names_are_the_nested_settings():
    """The 0.2 flat names and the dotted names give the same ``MPCConfig`` as the nested construction;
    lists (JSON) become tuples; every alias names a dotted setting and every subsystem field has one."""
    flat = {"q_translational": [2.0, 2.0, 1.0], "r_rotational": (0.5, 0.5, 0.5), "pop_size": 12, "horizon": 4,
            "control_horizon": 3, "rotational_hz": 8.0, "rotational_generations": 3, "du_max_rotational": [1, 1, 1],
            "du_scale_translational": (2.0, 1.0, 1.0), "compensation_rotational": (0.5, 0.5, 0.5), "rho": 0.25}
    dotted = {FLAT_ALIASES.get(k, k): v for k, v in flat.items()}
    assert "translational.q" in dotted and "rotational.hz" in dotted
    nested = MPCConfig(
        translational=SubsystemSettings(q=(2.0, 2.0, 1.0), r=(1.0, 3.0, 3.0), pop_size=12, horizon=4,
                                        control_horizon=3, du_scale=(2.0, 1.0, 1.0)),
        rotational=SubsystemSettings(hz=8.0, horizon=5, pop_size=20, generations=3, r=(0.5, 0.5, 0.5),
                                     du_max=(1, 1, 1), compensation=(0.5, 0.5, 0.5)), rho=0.25)
    for names in (flat, dotted):
        got = HierarchicalMPC.settings_for(mpc_config=MPCConfig(), **names)
        assert got == nested and got.translational.q == (2.0, 2.0, 1.0) and isinstance(got.rotational.du_max, tuple)
        assert HierarchicalMPC.resolve_kwargs(mpc_config=MPCConfig(), **names) == {"mpc_config": nested}
    # over a hierarchy: its entries, then the overrides (an alias overrides the table's dotted entry)
    paper = hierarchy_config("paper", r_translational=(1.0, 2.0, 2.0), rotational_pop_size=30)
    assert paper == hierarchy_config("paper", **{"translational.r": (1.0, 2.0, 2.0), "rotational.pop_size": 30})
    assert (paper.translational.r, paper.rotational.pop_size, paper.rotational.generations) == ((1.0, 2.0, 2.0), 30, 50)
    # a whole subsystem replaces the hierarchy's entries for it; dotted fields go on top of it
    whole = SubsystemSettings(hz=12.0, horizon=2)
    assert hierarchy_config("fast", rotational=whole).rotational == whole
    assert hierarchy_config("fast", rotational=whole, rotational_horizon=4).rotational == SubsystemSettings(hz=12.0,
                                                                                                          horizon=4)
    assert set(FLAT_ALIASES.values()) == {f"{s}.{f.name}" for s in ("translational", "rotational")
                                          for f in dataclasses.fields(SubsystemSettings)}
    assert set(MPC_SETTINGS) == {*(f.name for f in dataclasses.fields(MPCConfig)), *FLAT_ALIASES,
                                 *FLAT_ALIASES.values()}
    for entries in HIERARCHIES.values():
        assert set(entries) <= set(MPC_SETTINGS)


def test_unknown_or_repeated_setting_names_raise():
    for bad in ({"translational.qq": (1, 1, 1)}, {"yaw.q": (1, 1, 1)}, {"rotational.": 1}, {"q": (1, 1, 1)}):
        with pytest.raises(ValueError, match=r"unknown MPC setting.*valid: .*'rotational\.hz'.*'rotational_hz'"):
            HierarchicalMPC.settings_for(**bad)
    with pytest.raises(ValueError, match="given twice"):
        HierarchicalMPC.settings_for(**{"horizon": 3, "translational.horizon": 4})
    with pytest.raises(ValueError, match="takes a SubsystemSettings"):
        HierarchicalMPC.settings_for(rotational={"hz": 8.0})
