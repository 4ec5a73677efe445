"""Fig. 9 report: windows, RMSE, the online-adapted rollouts and the whole report on a tiny data set."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from agents.lab.prediction_report import HORIZONS, MODELS, _windows_np, fig9_report, online_rollouts, rmse_by_horizon
from agents.rnn import SUBSYSTEMS, AdaptConfig, DynamicalRNN, rnn_rollout_np
from agents.weights_io import save_weights
from quad_formation_env import dynamics
from quad_formation_env.params import QuadParams, pack


def _rnn(subsystem: str) -> DynamicalRNN:
    gen = torch.Generator().manual_seed(1)
    v_mean = [0.0, 0.0, 14.7] if subsystem == "translational" else [0.0, 0.0, 0.0]
    return DynamicalRNN(subsystem, [0.7, 0.7, 0.6, 0.6, 0.4, 0.4], [2.0, 2.0, 1.5], v_mean, generator=gen)


def _tiny_data(path, n_ep: int = 6, n_steps: int = 40) -> None:
    """Nominal-model sequences under random held inputs, splits 4 / 1 / 1."""
    rng = np.random.default_rng(0)
    params = pack(QuadParams())
    arrays = {}
    for sub in SUBSYSTEMS:
        if sub == "translational":
            u = np.column_stack([rng.uniform(13, 17, n_ep * n_steps), rng.uniform(-0.1, 0.1, (n_ep * n_steps, 2))])
            roll = dynamics.translational_rollout
        else:
            u = rng.uniform(-0.5, 0.5, (n_ep * n_steps, 3))
            roll = dynamics.rotational_rollout
        u = u.reshape(n_ep, n_steps, 3)
        x = np.zeros((n_ep, n_steps + 1, 6))
        x[:, 1:] = roll(np.zeros((n_ep, 6)), u, params, 0.25, 1)
        arrays[f"{sub}_states"], arrays[f"{sub}_inputs"] = x, u
    arrays["split"] = np.array(["train"] * 4 + ["val", "test"])
    np.savez(path, **arrays)


def test_windows_and_rmse():
    states = np.arange(2 * 11 * 6, dtype=float).reshape(2, 11, 6)
    inputs = np.ones((2, 10, 3))
    x0, u, y = _windows_np(states, inputs, 3)
    assert x0.shape == (2, 8, 6) and u.shape == (2, 8, 3, 3) and y.shape == (2, 8, 3, 6)
    np.testing.assert_array_equal(y[1, 4, 2], states[1, 7])
    err = np.zeros_like(y)
    err[..., 0, :] = 2.0
    np.testing.assert_allclose(rmse_by_horizon(y + err, y)[:, 0], [2.0, 0.0, 0.0])


def test_online_rollouts_without_adaptation_equal_offline():
    w = _rnn("rotational").to_weights()
    rng = np.random.default_rng(1)
    states, inputs = rng.normal(0, 0.1, (2, 13, 6)), rng.normal(0, 0.3, (2, 12, 3))
    x0, u, _ = _windows_np(states, inputs, 4)
    offline = rnn_rollout_np(w, x0, u)
    tiny = online_rollouts(w, states, inputs, 4, AdaptConfig(max_step=1e-15, max_deviation=1e-15))
    np.testing.assert_allclose(tiny, offline, atol=1e-9)
    adapted = online_rollouts(w, states, inputs, 4)
    np.testing.assert_array_equal(adapted[:, 0], offline[:, 0])  # first prediction: nothing seen yet
    assert not np.allclose(adapted[:, -1], offline[:, -1])


def test_fig9_report_on_tiny_data(tmp_path):
    data = tmp_path / "tiny.npz"
    _tiny_data(data)
    wdir = tmp_path / "w"
    for sub in SUBSYSTEMS:
        save_weights(wdir / f"rnn_{sub}", _rnn(sub))
    rep = fig9_report(tmp_path / "out", weights_dir=wdir, data=data, plot=False, fnn_max_time_s=0.5)
    for sub in SUBSYSTEMS:
        for m in MODELS:
            for h in HORIZONS:
                v = rep["rmse"][sub][m][f"h{h}"]
                assert len(v) == 3 and all(np.isfinite(v))
        assert max(rep["rmse"][sub]["nominal"]["h20"]) < 1e-6  # the data are the nominal model's
    assert rep["table_markdown"].count("\n") == 1 + len(HORIZONS) * len(MODELS)
    saved = json.loads((tmp_path / "out" / "fig9_report.json").read_text())
    assert saved["rmse"] == rep["rmse"]
    assert (tmp_path / "out" / "fnn_translational.safetensors").exists()
    with pytest.raises(FileNotFoundError, match="train-rnn"):
        fig9_report(tmp_path / "out", weights_dir=tmp_path / "none", data=data, plot=False)


def test_train_rnn_cli_on_tiny_data(tmp_path, capsys):
    from agents.cli import main
    from agents.rnn_mpc import load_rnn_weights

    data = tmp_path / "tiny.npz"
    _tiny_data(data)
    assert main(["train-rnn", "--data", str(data), "--out", str(tmp_path / "w"), "--max-time", "1", "--quiet"]) == 0
    weights, metas = load_rnn_weights(tmp_path / "w")
    assert set(weights) == set(SUBSYSTEMS)
    assert metas["rotational"]["metadata"]["command"].startswith("quad-formation")
    assert "total" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["train-rnn", "--max-time", "0"])
