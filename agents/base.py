"""The Policy protocol and the registry that builds any policy by name.

A policy acts for the whole team in one call: ``act(observations)`` maps each live
agent's observation to its action, in the env's physical units. It is built from
the env's public configuration (``PublicConfig``: nominal parameters, limits, rates,
formation, trajectory) and sees the plant only through observations. Each agent's
controller uses only its own observation and what a real quad could receive over
the communication graph.

A policy class declares the env settings it needs in ``env_overrides(**kwargs)``
(e.g. ``{"action_mode": "translational"}``); the evaluation harness builds the env
with them while the scenario, seeds, disturbance realization and scoring stay the same.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from quad_formation_env.config import PublicConfig


@runtime_checkable
class Policy(Protocol):
    """What the harness, the CLI and users call."""

    name: str

    def reset(self, seed: int | None = None) -> None:
        """Start a new episode (clear memories, warm starts; reseed the policy's own RNG)."""

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Actions for every agent in ``observations`` (physical units, env action space)."""


class PolicyBase:
    """Shared helpers for project policies (optional base class)."""

    name = "policy"

    def __init__(self, config: PublicConfig) -> None:
        if not isinstance(config, PublicConfig):
            raise TypeError(f"policies are built from a PublicConfig (env.public_config), got {type(config).__name__}")
        self.config = config
        self.diagnostics: dict[str, Any] = {}

    @classmethod
    def env_overrides(cls, **kwargs: Any) -> dict[str, Any]:
        """Env configuration fields this policy needs (action mode, control rate)."""
        return {}

    @classmethod
    def loops(cls, **kwargs: Any) -> str:
        """One line naming this policy's loops and their rates (for the comparison tables)."""
        mode = cls.env_overrides(**kwargs).get("action_mode")
        if mode == "translational":
            return "outer 4 Hz / built-in attitude PD at the physics rate (100 Hz)"
        return "[U1..U4] at the env's control rate"

    @classmethod
    def check_env(cls, config: PublicConfig, **kwargs: Any) -> None:
        """``ValueError`` naming the fix when ``config`` lacks a field value that ``env_overrides(**kwargs)``
        asks for (a hand-built env that does not fit the policy)."""
        need = cls.env_overrides(**kwargs)
        have = {k: getattr(config, k) for k in need if hasattr(config, k)}
        def fits(k: str, v: Any) -> bool:
            if k == "preview_steps":
                return have[k] >= v
            if isinstance(v, float):
                return abs(float(have[k]) - v) <= 1e-9 * max(1.0, abs(v))
            return have[k] == v

        wrong = {k: v for k, v in need.items() if k in have and not fits(k, v)}
        if wrong:
            got = ", ".join(f"{k}={have[k]!r}" for k in wrong)
            want = ", ".join(f"{k}={v!r}" for k, v in wrong.items())
            raise ValueError(f"{cls.__name__} needs an env with {want}, this one has {got}; build it with "
                             f"agents.make_env(policy, scenario) (or pass **env_overrides() to the env)")

    def reset(self, seed: int | None = None) -> None:
        self.rng = np.random.default_rng(seed)

    @staticmethod
    def stack_observations(observations: dict[str, np.ndarray], agents: list[str]) -> tuple[np.ndarray, list[str]]:
        """``(n_live, obs_dim)`` float64 array of the live agents' observations, in agent
        order, and their names. Raises ``ValueError`` for non-finite observations and
        ``KeyError`` for unknown agents."""
        unknown = sorted(set(observations) - set(agents))
        if unknown:
            raise KeyError(f"unknown agent(s) {unknown}; valid: {agents}")
        live = [a for a in agents if a in observations]
        obs = np.stack([np.asarray(observations[a], dtype=np.float64) for a in live]) if live else np.zeros((0, 0))
        bad = ~np.isfinite(obs)
        if bad.any():
            row, col = np.argwhere(bad)[0]
            raise ValueError(f"observation of {live[row]} has a non-finite value at index {col}")
        return obs, live


class MissingExtraError(RuntimeError):
    """An optional dependency is not installed; the message names the ``pip install`` of its extra.
    The CLI prints it as one line and exits 1, before any episode."""

