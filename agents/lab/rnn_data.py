"""Logged sequences of the subsystem predictors: loading, checks, windows, scaling, RMSE, nominal model.

Data: ``states (E, T+1, 6)`` and ``inputs (E, T, 3)`` at the control period, ``split (E,)`` of
``"train" / "val" / "test"`` (``agents.lab.datagen``'s ``.npz``), optionally the open-loop mask
``(E, T)`` and per-episode noise scales ``(E,)``.
"""

from __future__ import annotations

import hashlib
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from agents.rnn import POSITION_TIME_S, RATE_IDX, SUBSYSTEMS, input_map_np

SPLITS = ("train", "val", "test")
H_P = 3
"""The MPC's prediction horizon (Table 3): the reported multi-step RMSE is H_P steps ahead."""
PredictFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""``predict(x0 (N, 6), u_seq (N, H, 3)) -> (N, H, 6)``, physical units."""


# ---------------------------------------------------------------- data


def check_sequences(states: np.ndarray, inputs: np.ndarray, split: np.ndarray | None = None):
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
    return check_sequences(*arrays)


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


def windows(states: np.ndarray, inputs: np.ndarray, length: int):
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
    states, inputs = check_sequences(states, inputs)
    x0, u, y = (t.numpy() for t in windows(states, inputs, horizon))
    err = np.asarray(predict(x0, u)) - y
    return np.sqrt(np.mean(err**2, axis=0))


def nominal_predictor(subsystem: str, params=None, dt_s: float = 0.25, n_substeps: int = 25) -> PredictFn:
    """The nominal physics model (``dynamics``) as a ``PredictFn``: the conventional-MPC model of Fig. 9."""
    from quad_formation_env import dynamics
    from quad_formation_env.params import QuadParams

    params = QuadParams() if params is None else params
    roll = dynamics.translational_rollout if subsystem == "translational" else dynamics.rotational_rollout
    return lambda x0, u: roll(x0, u, params, dt_s, n_substeps)
