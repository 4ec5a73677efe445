"""Dynamical RNN (eqs. 19-21): construction, fast predictor, training, online update (eq. 27), weights I/O."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
import torch

from agents.lab.rnn_training import (
    RNNTrainConfig,
    compute_scaling,
    load_sequences,
    load_weights,
    nominal_predictor,
    prediction_rmse,
    save_weights,
    train_fnn,
    train_rnn,
)
from agents.rnn import (
    A_EPS_PER_S,
    W1_UNIT,
    AdaptConfig,
    DynamicalRNN,
    FNNPredictor,
    OnlineAdapter,
    RNNWeights,
    rnn_rollout_np,
)
from quad_formation_env import dynamics
from quad_formation_env.params import PlantEffects, QuadParams, pack

T_S = 0.25


def synthetic(subsystem: str, n_episodes: int = 6, n_steps: int = 160, seed: int = 0, mass_scale: float = 1.0,
              noise: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """PD-flown random step references on the subsystem model (held 5-15 s), velocity noise per period.

    Returns ``states (E, T+1, 6)`` and ``inputs (E, T, 3)`` at the 4 Hz control rate.
    """
    rng = np.random.default_rng(seed)
    nominal = QuadParams()
    plant = pack(nominal, PlantEffects(mass_scale=mass_scale))
    x = np.zeros((n_episodes, 6))
    ref = np.zeros((n_episodes, 3))
    hold = np.zeros(n_episodes, dtype=int)
    states, inputs = [x], []
    for _ in range(n_steps):
        new = hold <= 0
        lo, hi = ([-5, -5, 0], [5, 5, 5]) if subsystem == "translational" else ([-0.3, -0.3, -0.6], [0.3, 0.3, 0.6])
        ref[new] = rng.uniform(lo, hi, size=(new.sum(), 3))
        hold[new] = rng.integers(20, 60, size=new.sum())
        hold -= 1
        pos, vel = x[:, 0::2], x[:, 1::2]
        if subsystem == "translational":
            acc = 0.8 * (ref - pos) - 1.6 * vel + rng.normal(0, 0.5, size=(n_episodes, 3))
            acc[:, :2] = np.clip(acc[:, :2], -4, 4)
            force = nominal.mass_kg * (acc + [0, 0, nominal.gravity_mps2])
            force[:, 2] = np.maximum(force[:, 2], 2.0)
            norm = np.linalg.norm(force, axis=1)
            u = np.column_stack([np.clip(norm, 0, 60), force[:, 0] / norm, force[:, 1] / norm])
            x = dynamics.translational_rollout(x, u[:, None], plant, T_S, 5)[:, 0]
        else:
            alpha = 2.0 * (ref - pos) - 2.5 * vel + rng.normal(0, 0.3, size=(n_episodes, 3))
            u = np.clip(alpha * [1.25 / 0.24, 1.25 / 0.24, 2.5], [-50, -50, -10], [50, 50, 10])
            x = dynamics.rotational_rollout(x, u[:, None], plant, T_S, 5)[:, 0]
        x = x.copy()
        x[:, 1::2] += rng.normal(0, noise, size=(n_episodes, 3))
        states.append(x)
        inputs.append(u)
    return np.stack(states, axis=1), np.stack(inputs, axis=1)


def random_rnn(subsystem: str, seed: int = 0, n_substeps: int = 1) -> DynamicalRNN:
    gen = torch.Generator().manual_seed(seed)
    model = DynamicalRNN(subsystem, [0.7, 0.7, 0.6, 0.6, 0.4, 0.4], [2.0, 2.0, 1.5], [0.0, 0.0, 21.0],
                         n_substeps=n_substeps, generator=gen)
    with torch.no_grad():
        model.raw_a.copy_(torch.randn(6, generator=gen, dtype=torch.float64))
        model.log_b.copy_(0.3 * torch.randn(6, generator=gen, dtype=torch.float64))
        model.w1_raw.copy_(0.5 * torch.randn(6, 6, generator=gen, dtype=torch.float64))
        model.w2_raw.copy_(torch.randn(6, generator=gen, dtype=torch.float64))
    return model


def random_inputs(subsystem: str, shape: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
    if subsystem == "translational":
        return np.stack([rng.uniform(10, 35, shape), rng.uniform(-0.4, 0.4, shape), rng.uniform(-0.4, 0.4, shape)], -1)
    return rng.uniform(-10, 10, shape + (3,))


SMALL = {"curriculum": (3, 5), "max_epochs_per_stage": 3, "patience": 3, "batch_size": 128}


@pytest.fixture(scope="module")
def nominal_translational() -> tuple[DynamicalRNN, object]:
    states, inputs = synthetic("translational", n_episodes=6, n_steps=160, seed=1)
    split = np.array(["train"] * 4 + ["val", "test"])
    return train_rnn(states, inputs, split, RNNTrainConfig(**SMALL), seed=0)


# ---------------------------------------------------------------- structure


def test_a_negative_by_construction() -> None:
    model = DynamicalRNN("rotational", np.ones(6), np.ones(3), np.zeros(3))
    with torch.no_grad():
        model.raw_a.copy_(torch.tensor([-60.0, -5.0, 0.0, 5.0, 60.0, 700.0], dtype=torch.float64))
    assert torch.all(model.a <= -A_EPS_PER_S)
    # any gradient step keeps it negative
    opt = torch.optim.SGD(model.parameters(), lr=1e3)
    loss = -model.a.sum()
    loss.backward()
    opt.step()
    assert torch.all(model.a < 0)
    assert torch.all(model.b > 0)
    w = model.to_weights()
    with pytest.raises(ValueError, match="a < 0"):
        RNNWeights("rotational", np.abs(w.a), w.b, w.w1, w.w2, w.x_scale, w.v_scale, w.v_mean)


def test_shapes_and_bad_input() -> None:
    model = random_rnn("translational")
    rng = np.random.default_rng(0)
    x0 = torch.as_tensor(rng.normal(size=(7, 6)))
    u = torch.as_tensor(random_inputs("translational", (7, 4), rng))
    assert model(x0, u).shape == (7, 4, 6)
    assert model.step(x0, u[:, 0]).shape == (7, 6)
    assert model(x0, u[:, :0]).shape == (7, 0, 6)
    w = model.to_weights()
    xb = rng.normal(size=(2, 3, 6))
    ub = random_inputs("translational", (2, 3, 5), rng)
    assert rnn_rollout_np(w, xb, ub).shape == (2, 3, 5, 6)
    assert model.predict_np(xb, ub).shape == (2, 3, 5, 6)
    # broadcasting: one start state, many input sequences
    assert rnn_rollout_np(w, xb[0, 0], ub).shape == (2, 3, 5, 6)
    for bad in ((x0[:, :5], u), (x0, u[..., :2]), (x0[:3], u)):
        with pytest.raises(ValueError):
            model(*bad)
    with pytest.raises(ValueError):
        rnn_rollout_np(w, xb[..., :4], ub)
    with pytest.raises(ValueError):
        DynamicalRNN("sideways", np.ones(6), np.ones(3), np.zeros(3))


def test_first_outputs_follow_frame() -> None:
    """Predictions do not depend on the initial outputs except by a shift (anchored frame)."""
    model = random_rnn("translational", seed=3)
    rng = np.random.default_rng(1)
    x0 = rng.normal(size=(4, 6))
    u = random_inputs("translational", (4, 3), rng)
    shift = np.array([10.0, 0.0, -3.0, 0.0, 25.0, 0.0])
    a = model.predict_np(x0, u)
    b = model.predict_np(x0 + shift, u)
    np.testing.assert_allclose(b - a, np.broadcast_to(shift, a.shape), atol=1e-9)


# ---------------------------------------------------------------- fast predictor


@pytest.mark.parametrize("subsystem", ["translational", "rotational"])
@pytest.mark.parametrize("n_substeps", [1, 3])
def test_fast_predictor_matches_torch(subsystem: str, n_substeps: int) -> None:
    model = random_rnn(subsystem, seed=11, n_substeps=n_substeps)
    rng = np.random.default_rng(2)
    x0 = rng.normal(size=(250, 6)) * [3, 1, 3, 1, 3, 1]
    x0[:3] *= 200.0  # far into the sigmoid's saturation on both sides
    u = random_inputs(subsystem, (250, 3), rng)
    fast = rnn_rollout_np(model.to_weights(), x0, u)
    ref = model.predict_np(x0, u)
    assert np.all(np.isfinite(ref))
    np.testing.assert_allclose(fast, ref, rtol=1e-9, atol=1e-6)
    assert np.max(np.abs(fast - ref)) < 1e-6


def test_fast_predictor_per_quad_weights() -> None:
    """Weights with batch dims (one adapted copy per quad) lead the rollout batch."""
    models = [random_rnn("translational", seed=s) for s in range(3)]
    base = models[0].to_weights()
    batched = base.with_w(np.stack([m.to_weights().w1 for m in models]), np.stack([m.to_weights().w2 for m in models]))
    # a, b must be shared: use models that differ in W1, W2 only
    rng = np.random.default_rng(4)
    x0 = rng.normal(size=(3, 50, 6))
    u = random_inputs("translational", (3, 50, 3), rng)
    fast = rnn_rollout_np(batched, x0, u)
    for q, m in enumerate(models):
        with torch.no_grad():
            m.raw_a.copy_(models[0].raw_a)
            m.log_b.copy_(models[0].log_b)
        np.testing.assert_allclose(fast[q], m.predict_np(x0[q], u[q]), atol=1e-6)
    with pytest.raises(ValueError, match="lead"):
        rnn_rollout_np(batched, x0[:2], u[:2])


def test_weights_bundle_round_trip() -> None:
    model = random_rnn("rotational", seed=5)
    again = DynamicalRNN.from_weights(model.to_weights())
    for name in ("a", "b", "w1", "w2"):
        torch.testing.assert_close(getattr(again, name), getattr(model, name), rtol=1e-12, atol=1e-12)


# ---------------------------------------------------------------- training


def test_training_reduces_val_loss_and_is_deterministic() -> None:
    states, inputs = synthetic("translational", n_episodes=4, n_steps=120, seed=3)
    split = np.array(["train", "train", "train", "val"])
    cfg = RNNTrainConfig(lstsq_init=False, **SMALL)
    seen: list[dict] = []
    rng_before = torch.get_rng_state()
    model_a, rep_a = train_rnn(states, inputs, split, cfg, seed=5, progress=seen.append)
    assert torch.equal(torch.get_rng_state(), rng_before), "library code must not touch torch's global RNG"
    torch.manual_seed(1234)  # global seeds must not matter
    model_b, rep_b = train_rnn(states, inputs, split, cfg, seed=5)
    assert rep_a.best_val_loss < 0.5 * rep_a.initial_val_loss
    assert len(seen) == rep_a.epochs > 0 and {"val_loss", "epochs_max", "elapsed_s"} <= set(seen[0])
    for (ka, va), (kb, vb) in zip(model_a.state_dict().items(), model_b.state_dict().items(), strict=True):
        assert ka == kb and torch.equal(va, vb)
    assert [h["val_loss"] for h in rep_a.history] == [h["val_loss"] for h in rep_b.history]
    _, rep_c = train_rnn(states, inputs, split, cfg, seed=6)
    assert rep_c.history[-1]["val_loss"] != rep_a.history[-1]["val_loss"]
    assert rep_a.data_sha256 == rep_b.data_sha256 and len(rep_a.data_sha256) == 64
    json.dumps(rep_a.to_dict())


def test_trained_rnn_is_close_to_the_true_model(nominal_translational) -> None:
    """Fig. 9-style check on held-out data: the RNN predicts about as well as the exact physics."""
    model, report = nominal_translational
    states, inputs = synthetic("translational", n_episodes=2, n_steps=120, seed=9)
    rnn = prediction_rmse(lambda x, u: rnn_rollout_np(model.to_weights(), x, u), states, inputs, 3)
    physics = prediction_rmse(nominal_predictor("translational"), states, inputs, 3)
    assert np.all(rnn[-1] < 1.5 * physics[-1] + 0.01)
    assert set(report.val_rmse) == {"h1", "h3"} and set(report.test_rmse) == {"h1", "h3"}


def test_fnn_baseline_trains_with_same_interface() -> None:
    states, inputs = synthetic("rotational", n_episodes=4, n_steps=120, seed=4)
    split = np.array(["train"] * 3 + ["val"])
    rng_before = torch.get_rng_state()
    model, report = train_fnn(states, inputs, split, RNNTrainConfig(subsystem="rotational", **SMALL), seed=0)
    assert torch.equal(torch.get_rng_state(), rng_before)
    assert isinstance(model, FNNPredictor)
    assert report.best_val_loss < report.initial_val_loss
    x0 = torch.as_tensor(states[:, 0])
    u = torch.as_tensor(inputs[:, :3])
    assert model(x0, u).shape == (4, 3, 6) and model.step(x0, u[:, 0]).shape == (4, 6)
    assert model.predict_np(states[:, 0], inputs[:, :3]).shape == (4, 3, 6)


def test_missing_val_split_uses_episode_tails() -> None:
    states, inputs = synthetic("rotational", n_episodes=2, n_steps=80, seed=2)
    cfg = RNNTrainConfig(subsystem="rotational", curriculum=(3,), max_epochs_per_stage=1)
    _, report = train_rnn(states, inputs, np.array(["train", "train"]), cfg)
    assert report.n_val_transitions == 2 * 16 and report.n_train_transitions == 2 * 64


def test_bad_training_data_raises() -> None:
    states, inputs = synthetic("rotational", n_episodes=2, n_steps=20)
    with pytest.raises(ValueError, match="split values"):
        train_rnn(states, inputs, np.array(["train", "holdout"]))
    with pytest.raises(ValueError, match="train"):
        train_rnn(states, inputs, np.array(["val", "val"]))
    bad = states.copy()
    bad[0, 3, 1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        train_rnn(bad, inputs, np.array(["train", "val"]))
    with pytest.raises(ValueError):
        train_rnn(states[:, :5], inputs, np.array(["train", "val"]))
    with pytest.raises(ValueError, match="curriculum"):
        train_rnn(states, inputs, np.array(["train", "val"]), RNNTrainConfig(subsystem="rotational", curriculum=(30,)))
    with pytest.raises(TypeError):
        RNNTrainConfig(learnig_rate=1e-3)  # typo: unknown keys are an error
    with pytest.raises(ValueError):
        RNNTrainConfig(curriculum=())


def test_load_sequences(tmp_path) -> None:
    ts, ti = synthetic("translational", n_episodes=3, n_steps=10)
    rs, ri = synthetic("rotational", n_episodes=3, n_steps=10)
    split = np.array(["train", "val", "test"])
    path = tmp_path / "data.npz"
    np.savez(path, translational_states=ts, translational_inputs=ti, rotational_states=rs, rotational_inputs=ri,
             split=split)
    s, u, sp = load_sequences(path, "rotational")
    np.testing.assert_array_equal(s, rs)
    np.testing.assert_array_equal(u, ri)
    assert sp.tolist() == split.tolist()
    np.savez(tmp_path / "partial.npz", translational_states=ts, split=split)
    with pytest.raises(ValueError, match="missing"):
        load_sequences(tmp_path / "partial.npz", "translational")
    (tmp_path / "junk.npz").write_bytes(b"not a zip file")
    with pytest.raises(ValueError):
        load_sequences(tmp_path / "junk.npz", "translational")
    with pytest.raises(ValueError):
        load_sequences(path, "vertical")


def test_scaling_stats() -> None:
    states, inputs = synthetic("translational", n_episodes=2, n_steps=40)
    x_scale, v_scale, v_mean = compute_scaling(states, inputs, "translational")
    assert x_scale.shape == (6,) and v_scale.shape == (3,) and v_mean.shape == (3,)
    np.testing.assert_allclose(x_scale[0::2], x_scale[1::2])  # position scale = velocity scale * 1 s
    assert 15 < v_mean[2] < 30  # thrust z-component around m g


# ---------------------------------------------------------------- online adaptation


def test_online_adapter_reduces_error_under_mass_mismatch(nominal_translational) -> None:
    model, _ = nominal_translational
    weights = model.to_weights()
    states, inputs = synthetic("translational", n_episodes=5, n_steps=240, seed=7, mass_scale=1.3)
    on, off = OnlineAdapter(weights, 5), OnlineAdapter(weights, 5, enabled=False)
    err_on, err_off = [], []
    for k in range(inputs.shape[1]):
        err_on.append(on.update(states[:, k], inputs[:, k], states[:, k + 1]))
        err_off.append(off.update(states[:, k], inputs[:, k], states[:, k + 1]))
    last = slice(inputs.shape[1] // 2, None)
    mean_on = np.linalg.norm(np.array(err_on)[last] / weights.x_scale, axis=-1).mean()
    mean_off = np.linalg.norm(np.array(err_off)[last] / weights.x_scale, axis=-1).mean()
    assert mean_on < 0.5 * mean_off, (mean_on, mean_off)
    # disabled: weights untouched; enabled: each quad its own, bounded copy
    np.testing.assert_array_equal(off.weights.w1, np.broadcast_to(weights.w1, (5, 6, 6)))
    assert not np.allclose(on.weights.w1[0], on.weights.w1[1])
    cfg = on.config
    assert np.all(np.abs(on.weights.w1 - weights.w1) <= cfg.max_deviation * W1_UNIT + 1e-9)
    on.reset()
    np.testing.assert_array_equal(on.weights.w1, off.weights.w1)


def test_online_adapter_step_is_bounded_and_checks_input(nominal_translational) -> None:
    model, _ = nominal_translational
    weights = model.to_weights()
    cfg = AdaptConfig(gain=1.0, max_step=1e-3)
    adapter = OnlineAdapter(weights, 2, cfg)
    x = np.zeros((2, 6))
    u = np.tile([60.0, 0.3, -0.3], (2, 1))
    adapter.update(x, u, x + [0, -50.0, 0, 50.0, 0, -50.0])  # absurd error: one clipped step
    assert np.max(np.abs(adapter.weights.w1 - weights.w1)) <= 1e-3 * W1_UNIT * (1 + 1e-9)
    with pytest.raises(ValueError, match="non-finite"):
        adapter.update(x, u, np.full((2, 6), np.nan))
    with pytest.raises(ValueError):
        adapter.update(x[:1], u, x)
    with pytest.raises(ValueError):
        AdaptConfig(gain=2.0)


# ---------------------------------------------------------------- weights I/O


def test_weights_round_trip(tmp_path, nominal_translational) -> None:
    model, report = nominal_translational
    st, js = save_weights(tmp_path / "rnn_translational", model, {"training": report.to_dict()})
    assert st.suffix == ".safetensors" and js.suffix == ".json"
    loaded, meta = load_weights(tmp_path / "rnn_translational", architecture="dynamical_rnn",
                                subsystem="translational")
    assert isinstance(loaded, DynamicalRNN)
    rng = np.random.default_rng(0)
    x0 = rng.normal(size=(5, 6))
    u = random_inputs("translational", (5, 4), rng)
    np.testing.assert_allclose(loaded.predict_np(x0, u), model.predict_np(x0, u), rtol=0, atol=1e-12)
    assert meta["package_version"] and meta["metadata"]["training"]["data_sha256"] == report.data_sha256
    assert meta["architecture"]["name"] == "dynamical_rnn" and meta["tensors"]["w1"] == [6, 6]
    assert meta["scaling"]["x_scale"] == model.x_scale.tolist()


def test_fnn_weights_round_trip(tmp_path) -> None:
    model = FNNPredictor("rotational", np.ones(6), np.ones(3), np.zeros(3), hidden=(8, 5),
                         generator=torch.Generator().manual_seed(0))
    save_weights(tmp_path / "fnn", model)
    loaded, _ = load_weights(tmp_path / "fnn.json")
    x0, u = np.ones((2, 6)), np.ones((2, 3, 3))
    np.testing.assert_array_equal(loaded.predict_np(x0, u), model.predict_np(x0, u))
    with pytest.raises(ValueError, match="architecture"):
        load_weights(tmp_path / "fnn", architecture="dynamical_rnn")


def test_corrupt_or_mismatched_weights_raise(tmp_path) -> None:
    model = random_rnn("rotational")
    st, js = save_weights(tmp_path / "w", model, {"note": "test"})
    blob, meta = st.read_bytes(), json.loads(js.read_text())

    st.write_bytes(blob[: len(blob) // 2])  # truncated
    with pytest.raises(ValueError, match="SHA-256"):
        load_weights(tmp_path / "w")
    import hashlib

    meta_trunc = dict(meta, safetensors_sha256=hashlib.sha256(blob[: len(blob) // 2]).hexdigest())
    js.write_text(json.dumps(meta_trunc))  # hash "fixed" but the file is still truncated
    with pytest.raises(ValueError, match="parse"):
        load_weights(tmp_path / "w")

    st.write_bytes(blob)
    for bad in (
        dict(meta, tensors=dict(meta["tensors"], w1=[6, 5])),
        dict(meta, architecture=dict(meta["architecture"], name="lstm")),
        dict(meta, architecture=dict(meta["architecture"], constants=dict(meta["architecture"]["constants"], m1=1.0))),
        dict(meta, format_version=99),
        dict(meta, scaling=dict(meta["scaling"], x_scale=[2.0] * 6)),
    ):
        js.write_text(json.dumps(bad))
        with pytest.raises(ValueError):
            load_weights(tmp_path / "w")
    js.write_text("{not json")
    with pytest.raises(ValueError, match="JSON"):
        load_weights(tmp_path / "w")
    js.write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="subsystem"):
        load_weights(tmp_path / "w", subsystem="translational")
    loaded, _ = load_weights(tmp_path / "w")  # the untouched pair still loads
    assert isinstance(loaded, DynamicalRNN)


# ---------------------------------------------------------------- slow: the real budget


@pytest.mark.slow
@pytest.mark.parametrize("subsystem", ["translational", "rotational"])
def test_default_training_fits_budget(subsystem: str) -> None:
    """~4000 control steps, default config: under 5 minutes, 3-step error close to the exact model."""
    states, inputs = synthetic(subsystem, n_episodes=16, n_steps=250, seed=1)
    split = np.array(["train"] * 12 + ["val"] * 2 + ["test"] * 2)
    t0 = time.perf_counter()
    model, report = train_rnn(states, inputs, split, RNNTrainConfig(subsystem=subsystem), seed=0)
    assert time.perf_counter() - t0 < 300
    physics = prediction_rmse(nominal_predictor(subsystem), states[14:], inputs[14:], 3)
    rnn = prediction_rmse(model.predict_np, states[14:], inputs[14:], 3)
    assert np.all(rnn[-1] < 1.3 * physics[-1] + 0.005), (rnn[-1], physics[-1])
