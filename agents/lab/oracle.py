"""The oracle reference MPC : the conventional MPC with the true plant model. Harness only.

``OracleMPC`` is ``agents.mpc.HierarchicalMPC`` (same hierarchy, cost, DE, feedback compensation)
whose predictor is ``identification.OraclePredictor``: the physics with the **true** plant
parameters of the episode's ``EnvConfig`` (mass and inertia scales, translational and rotational
drag) and the **mean** wind, no gust and no noise. No learned model of the plant can do better in
this model class, so its IAE bounds what RNN-DE-MPC can gain over the nominal model: the gap
``IAE(mpc) - IAE(mpc/oracle)``.

It is never a shipped policy (a harness-only preset, ``mpc/oracle``): a controller never sees the plant
effects. The harness (``agents.lab.evaluation.evaluate``) builds it with the env's full
configuration because the class says ``harness_plant = True``.
"""

from __future__ import annotations

from typing import Any

from agents.mpc import HierarchicalMPC, MPCConfig
from quad_formation_env.config import EnvConfig, PublicConfig

from .identification import OraclePredictor


class OracleMPC(HierarchicalMPC):
    """Conventional MPC with the true plant parameters and mean wind (reference row, harness only).

    Args:
        config: the env's ``public_config``.
        plant: the env's full ``EnvConfig`` (its ``params`` and ``effects``), given by the harness.
        mpc_config, hierarchy, overrides: as ``HierarchicalMPC``.
    """

    name = "mpc/oracle"
    harness_plant = True
    """``agents.lab.evaluation.evaluate`` passes ``plant=<EnvConfig>`` to classes that say so."""

    def __init__(self, config: PublicConfig, plant: EnvConfig | None = None, mpc_config: MPCConfig | None = None,
                 hierarchy: str | None = None, **overrides: Any) -> None:
        if not isinstance(plant, EnvConfig):
            raise ValueError("OracleMPC needs the env's EnvConfig as plant= (it is a harness-only reference; "
                             "evaluate('mpc/oracle', ...) passes it)")
        settings = self.settings_for(mpc_config=mpc_config, hierarchy=hierarchy, **overrides)
        sub = {"translational": 1.0 / settings.translational.hz, "rotational": 1.0 / settings.rotational.hz}
        predictor = _MultiRateOracle(plant, sub, settings.n_substeps)
        super().__init__(config, settings, predictor)


class _MultiRateOracle:
    """``OraclePredictor`` per subsystem at its own MPC period (the hierarchy's rates)."""

    name = "oracle"

    def __init__(self, plant: EnvConfig, periods: dict[str, float], n_substeps: int) -> None:
        self.periods = dict(periods)
        self._by = {s: OraclePredictor(plant.params, plant.effects, dt, n_substeps) for s, dt in periods.items()}

    def predict(self, subsystem, x0, u_seq, agents=None):
        return self._by[subsystem].predict(subsystem, x0, u_seq, agents)

    def reset(self) -> None:
        """Nothing to reset."""

    def observe(self, subsystem, x_prev, u_prev, x_now, agents) -> None:
        """Ignored: the oracle does not learn."""

    def update(self) -> None:
        """No-op."""


__all__ = ["OracleMPC"]
