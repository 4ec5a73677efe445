"""Seeded disturbance processes: white noise on the velocities and the wind gust.

White noise (section 7.2, DESIGN section 4): over one reference period ``T`` each
velocity component gets a zero-mean Gaussian increment of std ``sigma``; a
physics substep of length ``h`` gets std ``sigma * sqrt(h / T)``, so statistics do
not depend on the physics rate. Independent per agent.

Wind: the ``PlantEffects`` steady mean plus an Ornstein-Uhlenbeck gust of
stationary std ``gust_std_mps`` and correlation time ``gust_tau_s``, shared by the
swarm (one air mass), sampled exactly at the control period and held over it.
"""

from __future__ import annotations

import math

import numpy as np

from .params import Disturbance, PlantEffects


def noise_scale(disturbance: Disturbance, substep_s: float) -> np.ndarray:
    """(6,) per-substep std of the increments ``[xdot, ydot, zdot, phidot, thetadot, psidot]``."""
    if not disturbance.enabled:
        return np.zeros(6)
    root = math.sqrt(substep_s / disturbance.period_s)
    return np.repeat([disturbance.translational_mps * root, disturbance.rotational_radps * root], 3)


def white_noise_rms(sigma: float, period_s: float, dt_s: float, n_substeps: int, horizon: int) -> np.ndarray:
    """``(horizon, 2)`` RMS effect of the white noise ``j = 1 .. horizon`` control periods ahead:
    ``[:, 0]`` on the integrated output (position or angle), ``[:, 1]`` on the velocity.

    One increment of variance ``sigma^2 h / period_s`` is added to the velocity after each physics
    substep ``h = dt_s / n_substeps`` (``DisturbanceProcess``); ``N = j n_substeps`` substeps ahead the
    velocity has variance ``sigma^2 N h / period_s`` and the output ``sigma^2 h^3 / period_s sum_{m<N} m^2``
    (``-> sigma^2 t^3 / (3 period_s)``). The floor under which no causal prediction of the plant can go.
    """
    h = dt_s / n_substeps
    n = n_substeps * np.arange(1, horizon + 1)
    var_rate = sigma**2 / period_s
    return np.column_stack([np.sqrt(var_rate * h**3 * (n - 1) * n * (2 * n - 1) / 6.0), np.sqrt(var_rate * h * n)])


class DisturbanceProcess:
    """Draws velocity increments and wind for ``batch_shape`` swarms of ``n_quads``.

    Args:
        disturbance: white-noise intensities.
        effects: plant effects (wind mean and gust statistics).
        n_quads: quads per swarm.
        control_dt_s: control period (wind is held over it).
        n_substeps: physics substeps per control period.
        batch_shape: leading dims of independent swarms (``()`` for one env).
    """

    def __init__(
        self,
        disturbance: Disturbance,
        effects: PlantEffects,
        n_quads: int,
        control_dt_s: float,
        n_substeps: int,
        batch_shape: tuple[int, ...] = (),
    ) -> None:
        self.n_quads = n_quads
        self.n_substeps = n_substeps
        self.batch_shape = tuple(batch_shape)
        self._scale = noise_scale(disturbance, control_dt_s / n_substeps)
        self._noisy = bool(np.any(self._scale > 0))
        self._wind_mean = np.asarray(effects.wind_mean_mps, dtype=float)
        self._gust_std = effects.gust_std_mps
        self._gust_decay = math.exp(-control_dt_s / effects.gust_tau_s)
        self.gust = np.zeros(self.batch_shape + (3,))

    def reset(self, rng: np.random.Generator, mask: np.ndarray | None = None) -> None:
        """Draw the gust from its stationary distribution (for the swarms in ``mask``)."""
        fresh = rng.standard_normal(self.batch_shape + (3,)) * self._gust_std
        if mask is None:
            self.gust = fresh
        else:
            self.gust[mask] = fresh[mask]

    def sample(self, rng: np.random.Generator) -> tuple[np.ndarray | None, np.ndarray]:
        """Advance one control period.

        Returns:
            noise: ``(*batch, n_quads, n_substeps, 6)`` increments, or ``None`` when disabled.
            wind: ``(*batch, 3)`` wind velocity [m/s] to hold over the period.
        """
        noise = None
        if self._noisy:
            noise = rng.standard_normal(self.batch_shape + (self.n_quads, self.n_substeps, 6)) * self._scale
        wind = self._wind_mean + self.gust
        if self._gust_std > 0:
            kick = self._gust_std * math.sqrt(1.0 - self._gust_decay**2)
            self.gust = self._gust_decay * self.gust + kick * rng.standard_normal(self.batch_shape + (3,))
        return noise, wind
