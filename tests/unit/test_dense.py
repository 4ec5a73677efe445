"""The compiled float64 actor: the SB3 networks' actions, bits independent of threads and batch size."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from gymnasium import spaces

from agents.dense import Actor, DenseNet

OBS = spaces.Box(-5.0, 5.0, (17,), dtype=np.float32)
ACT = spaces.Box(-1.0, 1.0, (3,), dtype=np.float32)


def _sb3_policy(algo: str):
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.sac.policies import SACPolicy
    from stable_baselines3.td3.policies import TD3Policy

    torch.manual_seed(0)
    lr = lambda _: 0.0  # noqa: E731
    if algo == "td3":
        return TD3Policy(OBS, ACT, lr, net_arch=[32, 16])
    if algo == "sac":
        return SACPolicy(OBS, ACT, lr, net_arch=[32, 16], activation_fn=torch.nn.Tanh)
    return ActorCriticPolicy(OBS, ACT, lr, net_arch=[32, 16], activation_fn=torch.nn.Tanh)


def _float64_mode_and_log_std(policy, x: np.ndarray):
    """The policy's Gaussian mean and log std by its own modules in float64 (TD3: its ``mu``, tanh included)."""
    xt = torch.as_tensor(x, dtype=torch.float64)
    with torch.no_grad():
        policy = policy.double()
        if hasattr(policy, "mlp_extractor"):
            return policy.action_net(policy.mlp_extractor.forward_actor(xt)).numpy(), policy.log_std.numpy()
        if hasattr(policy.actor, "latent_pi"):
            latent = policy.actor.latent_pi(xt)
            return policy.actor.mu(latent).numpy(), torch.clamp(policy.actor.log_std(latent), -20, 2).numpy()
        return policy.actor.mu(xt).numpy(), None


def _inputs(n: int = 37) -> np.ndarray:
    return np.random.default_rng(0).uniform(-5, 5, (n, OBS.shape[0])).astype(np.float32)


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_actor_gives_the_sb3_deterministic_action(algo):
    policy = _sb3_policy(algo)
    policy.set_training_mode(False)
    x = _inputs()
    with torch.no_grad():
        expected = policy._predict(torch.as_tensor(x), deterministic=True).numpy()
    got = Actor.from_sb3(policy)(x)
    mean64, _ = _float64_mode_and_log_std(policy, x)
    expected64 = np.tanh(mean64) if algo == "sac" else mean64
    assert got.dtype == np.float64 and got.shape == (len(x), 3)
    np.testing.assert_allclose(got, expected64, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-5)  # float32 torch rounding


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_sampled_actions_are_the_gaussian_of_the_policy(algo):
    policy = _sb3_policy(algo)
    x = _inputs(3)
    actor = Actor.from_sb3(policy)
    noise = np.random.default_rng(1).standard_normal((3, 3))
    mean, log_std = _float64_mode_and_log_std(policy, x)
    expected = mean + np.exp(log_std) * noise
    np.testing.assert_allclose(actor(x, noise), expected if algo == "ppo" else np.tanh(expected), rtol=0, atol=1e-12)


def test_bits_do_not_depend_on_batch_size_or_torch_threads():
    actor = Actor.from_sb3(_sb3_policy("ppo"))
    x = _inputs(65)
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        full = actor(x)
        torch.set_num_threads(2)
        again = actor(x)
    finally:
        torch.set_num_threads(threads)
    rows = np.concatenate([actor(x[i:i + 1]) for i in range(len(x))])
    np.testing.assert_array_equal(full, again)
    np.testing.assert_array_equal(full, rows)


def test_dense_net_matches_numpy_and_rejects_bad_layers():
    rng = np.random.default_rng(2)
    w1, b1, w2, b2 = rng.normal(size=(4, 3)), rng.normal(size=4), rng.normal(size=(2, 4)), rng.normal(size=2)
    net = DenseNet.from_layers([(w1, b1, "relu"), (w2, b2, "tanh")])
    x = rng.normal(size=(5, 3))
    np.testing.assert_allclose(net(x), np.tanh(np.maximum(x @ w1.T + b1, 0) @ w2.T + b2), rtol=1e-13)
    with pytest.raises(ValueError, match="width"):
        DenseNet.from_layers([(w1, b1, "relu"), (w1, b1, "tanh")])
    with pytest.raises(ValueError, match="activation"):
        DenseNet.from_layers([(w1, b1, "gelu")])
    with pytest.raises(ValueError, match=r"inputs \(B, 3\)"):
        net(np.zeros((2, 4)))
    with pytest.raises(ValueError, match="Dropout"):
        from agents.dense import _dense_layers

        _dense_layers([torch.nn.Linear(3, 4), torch.nn.Dropout()])
