"""Episode metrics: eq. (48) on the 4 Hz grid, RMSEs, counts, save/load."""

from __future__ import annotations

import math

import numpy as np
import pytest

import quad_formation_env as qf
from quad_formation_env.metrics import EpisodeRecord, EpisodeRecorder, compute_metrics
from quad_formation_env.params import Limits
from quad_formation_env.state import ATTITUDE, POSITION


def synthetic_record(rng, control_hz=4.0, seconds=5.0, n=3):
    t1 = int(seconds * control_hz) + 1
    times = np.arange(t1) / control_hz
    states = np.zeros((t1, n, 12))
    offsets = np.array([[0, 0, 0], [-4, 0, 0], [4, 0, 0]], float)[:n]
    path = np.stack([np.stack([times, np.zeros_like(times), 0.5 * times], -1)] * n, 1) + offsets
    # smooth deviations, linear in time between samples is not assumed
    states[..., POSITION] = path + 0.3 * np.sin(times)[:, None, None] * np.array([1.0, -0.5, 0.2])
    states[..., ATTITUDE] = 0.05 * np.cos(times)[:, None, None]
    refs = path.copy()
    refs[:, 1:] = states[:, :1, POSITION] + offsets[1:]
    atts = np.zeros((t1, n, 3))
    atts[..., 2] = math.pi / 6
    return EpisodeRecord(
        times_s=times, states=states, actions=np.zeros((t1 - 1, n, 4)), ref_positions=refs, path_positions=path,
        attitude_refs=atts, rewards=np.zeros((t1 - 1, n)), crashed=np.zeros(n, bool), d_safe_m=1.0, d_com_m=50.0,
        adjacency=~np.eye(n, dtype=bool), limits=Limits(), control_hz=control_hz, leader=0, offsets_m=offsets,
    )


def test_iae_is_equation_48(rng):
    rec = synthetic_record(rng)
    m = compute_metrics(rec)
    s = rec.states[1:]
    e = np.sum((s[..., POSITION] - rec.ref_positions[1:]) ** 2, -1) + np.sum(
        (s[..., ATTITUDE] - rec.attitude_refs[1:]) ** 2, -1)
    assert m["iae"] == pytest.approx(e.sum() / (rec.n_quads * (len(rec.times_s) - 1)), rel=1e-12)
    assert m["iae"] == pytest.approx(m["iae_position"] + m["iae_attitude"], rel=1e-12)


def test_iae_uses_the_4hz_grid_for_faster_records(rng):
    fast = synthetic_record(rng, control_hz=20.0)
    slow_idx = np.arange(0, len(fast.times_s), 5)
    slow = EpisodeRecord(
        times_s=fast.times_s[slow_idx], states=fast.states[slow_idx], actions=fast.actions[slow_idx[:-1]],
        ref_positions=fast.ref_positions[slow_idx], path_positions=fast.path_positions[slow_idx],
        attitude_refs=fast.attitude_refs[slow_idx], rewards=fast.rewards[slow_idx[:-1]], crashed=fast.crashed,
        d_safe_m=1.0, d_com_m=50.0, adjacency=fast.adjacency, limits=fast.limits, control_hz=4.0, leader=0,
        offsets_m=fast.offsets_m,
    )
    a, b = compute_metrics(fast), compute_metrics(slow)
    for key in ("iae", "path_rmse_m", "formation_rmse_m"):
        assert a[key] == pytest.approx(b[key], rel=1e-12), key


def test_every_count_is_taken_on_the_4hz_grid(rng):
    """A 20 Hz record whose off-grid samples violate limits, collide and lose contact counts exactly
    what its 4 Hz subsample counts; the rate-sample denominator and compute time per period too."""
    fast = synthetic_record(rng, control_hz=20.0)
    off = np.arange(len(fast.times_s)) % 5 != 0
    fast.states[off, 0, 7] = 3.0  # roll rate beyond Table 2 between the grid points
    fast.states[off, 1, 0] = fast.states[off, 0, 0] + 0.2  # quads 0 and 1 touch between the grid points
    fast.states[5, 2, 9] = -2.0  # one on-grid violation (t = 0.25 s)
    fast.compute_time_s = np.full(len(fast.times_s) - 1, 1e-3)
    idx = np.arange(0, len(fast.times_s), 5)
    slow = EpisodeRecord(
        times_s=fast.times_s[idx], states=fast.states[idx], actions=fast.actions[idx[:-1]],
        ref_positions=fast.ref_positions[idx], path_positions=fast.path_positions[idx],
        attitude_refs=fast.attitude_refs[idx], rewards=fast.rewards[idx[:-1]], crashed=fast.crashed,
        d_safe_m=1.0, d_com_m=50.0, adjacency=fast.adjacency, limits=fast.limits, control_hz=4.0, leader=0,
        offsets_m=fast.offsets_m, compute_time_s=np.full(len(idx) - 1, 5e-3),
    )
    a, b = compute_metrics(fast), compute_metrics(slow)
    assert a["violations"] == b["violations"] == 1
    assert a["collisions"] == b["collisions"] == 0 and a["min_pair_distance_m"] == b["min_pair_distance_m"]
    assert a["rate_samples"] == b["rate_samples"] == 3 * fast.n_quads * (len(idx) - 1)
    assert a["ms_per_period"] == pytest.approx(5.0) and b["ms_per_period"] == pytest.approx(5.0)
    assert a["ms_per_step"] == pytest.approx(1.0)


def test_rmse_and_pair_metrics(rng):
    rec = synthetic_record(rng)
    m = compute_metrics(rec)
    dev = 0.09 * np.sin(rec.times_s[1:]) ** 2 * (1 + 0.25 + 0.04)
    assert m["path_rmse_m"] == pytest.approx(math.sqrt(dev.mean()), rel=1e-9)
    assert m["formation_rmse_m"] == pytest.approx(0.0, abs=1e-12)
    assert m["min_pair_distance_m"] == pytest.approx(4.0)
    assert m["collisions"] == m["comm_losses"] == m["violations"] == m["crashes"] == 0
    assert math.isnan(m["ms_per_step"])


def test_counts_and_compute_time(rng):
    rec = synthetic_record(rng)
    rec.states[3:5, 1, POSITION] = rec.states[3:5, 0, POSITION] + [0.5, 0, 0]  # 2 collision steps
    rec.states[6, 2, POSITION] = rec.states[6, 0, POSITION] + [60.0, 0, 0]  # 1 comm loss (and 1 with quad 1)
    rec.states[7, 0, 7] = 2.0  # a rate violation
    rec.compute_time_s = np.full(len(rec.times_s) - 1, 0.004)
    m = compute_metrics(rec)
    assert m["collisions"] == 2
    assert m["comm_losses"] == 2
    assert m["violations"] == 1
    assert m["ms_per_step"] == pytest.approx(4.0)
    rec.done_steps = np.array([len(rec.times_s) - 1, 3, len(rec.times_s) - 1])  # quad 1 done after sample 3
    assert compute_metrics(rec)["collisions"] == 1


def test_save_load_roundtrip(tmp_path, rng):
    rec = synthetic_record(rng)
    rec.compute_time_s = np.linspace(0, 1, len(rec.times_s) - 1)
    rec.save_npz(tmp_path / "ep.npz")
    back = EpisodeRecord.load_npz(tmp_path / "ep.npz")
    assert back.limits == rec.limits and back.control_hz == rec.control_hz
    np.testing.assert_array_equal(back.states, rec.states)
    assert compute_metrics(back) == compute_metrics(rec) or np.isnan(compute_metrics(back)["ms_per_step"])


def test_record_shapes_are_checked(rng):
    rec = synthetic_record(rng)
    with pytest.raises(ValueError, match="rewards"):
        EpisodeRecord(**{**rec.__dict__, "rewards": np.zeros((3, 3))})


def test_recorder_on_the_env():
    env = qf.parallel_env(duration_s=2.0)
    rec = EpisodeRecorder(env)
    env.reset(seed=3)
    rec.start()
    u = np.array([env.config.params.hover_thrust_n * 1.1, 0, 0, 0])
    while env.agents:
        _, rewards, terms, _, infos = env.step({a: u for a in env.agents})
        rec.add(rewards, terms, infos, compute_time_s=0.001)
    record = rec.finish()
    assert record.states.shape == (9, 5, 12) and record.actions.shape == (8, 5, 4)
    np.testing.assert_allclose(record.times_s, np.arange(9) * 0.25)
    np.testing.assert_allclose(record.actions[0, 0], u)
    m = compute_metrics(record)
    assert np.isfinite(m["iae"]) and m["ms_per_step"] == pytest.approx(1.0)
