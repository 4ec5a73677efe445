"""The RL benchmark: every SB3 row through ``train-rl --algo``, the learning curve, ``rl-benchmark`` killed
with SIGKILL and resumed (finished runs reused, not retrained), its aggregation, and bad inputs."""

from __future__ import annotations

import csv
import importlib.util
import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import quad_formation_env as qf
from agents import cli
from agents.lab.rl_algorithms import (
    ALGORITHMS,
    CURVE_COLUMNS,
    HyperparamError,
    RunFolder,
    RunPolicy,
    load_hyperparams,
)

ROOT = Path(__file__).resolve().parents[2]
TINY = {  # seconds per algorithm: one swarm, a few hundred agent-steps
    "ppo": ["num_swarms=1", "n_steps=40", "batch_size=40", "n_epochs=1", "pretrain_steps=100"],
    "a2c": ["num_swarms=1", "n_steps=8", "pretrain_steps=0"],
    "sac": ["num_swarms=1", "learning_starts=50", "batch_size=32", "gradient_steps=1"],
    "td3": ["num_swarms=1", "learning_starts=50", "batch_size=32", "gradient_steps=1"],
    "tqc": ["num_swarms=1", "learning_starts=50", "batch_size=32", "gradient_steps=1", "n_quantiles=5"],
}
SB3_ROWS = [a for a in ("ppo", "a2c", "sac", "td3", "tqc")
            if a != "tqc" or importlib.util.find_spec("sb3_contrib") is not None]


@pytest.mark.parametrize("algo", SB3_ROWS)
def test_train_rl_every_sb3_algorithm_with_a_curve(tmp_path, algo):
    out = tmp_path / algo
    code = cli.main(["train-rl", "--algo", algo, "--steps", "400", "--hyperparams", *TINY[algo], "eval_every=200",
                     "--curve-seeds", "10", "--final-eval-seeds", "1", "--out", str(out), "--quiet"])
    assert code == 0
    with (out / "curve.csv").open() as f:
        reader = csv.DictReader(f)
        rows = list(reader)
    assert reader.fieldnames == [*CURVE_COLUMNS, "iae_seed10"]
    assert [int(r["rl_steps"]) for r in rows] == [0, 200, 400]
    assert all(float(r["cpu_seconds"]) >= 0 and float(r["iae_mean"]) > 0 for r in rows)
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "done" and run["settings"]["hyperparams"]["num_swarms"] == 1
    assert run["final"]["seeds"] == [0] and len(run["final"]["iae"]) == 1
    meta = json.loads((out / f"{algo}_paper.json").read_text())
    assert meta["algorithm"] == algo and meta["training"]["hyperparams"]["net_arch"] == [64, 64]
    policy = RunPolicy(qf.make_config("paper", action_mode="translational").public(), str(out))
    obs, _ = qf.parallel_env("paper", action_mode="translational").reset(seed=0)
    assert set(policy.act(obs)) == set(obs)
    # a second call reuses the finished run
    assert cli.main(["train-rl", "--algo", algo, "--steps", "400", "--hyperparams", *TINY[algo], "eval_every=200",
                     "--curve-seeds", "10", "--final-eval-seeds", "1", "--out", str(out), "--quiet"]) == 0
    assert json.loads((out / "run.json").read_text())["sessions"] == [0]


def test_hyperparameter_files_fit_their_sb3_classes():
    from agents.lab.rl_training import check_hyperparams

    ppo = load_hyperparams("ppo", "paper")
    assert (ppo["n_timesteps"], ppo["pretrain_steps"], ppo["gamma"], ppo["n_steps"]) == (6_000_000, 100_000, 0.97, 64)
    shipped = json.loads((ROOT / "agents" / "weights" / "ppo_paper.json").read_text())["training"]
    for key in ("learning_rate", "gamma", "n_steps", "batch_size", "n_epochs", "gae_lambda", "clip_range",
                "ent_coef", "log_std_init", "cost_cap", "reward_transform", "num_swarms", "pretrain_steps"):
        assert ppo[key] == shipped[key], key
    for algo in SB3_ROWS:
        check_hyperparams(algo, load_hyperparams(algo, "paper"))
    assert {"ppo", "a2c", "sac", "td3", "tqc"} <= set(ALGORITHMS)


KILLER = textwrap.dedent("""
    import os, signal, sys
    from agents import cli
    from agents.lab import rl_algorithms

    commit, count = rl_algorithms.RunFolder.commit_checkpoint, [0]

    def commit_then_maybe_die(self, *args, **kwargs):
        out = commit(self, *args, **kwargs)
        count[0] += 1
        if count[0] == int(sys.argv[1]):
            os.killpg(0, signal.SIGKILL)
        return out

    rl_algorithms.RunFolder.commit_checkpoint = commit_then_maybe_die
    sys.exit(cli.main(sys.argv[2:]))
""")


@pytest.mark.skipif(importlib.util.find_spec("rliable") is None, reason="needs rliable (pip install "
                                                                        "'quad-formation[bench]')")
def test_rl_benchmark_killed_resumes_and_aggregates(tmp_path):
    out = tmp_path / "bench"
    args = ["rl-benchmark", "--algos", "ppo,a2c", "--seeds", "0-1", "--steps", "400", "--evals", "2",
            "--hyperparams", "num_swarms=1", "ppo.n_steps=40", "ppo.batch_size=40", "ppo.n_epochs=1",
            "pretrain_steps=0", "--final-seeds", "0-1", "--curve-seeds", "10-11", "--checkpoint-evals", "1",
            "--workers", "1", "--bootstrap-reps", "200", "--references", "pid,pid/paper,ppo", "--out", str(out)]
    # each run commits a checkpoint at its two curve points after step 0 (the end of training is the second):
    # the 3rd commit is the second run's first
    killed = subprocess.run([sys.executable, "-c", KILLER, "3", *args], cwd=tmp_path, capture_output=True,
                            text=True, timeout=300, start_new_session=True)
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    first, second = out / "ppo_paper_seed0", out / "ppo_paper_seed1"
    assert RunFolder(first).read()["status"] == "done"
    assert RunFolder(second).read()["status"] == "running" and RunFolder(second).latest_checkpoint() is not None
    stamps = {p.name: p.read_bytes() for p in first.iterdir() if p.is_file()}

    done = subprocess.run([sys.executable, "-m", "agents", *args], cwd=tmp_path, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    assert "ppo seed 0: finished run reused" in done.stdout
    assert "ppo seed 1: resumed from the checkpoint at 200 agent-steps" in done.stdout
    assert {p.name: p.read_bytes() for p in first.iterdir() if p.is_file()} == stamps  # not trained again
    assert RunFolder(second).read()["sessions"] == [0, 200]
    with (second / "curve.csv").open() as f:
        curve = list(csv.DictReader(f))
    assert [r["agent_steps"] for r in curve] == ["0", "200", "400"]  # the rows kept at resume stay integers
    assert all(r["rl_steps"].isdigit() for r in curve)
    for name in ("benchmark.md", "benchmark.json", "curves.png", "profiles.png", "references.json"):
        assert (out / name).is_file(), name
    table = json.loads((out / "benchmark.json").read_text())
    rows = {r["name"]: r for r in table["rows"]}
    assert rows["pid"]["iqm_score"] == pytest.approx(1.0)
    # a reference that is also an algorithm (the shipped ppo preset beside the ppo runs) gets a row of its own
    assert rows["ppo preset"]["reference"] and rows["ppo preset"]["runs"] == 1 and not rows["ppo"]["reference"]
    assert table["references"] == ["pid", "pid/paper", "ppo preset"] and "p_improve_ppo preset" in rows["a2c"]
    for algo in ("ppo", "a2c"):
        assert rows[algo]["runs"] == 2 and rows[algo]["iqm_ci"][0] <= rows[algo]["iqm_score"] <= rows[algo]["iqm_ci"][1]
        assert 0.0 <= rows[algo]["p_improve_pid"] <= 1.0 and "p_improve_pid/paper" in rows[algo]
        assert rows[algo]["cpu_seconds"] > 0 and rows[algo]["reached_reference"].endswith("/2")
    assert "| ppo |" in (out / "benchmark.md").read_text()
    # the wall-time record: the killed invocation up to its last finished run, then the rerun, finished
    killed_entry, rerun = table["invocations"]
    assert not killed_entry["finished"] and killed_entry["trained"] == 1 and killed_entry["wall_s"] > 0
    assert rerun["finished"] and (rerun["reused"], rerun["resumed"], rerun["trained"]) == (1, 1, 2)
    assert json.loads((out / "invocations.json").read_text()) == table["invocations"]
    assert "over 2 invocation(s), 1 of them interrupted" in (out / "benchmark.md").read_text()
    # the results page's section 8 from this folder: the table, both figures, the invocations, the command
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
    import make_results

    page = make_results.build({k: tmp_path / "none" for k in make_results.RUNS}, tmp_path / "r.md", tmp_path / "f",
                              rl_benchmark=out).read_text()
    section = page.split("## 8. RL benchmark", 1)[1]
    assert "| ppo |" in section and "| a2c |" in section and "no (killed)" in section
    assert sorted(p.name for p in (tmp_path / "f").glob("rl_benchmark_*")) == ["rl_benchmark_curves.png",
                                                                              "rl_benchmark_profiles.png"]
    assert "--algos ppo,a2c" in section
    assert "Not run yet" in make_results.build({}, tmp_path / "r2.md", tmp_path / "f2",
                                               rl_benchmark=tmp_path / "none").read_text().split("## 8.", 1)[1]
    # a run folder is a policy spec (compare, evaluate): its weights through RLPolicy
    from agents.lab.evaluation import evaluate
    from agents.presets import resolve

    spec = resolve(f"run:{first}")
    assert spec.kwargs == resolve(str(first)).kwargs and spec.kwargs["sha256"]
    flown = evaluate(f"run:{first}", "paper", seeds=[0], overrides={"duration_s": 2.0}, record=False)
    assert flown.summary["iae"]["mean"] > 0


@pytest.mark.skipif(importlib.util.find_spec("rliable") is None, reason="needs rliable")
def test_probability_of_improvement_is_rliables():
    import numpy as np
    from rliable import metrics

    from agents.lab.rl_benchmark import normalized_scores, poi_interval, probability_of_improvement

    rng = np.random.default_rng(0)
    for _ in range(5):
        x, y = rng.random((3, 10)).round(1), rng.random((1, 10)).round(1)
        assert probability_of_improvement(x, y) == pytest.approx(metrics.probability_of_improvement(x, y))
    point, (lo, hi) = poi_interval(x, y, reps=500)
    assert lo <= point <= hi
    assert normalized_scores([2.0, float("nan"), 0.5], [1.0, 1.0, 1.0]).tolist() == [0.5, 0.0, 2.0]


BAD = [
    (["train-rl", "--algo", "dqn"], "invalid choice: 'dqn'"),
    (["train-rl", "--algorithm", "dqn"], "invalid choice"),
    (["train-rl", "--hyperparams", "foo=1"], "unknown hyperparameter 'foo' for ppo"),
    (["train-rl", "--algo", "sac", "--hyperparams", "gradient_steps=1.5"], "gradient_steps must be int"),
    (["train-rl", "--hyperparams", "activation=gelu"], "unknown activation 'gelu'"),
    (["train-rl", "--steps", "100", "--eval-every", "1000"], "too small for one evaluation"),
    (["train-rl", "--steps", "10"], "less than one vector step"),
    (["train-rl", "--curve-seeds", "3-12"], "overlap"),
    (["rl-benchmark", "--seeds", "x"], "invalid seeds"),
    (["rl-benchmark", "--algos", "ppo,dqn"], "invalid choice: 'dqn'"),
    (["rl-benchmark", "--steps", "10", "--evals", "20"], "too small for 20 evaluations"),
    (["rl-benchmark", "--bootstrap-reps", "10"], "--bootstrap-reps must be >= 100"),
    (["rl-benchmark", "--curve-seeds", "5-12"], "overlap"),
    (["rl-benchmark", "--algos", "ppo", "--hyperparams", "sac.gamma=0.9"], "not among --algos"),
    (["rl-benchmark", "--algos", "ppo", "--hyperparams", "gamma=high"], "gamma must be float"),
    (["rl-benchmark", "--references", "nope"], "unknown policy 'nope'"),
]


@pytest.mark.parametrize(("argv", "message"), BAD)
def test_bad_inputs_exit_2_before_training(tmp_path, capsys, argv, message):
    if argv[0] == "rl-benchmark" and importlib.util.find_spec("rliable") is None:
        pytest.skip("rl-benchmark checks rliable first")
    with pytest.raises(SystemExit) as e:
        cli.main([*argv, "--out", str(tmp_path / "out")])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err
    assert not (tmp_path / "out" / "run.json").exists()


def test_bad_hyperparameter_file_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.yml"
    bad.write_text("defaults:\n  n_timesteps: 1000\n  benchmark_steps: 1000\n  eval_every: 0\n  num_swarms: 1\n"
                   "paper:\n  n_timesteps: lots\n")
    with pytest.raises(SystemExit) as e:
        cli.main(["train-rl", "--hyperparams-file", str(bad), "--out", str(tmp_path / "out")])
    assert e.value.code == 2 and "n_timesteps must be int" in capsys.readouterr().err
    with pytest.raises(HyperparamError, match="unknown hyperparameter 'bogus'"):
        bad.write_text(bad.read_text().replace("n_timesteps: lots", "bogus: 1"))
        load_hyperparams("ppo", "paper", path=bad)


def test_missing_extras_exit_1(tmp_path, capsys, monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name in ("sb3_contrib", "rliable") else real(name, *a))
    assert cli.main(["train-rl", "--algo", "tqc", "--out", str(tmp_path / "a")]) == 1
    assert "pip install 'quad-formation[tqc]'" in capsys.readouterr().err
    assert cli.main(["rl-benchmark", "--out", str(tmp_path / "b")]) == 1
    assert "pip install 'quad-formation[bench]'" in capsys.readouterr().err


def test_a_folder_with_another_run_is_refused(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / "run.json").write_text(json.dumps({"status": "done", "fingerprint": "0" * 16, "settings": {"seed": 5}}))
    with pytest.raises(SystemExit) as e:
        cli.main(["train-rl", "--out", str(out)])
    assert e.value.code == 2 and "holds another run" in capsys.readouterr().err
    assert os.path.getsize(out / "run.json") > 0
