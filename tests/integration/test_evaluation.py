"""Evaluation harness, common random numbers, plots, and the PID flying the paper scenario within bounds."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

import quad_formation_env as qf
from agents.lab import plots
from agents.lab.evaluation import EvaluationResult, aggregate, evaluate, run_episode
from agents.pid import CascadedPID
from agents.presets import resolve
from quad_formation_env.metrics import EpisodeRecord, compute_metrics

# Achieved on the paper scenario, seeds 0-9 (see agents/pid.py): IAE 2.145 +- 0.27 (max 2.57),
# formation RMSE 1.49 +- 0.10 m, path RMSE 1.41 +- 0.11 m, min distance >= 4.1 m, no crash,
# collision or communication loss. The bounds leave a margin so that only a regression fails.
PID_BOUNDS = {"iae": 3.0, "formation_rmse_m": 2.0, "path_rmse_m": 1.9, "min_pair_distance_m": 2.5}
PID_MEAN_BOUNDS = {"iae": 2.6, "formation_rmse_m": 1.75, "path_rmse_m": 1.65}
# pid_translational (behind the built-in 100 Hz attitude loop): IAE 6.9 +- 1.7 (max 9.5), min distance >= 1.85 m.
TRANSLATIONAL_BOUNDS = {"iae": 12.0, "formation_rmse_m": 3.8, "path_rmse_m": 3.8, "min_pair_distance_m": 1.2}


class Hover:
    """Constant hover thrust, no torque: a policy that ignores its observations."""

    name = "hover"

    def __init__(self, config) -> None:
        self.u = np.array([config.params.hover_thrust_n, 0, 0, 0], dtype=np.float32)

    def reset(self, seed=None) -> None:
        pass

    def act(self, observations):
        return {a: self.u for a in observations}


def _check_flight(metrics: dict, bounds: dict) -> None:
    assert metrics["crashes"] == 0 and metrics["collisions"] == 0 and metrics["comm_losses"] == 0
    for key, bound in bounds.items():
        if key == "min_pair_distance_m":
            assert metrics[key] > bound, (key, metrics[key])
        else:
            assert metrics[key] < bound, (key, metrics[key])


def test_env_rng_use_does_not_depend_on_the_policy():
    """Same seed -> same initial state and the same generator state after every step, whatever the
    actions (PID, hover, or the translational mode)."""
    runs = []
    cases = (("thrust_torque", resolve("pid/paper")), ("thrust_torque", Hover), ("translational", resolve("pid")))
    for mode, policy_cls in cases:
        env = qf.parallel_env("paper", duration_s=3.0, action_mode=mode)
        policy = policy_cls(env.public_config)
        obs, _ = env.reset(seed=7)
        trace = [env.physical_state.copy(), json.dumps(env.np_random.bit_generator.state)]
        while env.agents:
            obs, *_ = env.step(policy.act(obs))
            trace.append(json.dumps(env.np_random.bit_generator.state))
        runs.append(trace)
    for other in runs[1:]:
        np.testing.assert_array_equal(runs[0][0], other[0])
        assert runs[0][1:] == other[1:]


def test_evaluate_records_metrics_and_saves(tmp_path):
    result = evaluate("pid/paper", seeds=[0, 1], overrides={"duration_s": 5.0}, out_dir=tmp_path)
    assert isinstance(result, EvaluationResult)
    assert result.policy == "pid/paper" and result.seeds == [0, 1]
    assert result.env_overrides == {"action_mode": "thrust_torque"}
    assert all(e.completed and e.steps == 20 for e in result.episodes)
    rec = result.records[0]
    assert rec.states.shape == (21, 5, 12) and rec.actions.shape == (20, 5, 4)
    assert np.all(np.isfinite(rec.compute_time_s)) and result.summary["ms_per_step"]["mean"] > 0
    # the summary aggregates the per-seed figures
    iae = result.metric("iae")
    assert result.summary["iae"]["mean"] == pytest.approx(iae.mean())
    assert result.summary["iae"]["std"] == pytest.approx(iae.std(ddof=1))
    # files: one npz per seed plus the JSON summary; the records reproduce the metrics
    summary = json.loads((tmp_path / "pid+paper@paper_summary.json").read_text())
    assert summary["record_files"] == ["pid+paper@paper_seed0.npz", "pid+paper@paper_seed1.npz"]
    loaded = EpisodeRecord.load_npz(tmp_path / "pid+paper@paper_seed1.npz")
    assert compute_metrics(loaded)["iae"] == pytest.approx(result.episodes[1].metrics["iae"])
    assert "iae" in result.table() and "completed episodes: 2/2" in result.table()


def test_evaluate_is_deterministic_and_accepts_classes_and_factories():
    a = evaluate("pid/paper", seeds=[3], overrides={"duration_s": 3.0})
    b = evaluate(CascadedPID, seeds=[3], overrides={"duration_s": 3.0}, policy_kwargs={"hierarchy": "paper"})
    c = evaluate(lambda cfg: CascadedPID(cfg, hierarchy="paper"), seeds=[3], overrides={"duration_s": 3.0})
    for r in (b, c):
        np.testing.assert_array_equal(a.records[0].states, r.records[0].states)
    assert b.policy == "pid"
    d = evaluate("pid", seeds=[4], overrides={"duration_s": 3.0}, record=False)
    assert d.records == [] and not np.array_equal(d.metric("iae"), a.metric("iae"))


def test_bad_arguments():
    with pytest.raises(ValueError, match="valid"):
        evaluate("no_such_policy", seeds=[0])
    with pytest.raises(ValueError, match="valid"):
        evaluate("pid", scenario="no_such_scenario", seeds=[0])
    with pytest.raises(ValueError, match="conflict"):
        evaluate("pid/paper", seeds=[0], overrides={"action_mode": "translational"})
    with pytest.raises(ValueError, match="seed"):
        evaluate("pid", seeds=[])


def test_other_control_rate_is_scored_on_the_scenario_grid():
    class FastPID(CascadedPID):
        name = "pid_10hz"

        @classmethod
        def env_overrides(cls, **kwargs):
            return {**super().env_overrides(), "control_hz": 10.0}

    result = evaluate(FastPID, seeds=[0], overrides={"duration_s": 3.0})
    rec = result.records[0]
    assert rec.control_hz == 10.0 and len(rec.times_s) == 31 and result.grid_hz == 4.0
    assert result.episodes[0].metrics["iae"] == pytest.approx(compute_metrics(rec, grid_hz=4.0)["iae"])
    assert result.episodes[0].completed


def test_run_episode_calls_back_every_step():
    env = qf.parallel_env("paper", duration_s=1.0)
    seen = []
    pid = CascadedPID(env.public_config, hierarchy="paper")
    res = run_episode(env, pid, 0, on_step=lambda e: seen.append(e.time_s))
    assert seen == [0.0, 0.25, 0.5, 0.75, 1.0] and res.steps == 4


def test_aggregate_skips_non_finite():
    s = aggregate([{"a": 1.0}, {"a": float("inf")}, {"a": 3.0}])["a"]
    assert s["mean"] == 2.0 and s["n_finite"] == 2 and s["max"] == float("inf")


def test_pid_flies_the_paper_scenario_fast():
    """Two full 50 s episodes (the 10-seed version is marked slow)."""
    result = evaluate("pid", seeds=[0, 1])
    for e in result.episodes:
        assert e.completed
        _check_flight(e.metrics, PID_BOUNDS)


@pytest.mark.slow
def test_pid_flies_the_paper_scenario_10_seeds():
    result = evaluate("pid", seeds=range(10))
    for e in result.episodes:
        assert e.completed
        _check_flight(e.metrics, PID_BOUNDS)
    for key, bound in PID_MEAN_BOUNDS.items():
        assert result.summary[key]["mean"] < bound, (key, result.summary[key])


def test_translational_pid_flies_fast():
    result = evaluate("pid_translational", seeds=[0])
    assert result.episodes[0].completed
    _check_flight(result.episodes[0].metrics, TRANSLATIONAL_BOUNDS)


@pytest.mark.slow
def test_translational_pid_flies_10_seeds():
    result = evaluate("pid_translational", seeds=range(10))
    for e in result.episodes:
        assert e.completed
        _check_flight(e.metrics, TRANSLATIONAL_BOUNDS)


# ---------------------------------------------------------------- plots


@pytest.fixture(scope="module")
def short_records():
    pid = evaluate("pid", seeds=[0], overrides={"duration_s": 3.0}).records[0]
    trans = evaluate("pid_translational", seeds=[0], overrides={"duration_s": 3.0}).records[0]
    return pid, trans


def test_figures_are_written_without_pyplot(tmp_path, short_records):
    pid, trans = short_records
    had_pyplot = "matplotlib.pyplot" in sys.modules
    paths = plots.save_figures(pid, tmp_path, prefix="pid_", dpi=50)
    assert sorted(p.name for p in paths) == ["pid_formation_3d.png", "pid_inputs.png", "pid_relative_errors.png",
                                             "pid_states.png"]
    assert all(p.stat().st_size > 1000 for p in paths)
    over = plots.save_overlay(plots.labelled([("pid", pid), ("pid", trans)]), tmp_path / "overlay.png", dpi=50)
    assert over.exists()
    assert ("matplotlib.pyplot" in sys.modules) == had_pyplot
    fig = plots.states_vs_reference(pid, quad=0)
    assert len(fig.axes) == 6
    with pytest.raises(ValueError):
        plots.overlay({})


def test_animation_writer(tmp_path):
    import imageio.v3 as iio

    frames = [np.full((16, 20, 3), 40 * k, dtype=np.uint8) for k in range(4)]
    path = plots.write_animation(frames, tmp_path / "a.gif", fps=4)
    assert iio.imread(path, index=None).shape[0] == 4
    with pytest.raises(ValueError, match="gif"):
        plots.write_animation(frames, tmp_path / "a.avi", fps=4)
    with pytest.raises(ValueError):
        plots.write_animation([], tmp_path / "b.gif", fps=4)
