"""RLlib backend (``agents.lab.rllib_training``): runs where ``ray[rllib]`` is installed (the second
CI environment of ``.ci/run``; RLlib pins its own gymnasium), skipped elsewhere."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents.lab.evaluation import evaluate
from agents.lab.rllib_training import FeatureParallelEnv, RllibSettings, export_policy, learner_state, sb3_state
from agents.rl import RLPolicy, load_policy

ray = pytest.importorskip("ray.rllib", reason="needs ray[rllib] (pip install 'quad-formation[rllib]')")


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    from agents.lab.rllib_training import train

    out = tmp_path_factory.mktemp("rllib")
    settings = RllibSettings(total_steps=1000, train_batch_size=500, minibatch_size=250, num_epochs=1,
                             num_env_runners=1, checkpoint_every=1)
    meta, prefix = train(settings, out, log=lambda _: None)
    return settings, meta, prefix


def test_train_writes_checkpoints_and_a_policy_that_runs_without_ray(trained):
    settings, meta, prefix = trained
    assert meta["training"]["backend"] == "rllib" and meta["training"]["steps_done"] >= 1000
    assert meta["training"]["iterations"] == 2 and (prefix.parent / "checkpoints" / "iter_2").is_dir()
    assert (prefix.parent / "checkpoints" / "iter_1").is_dir()
    policy, loaded = load_policy(prefix)  # plain torch + safetensors
    assert loaded["action"]["mode"] == "translational"
    np.testing.assert_allclose(policy.log_std.detach().numpy(), -1.0, atol=0.05)  # log_std_init, after 2 updates
    res = evaluate(RLPolicy, seeds=[0, 1], overrides={"duration_s": 2.0}, policy_kwargs={"weights": str(prefix)})
    assert all(e.steps == 8 for e in res.episodes)
    assert json.loads(prefix.with_suffix(".json").read_text())["sha256"]


def test_export_maps_the_rllib_module_onto_the_same_network(tmp_path):
    """The exported SB3 network gives the RLlib module's action means and values to float32 precision."""
    import ray
    import torch
    from ray.rllib.core.columns import Columns

    from agents.lab.rllib_training import build_config

    started = not ray.is_initialized()
    if started:  # "local": not whatever cluster an address file left behind on this machine names
        ray.init(address="local", num_cpus=1, include_dashboard=False, logging_level="ERROR")
    settings = RllibSettings(num_env_runners=0, net_arch=(32, 16))
    algo = build_config(settings).build_algo()
    x = np.random.default_rng(0).uniform(-2, 2, (64, FeatureParallelEnv().features.size)).astype(np.float32)

    def forward(learner):
        module = learner.module["shared"]
        with torch.no_grad():
            obs = {Columns.OBS: torch.as_tensor(x)}
            return (module.forward_train(obs)[Columns.ACTION_DIST_INPUTS].numpy(),
                    module.compute_values(obs).numpy())

    try:
        state = learner_state(algo)
        dist_inputs, values = next(iter(algo.learner_group.foreach_learner(forward))).get()
    finally:
        algo.stop()
        if started:
            ray.shutdown()
    export_policy(state, settings, tmp_path / "p")
    policy, _ = load_policy(tmp_path / "p")
    dim = policy.action_space.shape[0]
    with torch.no_grad():
        xt = torch.as_tensor(x)
        np.testing.assert_allclose(policy._predict(xt, deterministic=True).numpy(),
                                   dist_inputs[:, :dim], atol=1e-6)
        np.testing.assert_allclose(policy.predict_values(xt)[:, 0].numpy(), values, atol=1e-5)
    assert sb3_state(state, 2)["log_std"].shape == (dim,)


def test_cli_backend_rllib(tmp_path, capsys):
    from agents import cli

    out = tmp_path / "cli"
    code = cli.main(["train-rl", "--backend", "rllib", "--steps", "400", "--num-env-runners", "1",
                     "--final-eval-seeds", "1", "--out", str(out), "--name", "p", "--quiet"])
    assert code == 0
    meta = json.loads((out / "p.json").read_text())
    assert meta["training"]["backend"] == "rllib" and meta["evaluation"]["seeds"] == [0]
    assert "wrote" in capsys.readouterr().out
