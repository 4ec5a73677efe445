"""Your own policy wherever a policy name goes: module:attr, entry points, SB3 model zips; presets and names."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import agents
from agents import presets
from agents.cli import main as cli_main
from agents.lab.evaluation import evaluate
from agents.presets import DEPRECATED, PRESETS, PolicySpecError, make_env, resolve
from quad_formation_env.actions import action_bounds

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"


def test_every_preset_resolves_and_names_its_loops():
    for p in presets.public_presets():
        spec = resolve(p.name)
        assert spec.label == p.label and spec.loops() and spec.file_stem().count("@") == 0
        env = make_env(p.name, duration_s=0.5)
        policy = agents.make_policy(p.name, env.public_config)
        obs, _ = env.reset(seed=0)
        assert set(policy.act(obs)) == set(env.agents)
    assert resolve("mpc/fast").file_stem() == "mpc+fast"


def test_deprecated_names_resolve_with_one_warning():
    presets._WARNED.clear()
    with pytest.warns(FutureWarning, match="'mpc_fast' is deprecated.*'mpc/fast'"):
        assert resolve("mpc_fast").name == "mpc/fast"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert resolve("mpc_fast").name == "mpc/fast"  # once per process
    assert set(DEPRECATED.values()) <= set(PRESETS)


def test_a_mismatched_env_names_the_fix():
    env = agents.make_env("pid/paper")  # thrust_torque
    with pytest.raises(ValueError, match=r"action_mode='translational'.*agents.make_env"):
        agents.make_policy("mpc", env.public_config)


def test_module_attr_spec_flies_beside_the_baselines_on_workers(tmp_path):
    """The user module is imported by name in every worker (PYTHONPATH), with common random numbers."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(EXAMPLES), os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, "-m", "agents.cli", "compare", "--policies", "my_policy:PDPolicy,pid",
                          "--seeds", "0,1", "--duration", "2", "--workers", "2", "--no-plots", "--quiet",
                          "--out", str(tmp_path)], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "| my_policy:PDPolicy |" in out.stdout and "| PID |" in out.stdout
    sys.path.insert(0, str(EXAMPLES))
    try:
        serial = evaluate("my_policy:PDPolicy", seeds=[0, 1], overrides={"duration_s": 2.0})
    finally:
        sys.path.remove(str(EXAMPLES))
    data = json.loads((tmp_path / "compare.json").read_text())["results"]["paper"]["my_policy:PDPolicy"]
    assert [e["metrics"]["iae"] for e in data["episodes"]] == list(serial.metric("iae"))


def test_bad_user_specs_are_one_line_exit_2(capsys):
    for spec, text in (("no_such_module:Thing", "cannot be loaded: ModuleNotFoundError"),
                       ("agents.pid:NoSuchClass", "cannot be loaded: AttributeError"),
                       ("sb3:/no/such/model.zip", "no stable-baselines3 model zip")):
        with pytest.raises(SystemExit) as exc:
            cli_main(["evaluate", "--policy", spec, "--seeds", "0", "--quiet"])
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip()
        assert text in err and len(err.splitlines()) == 1, err


def test_entry_point_group_registers_third_party_policies(tmp_path, monkeypatch):
    dist = tmp_path / "thirdparty-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: thirdparty\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text(f"[{presets.ENTRY_POINT_GROUP}]\nmy-pd = my_policy:PDPolicy\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.syspath_prepend(str(EXAMPLES))
    spec = resolve("my-pd")
    assert (spec.kind, spec.target) == ("object", "my_policy:PDPolicy")
    result = evaluate("my-pd", seeds=[0], overrides={"duration_s": 1.0})
    assert result.policy == "my-pd" and result.episodes[0].completed


def _save_sb3(model_cls, env, path: Path, **kwargs) -> Path:
    model = model_cls("MlpPolicy", env, seed=0, device="cpu", **kwargs)
    model.save(path)
    return path


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_sb3_zip_on_the_swarm_adapter_acts_like_the_model(tmp_path, algo):
    from stable_baselines3 import PPO, SAC, TD3

    from agents.lab.sb3_adapter import SwarmVecEnv

    cls = {"ppo": PPO, "sac": SAC, "td3": TD3}[algo]
    extra = {"n_steps": 8, "batch_size": 8} if algo == "ppo" else {"learning_starts": 0}
    vec = SwarmVecEnv(1, "paper", action_mode="translational")
    path = _save_sb3(cls, vec, tmp_path / f"{algo}.zip", **extra)
    spec = resolve(f"sb3:{path}")
    env = make_env(spec, duration_s=1.0)
    policy = spec(env.public_config)
    obs, _ = env.reset(seed=0)
    act = policy.act(obs)
    model = cls.load(path, device="cpu")
    feats = policy.features(np.stack([obs[a] for a in env.agents]))
    expected, _ = model.predict(feats, deterministic=True)
    phys = policy.scaling.to_physical(np.clip(expected, -1, 1))
    np.testing.assert_allclose(np.stack([act[a] for a in env.agents]), phys, rtol=1e-5, atol=1e-5)
    result = evaluate(f"sb3:{path}", seeds=[0], overrides={"duration_s": 1.0})
    assert result.episodes[0].steps > 0


def test_sb3_zip_of_the_team_view_and_a_wrong_scenario(tmp_path, capsys):
    from stable_baselines3 import PPO

    team = gym.make("QuadFormation-v0")
    path = _save_sb3(PPO, team, tmp_path / "team.zip", n_steps=8, batch_size=8)
    spec = resolve(f"sb3:{path}")
    env = make_env(spec, duration_s=1.0)
    policy = spec(env.public_config)
    obs, _ = env.reset(seed=0)
    act = policy.act(obs)
    model = PPO.load(path, device="cpu")
    flat = np.concatenate([obs[a] for a in env.agents]).astype(np.float32)
    expected, _ = model.predict(flat, deterministic=True)
    low, high, _ = action_bounds(env.public_config)
    phys = (high + low) / 2 + (high - low) / 2 * np.clip(expected.reshape(5, -1), -1, 1)
    np.testing.assert_allclose(np.stack([act[a] for a in env.agents]), phys, rtol=1e-5, atol=1e-4)
    tracking = gym.make("QuadTracking-v0")
    one = _save_sb3(PPO, tracking, tmp_path / "one.zip", n_steps=8, batch_size=8)
    with pytest.raises(SystemExit) as exc:  # trained on one quad: the paper's five-quad formation does not fit
        cli_main(["evaluate", "--policy", f"sb3:{one}", "--scenario", "paper", "--seeds", "0", "--quiet"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "n_quads" in err and len(err.strip().splitlines()) == 1


def test_spec_errors():
    with pytest.raises(PolicySpecError, match="unknown policy 'nope'.*mpc/fast"):
        resolve("nope")
    with pytest.raises(ValueError, match="already registered"):
        presets.register("pid", "agents.pid:CascadedPID", label="x", summary="y")
    with pytest.raises(ValueError, match="family"):
        presets.register("Bad Name", "agents.pid:CascadedPID", label="x", summary="y")
