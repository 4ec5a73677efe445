"""Offline training of the subsystem predictors (paper section 7.1) by prediction error.

``train_rnn`` fits a ``DynamicalRNN`` (and ``train_fnn`` the ``FNNPredictor`` baseline of
Fig. 9, with the same procedure) to logged sequences:

1. Scaling stats from the training episodes (``rnn_data.compute_scaling``).
2. RNN only: a least-squares start. Eq. (19) is linear in ``W1`` and ``W2`` for fixed ``A, B``;
   the derivative of every logged transition is estimated by the midpoint difference
   ``(x(k+1) - x(k)) / T`` at ``(x(k) + x(k+1)) / 2`` (exact for the double integrator,
   consistent with the midpoint integrator), and each neuron's row is solved with the
   regressors at ``x(k)`` as instruments.
3. Adam on the **one-step prediction error** (``curriculum=(1,)``): the input of period ``k`` is
   set before that period's noise, so this loss is unbiased on closed-loop data. Longer windows
   of closed-loop PID logs are not (the logged inputs react to the noise). A multi-step term on
   the data set's **open-loop segments** (whose inputs do not react to the noise inside them)
   is available (``open_loop_weight``, off by default). Minibatches, gradient-norm clipping,
   early stopping on the validation loss after ``patience`` epochs; the best validation
   weights are returned.

Randomness only through a local ``torch.Generator`` seeded with ``seed`` (init
and shuffling); torch's global RNG is neither seeded nor consumed.

Data helpers live in ``agents.lab.rnn_data`` (re-exported here). Weights: ``save_weights`` /
``load_weights`` (safetensors + JSON, never pickle; ``agents.weights_io``, re-exported here).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import nn

from agents.rnn import (
    DELTA1,
    KAPPA,
    M1,
    M2,
    RATE_IDX,
    SUBSYSTEMS,
    W1_UNIT,
    W2_UNIT,
    XI_MASK,
    DynamicalRNN,
    FNNPredictor,
    SequenceModel,
    input_map_np,
)
from agents.weights_io import load_weights, save_weights  # noqa: F401  (the training API saves and loads)

from .rnn_data import (  # noqa: F401  (re-exported: the training API reads data too)
    H_P,
    SPLITS,
    PredictFn,
    check_sequences,
    compute_scaling,
    data_sha256,
    load_episode_info,
    load_sequences,
    nominal_predictor,
    open_loop_windows,
    prediction_rmse,
    windows,
)


@dataclass(frozen=True)
class RNNTrainConfig:
    """Offline training settings (one default, here). Unknown keys are a ``TypeError`` of the constructor."""

    subsystem: str = "translational"
    """``"translational"`` (inputs ``[U1, u_x, u_y]``) or ``"rotational"`` (``[U2, U3, U4]``)."""
    dt_s: float = 0.25
    """Control period T [s] of the data and of the model."""
    n_substeps: int = 1
    """Midpoint substeps per period of the RNN."""
    curriculum: tuple[int, ...] = (1,)
    """Training window lengths [control steps], one stage each, in order. Default: one-step prediction
    error only. Longer windows of closed-loop data are biased: the logged inputs react to the noise the
    model cannot see, and a multi-step fit learns that correlation (a low-gain model that beats a model
    with the true plant parameters on paper)."""
    val_window: int | None = 1
    """Validation (early stopping, model selection) window; ``None``: the longest curriculum window."""
    open_loop_weight: float = 0.0
    """Weight of the multi-step term on the open-loop segments (``open_loop`` mask of ``train_rnn``): the
    only windows whose inputs do not react to the noise inside them. 0 (the default) switches it off."""
    open_loop_window: int = 3
    """Length of the open-loop windows [control steps] (the data generator's ``open_loop_periods``)."""
    batch_size: int = 256
    """Windows per Adam step."""
    learning_rate: float = 3e-3
    """Adam step size (on the raw parameters, see ``DynamicalRNN``)."""
    lr_decay_per_stage: float = 0.7
    """Learning rate multiplier from one stage to the next."""
    grad_clip: float = 1.0
    """Max gradient 2-norm per step."""
    max_epochs_per_stage: int = 40
    """Epoch cap of each stage (one epoch = one pass over the stage's windows)."""
    patience: int = 6
    """Epochs without a validation improvement that end a stage."""
    min_rel_improvement: float = 1e-3
    """Relative decrease of the validation loss that counts as an improvement."""
    max_time_s: float = 300.0
    """Wall-clock budget of the whole run [s]."""
    max_windows_per_epoch: int | None = 8192
    """Random subset of the stage's windows per epoch (``None``: all)."""
    val_fraction: float = 0.2
    """Only without ``"val"`` episodes: the last fraction of each training episode validates."""
    lstsq_init: bool = True
    """RNN only: least-squares start of W1, W2 before Adam."""
    fnn_hidden: tuple[int, ...] = (64, 64)
    """FNN baseline: hidden layer sizes."""
    velocity_scale_floor: float = 1e-2
    """Lower bound of the velocity scales [m/s or rad/s]."""

    def __post_init__(self) -> None:
        if self.subsystem not in SUBSYSTEMS:
            raise ValueError(f"RNNTrainConfig.subsystem must be one of {SUBSYSTEMS}, got {self.subsystem!r}")
        if not self.curriculum or min(self.curriculum) < 1:
            raise ValueError(f"RNNTrainConfig.curriculum needs window lengths >= 1, got {self.curriculum}")
        positive = ("dt_s", "n_substeps", "batch_size", "learning_rate", "grad_clip", "max_epochs_per_stage",
                    "patience", "max_time_s", "velocity_scale_floor", "lr_decay_per_stage")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"RNNTrainConfig.{name} must be > 0, got {getattr(self, name)}")
        if self.open_loop_weight < 0 or self.open_loop_window < 1:
            raise ValueError("RNNTrainConfig needs open_loop_weight >= 0 and open_loop_window >= 1")
        if self.val_window is not None and self.val_window < 1:
            raise ValueError(f"RNNTrainConfig.val_window must be >= 1, got {self.val_window}")
        if self.max_windows_per_epoch is not None and self.max_windows_per_epoch < 1:
            raise ValueError("RNNTrainConfig.max_windows_per_epoch must be >= 1 or None")
        if not 0 < self.val_fraction < 1 or self.min_rel_improvement < 0:
            raise ValueError("RNNTrainConfig needs 0 < val_fraction < 1 and min_rel_improvement >= 0")

    @property
    def validation_window(self) -> int:
        return self.val_window or max(self.curriculum)


@dataclass
class TrainReport:
    """What a training run did; ``to_dict()`` is JSON-ready (goes into the weights' metadata)."""

    architecture: str
    subsystem: str
    seed: int
    data_sha256: str
    n_train_transitions: int
    n_val_transitions: int
    initial_val_loss: float
    """Validation loss right after initialization (incl. the least-squares start)."""
    best_val_loss: float
    epochs: int = 0
    wall_time_s: float = 0.0
    stop_reason: str = ""
    history: list[dict[str, float]] = field(default_factory=list)
    n_open_loop_windows: int = 0
    """Open-loop training windows (0 when the term is off or the data has none)."""
    val_open_loop_rmse: list[float] = field(default_factory=list)
    """Per-state RMSE at the end of the open-loop validation windows [physical units] (empty if none)."""
    val_rmse: dict[str, list[float]] = field(default_factory=dict)
    """Per-state RMSE [physical units] of the 1-step and H-step predictions on the validation episodes."""
    test_rmse: dict[str, list[float]] = field(default_factory=dict)
    config: dict[str, Any] = field(default_factory=dict)
    """The ``RNNTrainConfig`` used."""

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _split_data(states, inputs, split, cfg: RNNTrainConfig, open_loop=None) -> dict[str, tuple[np.ndarray, ...]]:
    """``{split: (states, inputs, open_loop)}``; without ``"val"`` episodes the training tails validate."""
    ol = np.zeros(inputs.shape[:2], bool) if open_loop is None else np.asarray(open_loop, dtype=bool)
    if ol.shape != inputs.shape[:2]:
        raise ValueError(f"open_loop must have shape {inputs.shape[:2]}, got {ol.shape}")
    parts = {name: (states[split == name], inputs[split == name], ol[split == name]) for name in SPLITS}
    if len(parts["train"][0]) == 0:
        raise ValueError('no "train" episodes in the split')
    if len(parts["val"][0]) == 0:
        s, u, o = parts["train"]
        cut = int(round(u.shape[1] * (1 - cfg.val_fraction)))
        parts["train"], parts["val"] = (s[:, : cut + 1], u[:, :cut], o[:, :cut]), (s[:, cut:], u[:, cut:], o[:, cut:])
    return parts


# ---------------------------------------------------------------- training


def _lstsq_init(model: DynamicalRNN, states: np.ndarray, inputs: np.ndarray, ridge: float = 1e-3) -> None:
    """Least-squares start of W1, W2 for the current A, B (instrumental variables, ridge).

    Eq. (19) at the midpoint ``(x(k) + x(k+1)) / 2`` of each transition should
    match ``(x(k+1) - x(k)) / T``. The midpoint carries the noise of ``x(k+1)``,
    which plain least squares turns into a positive (unstable) self-coupling, so
    the regressors evaluated at ``x(k)`` serve as instruments. The ridge acts on
    the raw parameters (units of W1_UNIT, W2_UNIT): the output neurons' saturated
    sigmoids give three nearly equal bias columns whose tiny differences would
    otherwise blow up into large, unstable weights.
    """
    xk, xk1 = states[:, :-1].reshape(-1, 6), states[:, 1:].reshape(-1, 6)
    scale, offset, mask = (t.numpy() for t in (model.x_scale, model.offset, model.out_mask))
    xa = (xk - xk * mask) / scale + offset
    xb = (xk1 - xk * mask) / scale + offset
    xm, deriv = 0.5 * (xa + xb), (xb - xa) / model.dt_s
    vn = (input_map_np(model.subsystem, inputs.reshape(-1, 3)) - model.v_mean.numpy()) / model.v_scale.numpy()

    def regressors(xn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        sig = 1.0 / (1.0 + np.exp(-DELTA1 * xn))
        return W1_UNIT * M1 * sig, W2_UNIT * (M2 * sig + KAPPA) * (vn @ XI_MASK.T)

    (phi_m, xiv_m), (phi_k, xiv_k) = regressors(xm), regressors(xa)
    with torch.no_grad():
        a, b = model.a.numpy(), model.b.numpy()
        w1_raw, w2_raw = model.w1_raw.numpy().copy(), model.w2_raw.numpy().copy()
    for i in range(6):
        target = (deriv[:, i] - a[i] * xm[:, i]) / b[i]
        cols, inst = phi_m, phi_k
        if i in RATE_IDX:
            cols, inst = np.column_stack([phi_m, xiv_m[:, i]]), np.column_stack([phi_k, xiv_k[:, i]])
        gram = inst.T @ cols / len(cols) + ridge * np.eye(cols.shape[1])
        sol = np.linalg.solve(gram, inst.T @ target / len(cols))
        w1_raw[i] = sol[:6]
        if i in RATE_IDX:
            w2_raw[i] = sol[6]
    with torch.no_grad():
        model.w1_raw.copy_(torch.as_tensor(w1_raw))
        model.w2_raw.copy_(torch.as_tensor(w2_raw))


def _loss(model: SequenceModel, x0, u, y) -> torch.Tensor:
    return (((model(x0, u) - y) / model.x_scale) ** 2).mean()


def _rmse_dict(model: SequenceModel, states, inputs, horizon: int) -> dict[str, list[float]]:
    if len(states) == 0 or inputs.shape[1] < horizon:
        return {}
    r = prediction_rmse(model.predict_np, states, inputs, horizon)
    return {"h1": r[0].tolist(), f"h{horizon}": r[-1].tolist()}


def _fit(model: SequenceModel, states, inputs, split, cfg: RNNTrainConfig, seed: int,
         progress: Callable[[dict[str, Any]], None] | None, architecture: str, open_loop=None) -> TrainReport:
    t_start = time.perf_counter()
    gen = torch.Generator().manual_seed(int(seed))
    parts = _split_data(states, inputs, split, cfg, open_loop)
    (s_tr, u_tr, o_tr), (s_va, u_va, o_va) = parts["train"], parts["val"]
    if u_tr.shape[1] < max(cfg.curriculum):
        raise ValueError(f"training episodes have {u_tr.shape[1]} steps, fewer than the longest curriculum window "
                         f"{max(cfg.curriculum)}; shorten RNNTrainConfig.curriculum")
    if isinstance(model, DynamicalRNN) and cfg.lstsq_init:
        _lstsq_init(model, s_tr, u_tr)
    val = windows(s_va, u_va, min(cfg.validation_window, u_va.shape[1]))
    w_open = cfg.open_loop_weight
    open_tr = open_loop_windows(s_tr, u_tr, o_tr, cfg.open_loop_window)
    open_va = open_loop_windows(s_va, u_va, o_va, cfg.open_loop_window)
    if w_open > 0 and (len(open_tr[0]) == 0 or len(open_va[0]) == 0):
        raise ValueError("RNNTrainConfig.open_loop_weight > 0 needs open-loop segments in the training and the "
                         "validation episodes (generate-data --preset dithered)")

    def val_loss() -> float:
        with torch.no_grad():
            v = float(_loss(model, *val))
            return v + w_open * float(_loss(model, *open_va)) if w_open > 0 else v

    best = val_loss()
    best_state = copy.deepcopy(model.state_dict())
    report = TrainReport(architecture, cfg.subsystem, int(seed), data_sha256(states, inputs, split),
                         int(u_tr.shape[0] * u_tr.shape[1]), int(u_va.shape[0] * u_va.shape[1]), best, best)
    report.n_open_loop_windows = int(len(open_tr[0])) if w_open > 0 else 0
    report.config = dataclasses.asdict(cfg)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.learning_rate)
    epochs_max = len(cfg.curriculum) * cfg.max_epochs_per_stage
    report.stop_reason = "curriculum finished"
    for stage, length in enumerate(cfg.curriculum):
        for group in opt.param_groups:
            group["lr"] = cfg.learning_rate * cfg.lr_decay_per_stage**stage
        x0, u, y = windows(s_tr, u_tr, length)
        since_best = 0
        for epoch in range(cfg.max_epochs_per_stage):
            order = torch.randperm(len(x0), generator=gen)[: cfg.max_windows_per_epoch]
            total = 0.0
            for start in range(0, len(order), cfg.batch_size):
                idx = order[start : start + cfg.batch_size]
                loss = _loss(model, x0[idx], u[idx], y[idx])
                if w_open > 0:
                    pick = torch.randint(len(open_tr[0]), (min(len(idx), len(open_tr[0])),), generator=gen)
                    loss = loss + w_open * _loss(model, *(t[pick] for t in open_tr))
                opt.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
                opt.step()
                total += float(loss.detach()) * len(idx)
            v = val_loss()
            report.epochs += 1
            since_best = 0 if v < best * (1 - cfg.min_rel_improvement) else since_best + 1
            if v < best:
                best, best_state = v, copy.deepcopy(model.state_dict())
            elapsed = time.perf_counter() - t_start
            info = {"stage": stage, "window": length, "epoch": epoch, "epochs_done": report.epochs,
                    "epochs_max": epochs_max, "train_loss": total / len(order), "val_loss": v,
                    "best_val_loss": best, "elapsed_s": elapsed}
            report.history.append(info)
            if progress is not None:
                progress(info)
            if not math.isfinite(v) or not math.isfinite(total):
                report.stop_reason = f"non-finite loss in stage {stage}"
                break
            if elapsed > cfg.max_time_s:
                report.stop_reason = "time budget"
                break
            if since_best >= cfg.patience:
                break
        if report.stop_reason != "curriculum finished":
            break
    model.load_state_dict(best_state)
    model.eval()
    report.best_val_loss = best
    if len(open_va[0]):
        with torch.no_grad():
            err = model(open_va[0], open_va[1])[:, -1] - open_va[2][:, -1]
        report.val_open_loop_rmse = torch.sqrt((err**2).mean(0)).tolist()
    report.val_rmse = _rmse_dict(model, s_va, u_va, H_P)
    report.test_rmse = _rmse_dict(model, *parts["test"][:2], H_P)
    report.wall_time_s = time.perf_counter() - t_start
    return report


def _setup(states, inputs, split, config: RNNTrainConfig | None, seed: int):
    """Checked data, config, scaling stats of the training episodes and the init generator."""
    cfg = config or RNNTrainConfig()
    states, inputs, split = check_sequences(states, inputs, split)
    train = split == "train"
    if not train.any():
        raise ValueError('no "train" episodes in the split')
    stats = compute_scaling(states[train], inputs[train], cfg.subsystem, cfg.velocity_scale_floor)
    return cfg, states, inputs, split, stats, torch.Generator().manual_seed(int(seed) + 7919)


def train_rnn(states: np.ndarray, inputs: np.ndarray, episode_split: np.ndarray,
              config: RNNTrainConfig | None = None, seed: int = 0,
              progress: Callable[[dict[str, Any]], None] | None = None,
              open_loop: np.ndarray | None = None) -> tuple[DynamicalRNN, TrainReport]:
    """Fit a ``DynamicalRNN`` to ``states (E, T+1, 6)``, ``inputs (E, T, 3)``, ``episode_split (E,)``.

    ``open_loop (E, T)`` marks the data generator's open-loop segments (needed only for
    ``RNNTrainConfig.open_loop_weight > 0``; its validation RMSE is reported whenever given).

    ``progress(info)`` is called after every epoch with ``stage, window, epoch,
    epochs_done, epochs_max, train_loss, val_loss, best_val_loss, elapsed_s`` (e.g.
    to drive a tqdm bar). Deterministic for a given ``seed``. Returns the model with
    the best validation weights and the ``TrainReport``.
    """
    cfg, states, inputs, split, stats, gen = _setup(states, inputs, episode_split, config, seed)
    model = DynamicalRNN(cfg.subsystem, *stats, cfg.dt_s, cfg.n_substeps, generator=gen)
    return model, _fit(model, states, inputs, split, cfg, seed, progress, "dynamical_rnn", open_loop)


def train_fnn(states: np.ndarray, inputs: np.ndarray, episode_split: np.ndarray,
              config: RNNTrainConfig | None = None, seed: int = 0,
              progress: Callable[[dict[str, Any]], None] | None = None,
              open_loop: np.ndarray | None = None) -> tuple[FNNPredictor, TrainReport]:
    """The Fig. 9 feed-forward baseline, trained exactly like ``train_rnn`` (same data, windows, stopping)."""
    cfg, states, inputs, split, stats, gen = _setup(states, inputs, episode_split, config, seed)
    model = FNNPredictor(cfg.subsystem, *stats, cfg.dt_s, cfg.fnn_hidden, generator=gen)
    return model, _fit(model, states, inputs, split, cfg, seed, progress, "fnn", open_loop)


def fit_and_save(data, subsystem: str, out_dir, seed: int = 0, max_time_s: float = 240.0, command: str = "",
                 open_loop_weight: float = 0.0, fnn: bool = True,
                 progress: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Train one subsystem's RNN (and, with ``fnn``, the Fig. 9 FNN baseline) on the data set ``data``
    (``.npz`` of ``generate-data``) and save ``<out_dir>/rnn_<subsystem>`` (and ``fnn_<subsystem>``),
    safetensors + JSON with the training report and provenance; returns the RNN's report dict
    (``paths``, ``wall_time_s``, ``cpu_time_s`` added). ``progress`` gets ``train_rnn``'s per-epoch info."""
    from pathlib import Path

    states, inputs, split = load_sequences(data, subsystem)
    open_loop = load_episode_info(data, len(states), inputs.shape[1])["open_loop"]
    cfg = RNNTrainConfig(subsystem=subsystem, max_time_s=max_time_s, open_loop_weight=open_loop_weight)
    t0, c0 = time.perf_counter(), time.process_time()
    model, report = train_rnn(states, inputs, split, cfg, seed=seed, progress=progress, open_loop=open_loop)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    rep = report.to_dict()
    rep.pop("history", None)
    provenance = {"training_data": {"path": str(data), "sha256": data_sha256(states, inputs, split),
                                    "n_episodes": int(len(states))},
                  "seed": int(seed), "command": command}
    st, js = save_weights(Path(out_dir) / f"rnn_{subsystem}", model,
                          {"training": rep, "wall_time_s": wall, "cpu_time_s": cpu, **provenance})
    rep.update(paths=[str(st), str(js)], wall_time_s=wall, cpu_time_s=cpu)
    if fnn:
        c1 = time.process_time()
        fnn_model, fnn_report = train_fnn(states, inputs, split, cfg, seed=seed, open_loop=open_loop)
        frep = fnn_report.to_dict()
        frep.pop("history", None)
        paths = save_weights(Path(out_dir) / f"fnn_{subsystem}", fnn_model,
                             {"training": frep, "cpu_time_s": time.process_time() - c1, **provenance})
        rep["paths"] += [str(p) for p in paths]
    return rep
