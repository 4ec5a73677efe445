"""Fig. 9 report: windows, RMSE, the online-adapted rollouts, the checks and the report on a tiny data set."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from agents.lab import datagen
from agents.lab.prediction_report import (
    HORIZONS,
    MODELS,
    _checks,
    fig9_report,
    online_rollouts,
    rmse_by_horizon,
    windows_np,
)
from agents.rnn import SUBSYSTEMS, AdaptConfig, DynamicalRNN, rnn_rollout_np
from agents.weights_io import save_weights


def _rnn(subsystem: str) -> DynamicalRNN:
    gen = torch.Generator().manual_seed(1)
    v_mean = [0.0, 0.0, 14.7] if subsystem == "translational" else [0.0, 0.0, 0.0]
    return DynamicalRNN(subsystem, [0.7, 0.7, 0.6, 0.6, 0.4, 0.4], [2.0, 2.0, 1.5], v_mean, generator=gen)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A small dithered PID data set (3 episodes x 30 s, one per split)."""
    path = tmp_path_factory.mktemp("data") / "tiny.npz"
    cfg = datagen.DataConfig.dithered(n_episodes=3, episode_s=30.0, hold_s=(5.0, 6.0), open_loop_every=6)
    datagen.save(*datagen.generate(cfg, seed=2), path)
    return path


def test_windows_and_rmse():
    states = np.arange(2 * 11 * 6, dtype=float).reshape(2, 11, 6)
    inputs = np.ones((2, 10, 3))
    x0, u, y = windows_np(states, inputs, 3)
    assert x0.shape == (2, 8, 6) and u.shape == (2, 8, 3, 3) and y.shape == (2, 8, 3, 6)
    np.testing.assert_array_equal(y[1, 4, 2], states[1, 7])
    err = np.zeros_like(y)
    err[..., 0, :] = 2.0
    np.testing.assert_allclose(rmse_by_horizon(y + err, y)[:, 0], [2.0, 0.0, 0.0])


def test_online_rollouts_without_adaptation_equal_offline():
    w = _rnn("rotational").to_weights()
    rng = np.random.default_rng(1)
    states, inputs = rng.normal(0, 0.1, (2, 13, 6)), rng.normal(0, 0.3, (2, 12, 3))
    x0, u, _ = windows_np(states, inputs, 4)
    offline = rnn_rollout_np(w, x0, u)
    tiny = online_rollouts(w, states, inputs, 4, AdaptConfig(max_step=1e-15, max_deviation=1e-15))
    np.testing.assert_allclose(tiny, offline, atol=1e-9)
    adapted = online_rollouts(w, states, inputs, 4, AdaptConfig(dead_zone=0.0))
    np.testing.assert_array_equal(adapted[:, 0], offline[:, 0])  # first prediction: nothing seen yet
    assert not np.allclose(adapted[:, -1], offline[:, -1])


def test_checks_flag_a_model_below_the_oracle_or_the_floor():
    oracle = {"h1": [1.0] * 3, "h3": [3.0] * 3, "open3": [2.0] * 3}
    floor = {"h1": [0.95] * 3, "h3": [2.9] * 3, "open3": [2.0] * 3}
    err = {"h1": 0.01, "h3": 0.02, "open3": 0.05}
    assert _checks(oracle, oracle, floor, err) == {"beats_oracle": [], "beats_floor": []}
    cheat = {"h1": [1.0, 0.9, 1.0], "h3": [2.5, 3.0, 3.0], "open3": [2.0, 2.0, 1.5]}
    assert _checks(cheat, oracle, floor, err) == {"beats_oracle": ["h1", "h3", "open3"],
                                                  "beats_floor": ["h1", "open3"]}


def test_fig9_report_on_tiny_data(tiny, tmp_path):
    wdir = tmp_path / "w"
    for sub in SUBSYSTEMS:
        save_weights(wdir / f"rnn_{sub}", _rnn(sub))
    rep = fig9_report(tmp_path / "out", weights_dir=wdir, data=tiny, plot=False, train_fnn=True)
    for sub in SUBSYSTEMS:
        for m in MODELS:
            for key in [f"h{h}" for h in HORIZONS] + ["open3"]:
                v = rep["rmse"][sub][m][key]
                assert len(v) == 3 and all(np.isfinite(v))
        assert rep["n_open_windows"][sub] > 0 and set(rep["floor"][sub]) == {"h1", "h3", "h20", "open3"}
        assert set(rep["gains"][sub]) == {"RNN", "FNN", "nominal", "oracle"}
        assert all(abs(g - 1) < 1e-9 for v in rep["gains"][sub]["oracle"].values() for g in v)
        # one step ahead the oracle sits on the floor (within the sampling error of ~120 windows)
        ratio = np.array(rep["rmse"][sub]["oracle"]["h1"]) / np.array(rep["floor"][sub]["h1"])
        assert np.all(np.abs(ratio - 1) < 4 * rep["sampling_error"][sub]["h1"] + 0.1), ratio
    assert rep["table_markdown"].count("\n") == 1 + (len(HORIZONS) + 1) * (len(MODELS) + 1)
    saved = json.loads((tmp_path / "out" / "fig9_report.json").read_text())
    assert saved["rmse"] == rep["rmse"] and saved["checks"] == rep["checks"]
    assert (tmp_path / "out" / "fnn_translational.safetensors").exists()
    with pytest.raises(FileNotFoundError, match="train-rnn"):
        fig9_report(tmp_path / "out", weights_dir=tmp_path / "none", data=tiny, plot=False)


def test_train_rnn_cli_on_tiny_data(tiny, tmp_path, capsys):
    from agents.cli import main
    from agents.rnn_mpc import load_rnn_weights

    assert main(["train-rnn", "--data", str(tiny), "--out", str(tmp_path / "w"), "--max-time", "5", "--quiet"]) == 0
    weights, metas = load_rnn_weights(tmp_path / "w")
    assert set(weights) == set(SUBSYSTEMS)
    assert metas["rotational"]["metadata"]["command"].startswith("quad-formation")
    assert (tmp_path / "w" / "fnn_rotational.json").exists()
    assert "total" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["train-rnn", "--max-time", "0"])
    with pytest.raises(SystemExit):
        main(["train-rnn", "--open-loop-weight", "-1"])
