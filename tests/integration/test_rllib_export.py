"""The RLlib backend's env and export, without Ray (these run in the main environment; the
training itself is ``test_rllib.py``, in RLlib's own venv)."""

from __future__ import annotations

import numpy as np
import torch

from agents.lab.rllib_training import FeatureParallelEnv, RllibSettings, export_policy
from agents.rl import RLPolicy, load_policy


def test_feature_env_passes_the_pettingzoo_parallel_api_test():
    from pettingzoo.test import parallel_api_test

    parallel_api_test(FeatureParallelEnv(duration_s=3.0), num_cycles=20)


def test_episode_ends_for_every_quad_at_once():
    env = FeatureParallelEnv(duration_s=1.0, cost_cap=1e-9)  # every step exceeds the cap
    env.reset(seed=0)
    _, rew, term, trunc, _ = env.step({a: np.zeros(3, np.float32) for a in env.agents})
    assert all(trunc.values()) and all(term.values()) and env.agents == []
    assert all(r == -1.0 for r in rew.values())


def _rllib_like_state(rng, obs_dim: int, act_dim: int, arch=(32, 16)) -> dict[str, np.ndarray]:
    """Random tensors named and shaped as RLlib's default PPO module (separate actor / critic MLPs)."""
    state, sizes = {}, [obs_dim, *arch]
    for enc in ("actor_encoder", "critic_encoder"):
        for i in range(len(arch)):
            state[f"encoder.{enc}.net.mlp.{2 * i}.weight"] = rng.normal(0, 0.3, (sizes[i + 1], sizes[i]))
            state[f"encoder.{enc}.net.mlp.{2 * i}.bias"] = rng.normal(0, 0.1, sizes[i + 1])
    state["pi.net.mlp.0.weight"] = rng.normal(0, 0.3, (act_dim, arch[-1]))
    state["pi.net.mlp.0.bias"] = np.zeros(act_dim)
    state["vf.net.mlp.0.weight"], state["vf.net.mlp.0.bias"] = rng.normal(0, 0.3, (1, arch[-1])), np.ones(1)
    state["pi.log_std"] = np.full(act_dim, -0.7)
    return {k: np.asarray(v, np.float32) for k, v in state.items()}


def _mlp(state, enc, x):
    for i in range(2):
        x = np.tanh(x @ state[f"encoder.{enc}.net.mlp.{2 * i}.weight"].T + state[f"encoder.{enc}.net.mlp.{2 * i}.bias"])
    return x


def test_export_is_the_same_network_and_runs_as_a_policy(tmp_path):
    settings = RllibSettings(net_arch=(32, 16))
    env = FeatureParallelEnv()
    state = _rllib_like_state(np.random.default_rng(0), env.features.size, env.scaling.dim)
    export_policy(state, settings, tmp_path / "p", eval_seeds=[0], extra_key="kept")
    policy, meta = load_policy(tmp_path / "p")
    assert meta["extra_key"] == "kept" and meta["evaluation"]["seeds"] == [0]
    x = np.random.default_rng(1).uniform(-2, 2, (32, env.features.size)).astype(np.float32)
    mean = _mlp(state, "actor_encoder", x) @ state["pi.net.mlp.0.weight"].T + state["pi.net.mlp.0.bias"]
    value = _mlp(state, "critic_encoder", x) @ state["vf.net.mlp.0.weight"].T + state["vf.net.mlp.0.bias"]
    with torch.no_grad():
        xt = torch.as_tensor(x)
        np.testing.assert_allclose(policy._predict(xt, deterministic=True).numpy(), mean, atol=1e-5)
        np.testing.assert_allclose(policy.predict_values(xt).numpy(), value, atol=1e-5)
    np.testing.assert_array_equal(policy.log_std.detach().numpy(), state["pi.log_std"])
    obs, _ = env.env.reset(seed=0)
    act = RLPolicy(env.public_config, weights=tmp_path / "p").act(obs)
    assert set(act) == set(obs) and all(a.shape == (3,) and np.all(np.isfinite(a)) for a in act.values())
