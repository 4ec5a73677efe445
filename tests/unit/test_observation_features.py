"""``agents.rl.ObservationFeatures``: the compiled kernel gives, bit for bit, the docstring table's
formulas evaluated with numpy (float32), on flown observations, on NaN / inf / huge values, for
several swarm sizes and previews, and for every input shape and dtype."""

from __future__ import annotations

import numpy as np
import pytest

import quad_formation_env as qf
from agents.rl import FEATURE_CLIP, ObservationFeatures
from quad_formation_env.state import ATTITUDE, RATES, VELOCITY, wrap_angle


def table_formulas(feats: ObservationFeatures, obs: np.ndarray) -> np.ndarray:
    """The docstring table, part by part, in numpy (the specification the kernel is held to)."""
    lay = feats.layout
    obs = np.asarray(obs, dtype=np.float32)
    state, err = lay.get(obs, "state"), lay.get(obs, "position_error")
    att_ref = lay.get(obs, "attitude_ref")
    att = state[..., ATTITUDE].copy()
    att[..., 2] = wrap_angle(att[..., 2] - att_ref[..., 2])
    vel = state[..., VELOCITY]
    preview = lay.get(obs, "preview") - err[..., None, :]
    parts = [err / 2.0, (lay.get(obs, "ref_velocity") - vel) / 2.0, lay.get(obs, "ref_acceleration") / 4.0,
             preview.reshape(obs.shape[:-1] + (-1,)) / 2.0, att / 0.5, state[..., RATES], att_ref[..., :2] / 0.5,
             vel / 5.0, lay.get(obs, "leader_flag")]
    if feats.n_neighbors:
        rel, mask = lay.get(obs, "neighbor_rel_position"), lay.get(obs, "neighbor_mask")[..., None]
        dist = np.linalg.norm(rel, axis=-1, keepdims=True)
        close = np.maximum(0.0, 1.0 - dist / (3.0 * feats.d_safe_m)) * mask
        parts.append((rel / np.maximum(dist, 1e-6) * close).reshape(obs.shape[:-1] + (-1,)))
    out = np.concatenate(parts, axis=-1).astype(np.float32)
    np.nan_to_num(out, copy=False, nan=0.0, posinf=FEATURE_CLIP, neginf=-FEATURE_CLIP)
    return np.clip(out, -FEATURE_CLIP, FEATURE_CLIP, out=out)


def flown(scenario: str, steps: int = 120, seed: int = 0, **overrides) -> tuple[ObservationFeatures, np.ndarray]:
    """Observations of every quad over ``steps`` random-action steps (crashes included)."""
    env = qf.parallel_env(scenario, **overrides)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    rows = [env.observation_array.copy()]
    for _ in range(steps):
        if not env.agents:
            env.reset(seed=int(rng.integers(1 << 30)))
        env.step({a: env.action_space(a).sample() * 0.3 + rng.normal(0, 0.05, env.action_space(a).shape)
                  .astype(np.float32) for a in env.agents})
        rows.append(env.observation_array.copy())
    return ObservationFeatures.for_config(env.public_config), np.concatenate(rows)


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype == np.float32 and np.array_equal(a.view(np.uint32),
                                                                                      b.view(np.uint32))


@pytest.mark.parametrize(("scenario", "overrides"), [("paper", {}), ("v", {"n_quads": 7}), ("paper",
                                                     {"preview_steps": 1}), ("tracking", {})])
def test_kernel_is_the_table_bit_for_bit(scenario, overrides):
    feats, obs = flown(scenario, **overrides)
    assert obs.dtype == np.float32 and feats(obs).shape == (len(obs), feats.size)
    assert same_bits(feats(obs), table_formulas(feats, obs))
    rng = np.random.default_rng(1)
    wild = obs * rng.choice(np.float32([1, -1, 1e-3, 1e3, 1e30]), size=obs.shape)
    wild[::7, ::5], wild[::11, ::3], wild[::13, ::4] = np.nan, np.inf, -np.inf
    wild[::3, feats.layout.slices["neighbor_rel_position"]] = 0.0  # coincident neighbours: the 1e-6 floor
    with np.errstate(all="ignore"):
        assert same_bits(feats(wild), table_formulas(feats, wild))
    assert np.all(np.abs(feats(wild)) <= FEATURE_CLIP)


def test_any_leading_shape_and_dtype():
    feats, obs = flown("paper", steps=10)
    ref = table_formulas(feats, obs)
    assert same_bits(feats(obs.astype(np.float64)), ref)
    assert same_bits(feats(obs[0]), ref[0])
    assert same_bits(feats(obs[:10].reshape(2, 5, -1)), ref[:10].reshape(2, 5, -1))
    assert same_bits(feats(obs[:, ::-1][:, ::-1]), ref)  # a non-contiguous view
    assert feats(obs[:0]).shape == (0, feats.size)
