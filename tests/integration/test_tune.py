"""``quad-formation tune``: a short PID study finishes and writes a tuned preset that resolves and flies;
an interrupted study resumes without repeating a trial (and proposes what an uninterrupted one would);
a trained family (ppo) trains each trial's policy first; every bad input is one line and exit 2 before any
episode; a missing optuna is exit 1 naming the extra."""

from __future__ import annotations

import importlib.util
import json
import signal

import pytest

optuna = pytest.importorskip("optuna")

from agents.cli import main  # noqa: E402
from agents.lab import interrupts, tuning  # noqa: E402
from agents.lab.evaluation import evaluate  # noqa: E402
from agents.presets import resolve  # noqa: E402

SHORT = ["--duration", "5", "--workers", "1", "--quiet"]


def _tune(out, *extra, seeds="100", trials="3"):
    return ["tune", "--policy", "pid", "--trials", trials, "--seeds", seeds, "--out", str(out), *SHORT, *extra]


def _complete(out, name="pid@paper"):
    study = optuna.load_study(study_name=name, storage=tuning.storage_url(out / f"{name}_study.db"))
    return [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE], study


def test_study_writes_a_tuned_preset_that_resolves_and_flies(tmp_path, capsys):
    assert main(_tune(tmp_path)) == 0
    out = capsys.readouterr().out
    assert "trial 2 (3/3)" in out and "best: trial" in out
    tuned = tmp_path / "pid@paper_tuned.json"
    data = json.loads(tuned.read_text())
    assert data["base"] == "pid" and data["complete_trials"] == 3
    assert set(data["kwargs"]) == {"position.kp", "position.kd", "position.ki", "position.max_tilt_rad"}
    record = json.loads((tmp_path / "pid@paper_study.json").read_text())
    assert len(record["trials"]) == 3 and record["trials"][0]["shipped"]
    assert all(t["constraint_bad_episodes"] is not None for t in record["trials"])
    assert data["value"] == min(t["value"] for t in record["trials"] if t["feasible"])  # the rule, not the value
    assert record["importances"]["evaluator"] in ("fanova", "ped_anova")
    assert (tmp_path / "pid@paper_history.png").stat().st_size > 1000
    assert (tmp_path / "pid@paper_trials.csv").read_text().count("\n") == 4
    trials, _ = _complete(tmp_path)
    assert all(len(t.user_attrs["constraint"]) == 2 for t in trials)
    for spec in (str(tuned), f"tuned:{tuned}"):
        s = resolve(spec)
        assert s.kwargs["position.kp"] == data["kwargs"]["position.kp"] and s.kwargs["hierarchy"] == "builtin"
    res = evaluate(str(tuned), seeds=[0], overrides={"duration_s": 5.0}, record=False)
    assert res.episodes[0].completed
    # the budget reached: running it again flies nothing and says so
    assert main(_tune(tmp_path)) == 0
    assert "(3 complete)" in capsys.readouterr().out


def test_interrupted_study_resumes_without_repeating_a_trial(tmp_path, monkeypatch, capsys):
    ref = tmp_path / "ref"
    assert main(_tune(ref)) == 0
    reference = [t.params for t in _complete(ref)[0]]

    def stop_after_second(study, trial):
        if trial.number == 1:
            raise interrupts.Interrupted(signal.SIGINT)

    monkeypatch.setattr(tuning, "_after_trial", stop_after_second)
    run = tmp_path / "run"
    assert main(_tune(run)) == 130
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "resume with: quad-formation tune --policy pid --trials 3" in err
    assert len(_complete(run)[0]) == 2
    monkeypatch.undo()
    assert main(_tune(run)) == 0
    trials, _ = _complete(run)
    assert [t.number for t in trials] == [0, 1, 2]
    assert [t.params for t in trials] == reference  # the same points as without the interrupt


def test_trial_cut_short_is_flown_again_from_its_finished_episodes(tmp_path, monkeypatch, capsys):
    real = tuning.run_episodes
    calls = []

    def cut(tasks, *args, **kwargs):
        calls.append(len(tasks))
        if len(calls) == 2:  # trial 1: its first seed finishes, then the interrupt
            real(tasks[:1], *args, **kwargs)
            raise interrupts.Interrupted(signal.SIGINT)
        return real(tasks, *args, **kwargs)

    monkeypatch.setattr(tuning, "run_episodes", cut)
    assert main(_tune(tmp_path, seeds="100,101")) == 130
    capsys.readouterr()
    monkeypatch.undo()
    assert main(_tune(tmp_path, seeds="100,101")) == 0
    assert "resuming: 1 of 2 episodes read from" in capsys.readouterr().out
    trials, study = _complete(tmp_path)
    failed = [t for t in study.trials if t.state == optuna.trial.TrialState.FAIL]
    assert len(trials) == 3 and len(failed) == 1 and failed[0].user_attrs["interrupted"]
    retry = next(t for t in trials if t.user_attrs.get("retry_of") == failed[0].number)
    assert retry.params == failed[0].params
    assert len({json.dumps(t.params, sort_keys=True) for t in trials}) == 3  # no trial repeated


def _other_study(tmp_path):
    """A storage holding a PID study on seed 100 (no trial flown)."""
    setup = tuning.TuneSetup("pid", "paper", {"duration_s": 5.0}, [100], tuning.build_space("pid"), 3,
                             tmp_path / "other.db", "pid@paper", tmp_path,
                             preset_kwargs={"hierarchy": "builtin"})
    tuning.open_study(setup, lambda m: None)
    return str(setup.storage)


BAD = [
    (["--policy", "nosuch"], "unknown policy 'nosuch'"),
    (["--policy", "mpc", "--param", "translational.weights.foo=0:1"], "unknown MPC setting"),
    (["--param", "position.foo=0:1"], "unknown PID setting"),
    (["--param", "position.kp=1:1"], "empty range"),
    (["--param", "position.kp=2:1"], "inverted range"),
    (["--param", "position.kp=0:2:log"], "log range needs LOW > 0"),
    (["--param", "position.ki=0:1"], "not in the search space"),
    (["--param", "position.kp"], "expected NAME=LOW:HIGH"),
    (["--trials", "0"], "--trials: must be > 0"),
    (["--space", "SPACE"], "unknown PID setting"),
    (["--storage", "OTHER", "--seeds", "101"], "holds study 'pid@paper' of another setup (seeds 100 vs 101)"),
    (["--storage", "OTHER", "--seeds", "100", "--no-resume"], "never overwrites it"),
    (["--storage", "NOTDB"], "is not an SQLite database"),
    (["--policy", "ppo", "--param", "nosuch=0:1"], "unknown hyperparameter 'nosuch' for ppo"),
    (["--policy", "ppo", "--param", "n_epochs=1.5:3"], "n_epochs must be int"),
    (["--train-steps", "5"], "'pid' trains nothing per trial"),
]


@pytest.mark.parametrize(("args", "message"), BAD, ids=[m for _, m in BAD])
def test_bad_input_is_one_line_and_exit_2_before_any_episode(tmp_path, capsys, args, message):
    space = tmp_path / "space.json"
    space.write_text(json.dumps([{"name": "position.nope", "low": 0, "high": 1}]))
    notdb = tmp_path / "notdb.db"
    notdb.write_text("not a database")
    subst = {"SPACE": str(space), "NOTDB": str(notdb)}
    if "OTHER" in args:
        subst["OTHER"] = _other_study(tmp_path)
    args = [subst.get(a, a) for a in args]
    seeds = ["--seeds", "100"] if "--seeds" not in args else []
    argv = ["tune", "--policy", "pid", *seeds, "--out", str(tmp_path / "out"), *SHORT, *args]
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "out" / "episodes").exists()


def test_missing_optuna_is_exit_1_naming_the_extra(tmp_path, monkeypatch, capsys):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "optuna" else real(name, *a))
    assert main(_tune(tmp_path)) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'quad-formation[tune]'" in err


def test_trained_family_trains_each_trial_and_its_tuned_preset_flies(tmp_path, capsys):
    """ppo: each trial trains a policy with the sampled hyperparameters (tiny budget) and flies the seeds with
    it; trial 0 is the hyperparameter file's point; the tuned preset names the best trial's weights."""
    argv = ["tune", "--policy", "ppo", "--trials", "2", "--seeds", "100", "--train-steps", "2000",
            "--out", str(tmp_path), "--no-plots", *SHORT]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert out.count("trained ppo for") == 2 and "trial 1 (2/2)" in out
    data = json.loads((tmp_path / "ppo@paper_tuned.json").read_text())
    record = json.loads((tmp_path / "ppo@paper_study.json").read_text())
    first, second = record["trials"]
    assert first["shipped"] and first["hyperparams"]["learning_rate"] == 3e-4
    assert first["kwargs"]["weights"] != second["kwargs"]["weights"]
    assert data["training"]["steps"] == 2000
    assert data["training"]["hyperparams"] == record["trials"][data["trial"]]["hyperparams"]
    assert data["kwargs"] == record["trials"][data["trial"]]["kwargs"]
    res = evaluate(str(tmp_path / "ppo@paper_tuned.json"), seeds=[100], overrides={"duration_s": 5.0}, record=False)
    assert res.episodes[0].metrics["iae"] == pytest.approx(data["value"], rel=0, abs=0)
    # run again: the finished runs are reused, nothing trains
    assert main([*argv[:4], "3", *argv[5:]]) == 0
    assert capsys.readouterr().out.count("trained ppo for") == 1
