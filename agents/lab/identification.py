"""Validation of a learned plant model that cannot be fooled.

Closed-loop logs reward a model that learns how the PID reacts to the noise. These
checks do not:

* ``noise_floor``: the analytic RMSE floor of any causal prediction. The white noise adds a
  Wiener-like increment of variance ``sigma^2`` per period ``T`` to each velocity, so ``j``
  periods ahead the output (position or angle) error has std ``~ sigma T sqrt(j^3 / 3)``
  (0.070 m / 0.042 rad at j = 1, 0.37 m / 0.22 rad at j = 3 for the paper's 0.5 m/s,
  0.3 rad/s with 25 physics substeps) and the velocity error ``sigma sqrt(j)``. No model of the plant can
  go below it; one that does uses information it cannot have.
* ``oracle_predictor`` / ``OraclePredictor``: the physics (``dynamics``) with the **true**
  plant parameters (mass, inertia, drag, from the data set's or the env's ``PlantEffects``)
  and the mean wind, no gust. It is the best model of the plant in the model class; a learned
  model that beats it by more than the sampling error is wrong. Harness only: a controller never
  receives the plant effects. The rotor-gyro term is left out (``omega_r = 0``: under 1e-3 rad
  per period here).
* ``step_gains``: responses to designed inputs (steps and one-period impulses from rest)
  against the noise-free true plant, as the ratio of the input-driven change of the driven
  output (model minus its own baseline response, over the same for the plant) at 1, 2, 3
  periods. A biased closed-loop fit shows up here at once (a gain well below 1).

Shapes: states ``(..., 6)`` [m, m/s | rad, rad/s], inputs ``(..., 3)`` as in ``agents.predictors``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from agents.predictors import check_batch, check_subsystem
from quad_formation_env import dynamics
from quad_formation_env.disturbances import white_noise_rms
from quad_formation_env.dynamics import SUBSYSTEMS
from quad_formation_env.params import Disturbance, PlantEffects, QuadParams, pack

PredictFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
OUTPUTS = (0, 2, 4)
STEP_PERIODS = 3
"""Designed-input responses are compared at 1 .. STEP_PERIODS control periods."""
GAIN_TOLERANCE = 0.15
"""A model's step gain must lie within this fraction of the plant's (the identification target)."""


def noise_floor(subsystem: str, horizon: int, noise_scale: float | np.ndarray = 1.0,
                disturbance: Disturbance | None = None, dt_s: float = 0.25, n_substeps: int = 25) -> np.ndarray:
    """``(horizon, 6)`` RMSE floor of any causal ``j``-step prediction, ``j = 1 .. horizon``.

    ``quad_formation_env.disturbances.white_noise_rms`` per output and velocity (25 physics
    substeps give 3 % less than the continuous ``sigma T sqrt(j^3 / 3)`` at ``j = 1``).
    ``noise_scale`` may be per episode ``(E,)`` (the data generator's intensities): the floor is
    then the RMS over episodes, equal weight each.
    """
    check_subsystem(subsystem)
    d = disturbance or Disturbance()
    sigma = d.translational_mps if subsystem == "translational" else d.rotational_radps
    rms_scale = float(np.sqrt(np.mean(np.square(np.asarray(noise_scale, dtype=float)))))
    rms = white_noise_rms(sigma * rms_scale, d.period_s, dt_s, n_substeps, horizon)
    return np.tile(rms, (1, 3))


def rmse_sampling_error(n_windows: int, horizon: int = 1, noise_scale: np.ndarray | None = None) -> float:
    """Relative standard error of an RMSE over ``n_windows`` windows of ``horizon`` steps.

    Gaussian errors: an RMSE of ``n`` independent samples has relative std ``1 / sqrt(2 n)``.
    Windows that overlap (every start of a log) count as ``n_windows / horizon`` independent ones;
    windows of unequal noise ``noise_scale (n_windows,)`` as ``(sum s^2)^2 / sum s^4`` (the loud
    ones dominate the mean square).
    """
    n = float(n_windows)
    if noise_scale is not None and len(noise_scale):
        s2 = np.square(np.asarray(noise_scale, dtype=float))
        n = float(s2.sum() ** 2 / max(np.sum(s2**2), 1e-300))
    return 1.0 / math.sqrt(2.0 * max(n / max(horizon, 1), 1.0))


def plant_from_metadata(meta: Mapping[str, Any]) -> tuple[QuadParams, PlantEffects, Disturbance]:
    """The true plant of a data set from its metadata ``"plant"`` entry (``agents.lab.datagen``)."""
    plant = meta.get("plant")
    if not isinstance(plant, Mapping):
        raise ValueError("data set metadata has no 'plant' entry; regenerate it with generate-data")
    tup = lambda d: {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}  # noqa: E731
    return QuadParams(**tup(plant["params"])), PlantEffects(**tup(plant["effects"])), \
        Disturbance(**tup(plant["disturbance"]))


def oracle_predictor(subsystem: str, params: QuadParams, effects: PlantEffects, dt_s: float = 0.25,
                     n_substeps: int = 25) -> PredictFn:
    """``predict(x0 (N, 6), u (N, H, 3)) -> (N, H, 6)``: the physics with the true parameters and mean wind."""
    check_subsystem(subsystem)
    p = pack(params, effects)
    if subsystem == "translational":
        wind = np.asarray(effects.wind_mean_mps, dtype=float)
        return lambda x0, u: dynamics.translational_rollout(x0, u, p, dt_s, n_substeps, wind)
    return lambda x0, u: dynamics.rotational_rollout(x0, u, p, dt_s, n_substeps)


def plant_predictor(subsystem: str, params: QuadParams, effects: PlantEffects, dt_s: float = 0.25,
                    n_substeps: int = 25) -> PredictFn:
    """The noise-free true plant without wind (the reference of ``step_gains``; drag is linear in the
    air-relative velocity, so a steady wind cancels in the input-driven response anyway)."""
    still = dataclasses.replace(effects, wind_mean_mps=(0.0, 0.0, 0.0), gust_std_mps=0.0)
    return oracle_predictor(subsystem, params, still, dt_s, n_substeps)


class OraclePredictor:
    """``agents.predictors.Predictor`` with the true plant parameters and the mean wind (harness only).

    The oracle reference MPC (``agents.lab.oracle``) is the conventional MPC with this model: it bounds what any
    learned model can gain. Built by the harness from the env's ``EnvConfig`` (``params``, ``effects``),
    never by a policy. ``n_substeps`` RK4 steps per control period (drag is linear: 1 is accurate).
    """

    name = "oracle"

    def __init__(self, params: QuadParams, effects: PlantEffects, dt_s: float, n_substeps: int = 1) -> None:
        self.dt_s, self.n_substeps = float(dt_s), int(n_substeps)
        self._fns = {s: oracle_predictor(s, params, effects, self.dt_s, self.n_substeps) for s in SUBSYSTEMS}

    def predict(self, subsystem: str, x0: np.ndarray, u_seq: np.ndarray,
                agents: np.ndarray | None = None) -> np.ndarray:
        check_subsystem(subsystem)
        x0, u_seq = check_batch(x0, u_seq)
        return self._fns[subsystem](x0, u_seq)

    def reset(self) -> None:
        """Nothing to reset."""

    def observe(self, subsystem, x_prev, u_prev, x_now, agents) -> None:
        """Ignored: the oracle does not learn."""

    def update(self) -> None:
        """No-op."""


def designed_inputs(subsystem: str, params: QuadParams | None = None,
                    periods: int = STEP_PERIODS) -> dict[str, tuple[np.ndarray, np.ndarray, int]]:
    """``{test: (baseline u (H, 3), test u (H, 3), driven output column)}`` from rest.

    Rotational: 10 N m on U2 / U3, 2 N m on U4, as a step (all ``periods``) and an impulse
    (first period only), baseline zero torque. Translational: from hover at the nominal thrust,
    ``u_x`` / ``u_y`` + 0.1 (a ~6 degree tilt) and U1 + 2 N.
    """
    check_subsystem(subsystem)
    p = params or QuadParams()
    if subsystem == "rotational":
        base = np.zeros(3)
        kicks = ((0, 10.0, "phi"), (1, 10.0, "theta"), (2, 2.0, "psi"))
    else:
        base = np.array([p.mass_kg * p.gravity_mps2, 0.0, 0.0])
        kicks = ((1, 0.1, "x"), (2, 0.1, "y"), (0, 2.0, "z"))
    out_col = {"phi": 0, "theta": 2, "psi": 4, "x": 0, "y": 2, "z": 4}
    tests = {}
    for ch, amp, name in kicks:
        b = np.tile(base, (periods, 1))
        for kind, n_on in (("step", periods), ("impulse", 1)):
            u = b.copy()
            u[:n_on, ch] += amp
            tests[f"{name} {kind}"] = (b, u, out_col[name])
    return tests


def step_gains(predict: PredictFn, plant: PredictFn, subsystem: str, params: QuadParams | None = None,
               periods: int = STEP_PERIODS) -> dict[str, list[float]]:
    """``{test: [gain at 1 .. periods]}``: the model's input-driven output change over the plant's."""
    tests = designed_inputs(subsystem, params, periods)
    x0 = np.zeros((2, 6))
    gains = {}
    for name, (base, u, col) in tests.items():
        pair = np.stack([base, u])
        model, true = (np.asarray(f(x0, pair), dtype=float) for f in (predict, plant))
        gains[name] = ((model[1, :, col] - model[0, :, col]) / (true[1, :, col] - true[0, :, col])).tolist()
    return gains


def gains_within(gains: Mapping[str, list[float]], tolerance: float = GAIN_TOLERANCE) -> bool:
    """Every step and impulse gain within ``1 +- tolerance``."""
    return all(abs(g - 1.0) <= tolerance for v in gains.values() for g in v)


__all__ = ["noise_floor", "rmse_sampling_error", "plant_from_metadata", "oracle_predictor", "plant_predictor",
           "OraclePredictor", "designed_inputs", "step_gains", "gains_within", "GAIN_TOLERANCE", "STEP_PERIODS"]
