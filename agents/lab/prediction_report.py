"""Fig. 9 of the paper, made unfoolable: prediction accuracy against the noise floor and an oracle.

On the held-out **test** episodes of a PID data set (``agents.lab.datagen``; split by episode,
so none of these sequences was seen in training or model selection), every model predicts
from every sample ``k`` the states ``k+1 .. k+20`` under the logged inputs. Reported per
output (``x, y, z`` [m], ``phi, theta, psi`` [rad]):

* ``h1``, ``h3`` (``H_p``), ``h20``: RMSE over all windows of the closed-loop logs;
* ``open3``: RMSE 3 steps ahead on the **open-loop segments** (``DataConfig.open_loop_*``),
  the only windows whose inputs do not react to the noise inside them;
* the **noise floor** (``agents.lab.identification.noise_floor``, with each window's episode noise
  intensity) and the **oracle** (the physics with the true plant parameters and mean wind):
  no causal model of the plant can beat either by more than the sampling error. On closed-loop
  windows of more than one step a model *can* (it learns the PID's reaction to the noise);
  ``checks`` flags that;
* **step gains** (``identification.step_gains``): designed steps and impulses from rest
  against the noise-free true plant, the ratio at 1, 2, 3 periods (target: within 15 %).

Models: ``RNN`` (the trained ``DynamicalRNN``, default the shipped weights), ``RNN+online``
(the same with eq. (27) running along each test episode, ``OnlineAdapter`` with the default
``AdaptConfig``), ``FNN`` (the paper's feed-forward baseline, shipped as
``agents/weights/fnn_*``; trained here with the RNN's one-step procedure when missing or when
asked), ``nominal`` (the conventional MPC's model) and ``oracle``.

``fig9_report(out_dir)`` writes ``fig9_table.md``, ``fig9_prediction.png`` and
``fig9_report.json``; ``prediction_comparison(out_dir)`` is the hook ``agents.lab.compare`` calls.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from agents.rnn import SUBSYSTEMS, AdaptConfig, OnlineAdapter, RNNWeights, rnn_rollout_np
from quad_formation_env.state import SUB_OUTPUT

from . import identification as ident

HORIZONS = (1, 3, 20)
"""Steps ahead reported on the closed-loop windows (1, H_p, 20)."""
OPEN_HORIZON = 3
"""Steps ahead reported on the open-loop segments."""
OUTPUT_NAMES = {"translational": ("x", "y", "z"), "rotational": ("phi", "theta", "psi")}
OUTPUT_UNITS = {"translational": "m", "rotational": "rad"}
FNN_SEED = 0
TRACE_STEPS = 160
"""Fig. 9 traces: the first 40 s of the first test episode."""
MODELS = ("RNN", "RNN+online", "FNN", "nominal", "oracle")
CHECKED = ("RNN", "RNN+online", "FNN")
"""Learned models held to ``checks`` (must not beat the oracle or the floor beyond the sampling error)."""
SIGMAS = 3.0
"""Sampling-error multiple a model may beat a reference by before ``checks`` flags it."""
_STYLE = {"RNN": ("C0", "-"), "RNN+online": ("C9", ":"), "FNN": ("C1", "--"), "nominal": ("C2", "-."),
          "oracle": ("C3", "-")}


def windows_np(states: np.ndarray, inputs: np.ndarray, horizon: int):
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
    x0, u, _ = windows_np(states, inputs, horizon)
    ad = OnlineAdapter(weights, n_ep, config)
    out = np.empty(x0.shape[:2] + (horizon, 6))
    for k in range(x0.shape[1]):
        out[:, k] = rnn_rollout_np(ad.weights, x0[:, k, None], u[:, k, None])[:, 0]
        ad.update(states[:, k], inputs[:, k], states[:, k + 1])
    return out


def _fnn(states, inputs, split, open_loop, subsystem: str, weights_dir: Path | None, out_dir: Path,
         train: bool) -> tuple[Any, dict]:
    """The FNN baseline: shipped/saved weights unless ``train``; else one-step training, saved to ``out_dir``."""
    from .rnn_training import RNNTrainConfig, load_weights, save_weights, train_fnn

    if not train:
        for folder in [p for p in (weights_dir, _weights_dir()) if p is not None]:
            stem = Path(folder) / f"fnn_{subsystem}"
            if stem.with_suffix(".json").exists():
                model, meta = load_weights(stem, architecture="fnn", subsystem=subsystem)
                return model, {"source": str(stem), **meta.get("metadata", {}).get("training", {})}
    model, report = train_fnn(states, inputs, split, RNNTrainConfig(subsystem=subsystem), seed=FNN_SEED,
                              open_loop=open_loop)
    rep = report.to_dict()
    rep.pop("history", None)
    save_weights(out_dir / f"fnn_{subsystem}", model, {"training": rep})
    return model, {"source": "trained", **rep}


def _weights_dir() -> Path:
    from agents.rnn_mpc import WEIGHTS_DIR

    return WEIGHTS_DIR


def _open_windows(states, inputs, open_loop, noise_scale):
    """Open-loop windows of ``OPEN_HORIZON`` steps and each one's episode noise scale."""
    from .rnn_training import open_loop_windows

    x0, u, y = (t.numpy() for t in open_loop_windows(states, inputs, open_loop, OPEN_HORIZON))
    per_episode = [len(open_loop_windows(states[e:e + 1], inputs[e:e + 1], open_loop[e:e + 1], OPEN_HORIZON)[0])
                   for e in range(len(states))]
    return x0, u, y, np.repeat(noise_scale, per_episode)


def fig9_report(out_dir: str | Path, weights_dir: str | Path | None = None, data: str | Path | None = None,
                plot: bool = True, train_fnn: bool = False) -> dict[str, Any]:
    """Compute the Fig. 9 comparison and write it to ``out_dir``.

    Args:
        out_dir: output folder (created).
        weights_dir: folder of ``rnn_*`` (and optionally ``fnn_*``) weights (default: shipped).
        data: PID data set ``.npz`` with its ``.json`` (default: the dithered set, made if missing).
        plot: also write ``fig9_prediction.png``.
        train_fnn: train the FNN baseline even if weights for it exist.

    Returns ``{"rmse": {sub: {model: {"h1"|"h3"|"h20"|"open3": [3]}}}, "floor": {sub: {...}},
    "gains": {sub: {model: {test: [3]}}}, "checks": {sub: {model: {...}}}, "table_markdown", "files",
    ...}``; RMSE in m (translational) and rad (rotational).
    """
    from agents.rnn_mpc import load_rnn_weights

    from . import datagen
    from .rnn_training import nominal_predictor

    t0 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = datagen.ensure_data(Path(data) if data is not None else datagen.DEFAULT_DATA)
    arrays, meta = datagen.load(data)
    params, effects, disturbance = ident.plant_from_metadata(meta)
    n_sub = int(round(meta.get("physics_hz", 100.0) / meta.get("control_hz", 4.0)))
    rnn_w, rnn_meta = load_rnn_weights(weights_dir)
    split = arrays["split"].astype(str)
    test = split == "test"
    if not test.any():
        raise ValueError(f"{data}: no 'test' episodes; regenerate it with generate-data")
    n_ep, n_steps = arrays["split"].shape[0], arrays["translational_inputs"].shape[1]
    open_loop = arrays.get("open_loop", np.zeros((n_ep, n_steps), bool))
    noise_scale = arrays.get("noise_scale", np.ones(n_ep))
    hmax = max(HORIZONS)
    result: dict[str, Any] = {"rmse": {}, "floor": {}, "gains": {}, "checks": {}, "n_test_windows": {},
                              "n_open_windows": {}, "sampling_error": {}, "fnn": {}, "data": str(data),
                              "data_sha256": meta.get("content_sha256"),
                              "rnn_metadata": {s: rnn_meta[s].get("metadata", {}).get("training_data", {})
                                               for s in SUBSYSTEMS}}
    traces: dict[str, dict[str, np.ndarray]] = {}
    for sub in SUBSYSTEMS:
        states, inputs = arrays[f"{sub}_states"], arrays[f"{sub}_inputs"]
        s_te, u_te, ol_te, ns_te = states[test], inputs[test], open_loop[test], noise_scale[test]
        x0, u, y = windows_np(s_te, u_te, hmax)
        flat = (x0.reshape(-1, 6), u.reshape(-1, hmax, 3))
        fnn, result["fnn"][sub] = _fnn(states, inputs, split, open_loop, sub, weights_dir, out, train_fnn)
        fns = {"RNN": lambda a, b, w=rnn_w[sub]: rnn_rollout_np(w, a, b), "FNN": fnn.predict_np,
               "nominal": nominal_predictor(sub, n_substeps=n_sub),
               "oracle": ident.oracle_predictor(sub, params, effects, n_substeps=n_sub)}
        preds = {m: np.asarray(f(*flat)).reshape(y.shape) for m, f in fns.items()}
        preds["RNN+online"] = online_rollouts(rnn_w[sub], s_te, u_te, hmax)
        ox0, ou, oy, ons = _open_windows(s_te, u_te, ol_te, ns_te)
        cols = list(SUB_OUTPUT)
        rm: dict[str, dict[str, list[float]]] = {}
        for m in MODELS:
            r = rmse_by_horizon(preds[m], y)
            rm[m] = {f"h{h}": r[h - 1, cols].tolist() for h in HORIZONS}
            if len(ox0):  # RNN+online: the offline weights here (the segments are too short to adapt along)
                fo = fns.get(m, fns["RNN"])
                rm[m]["open3"] = np.sqrt(np.mean((np.asarray(fo(ox0, ou)) - oy) ** 2, axis=0))[-1, cols].tolist()
        result["rmse"][sub] = {m: rm[m] for m in MODELS}
        fl = ident.noise_floor(sub, hmax, ns_te, disturbance, n_substeps=n_sub)
        result["floor"][sub] = {f"h{h}": fl[h - 1, cols].tolist() for h in HORIZONS}
        if len(ox0):
            result["floor"][sub]["open3"] = ident.noise_floor(sub, OPEN_HORIZON, ons, disturbance,
                                                              n_substeps=n_sub)[-1, cols].tolist()
        n_win = int(np.prod(y.shape[:2]))
        result["n_test_windows"][sub], result["n_open_windows"][sub] = n_win, int(len(ox0))
        win_scale = np.repeat(ns_te, y.shape[1])
        err = {"h1": ident.rmse_sampling_error(n_win, 1, win_scale),
               "h3": ident.rmse_sampling_error(n_win, 3, win_scale),
               "open3": ident.rmse_sampling_error(len(ox0), 1, ons) if len(ox0) else None}
        result["sampling_error"][sub] = err
        result["checks"][sub] = {m: _checks(rm[m], rm["oracle"], result["floor"][sub], err) for m in CHECKED}
        plant = ident.plant_predictor(sub, params, effects, n_substeps=n_sub)
        result["gains"][sub] = {m: ident.step_gains(f, plant, sub) for m, f in fns.items()}
        n_show = min(x0.shape[1], TRACE_STEPS)
        traces[sub] = {"measured": s_te[0, 3 : 3 + n_show], **{m: p[0, :n_show, 2] for m, p in preds.items()}}
    result["table_markdown"] = table_markdown(result)
    result["gains_markdown"] = gains_markdown(result["gains"])
    files = [out / "fig9_table.md", out / "fig9_report.json"]
    files[0].write_text("# Fig. 9: prediction RMSE on the held-out test episodes\n\n" + result["table_markdown"]
                        + "\n\n## Step and impulse gains (model / noise-free true plant, at 1, 2, 3 periods)\n\n"
                        + result["gains_markdown"] + "\n")
    if plot:
        files.append(_plot(traces, result, out / "fig9_prediction.png"))
    result["files"] = [str(p) for p in files]
    result["wall_time_s"] = time.perf_counter() - t0
    files[1].write_text(json.dumps(result, indent=2) + "\n")
    return result


def _checks(model: dict, oracle: dict, floor: dict, err: dict) -> dict[str, Any]:
    """Where the model beats a reference by more than ``SIGMAS`` sampling errors (lists of window keys).

    Bounds: one step ahead (the input of period k is set before its noise) and the open-loop
    segments, both for the floor and the oracle. On closed-loop windows of 3 steps the logged inputs
    react to the noise, so neither is a bound for an arbitrary predictor; a model that beats the
    oracle there has learned the PID's reaction: flagged as well.
    """
    out: dict[str, list[str]] = {"beats_oracle": [], "beats_floor": []}
    for key in ("h1", "h3", "open3"):
        if key not in model or err.get(key) is None:
            continue
        tol = 1.0 - SIGMAS * err[key]
        if np.any(np.asarray(model[key]) < tol * np.asarray(oracle[key])):
            out["beats_oracle"].append(key)
        if key != "h3" and np.any(np.asarray(model[key]) < tol * np.asarray(floor[key])):
            out["beats_floor"].append(key)
    return out


def table_markdown(result: dict[str, Any]) -> str:
    """One row per model and horizon (plus the noise floor), one column per output (RMSE, m or rad)."""
    rmse, floor = result["rmse"], result["floor"]
    cols = [f"{n} [{OUTPUT_UNITS[s]}]" for s in SUBSYSTEMS for n in OUTPUT_NAMES[s]]
    lines = ["| model | windows | " + " | ".join(cols) + " |", "|---|---|" + "---|" * len(cols)]
    keys = [(f"h{h}", f"closed loop, {h} step{'s' if h > 1 else ''}") for h in HORIZONS]
    if all("open3" in floor[s] for s in SUBSYSTEMS):
        keys.append(("open3", f"open loop, {OPEN_HORIZON} steps"))
    for key, text in keys:
        for m in MODELS:
            vals = [v for s in SUBSYSTEMS for v in rmse[s][m][key]]
            lines.append(f"| {m} | {text} | " + " | ".join(f"{v:.4f}" for v in vals) + " |")
        vals = [v for s in SUBSYSTEMS for v in floor[s][key]]
        lines.append(f"| *noise floor* | {text} | " + " | ".join(f"{v:.4f}" for v in vals) + " |")
    return "\n".join(lines)


def gains_markdown(gains: dict[str, dict[str, dict[str, list[float]]]]) -> str:
    """Step-gain table: one row per model, one column per designed test, ``g1 / g2 / g3``."""
    tests = [t for s in SUBSYSTEMS for t in gains[s]["RNN"] if t.endswith("step")]
    lines = ["| model | " + " | ".join(tests) + " |", "|---|" + "---|" * len(tests)]
    for m in gains[SUBSYSTEMS[0]]:
        cells = []
        for s in SUBSYSTEMS:
            for t in gains[s][m]:
                if t.endswith("step"):
                    cells.append(" / ".join(f"{g:.2f}" for g in gains[s][m][t]))
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _plot(traces, result, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rmse, floor = result["rmse"], result["floor"]
    fig, axes = plt.subplots(3, 3, figsize=(13, 9.5), constrained_layout=True)
    for r, sub in enumerate(SUBSYSTEMS):
        tr = traces[sub]
        t = 0.25 * (np.arange(len(tr["measured"])) + 3)
        for c, (i, name) in enumerate(zip(SUB_OUTPUT, OUTPUT_NAMES[sub], strict=True)):
            ax = axes[r, c]
            ax.plot(t, tr["measured"][:, i], "k-", lw=1.5, label="measured")
            for m in MODELS:
                ax.plot(t, tr[m][:, i], color=_STYLE[m][0], ls=_STYLE[m][1], lw=1, label=f"{m} (3 steps ahead)")
            ax.set_title(f"{name} [{OUTPUT_UNITS[sub]}], test episode 0")
            ax.set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=7)
    keys = ["h1", "h3"] + (["open3"] if "open3" in floor["translational"] else [])
    for c, sub in enumerate(SUBSYSTEMS):
        ax = axes[2, c]
        x = np.arange(len(keys) * 3)
        w = 0.8 / len(MODELS)
        for j, m in enumerate(MODELS):
            ratio = [rv / fv for k in keys for rv, fv in zip(rmse[sub][m][k], floor[sub][k], strict=True)]
            ax.bar(x + w * (j - (len(MODELS) - 1) / 2), ratio, w, label=m, color=_STYLE[m][0])
        ax.axhline(1.0, color="k", lw=1, ls="--", label="noise floor")
        ax.set_xticks(x, [f"{n}\n{k}" for k in keys for n in OUTPUT_NAMES[sub]], fontsize=7)
        ax.set_ylim(0.5, None)
        ax.set_title(f"{sub}: RMSE / noise floor")
    axes[2, 0].legend(fontsize=7)
    ax = axes[2, 2]
    tests = [(s, t) for s in SUBSYSTEMS for t in result["gains"][s]["RNN"] if t.endswith("step")]
    x = np.arange(len(tests))
    gm = list(result["gains"][SUBSYSTEMS[0]])
    w = 0.8 / len(gm)
    for j, m in enumerate(gm):
        ax.bar(x + w * (j - (len(gm) - 1) / 2), [result["gains"][s][m][t][-1] for s, t in tests], w,
               color=_STYLE[m][0], label=m)
    ax.axhspan(1 - ident.GAIN_TOLERANCE, 1 + ident.GAIN_TOLERANCE, color="0.9", zorder=0)
    ax.set_xticks(x, [t.split()[0] for _, t in tests])
    ax.set_title("3-period step gain / true plant (band: 15 %)")
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def prediction_comparison(out_dir: str | Path) -> list[Path]:
    """The hook ``agents.lab.compare.prediction_figure`` calls: writes the report, returns its files."""
    return [Path(p) for p in fig9_report(out_dir)["files"]]


__all__ = ["fig9_report", "prediction_comparison", "table_markdown", "gains_markdown", "online_rollouts",
           "windows_np", "rmse_by_horizon", "HORIZONS", "MODELS"]
