"""MAPPO / IPPO on torchrl (agents.lab.marl_training): the env's global state, tiny runs whose
exported actor flies through RLPolicy, a bit-identical resume, the missing-extra message."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

import quad_formation_env as qf
from agents.lab import marl_training
from agents.lab.rl_algorithms import RunFolder, RunSpec, get_algorithm, load_hyperparams, run_training
from agents.rl import ObservationFeatures, RLPolicy

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

TINY = {"num_swarms": 2, "rollout_steps": 4, "minibatch_size": 20, "n_epochs": 1}
BATCH = 2 * 4 * 5  # agent-steps of one TINY batch


def tiny_spec(algo: str, out, **kw) -> RunSpec:
    base = {"algo": algo, "out": str(out), "total_steps": 4 * BATCH, "hyperparams": load_hyperparams(algo, "paper",
                                                                                                       TINY),
            "eval_every": 2 * BATCH, "curve_seeds": (10,), "final_seeds": (0,), "checkpoint_evals": 1, "seed": 3}
    return RunSpec(**{**base, **kw})


def test_global_state_is_the_parallel_envs_state():
    env_cls, _ = marl_training._torch_classes()
    hp = marl_training.settings_of(tiny_spec("mappo", "unused"))
    env = env_cls(qf.make_config("paper", action_mode="translational"), 2, hp)
    env.set_seed(7)
    td = env.reset()
    single = qf.parallel_env("paper", action_mode="translational")
    single.reset(seed=8)  # swarm 1 of seed 7
    action = np.full((2, 5, 3), 0.1, np.float32)
    for _ in range(3):
        assert np.array_equal(td["state"][1].numpy(), single.state())
        assert np.array_equal(td["quad", "observation"][1].numpy(), env.features(single.observation_array))
        td = env.step(td.set(("quad", "action"), torch.from_numpy(action)))["next"]
        phys = env.scaling.to_physical(action[1])
        single.step({a: phys[i] for i, a in enumerate(single.agents)})


@pytest.mark.parametrize("algo", ["mappo", "ippo"])
def test_tiny_run_exports_a_policy_rlpolicy_flies(algo, tmp_path):
    data = run_training(tiny_spec(algo, tmp_path))
    assert data["status"] == "done" and data["agent_steps"] == 4 * BATCH and data["evaluations"] == 3
    curve = (tmp_path / "curve.csv").read_text().splitlines()
    assert [int(r.split(",")[0]) for r in curve[1:]] == [0, 2 * BATCH, 4 * BATCH]
    meta = json.loads((tmp_path / "policy.json").read_text())
    assert meta["algorithm"] == "ppo" and meta["training"]["algo"] == algo
    assert meta["training"]["backend"] == "torchrl"
    env = qf.parallel_env("paper", action_mode="translational", duration_s=5.0)
    policy = RLPolicy(env.public_config, tmp_path / "policy")
    obs, _ = env.reset(seed=0)
    feats = ObservationFeatures.for_config(env.public_config)(env.observation_array)
    from agents.lab.evaluation import evaluate

    result = evaluate(lambda cfg: RLPolicy(cfg, tmp_path / "policy"), "paper", seeds=[0],
                      overrides={"action_mode": "translational", "duration_s": 5.0}, record=False)
    assert np.isfinite(result.summary["iae"]["mean"])
    acts = policy.act_normalized(feats)
    assert acts.shape == (5, 3) and np.all(np.abs(acts) <= 1.0)


def test_export_matches_the_torchrl_actor(tmp_path):
    spec = tiny_spec("ippo", tmp_path)
    s = marl_training.settings_of(spec)
    env_cls, _ = marl_training._torch_classes()
    env = env_cls(qf.make_config("paper", action_mode="translational"), 2, s)
    torch.manual_seed(0)
    actor, critic = marl_training.build_modules("ippo", env, s)
    with torch.no_grad():  # move every weight off its initial value
        for p in [*actor.parameters(), *critic.parameters()]:
            p.add_(0.1 * torch.randn_like(p))
    policy, meta = marl_training.export_policy(env, actor, critic, "ippo", s)
    td = env.reset()
    with torch.no_grad():
        loc = actor.module[0](td)["quad", "loc"].numpy().reshape(-1, 3)
        value = critic(td)["quad", "state_value"].numpy().reshape(-1)
    rl = RLPolicy.from_network(env.public_config, policy, meta)
    feats = td["quad", "observation"].numpy().reshape(-1, env.features.size)
    assert np.allclose(rl.act_normalized(feats), np.clip(loc, -1, 1), atol=1e-5)
    with torch.no_grad():
        sb3_value = policy.predict_values(torch.from_numpy(feats)).numpy().reshape(-1)
    assert np.allclose(sb3_value, value, atol=1e-5)


def test_resume_after_an_interruption_is_bit_identical(tmp_path, monkeypatch, capsys):
    whole = run_training(tiny_spec("mappo", tmp_path / "whole"))
    commit = RunFolder.commit_checkpoint

    def commit_then_die(self, steps, write, state):
        path = commit(self, steps, write, state)
        if steps == 2 * BATCH:
            raise KeyboardInterrupt  # stands in for a kill right after the checkpoint
        return path

    monkeypatch.setattr(RunFolder, "commit_checkpoint", commit_then_die)
    with pytest.raises(KeyboardInterrupt):
        run_training(tiny_spec("mappo", tmp_path / "cut"))
    monkeypatch.setattr(RunFolder, "commit_checkpoint", commit)
    assert json.loads((tmp_path / "cut" / "run.json").read_text())["status"] == "running"
    capsys.readouterr()
    resumed = run_training(tiny_spec("mappo", tmp_path / "cut"))
    assert f"resumed from the checkpoint at {2 * BATCH} agent-steps" in capsys.readouterr().out
    assert resumed["agent_steps"] == whole["agent_steps"] and resumed["evaluations"] == whole["evaluations"]
    weights = [(tmp_path / d / "policy.safetensors").read_bytes() for d in ("whole", "cut")]
    assert weights[0] == weights[1]
    assert resumed["final"]["iae"] == whole["final"]["iae"]
    def curve(run: str) -> list[dict[str, float]]:  # every column but the timings
        rows = RunFolder(tmp_path / run).curve_csv.read_text().splitlines()
        keys = rows[0].split(",")
        return [{k: float(v) for k, v in zip(keys, r.split(","), strict=True) if not k.endswith("seconds")}
                for r in rows[1:]]

    assert curve("cut") == curve("whole")


def test_missing_torchrl_names_the_extra(tmp_path, monkeypatch, capsys):
    from agents.cli import main as cli_main

    monkeypatch.setitem(sys.modules, "torchrl", None)  # import torchrl -> ImportError, find_spec -> None
    assert get_algorithm("mappo").missing() == "pip install 'quad-formation[torchrl]'"
    code = cli_main(["train-rl", "--algo", "mappo", "--steps", "1000", "--out", str(tmp_path / "run"), "--quiet"])
    assert code == 1
    assert "pip install 'quad-formation[torchrl]'" in capsys.readouterr().err
