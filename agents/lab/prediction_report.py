"""Fig. 9 of the paper: prediction accuracy of the RNN vs a feed-forward net vs the nominal model.

On the held-out **test** episodes of the PID data set (``agents.lab.datagen``; episodes are
split by episode, so none of these sequences was seen in training or model selection),
every model predicts from every sample ``k`` the states ``k+1 .. k+20`` under the logged
inputs; the report gives the RMSE one step, ``H_p = 3`` steps and 20 steps ahead, per
output (``x, y, z`` [m] of the translational, ``phi, theta, psi`` [rad] of the rotational
subsystem), all horizons over the same windows (every start with 20 logged steps ahead).

Models:

* ``RNN``: the trained ``DynamicalRNN`` (offline weights, default the shipped ones).
* ``RNN+online``: the same with the online law eq. (27) running along each test
  episode (``OnlineAdapter``, default ``AdaptConfig``): the prediction from ``k`` uses
  the weights adapted on the transitions up to ``k``, as inside RNN-DE-MPC.
* ``FNN``: the paper's feed-forward baseline (``FNNPredictor``), trained here on the
  same training/validation episodes with the same procedure (``train_fnn``, seed
  ``FNN_SEED``; windows ``FNN_CURRICULUM``, ``FNN_EPOCHS_PER_STAGE`` epochs per stage at most,
  to stay under a minute per subsystem); its weights are saved next to the report.
* ``nominal``: the physics with nominal parameters (the conventional MPC's model).

``fig9_report(out_dir)`` writes ``fig9_table.md``, ``fig9_prediction.png`` and
``fig9_report.json`` and returns the figures as a dict; ``prediction_comparison(out_dir)``
(the hook ``agents.lab.compare`` looks for) returns the written paths.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from agents.rnn import SUBSYSTEMS, AdaptConfig, OnlineAdapter, RNNWeights, rnn_rollout_np

HORIZONS = (1, 3, 20)
"""Steps ahead reported (1, H_p, 20)."""
OUTPUT_NAMES = {"translational": ("x", "y", "z"), "rotational": ("phi", "theta", "psi")}
OUTPUT_UNITS = {"translational": "m", "rotational": "rad"}
OUTPUT_IDX = (0, 2, 4)
FNN_SEED = 0
FNN_CURRICULUM = (3, 5, 10)
FNN_EPOCHS_PER_STAGE = 8
"""The FNN baseline's training: ``train_fnn`` with these windows and epoch caps (deterministic, about
a minute per subsystem on the shared 2-core CPU); ``FNN_MAX_TIME_S`` is only a safety stop, reported
as ``stop_reason`` if it ever cuts a run short."""
FNN_MAX_TIME_S = 240.0
"""Wall-clock safety stop of the FNN baseline per subsystem [s]."""
MODELS = ("RNN", "RNN+online", "FNN", "nominal")
_STYLE = {"RNN": ("C0", "-"), "RNN+online": ("C9", ":"), "FNN": ("C1", "--"), "nominal": ("C2", "-.")}


def _windows_np(states: np.ndarray, inputs: np.ndarray, horizon: int):
    """``x0 (E, K, 6), u (E, K, H, 3), y (E, K, H, 6)`` for all ``K = T - H + 1`` starts of each episode."""
    k = inputs.shape[1] - horizon + 1
    idx = np.arange(k)[:, None] + np.arange(horizon + 1)[None, :]
    s = states[:, idx]
    return s[:, :, 0], inputs[:, idx[:, :-1]], s[:, :, 1:]


def rmse_by_horizon(pred: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``(H, 6)`` RMSE over episodes and starts of ``pred, y (E, K, H, 6)``."""
    return np.sqrt(np.mean((pred - y) ** 2, axis=(0, 1)))


def online_rollouts(weights: RNNWeights, states: np.ndarray, inputs: np.ndarray, horizon: int,
                    config: AdaptConfig | None = None) -> np.ndarray:
    """``(E, K, H, 6)`` predictions with eq. (27) adapting along each episode (one weight copy per episode)."""
    n_ep = states.shape[0]
    x0, u, _ = _windows_np(states, inputs, horizon)
    ad = OnlineAdapter(weights, n_ep, config)
    out = np.empty(x0.shape[:2] + (horizon, 6))
    for k in range(x0.shape[1]):
        out[:, k] = rnn_rollout_np(ad.weights, x0[:, k, None], u[:, k, None])[:, 0]
        ad.update(states[:, k], inputs[:, k], states[:, k + 1])
    return out


def _fnn(states, inputs, split, subsystem: str, out_dir: Path, max_time_s: float) -> tuple[Any, dict]:
    from .rnn_training import RNNTrainConfig, save_weights, train_fnn

    cfg = RNNTrainConfig(subsystem=subsystem, curriculum=FNN_CURRICULUM, max_epochs_per_stage=FNN_EPOCHS_PER_STAGE,
                         max_time_s=max_time_s)
    model, report = train_fnn(states, inputs, split, cfg, seed=FNN_SEED)
    rep = report.to_dict()
    rep.pop("history", None)
    save_weights(out_dir / f"fnn_{subsystem}", model, {"training": rep})
    return model, rep


def fig9_report(out_dir: str | Path, weights_dir: str | Path | None = None, data: str | Path | None = None,
                plot: bool = True, fnn_max_time_s: float = FNN_MAX_TIME_S) -> dict[str, Any]:
    """Compute the Fig. 9 comparison and write it to ``out_dir``.

    Args:
        out_dir: output folder (created).
        weights_dir: RNN weights folder (default: shipped ``agents/weights``).
        data: PID data set ``.npz`` (default ``data/pid_steps.npz``, generated if missing).
        plot: also write ``fig9_prediction.png``.
        fnn_max_time_s: training budget of the FNN baseline per subsystem [s].

    Returns ``{"rmse": {subsystem: {model: {"h1"|"h3"|"h20": [3 outputs]}}}, "table_markdown",
    "files", "n_test_windows", "fnn_training", "rnn_metadata", "wall_time_s"}``; RMSE in
    m (translational) and rad (rotational).
    """
    from agents.rnn_mpc import load_rnn_weights

    from .datagen import DEFAULT_DATA, ensure_data
    from .rnn_training import load_sequences, nominal_predictor

    t0 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = ensure_data(Path(data) if data is not None else DEFAULT_DATA)
    rnn_w, rnn_meta = load_rnn_weights(weights_dir)
    hmax = max(HORIZONS)
    result: dict[str, Any] = {"rmse": {}, "n_test_windows": {}, "fnn_training": {}, "data": str(data),
                              "rnn_metadata": {s: rnn_meta[s].get("metadata", {}).get("training_data", {})
                                               for s in SUBSYSTEMS}}
    traces: dict[str, dict[str, np.ndarray]] = {}
    for sub in SUBSYSTEMS:
        states, inputs, split = load_sequences(data, sub)
        test = split == "test"
        if not test.any():
            raise ValueError(f"{data}: no 'test' episodes; regenerate it with generate-data")
        s_te, u_te = states[test], inputs[test]
        x0, u, y = _windows_np(s_te, u_te, hmax)
        flat = (x0.reshape(-1, 6), u.reshape(-1, hmax, 3))
        fnn, fnn_rep = _fnn(states, inputs, split, sub, out, fnn_max_time_s)
        nominal = nominal_predictor(sub)
        preds = {
            "RNN": rnn_rollout_np(rnn_w[sub], *flat).reshape(y.shape),
            "RNN+online": online_rollouts(rnn_w[sub], s_te, u_te, hmax),
            "FNN": fnn.predict_np(*flat).reshape(y.shape),
            "nominal": np.asarray(nominal(*flat)).reshape(y.shape),
        }
        result["rmse"][sub] = {m: {f"h{h}": rmse_by_horizon(p, y)[h - 1, list(OUTPUT_IDX)].tolist()
                                   for h in HORIZONS} for m, p in preds.items()}
        result["n_test_windows"][sub] = int(np.prod(y.shape[:2]))
        result["fnn_training"][sub] = {k: fnn_rep[k] for k in ("epochs", "wall_time_s", "stop_reason", "best_val_loss")}
        traces[sub] = {"measured": s_te[0, 3 : 3 + x0.shape[1]], **{m: p[0, :, 2] for m, p in preds.items()}}
    result["table_markdown"] = table_markdown(result["rmse"])
    files = [out / "fig9_table.md", out / "fig9_report.json"]
    files[0].write_text("# Fig. 9: prediction RMSE on the held-out test episodes\n\n" + result["table_markdown"] + "\n")
    if plot:
        files.append(_plot(traces, result["rmse"], out / "fig9_prediction.png"))
    result["files"] = [str(p) for p in files]
    result["wall_time_s"] = time.perf_counter() - t0
    files[1].write_text(json.dumps(result, indent=2) + "\n")
    return result


def table_markdown(rmse: dict[str, dict[str, dict[str, list[float]]]]) -> str:
    """Markdown table: one row per model and horizon, one column per output (RMSE, m or rad)."""
    cols = [f"{n} [{OUTPUT_UNITS[s]}]" for s in SUBSYSTEMS for n in OUTPUT_NAMES[s]]
    lines = ["| model | steps ahead | " + " | ".join(cols) + " |", "|---|---|" + "---|" * len(cols)]
    for h in HORIZONS:
        for m in MODELS:
            vals = [v for s in SUBSYSTEMS for v in rmse[s][m][f"h{h}"]]
            lines.append(f"| {m} | {h} | " + " | ".join(f"{v:.4f}" for v in vals) + " |")
    return "\n".join(lines)


def _plot(traces, rmse, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 3, figsize=(13, 9), constrained_layout=True)
    t = 0.25 * (np.arange(len(traces["translational"]["measured"])) + 3)
    for r, sub in enumerate(SUBSYSTEMS):
        tr = traces[sub]
        for c, (i, name) in enumerate(zip(OUTPUT_IDX, OUTPUT_NAMES[sub], strict=True)):
            ax = axes[r, c]
            ax.plot(t, tr["measured"][:, i], "k-", lw=1.5, label="measured")
            for m in MODELS:
                ax.plot(t, tr[m][:, i], color=_STYLE[m][0], ls=_STYLE[m][1], lw=1, label=f"{m} (3 steps ahead)")
            ax.set_title(f"{name} [{OUTPUT_UNITS[sub]}], test episode 0")
            ax.set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=7)
    for c, sub in enumerate(SUBSYSTEMS):
        ax = axes[2, c]
        x = np.arange(3)
        for j, m in enumerate(MODELS):
            ax.bar(x + 0.2 * (j - 1.5), rmse[sub][m]["h3"], 0.2, label=m, color=_STYLE[m][0])
        ax.set_xticks(x, OUTPUT_NAMES[sub])
        ax.set_title(f"{sub}: 3-step (H_p) RMSE [{OUTPUT_UNITS[sub]}]")
        ax.set_yscale("log")
    axes[2, 0].legend(fontsize=7)
    ax = axes[2, 2]
    x = np.arange(len(HORIZONS))
    for j, m in enumerate(MODELS):
        ax.bar(x + 0.2 * (j - 1.5), [np.mean(rmse["translational"][m][f"h{h}"]) for h in HORIZONS], 0.2, label=m,
               color=_STYLE[m][0])
    ax.set_xticks(x, [f"{h} step" for h in HORIZONS])
    ax.set_title("mean x, y, z RMSE [m] by horizon")
    ax.set_yscale("log")
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def prediction_comparison(out_dir: str | Path) -> list[Path]:
    """The hook ``agents.lab.compare.prediction_figure`` calls: writes the report, returns its files."""
    return [Path(p) for p in fig9_report(out_dir)["files"]]


__all__ = ["fig9_report", "prediction_comparison", "table_markdown", "online_rollouts", "HORIZONS", "MODELS"]
