"""PID-driven RNN training data: shapes, limits, splits, determinism, files."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from agents.lab.datagen import (
    DataConfig,
    RandomSteps,
    content_sha256,
    eq1_inputs,
    generate,
    load,
    random_steps,
    save,
    split_assignment,
)
from quad_formation_env.dynamics import tilt_from_translational
from quad_formation_env.params import Limits

SMALL = DataConfig(n_episodes=3, episode_s=12.0, hold_s=(5.0, 6.0))


@pytest.fixture(scope="module")
def small():
    return generate(SMALL, seed=11)


def test_shapes_and_dtypes(small):
    arrays, meta = small
    e, t = 3, 48
    expect = {
        "translational_states": (e, t + 1, 6), "translational_inputs": (e, t, 3), "rotational_states": (e, t + 1, 6),
        "rotational_inputs": (e, t, 3), "translational_commands": (e, t, 3), "state_in_limits": (e, t + 1),
        "split": (e,), "times_s": (t + 1,), "psi_ref_rad": (e,), "noise_scale": (e,), "dither": (e, t, 6),
        "open_loop": (e, t),
    }
    assert {k: v.shape for k, v in arrays.items()} == expect
    assert arrays["translational_states"].dtype == np.float64 and arrays["state_in_limits"].dtype == bool
    assert sorted(arrays["split"].tolist()) == ["test", "train", "val"]
    assert meta["steps_per_episode"] == t and meta["total_s"] == pytest.approx(36.0)
    assert meta["split_counts"] == {"train": 1, "val": 1, "test": 1}
    np.testing.assert_allclose(arrays["times_s"][1] - arrays["times_s"][0], 0.25)
    for name in ("seed", "data_config", "plant", "content_sha256", "fraction_in_limits", "one_step_rmse"):
        assert name in meta
    assert not arrays["dither"].any() and not arrays["open_loop"].any()  # the plain set: no excitation


DITHERED = DataConfig.dithered(n_episodes=3, episode_s=20.0, hold_s=(5.0, 6.0), open_loop_every=8)


@pytest.fixture(scope="module")
def dithered():
    return generate(DITHERED, seed=5)


def test_dithered_set_excitation_and_open_loop_segments(dithered):
    arrays, meta = dithered
    d, ol = arrays["dither"], arrays["open_loop"]
    lim, p = Limits(), meta["plant"]["params"]
    amp = 0.2 * np.array([0.5 * p["mass_kg"] * p["gravity_mps2"], 0.6, 0.6, p["ixx"] / p["arm_m"] / 0.25,
                          p["iyy"] / p["arm_m"] / 0.25, p["izz"] / 0.25])
    np.testing.assert_allclose(np.abs(d), np.broadcast_to(amp, d.shape))  # a +-amplitude telegraph per channel
    assert np.all(np.mean(d > 0, axis=(0, 1)) > 0.2) and np.all(np.mean(d > 0, axis=(0, 1)) < 0.8)
    np.testing.assert_array_equal(arrays["noise_scale"], [0.5, 1.0, 1.5])
    assert meta["plant"]["disturbance"]["rotational_radps"] == 0.3  # the base intensity; scales per episode
    assert ol.any() and not ol[:, :8].any()
    # inside a segment (after its first period) the torques are the dither alone: no feedback on the noise
    later = ol & np.concatenate([np.zeros((3, 1), bool), ol[:, :-1]], axis=1)
    assert later.any()
    np.testing.assert_allclose(arrays["rotational_inputs"][later], np.clip(d[later][:, 3:], lim.u_low[1:],
                                                                          lim.u_high[1:]), atol=1e-5)
    u1 = arrays["translational_inputs"][..., 0]
    e, k = np.nonzero(later)
    np.testing.assert_allclose(u1[e, k] - d[e, k, 0], u1[e, k - 1] - d[e, k - 1, 0], atol=1e-4)  # U1 held


def test_dither_does_not_depend_on_the_noise(dithered):
    arrays, _ = dithered
    quiet, _ = generate(dataclasses.replace(DITHERED, noise_scales=(0.0,)), seed=5)
    np.testing.assert_array_equal(quiet["dither"], arrays["dither"])
    assert not np.allclose(quiet["rotational_states"], arrays["rotational_states"])


def test_values_inside_limits_and_consistent(small):
    arrays, meta = small
    lim = Limits()
    rot_u = arrays["rotational_inputs"]
    assert np.all(rot_u >= lim.u_low[1:]) and np.all(rot_u <= lim.u_high[1:])
    u1 = arrays["translational_inputs"][..., 0]
    assert np.all(u1 >= lim.u1_n[0]) and np.all(u1 <= lim.u1_n[1])
    assert np.all(np.hypot(arrays["translational_inputs"][..., 1], arrays["translational_inputs"][..., 2]) < 1)
    for k in ("translational_states", "rotational_states"):
        assert np.all(np.isfinite(arrays[k]))
    assert np.all(np.abs(arrays["rotational_states"][..., [0, 2]]) < lim.roll_pitch_rad)
    # the flag is exactly the Table 2 check
    rates = np.abs(arrays["rotational_states"][..., [1, 3, 5]])
    np.testing.assert_array_equal(arrays["state_in_limits"], np.all(rates <= lim.rate_radps, -1))
    assert 0.5 < meta["fraction_in_limits"] <= 1.0
    # the PID commands what it applies: U1 command equals the applied thrust
    np.testing.assert_allclose(arrays["translational_commands"][..., 0], u1, rtol=1e-5)
    # torques are constant over the period (thrust_torque mode): the applied ones are the commanded ones
    assert meta["action_mode"] == "thrust_torque"


def test_deterministic_for_a_seed(small):
    arrays, meta = small
    again, meta2 = generate(SMALL, seed=11)
    assert meta2["content_sha256"] == meta["content_sha256"]
    for k in arrays:
        np.testing.assert_array_equal(arrays[k], again[k])
    other, meta3 = generate(SMALL, seed=12)
    assert meta3["content_sha256"] != meta["content_sha256"]


def test_save_and_load_round_trip(small, tmp_path):
    arrays, meta = small
    npz, js = save(arrays, meta, tmp_path / "sub" / "data.npz")
    assert npz.exists() and js.name == "data.json"
    loaded, meta_loaded = load(npz)
    assert meta_loaded["content_sha256"] == content_sha256(arrays) and meta_loaded["file"] == "data.npz"
    for k in arrays:
        np.testing.assert_array_equal(arrays[k], loaded[k])
    bad = json.loads(js.read_text())
    bad["content_sha256"] = "0" * 64
    js.write_text(json.dumps(bad))
    with pytest.raises(ValueError, match="hash"):
        load(npz)


def test_random_steps_reference():
    cfg = DataConfig()
    steps = random_steps(np.random.default_rng(0), 200.0, cfg, np.zeros(3))
    holds = np.diff(steps.times_s)
    assert np.all(holds >= 5.0) and np.all(holds <= 15.0) and steps.times_s[-1] < 200.0
    pts = np.asarray(steps.points_m)
    assert np.all(pts >= cfg.box_low_m) and np.all(pts <= cfg.box_high_m)
    assert np.all(np.abs(np.diff(pts, axis=0)) <= cfg.max_step_m + 1e-12)
    p, v, a = steps.evaluate(np.array([0.0, steps.times_s[1] - 1e-6, steps.times_s[1], 1e4]))
    np.testing.assert_array_equal(p[0], p[1])
    np.testing.assert_array_equal(p[2], pts[1])
    np.testing.assert_array_equal(p[3], pts[-1])
    assert not v.any() and not a.any()
    with pytest.raises(ValueError):
        RandomSteps((1.0,), ((0.0, 0.0, 0.0),))


def test_eq1_inputs_inverts_tilt_from_translational():
    rng = np.random.default_rng(1)
    ux, uy = rng.uniform(-0.4, 0.4, (2, 50))
    psi = rng.uniform(-math.pi, math.pi, 50)
    phi, theta = tilt_from_translational(ux, uy, psi)
    u = eq1_inputs(np.full(50, 20.0), np.stack([phi, theta, psi], -1))
    np.testing.assert_allclose(u[:, 1], ux, atol=1e-12)
    np.testing.assert_allclose(u[:, 2], uy, atol=1e-12)


def test_split_assignment_and_config_validation():
    labels = split_assignment(12, (0.7, 0.15, 0.15), np.random.default_rng(0))
    assert sorted(labels.tolist()).count("train") == 8 and list(labels).count("val") == 2
    assert sorted(split_assignment(3, (0.7, 0.15, 0.15), np.random.default_rng(0)).tolist()) == ["test", "train", "val"]
    assert split_assignment(1, (0.7, 0.15, 0.15), np.random.default_rng(0)).tolist() == ["train"]
    for bad in ({"n_episodes": 0}, {"hold_s": (6.0, 5.0)}, {"split_fractions": (0.5, 0.5, 0.5)},
                {"box_low_m": (1.0, 0.0, 0.0), "box_high_m": (0.0, 1.0, 1.0)}, {"episode_s": -1.0},
                {"dither": "chirp"}, {"noise_scales": ()}, {"dither_fraction": 0.9}, {"open_loop_every": 2},
                {"max_tilt_rad": 2.0}):
        with pytest.raises(ValueError):
            DataConfig(**bad)


@pytest.mark.slow
def test_default_data_set_spans_1000_s():
    arrays, meta = generate(seed=0)
    assert meta["total_s"] >= 1000.0 and meta["rejected_episodes"] == 0
    assert meta["split_counts"] == {"train": 8, "val": 2, "test": 2}
    assert meta["fraction_in_limits"] > 0.9
    rmse = meta["one_step_rmse"]
    assert rmse["trapezoid (stored)"] <= min(rmse["start_of_step"], rmse["commanded"])
