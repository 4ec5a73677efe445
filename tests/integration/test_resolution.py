"""Configuration is resolved once at the entry: the EnvConfig and the MPC's settings per condition, never per
episode, and the policy is built once per episode (no trial builds)."""

from __future__ import annotations

import functools

import pytest

import quad_formation_env.config as env_config
from agents.cli import main as cli_main
from agents.lab.evaluation import evaluate
from agents.mpc import HierarchicalMPC
from agents.mpc import settings as mpc_settings


@pytest.fixture
def counts(monkeypatch):
    seen = {"make_config": 0, "settings": 0, "mpc_built": 0}
    make, post, init = env_config.make_config, mpc_settings.MPCConfig.__post_init__, HierarchicalMPC.__init__

    def counted(name, fn):
        @functools.wraps(fn)  # keeps the signature (the CLI checks --policy-arg names against it)
        def wrapper(*a, **k):
            seen[name] += 1
            return fn(*a, **k)
        return wrapper

    monkeypatch.setattr(env_config, "make_config", counted("make_config", make))
    monkeypatch.setattr(mpc_settings.MPCConfig, "__post_init__", counted("settings", post))
    monkeypatch.setattr(HierarchicalMPC, "__init__", counted("mpc_built", init))
    return seen


@pytest.mark.parametrize("n_seeds", [1, 3])
def test_evaluate_resolves_once_and_builds_once_per_episode(counts, n_seeds):
    evaluate("mpc/fast", seeds=range(n_seeds), overrides={"duration_s": 0.5}, policy_kwargs={"generations": 2},
             record=False)
    assert counts["make_config"] == 1  # the EnvConfig of the condition
    assert counts["settings"] <= 2  # MPCConfig(): the defaults, then the hierarchy's (+ the override)
    assert counts["mpc_built"] == n_seeds


def test_the_cli_resolves_once(counts, tmp_path, capsys, monkeypatch):
    import agents.cli.evaluate

    monkeypatch.setattr(agents.cli.evaluate, "prepare_kernels", lambda *a, **k: False)  # its example arguments
    code = cli_main(["evaluate", "--policy", "mpc/fast", "--policy-arg", "generations=2", "--seeds", "0-2",
                     "--duration", "0.5", "--workers", "1", "--no-plots", "--quiet", "--out", str(tmp_path)])
    assert code == 0
    assert counts["make_config"] == 1 and counts["settings"] <= 2 and counts["mpc_built"] == 3
