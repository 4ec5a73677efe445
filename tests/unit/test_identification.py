"""Identification checks: the noise floor against the env's own noise, the oracle, designed-input gains."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from agents.lab import identification as ident
from agents.lab.rnn_training import nominal_predictor
from quad_formation_env import dynamics
from quad_formation_env.disturbances import realize, spec
from quad_formation_env.params import Disturbance, PlantEffects, QuadParams


def _hover_under_noise(disturbance: Disturbance, n: int, horizon: int, n_sub: int) -> np.ndarray:
    """``(n, horizon, 12)`` states of n quads hovering from rest under the env's white noise."""
    p = QuadParams()
    dist, gust = spec(disturbance, PlantEffects(), 0.25 / n_sub), None
    state = np.zeros((n, 12))
    u = np.tile([p.hover_thrust_n, 0.0, 0.0, 0.0], (n, 1))
    out = []
    for k in range(horizon):
        wind, noise, gust = realize(0, dist, n, k * n_sub, n_sub, gust)
        state = dynamics.step(state, u, p, 0.25, n_sub, None, np.broadcast_to(wind, (n, n_sub, 3)), noise)
        out.append(state.copy())
    return np.stack(out, 1)


def test_noise_floor_matches_the_env_noise_through_the_physics():
    """Monte Carlo, nominal plant, 3 periods (translational noise alone: tilting would add inputs)."""
    n, horizon, n_sub = 3000, 3, 25
    rel = 3 * ident.rmse_sampling_error(n)
    for sub, dist, cols in (("translational", Disturbance(rotational_radps=0.0), slice(0, 6)),
                            ("rotational", Disturbance(), slice(6, 12))):
        rms = np.sqrt(np.mean(_hover_under_noise(dist, n, horizon, n_sub)[..., cols] ** 2, axis=0))
        np.testing.assert_allclose(rms, ident.noise_floor(sub, horizon, n_substeps=n_sub), rtol=rel)
    np.testing.assert_allclose(ident.noise_floor("rotational", 3)[:, 0], [0.042, 0.1206, 0.2227], atol=1e-4)
    # per-episode intensities: the RMS scale
    np.testing.assert_allclose(ident.noise_floor("translational", 1, np.array([0.5, 1.5]))[0, 0],
                               np.sqrt(1.25) * ident.noise_floor("translational", 1)[0, 0])


def test_sampling_error_counts_overlap_and_unequal_noise():
    assert ident.rmse_sampling_error(200, 1) == pytest.approx(0.05)
    assert ident.rmse_sampling_error(600, 3) == pytest.approx(0.05)
    loud = np.r_[np.full(100, 0.1), np.full(100, 1.0)]
    assert ident.rmse_sampling_error(200, 1, loud) > 1.35 * ident.rmse_sampling_error(200, 1)


def test_oracle_is_the_noise_free_plant_with_mean_wind():
    p, e = QuadParams(), dataclasses.replace(PlantEffects.paper(), gust_std_mps=0.0, rotor_inertia_kgm2=0.0)
    rng = np.random.default_rng(2)
    x0 = rng.normal(0, 0.5, (20, 12))
    x0[:, [6, 8]] *= 0.3
    u = np.column_stack([rng.uniform(15, 30, 20), rng.uniform(-3, 3, (20, 3))])
    true = dynamics.step(x0, u, p, 0.25, 25, e, np.asarray(e.wind_mean_mps))
    rot = ident.oracle_predictor("rotational", p, e)(x0[:, 6:], u[:, None, 1:])[:, 0]
    np.testing.assert_allclose(rot, true[:, 6:], atol=1e-9)
    # translational: constant attitude over the step only for zero rates; compare with a frozen attitude
    x0[:, 7::2] = 0.0
    true = dynamics.step(x0, u * [1, 0, 0, 0], p, 0.25, 25, e, np.asarray(e.wind_mean_mps))
    phi, th, psi = x0[:, 6], x0[:, 8], x0[:, 10]
    uz = np.column_stack([u[:, 0], np.cos(phi) * np.sin(th) * np.cos(psi) + np.sin(phi) * np.sin(psi),
                          np.cos(phi) * np.sin(th) * np.sin(psi) - np.sin(phi) * np.cos(psi)])
    tr = ident.oracle_predictor("translational", p, e)(x0[:, :6], uz[:, None])[:, 0]
    np.testing.assert_allclose(tr, true[:, :6], atol=1e-9)


def test_step_gains_of_oracle_nominal_and_a_low_gain_model():
    p, e = QuadParams(), PlantEffects.paper()
    for sub in ident.SUBSYSTEMS:
        plant = ident.plant_predictor(sub, p, e)
        oracle = ident.step_gains(ident.oracle_predictor(sub, p, e), plant, sub)
        assert ident.gains_within(oracle, 1e-9)
        nominal = ident.step_gains(nominal_predictor(sub), plant, sub)
        g = np.array(list(nominal.values()))
        assert np.all((g > 1.08) & (g < 1.16))  # the nominal model: 10 % lighter, no drag (at the 15 % edge)
        heavy = dataclasses.replace(p, mass_kg=2.5 * p.mass_kg, ixx=2.5 * p.ixx, iyy=2.5 * p.iyy, izz=2.5 * p.izz)
        half = ident.step_gains(nominal_predictor(sub, heavy), plant, sub)
        assert not ident.gains_within(half)
        assert set(half) == {f"{o} {k}" for o in (("x", "y", "z") if sub == "translational" else
                                                   ("phi", "theta", "psi")) for k in ("step", "impulse")}


def test_plant_from_metadata_round_trip():
    meta = {"plant": {"params": dataclasses.asdict(QuadParams()),
                      "effects": {k: list(v) if isinstance(v, tuple) else v
                                  for k, v in dataclasses.asdict(PlantEffects.paper()).items()},
                      "disturbance": dataclasses.asdict(Disturbance())}}
    p, e, d = ident.plant_from_metadata(meta)
    assert p == QuadParams() and e == PlantEffects.paper() and d == Disturbance()
    with pytest.raises(ValueError, match="plant"):
        ident.plant_from_metadata({})
