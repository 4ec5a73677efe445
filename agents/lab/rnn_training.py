"""Offline training of the subsystem predictors (paper section 7.1), evaluation, data and weights I/O.

``train_rnn`` fits a ``DynamicalRNN`` (and ``train_fnn`` the ``FNNPredictor``
baseline of Fig. 9, with the same procedure) to logged sequences by
backpropagation through multi-step rollouts:

1. Scaling stats from the training episodes (``compute_scaling``).
2. RNN only: a least-squares start. Eq. (19) is linear in ``W1`` and ``W2`` for
   fixed ``A, B``; the derivative of every logged transition is estimated by the
   midpoint difference ``(x(k+1) - x(k)) / T`` at ``(x(k) + x(k+1)) / 2`` (exact
   for the double integrator, consistent with the midpoint integrator), and each
   neuron's row is solved by ``lstsq``.
3. Adam on rollouts over windows of ``curriculum`` lengths (default 3, 5, 10, 20
   control steps; ``H_p = 3`` first), minibatches, gradient-norm clipping. The
   loss is the mean squared error of the states in the model's normalized units
   (positions relative to the window start). After each epoch the validation loss
   (windows of ``val_window`` steps, default ``H_p = 3``) is computed; a stage
   ends after ``patience`` epochs without improvement, the run ends after the
   last stage or ``max_time_s``; the best validation weights are returned.

Randomness only through a local ``torch.Generator`` seeded with ``seed`` (init
and shuffling); torch's global RNG is neither seeded nor consumed.

Data: ``states (E, T+1, 6)`` and ``inputs (E, T, 3)`` at the control period,
``split (E,)`` of ``"train" / "val" / "test"``; ``load_sequences`` reads them from
the data generator's ``.npz``. Weights: ``save_weights`` / ``load_weights``
(safetensors + JSON, never pickle; ``agents.weights_io``, re-exported here).
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import math
import time
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from agents.rnn import (
    DELTA1,
    KAPPA,
    M1,
    M2,
    POSITION_TIME_S,
    RATE_IDX,
    SUBSYSTEMS,
    W1_UNIT,
    W2_UNIT,
    XI_MASK,
    DynamicalRNN,
    FNNPredictor,
    _SequenceModel,
    input_map_np,
)
from agents.weights_io import load_weights, save_weights  # noqa: F401  (the training API saves and loads)

SPLITS = ("train", "val", "test")
H_P = 3
"""The MPC's prediction horizon (Table 3): the reported multi-step RMSE is H_P steps ahead."""
PredictFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""``predict(x0 (N, 6), u_seq (N, H, 3)) -> (N, H, 6)``, physical units."""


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
    with the true plant parameters on paper; DESIGN section 7, identification rules)."""
    val_window: int | None = 1
    """Validation (early stopping, model selection) window; ``None``: the longest curriculum window."""
    open_loop_weight: float = 0.0
    """Weight of the multi-step term on the open-loop segments (``open_loop`` mask of ``train_rnn``): the
    only windows whose inputs do not react to the noise inside them. 0 switches it off (the default:
    measured not to help on the validation split, see ``agents.rnn_cli``)."""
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


# ---------------------------------------------------------------- data


def _check_sequences(states: np.ndarray, inputs: np.ndarray, split: np.ndarray | None = None):
    states = np.asarray(states, dtype=np.float64)
    inputs = np.asarray(inputs, dtype=np.float64)
    if states.ndim != 3 or states.shape[-1] != 6 or inputs.shape != (states.shape[0], states.shape[1] - 1, 3):
        raise ValueError(f"need states (E, T+1, 6) and inputs (E, T, 3), got {states.shape} and {inputs.shape}")
    if not (np.all(np.isfinite(states)) and np.all(np.isfinite(inputs))):
        raise ValueError("states and inputs must be finite")
    if split is None:
        return states, inputs
    split = np.asarray(split).astype(str)
    if split.shape != (states.shape[0],):
        raise ValueError(f"need split ({states.shape[0]},), got {split.shape}")
    bad = sorted(set(split.tolist()) - set(SPLITS))
    if bad:
        raise ValueError(f"split values must be in {SPLITS}, got {bad}")
    return states, inputs, split


def load_sequences(path: str | Path, subsystem: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(states (E, T+1, 6), inputs (E, T, 3), split (E,) str)`` of one subsystem from the generator's ``.npz``.

    Expects arrays ``{subsystem}_states``, ``{subsystem}_inputs`` and ``split``;
    loads without pickle and raises ``ValueError`` naming what is missing or wrong.
    """
    if subsystem not in SUBSYSTEMS:
        raise ValueError(f"subsystem must be one of {SUBSYSTEMS}, got {subsystem!r}")
    keys = (f"{subsystem}_states", f"{subsystem}_inputs", "split")
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in keys if k not in data.files]
            if missing:
                raise ValueError(f"{path}: missing arrays {missing}; found {sorted(data.files)}")
            arrays = [data[k] for k in keys]
    except (OSError, EOFError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{path}: cannot read .npz ({exc})") from exc
    return _check_sequences(*arrays)


def load_episode_info(path: str | Path, n_episodes: int, n_steps: int) -> dict[str, np.ndarray]:
    """``{"open_loop": (E, T) bool, "noise_scale": (E,)}`` of a data set; older sets without them give no
    open-loop segments and the paper's noise intensity (scale 1)."""
    with np.load(path, allow_pickle=False) as data:
        ol = data["open_loop"] if "open_loop" in data.files else np.zeros((n_episodes, n_steps), bool)
        ns = data["noise_scale"] if "noise_scale" in data.files else np.ones(n_episodes)
    if ol.shape != (n_episodes, n_steps) or ns.shape != (n_episodes,):
        raise ValueError(f"{path}: open_loop {ol.shape} / noise_scale {ns.shape} do not match "
                         f"{(n_episodes, n_steps)} episodes x steps")
    return {"open_loop": ol.astype(bool), "noise_scale": ns.astype(np.float64)}


def data_sha256(states: np.ndarray, inputs: np.ndarray, split: np.ndarray | None = None) -> str:
    """SHA-256 over shapes and float64 bytes of the arrays (and the split labels)."""
    h = hashlib.sha256()
    for a in (states, inputs):
        a = np.ascontiguousarray(a, dtype=np.float64)
        h.update(repr(a.shape).encode())
        h.update(a.tobytes())
    if split is not None:
        h.update("\n".join(np.asarray(split).astype(str).tolist()).encode())
    return h.hexdigest()


def compute_scaling(states: np.ndarray, inputs: np.ndarray, subsystem: str,
                    velocity_floor: float = 1e-2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(x_scale (6,), v_scale (3,), v_mean (3,))`` from training data (see ``agents.rnn``).

    Velocity scale: RMS per axis (floored); position scale: velocity scale * 1 s;
    inputs ``v`` (after the input map): mean and standard deviation per channel,
    a channel that hardly varies floored at 1e-3 of the largest deviation.
    """
    vel = np.sqrt(np.mean(np.asarray(states)[..., RATE_IDX] ** 2, axis=(0, 1)))
    vel = np.maximum(vel, velocity_floor)
    x_scale = np.repeat(vel, 2) * np.tile([POSITION_TIME_S, 1.0], 3)
    v = input_map_np(subsystem, inputs).reshape(-1, 3)
    v_mean, v_std = v.mean(axis=0), v.std(axis=0)
    return x_scale, np.maximum(v_std, 1e-3 * v_std.max() + 1e-12), v_mean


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


def _windows(states: np.ndarray, inputs: np.ndarray, length: int):
    """All windows of ``length`` steps: ``x0 (N, 6), u (N, L, 3), y (N, L, 6)`` as float64 tensors."""
    n_steps = inputs.shape[1]
    if n_steps < length:
        raise ValueError(f"episodes of {n_steps} steps are shorter than the window of {length} steps")
    idx = np.arange(n_steps - length + 1)[:, None] + np.arange(length + 1)[None, :]
    s = states[:, idx].reshape(-1, length + 1, 6)
    u = inputs[:, idx[:, :-1]].reshape(-1, length, 3)
    as_t = lambda a: torch.as_tensor(np.ascontiguousarray(a))  # noqa: E731
    return as_t(s[:, 0]), as_t(u), as_t(s[:, 1:])


def open_loop_windows(states: np.ndarray, inputs: np.ndarray, open_loop: np.ndarray, length: int):
    """Windows ``x0 (N, 6), u (N, L, 3), y (N, L, 6)`` (tensors) that start where an open-loop segment starts
    (``open_loop (E, T)`` True inside segments) and stay inside it for ``length`` periods."""
    mask = np.asarray(open_loop, dtype=bool)
    if mask.shape != inputs.shape[:2]:
        raise ValueError(f"open_loop must have shape {inputs.shape[:2]}, got {mask.shape}")
    n = max(inputs.shape[1] - length + 1, 0)
    start = mask[:, :n] & ~np.concatenate([np.zeros((len(mask), 1), bool), mask[:, : n - 1]], axis=1)
    inside = np.all(np.stack([mask[:, j : j + n] for j in range(length)]), axis=0)
    e, k = np.nonzero(start & inside)
    idx = k[:, None] + np.arange(length + 1)[None, :]
    s = states[e[:, None], idx]
    u = inputs[e[:, None], idx[:, :-1]]
    as_t = lambda a: torch.as_tensor(np.ascontiguousarray(a, dtype=np.float64))  # noqa: E731
    return as_t(s[:, 0]), as_t(u), as_t(s[:, 1:])


def prediction_rmse(predict: PredictFn, states: np.ndarray, inputs: np.ndarray, horizon: int = 3) -> np.ndarray:
    """RMSE ``(horizon, 6)`` [physical units] of ``predict`` over every window of ``horizon`` steps.

    Row ``j`` is the error ``j + 1`` steps ahead; works for any predictor, e.g.
    ``model.predict_np``, ``partial(rnn_rollout_np, weights)`` or ``nominal_predictor``.
    """
    states, inputs = _check_sequences(states, inputs)
    x0, u, y = (t.numpy() for t in _windows(states, inputs, horizon))
    err = np.asarray(predict(x0, u)) - y
    return np.sqrt(np.mean(err**2, axis=0))


def nominal_predictor(subsystem: str, params=None, dt_s: float = 0.25, n_substeps: int = 25) -> PredictFn:
    """The nominal physics model (``dynamics``) as a ``PredictFn``: the conventional-MPC model of Fig. 9."""
    from quad_formation_env import dynamics
    from quad_formation_env.params import QuadParams

    params = QuadParams() if params is None else params
    roll = dynamics.translational_rollout if subsystem == "translational" else dynamics.rotational_rollout
    return lambda x0, u: roll(x0, u, params, dt_s, n_substeps)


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


def _loss(model: _SequenceModel, x0, u, y) -> torch.Tensor:
    return (((model(x0, u) - y) / model.x_scale) ** 2).mean()


def _rmse_dict(model: _SequenceModel, states, inputs, horizon: int) -> dict[str, list[float]]:
    if len(states) == 0 or inputs.shape[1] < horizon:
        return {}
    r = prediction_rmse(model.predict_np, states, inputs, horizon)
    return {"h1": r[0].tolist(), f"h{horizon}": r[-1].tolist()}


def _fit(model: _SequenceModel, states, inputs, split, cfg: RNNTrainConfig, seed: int,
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
    val = _windows(s_va, u_va, min(cfg.validation_window, u_va.shape[1]))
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
        x0, u, y = _windows(s_tr, u_tr, length)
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
    states, inputs, split = _check_sequences(states, inputs, split)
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
