"""The SB3 adapter's conventions, deterministic training, weights without pickle, RLPolicy."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO, SAC

import quad_formation_env as qf
from agents.cli import main as cli_main
from agents.lab.sb3_adapter import SwarmVecEnv
from agents.rl import (
    DEFAULT_WEIGHTS,
    ActionScaling,
    ObservationFeatures,
    RLPolicy,
    load_policy,
    policy_metadata,
)
from agents.weights_io import save_policy


def test_slots_are_single_env_quads_seeded_s_plus_m():
    env = SwarmVecEnv(3, action_mode="translational")
    assert env.num_envs == 15
    env.seed(21)
    obs = env.reset()
    for m in range(3):
        single = qf.parallel_env("paper", action_mode="translational")
        single.reset(seed=21 + m)
        assert np.array_equal(obs[5 * m:5 * m + 5], env.features(single.observation_array))
    assert env.seed(5) == [5 + j // 5 for j in range(15)]


def test_time_limit_and_terminal_observation():
    env = SwarmVecEnv(2, action_mode="translational", duration_s=1.0)  # 4 control steps
    env.seed(0)
    env.reset()
    for _ in range(4):
        obs, rew, dones, infos = env.step(np.zeros((10, 3), np.float32))
        assert rew.dtype == np.float32 and rew.shape == (10,)
    assert dones.all()
    for info in infos:
        assert info["TimeLimit.truncated"] is True
        assert info["terminal_observation"].shape == (env.features.size,)
    assert not np.array_equal(infos[0]["terminal_observation"], obs[0])  # obs is the next episode's first


def test_crash_terminates_that_quad_and_truncates_teammates():
    env = SwarmVecEnv(1, action_mode="thrust_torque")
    env.seed(0)
    env.reset()
    act = np.zeros((5, 4), np.float32)
    act[1] = [0.0, 1.0, 1.0, 0.0]  # quad_1 rolls over
    for _ in range(20):
        _, _, dones, infos = env.step(act)
        if dones.any():
            break
    assert dones.all()
    assert infos[1]["TimeLimit.truncated"] is False and infos[1]["crash_reason"] == "tilt"
    assert all(infos[j]["TimeLimit.truncated"] for j in (0, 2, 3, 4))


def test_bounded_reward_caps_episodes():
    env = SwarmVecEnv(1, action_mode="translational", reward_transform="bounded", cost_cap=1.0)
    env.seed(0)
    env.reset()
    for _ in range(30):
        _, rew, dones, infos = env.step(-np.ones((5, 3), np.float32))  # dive
        assert np.all(rew >= -1.0) and np.all(rew <= 1.0)
        if dones.any():
            break
    assert dones.all() and any(i.get("crash_reason") == "cost_cap" for i in infos)


def test_action_scaling():
    cfg = qf.make_config("paper", action_mode="translational").public()
    acc = ActionScaling.for_config(cfg)
    hover = acc.to_physical(np.zeros(3))
    assert np.allclose(hover, [cfg.params.hover_thrust_n, 0.0, 0.0])
    up = acc.to_physical(np.array([1.0, 0.0, 0.0]))  # +x acceleration: tilt towards +x
    assert up[1] > 0 and abs(up[2]) < 1e-12
    assert ActionScaling.from_spec(json.loads(json.dumps(acc.spec()))) == acc
    lin = ActionScaling.for_config(qf.make_config("paper").public())
    phys = lin.to_physical(np.array([[2.0, -2.0, 0.5, 0.0]]))
    assert phys.shape == (1, 4) and phys[0, 0] == 2 * cfg.params.hover_thrust_n and phys[0, 1] == -10.0
    feats = ObservationFeatures.for_config(cfg)
    assert ObservationFeatures.from_spec(feats.spec()).size == feats.size


def _ppo(seed: int) -> PPO:
    env = SwarmVecEnv(2, action_mode="translational", reward_transform="bounded")
    return PPO("MlpPolicy", env, n_steps=16, batch_size=80, n_epochs=2, seed=seed, device="cpu",
               policy_kwargs={"net_arch": [16, 16]})


def test_ppo_training_is_deterministic():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        params = []
        for _ in range(2):
            model = _ppo(0).learn(2 * 16 * 10)
            params.append({k: v.clone() for k, v in model.policy.state_dict().items()})
        other = _ppo(1).learn(16 * 10)
    finally:
        torch.set_num_threads(threads)
    assert params[0].keys() == params[1].keys()
    assert all(torch.equal(params[0][k], params[1][k]) for k in params[0])
    assert not all(torch.equal(params[0][k], other.policy.state_dict()[k]) for k in params[0])


@pytest.mark.parametrize("algorithm", ["ppo", "sac"])
def test_weights_roundtrip_without_pickle(tmp_path, algorithm):
    env = SwarmVecEnv(1, action_mode="translational")
    if algorithm == "ppo":
        model, arch = PPO("MlpPolicy", env, n_steps=8, batch_size=40, n_epochs=1, seed=0,
                          policy_kwargs={"net_arch": {"pi": [8], "vf": [8]}}), {"pi": [8], "vf": [8]}
        model.learn(40)
        activation = "tanh"
    else:
        model, arch = SAC("MlpPolicy", env, learning_starts=5, batch_size=16, seed=0,
                          policy_kwargs={"net_arch": [8]}), [8]
        model.learn(50)
        activation = "relu"
    meta = policy_metadata(algorithm, model.policy, env.features, env.scaling, env.public_config, arch, activation)
    prefix = tmp_path / f"{algorithm}_test"
    save_policy(model.policy, prefix, meta)
    policy, loaded_meta = load_policy(prefix)
    assert loaded_meta["algorithm"] == algorithm and loaded_meta["sha256"]
    x = torch.as_tensor(env.reset())
    with torch.no_grad():
        assert torch.equal(model.policy._predict(x, deterministic=True), policy._predict(x, deterministic=True))
    rl = RLPolicy(env.public_config, prefix)
    single = qf.parallel_env("paper", action_mode="translational")
    obs, _ = single.reset(seed=0)
    actions = rl.act(obs)
    for agent, a in actions.items():
        assert single.action_space(agent).contains(a)
    # corrupt weights and bad metadata give clear errors
    st = prefix.with_suffix(".safetensors")
    st.write_bytes(st.read_bytes()[:-7] + b"garbage")
    with pytest.raises(ValueError, match="SHA-256"):
        load_policy(prefix)
    js = prefix.with_suffix(".json")
    js.write_text("{not json")
    with pytest.raises(ValueError, match="JSON"):
        load_policy(prefix)
    with pytest.raises(ValueError, match="not found"):
        load_policy(tmp_path / "missing")


def test_rl_policy_checks_the_env():
    if not DEFAULT_WEIGHTS.with_suffix(".json").is_file():
        pytest.skip("no shipped weights")
    assert RLPolicy.env_overrides() == {"action_mode": "translational"}
    with pytest.raises(ValueError, match="action_mode"):
        RLPolicy(qf.make_config("paper").public())
    with pytest.raises(ValueError, match="n_quads"):
        RLPolicy(qf.make_config("paper", action_mode="translational", n_quads=3, formation="line").public())


def test_shipped_policy_flies_through_the_harness():
    if not DEFAULT_WEIGHTS.with_suffix(".json").is_file():
        pytest.skip("no shipped weights")
    from agents.lab.evaluation import evaluate

    result = evaluate("ppo", "paper", seeds=[0], overrides={"duration_s": 5.0}, record=False)
    assert result.summary["crashes"]["mean"] == 0
    assert np.isfinite(result.summary["iae"]["mean"])
    meta = json.loads(DEFAULT_WEIGHTS.with_suffix(".json").read_text())
    for key in ("algorithm", "observation", "action", "training", "package_version", "evaluation", "sha256"):
        assert key in meta


def test_train_rl_cli_smoke(tmp_path):
    code = cli_main(["train-rl", "--steps", "1280", "--swarms", "2", "--pretrain-steps", "200", "--final-eval-seeds",
                     "0", "--checkpoint-every", "640", "--eval-every", "1280", "--out", str(tmp_path), "--name",
                     "smoke", "--quiet"])
    assert code == 0
    meta = json.loads((tmp_path / "smoke.json").read_text())
    assert meta["training"]["steps_done"] >= 1280 and meta["algorithm"] == "ppo"
    assert (tmp_path / "checkpoints" / "smoke_640.safetensors").is_file()
    RLPolicy(qf.make_config("paper", action_mode="translational").public(), tmp_path / "smoke")


@pytest.mark.slow
def test_shipped_ppo_on_the_paper_scenario():
    """The shipped policy reproduces its recorded metrics, flies safely and beats the PID over the
    same built-in inner loop in IAE and violations (issue 11; it reached 1.26 vs 1.51 with 72 vs
    110 violations per episode: agents/weights/ppo_paper.json, docs/results.md)."""
    from agents.lab.evaluation import evaluate

    meta = json.loads(DEFAULT_WEIGHTS.with_suffix(".json").read_text())
    ppo = evaluate("ppo", "paper", seeds=range(10), record=False)
    pid = evaluate("pid_translational", "paper", seeds=range(10), record=False)
    assert ppo.summary["iae"]["mean"] == pytest.approx(meta["evaluation"]["metrics"]["iae"], rel=1e-9)
    assert ppo.summary["crashes"]["mean"] == 0 and ppo.summary["collisions"]["mean"] == 0
    assert ppo.summary["iae"]["mean"] <= pid.summary["iae"]["mean"]
    assert ppo.summary["violations"]["mean"] < pid.summary["violations"]["mean"]


def test_train_sac_smoke(tmp_path):
    from agents.lab.rl_algorithms import HyperparamError, RunSpec, load_hyperparams
    from agents.lab.rl_training import train_run

    hp = load_hyperparams("sac", "paper", {"num_swarms": 1, "batch_size": 32, "net_arch": [16], "gradient_steps": 1,
                                           "learning_starts": 50})
    data = train_run(RunSpec("sac", str(tmp_path), total_steps=600, hyperparams=hp, final_seeds=(), name="sac_smoke"))
    assert data["status"] == "done" and data["rl_steps"] >= 600
    policy = RLPolicy(qf.make_config("paper", action_mode="translational").public(), tmp_path / "sac_smoke")
    assert policy.name == "sac"
    with pytest.raises(HyperparamError, match="unknown hyperparameter 'pretrain_steps'"):
        load_hyperparams("sac", "paper", {"pretrain_steps": 10})
