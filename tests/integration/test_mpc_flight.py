"""The conventional DE-MPC flies the paper scenario within bounds (through the evaluation harness)."""

from __future__ import annotations

import numpy as np
import pytest

from agents.lab.evaluation import evaluate
from agents.presets import resolve
from quad_formation_env.config import make_config

ConventionalMPC = resolve("mpc")


def _check(result, max_formation_rmse_m: float, min_distance_m: float) -> None:
    for ep in result.episodes:
        m = ep.metrics
        assert ep.completed, f"seed {ep.seed}: the MPC crashed or stopped early ({ep.steps} steps)"
        assert m["crashes"] == 0
        assert m["collisions"] == 0 and m["min_pair_distance_m"] > min_distance_m, m["min_pair_distance_m"]
        assert m["comm_losses"] == 0
        assert np.isfinite(m["iae"]) and m["formation_rmse_m"] < max_formation_rmse_m, m["formation_rmse_m"]
        assert np.all(np.isfinite(ep.record.actions)) and np.all(np.isfinite(ep.record.states))


def test_short_paper_flight_within_bounds():
    """8 s of the paper scenario (plant effects on), Table 3 settings: no crash, no collision
    (distance > 2 D_safe), connected, formation error bounded."""
    result = evaluate("mpc", "paper", seeds=[0], overrides={"duration_s": 8.0})
    _check(result, max_formation_rmse_m=3.0, min_distance_m=2.0)


def test_actions_stay_in_the_action_space_in_flight():
    import quad_formation_env as qfe

    env = qfe.parallel_env(scenario="paper", duration_s=3.0, **ConventionalMPC.env_overrides())
    policy = ConventionalMPC(env.public_config, pop_size=20, generations=10)
    obs, _ = env.reset(seed=1)
    policy.reset(seed=1)
    while env.agents:
        actions = policy.act(obs)
        for agent, a in actions.items():
            assert env.action_space(agent).contains(a), (agent, a)
        obs, _, _, _, infos = env.step(actions)
        assert not any(i.get("action_clipped", False) for i in infos.values())


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["paper", "paper_nominal"])
def test_full_paper_flight_within_bounds(scenario):
    """The full 50 s scenario, plant effects on and off."""
    assert make_config(scenario).duration_s == 50.0
    result = evaluate("mpc", scenario, seeds=[0])
    _check(result, max_formation_rmse_m=3.0, min_distance_m=2.0)


def test_bench_mpc_quick_smoke():
    """scripts/bench_mpc.py runs (quick mode) and reports its figures."""
    import argparse
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
    try:
        import bench_mpc
    finally:
        sys.path.pop(0)
    result = bench_mpc.run(argparse.Namespace(quick=True, repeats=1))
    for key in ("scipy_ratio", "ours_cost", "scipy_cost"):
        assert np.isfinite(result[key]) and result[key] > 0, key
    assert set(result["period_cpu_ms"]) == {"mpc", "mpc/fast"}
    assert all(np.isfinite(v) and v > 0 for v in result["period_cpu_ms"].values())
    assert "rotational DE-MPC 20 Hz" in result["loops"]["mpc/fast"]
    assert len(bench_mpc.rows(result)) >= 10


@pytest.mark.slow
@pytest.mark.parametrize("mpc, pid", [("mpc", "pid"), ("mpc/fast", "pid/fast")])
def test_default_mpc_beats_the_same_inner_loop_pid(mpc, pid):
    """Seeds 100-102 (tuning seeds), full paper episodes: the MPC's IAE is below the PID's with the same
    inner loop on every seed, and its Table 2 rate violations stay under 5 % of the rate samples."""
    seeds = [100, 101, 102]
    ours, theirs = evaluate(mpc, "paper", seeds, record=False), evaluate(pid, "paper", seeds, record=False)
    assert np.all(ours.metric("iae") < theirs.metric("iae")), (ours.metric("iae"), theirs.metric("iae"))
    assert np.all(ours.metric("violations") < 0.05 * ours.metric("rate_samples"))
    assert np.all(ours.metric("crashes") == 0) and np.all(ours.metric("collisions") == 0)
