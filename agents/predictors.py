"""Prediction models for the MPC behind one protocol (paper sections 3-5).

The MPC asks a :class:`Predictor` for the subsystem states at the end of each control
period of the horizon, for a batch of candidate input sequences that all start from
measured states (Step 2: the model is reset to the measured state before each
candidate's rollout, so a stateful model never carries one candidate into the next).

Protocol
--------
``predict(subsystem, x0, u_seq, agents=None) -> (B, H, 6)``
    ``subsystem`` is ``"translational"`` (``x^zeta = [x, xdot, y, ydot, z, zdot]``,
    inputs ``[U1, u_x, u_y]`` [N, -, -]) or ``"rotational"`` (``x^eta = [phi, phidot,
    theta, thetadot, psi, psidot]``, inputs ``[U2, U3, U4]`` [N m]). ``x0 (B, 6)`` start
    states [m, m/s | rad, rad/s]; ``u_seq (B, H, 3)`` inputs, each held (ZOH) over one
    period ``T`` of that subsystem's MPC (``predictor.periods[subsystem]`` where a predictor has
    them; by default the env's control period); result row ``[b, j]`` is the state
    at the end of period ``j`` (time ``k + j + 1``). ``agents (B,)`` int: which agent's
    model predicts each row (``None``: row-independent). A model adapted online per agent
    (the RNN of eq. 27) reads it; the nominal model ignores it. The MPC calls ``predict``
    once per DE generation with every agent's whole population at once
    (``B = n_agents * NP``, rows of agent ``p`` contiguous), so a predictor should be
    batched and cheap per call (numba or plain numpy on ``(B, H, 6)`` arrays; no per-row
    Python loop).
``reset()``
    Start of an episode: drop online adaptation and memories.
``observe(subsystem, x_prev, u_prev, x_now, agents)``
    After each control step, once per subsystem: the measured transition of the agents
    ``agents (n,)`` from ``x_prev (n, 6)`` under the applied ``u_prev (n, 3)`` (held one
    period) to ``x_now (n, 6)``. For predictors that learn online; the nominal one
    ignores it.
``update()``
    Called once per control step after all ``observe`` calls: apply what was observed
    (e.g. one step of the Lyapunov law eq. 27). No-op for the nominal model.

Which inputs. ``u_seq`` holds the input *acting* over each period, after the MPC's
translational tilt-lag convention (``MPCConfig.tilt_lag``: period ``j`` gets
``(1 - c1) t_start + c1 u(k+j)``, ``t_start`` the tilt ``(u_x, u_y)`` of eq. (1) at the measured
attitude for period 0 and the tilt planned for ``k + j - 1`` after it; "delay" ``c1 = 0``,
"trapezoid" 1/2, "step_response" the built-in loop's; ``U1`` is never delayed) and the
projection onto the tilt disc. ``observe`` receives the same kind of input for the elapsed
period (the applied ``U1`` and that blend for the tilt). A model trained on period inputs of
another convention should say so; the MPC's
``tilt_lag`` can be set to match it.

Plug-in: the MPC never looks at the predictor's class. A predictor may additionally
offer the compiled fast path of :class:`NominalPredictor` (``compiled_params``,
``n_substeps``), in which case the MPC fuses the rollout into its compiled cost
kernel (``dynamics.subsystem_rk4_nb``); any other predictor (an ``RNNPredictor``) goes
through ``predict``. Both paths give the same costs for the nominal model (tested).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from quad_formation_env import dynamics
from quad_formation_env.config import PublicConfig
from quad_formation_env.dynamics import SUBSYSTEMS, Subsystem
from quad_formation_env.params import pack


@runtime_checkable
class Predictor(Protocol):
    """What the MPC needs from a prediction model (see the module docstring)."""

    name: str

    def predict(
        self, subsystem: str, x0: np.ndarray, u_seq: np.ndarray, agents: np.ndarray | None = None
    ) -> np.ndarray:
        """``(B, H, 6)`` states at the end of each control period for ``x0 (B, 6)``, ``u_seq (B, H, 3)``."""

    def reset(self) -> None:
        """Start of an episode."""

    def observe(
        self, subsystem: str, x_prev: np.ndarray, u_prev: np.ndarray, x_now: np.ndarray, agents: np.ndarray
    ) -> None:
        """A measured transition per agent (online learning hook)."""

    def update(self) -> None:
        """Apply what was observed this control step (online learning hook)."""


def check_subsystem(subsystem: str) -> Subsystem:
    """``subsystem`` (a ``Subsystem`` or its name) as a ``Subsystem``; ``ValueError`` for an unknown name."""
    if subsystem not in SUBSYSTEMS:
        raise ValueError(f"unknown subsystem {subsystem!r}; valid: {list(SUBSYSTEMS)}")
    return Subsystem(subsystem)


def check_batch(x0: np.ndarray, u_seq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Validate ``x0 (B, 6)`` and ``u_seq (B, H, 3)``; return them as float64 arrays."""
    x0 = np.asarray(x0, dtype=np.float64)
    u_seq = np.asarray(u_seq, dtype=np.float64)
    if x0.ndim != 2 or x0.shape[1] != 6 or u_seq.ndim != 3 or u_seq.shape[2] != 3 or u_seq.shape[0] != x0.shape[0]:
        raise ValueError(f"need x0 (B, 6) and u_seq (B, H, 3) with the same B, got {x0.shape} and {u_seq.shape}")
    return x0, u_seq


class NominalPredictor:
    """The nominal physics model: ``dynamics`` with the public ``QuadParams``, no plant effects.

    This is "conventional MPC"'s model. It calls ``dynamics.translational_rollout`` /
    ``rotational_rollout`` (no second copy of the physics) with ``n_substeps`` RK4 steps
    per control period.

    Substeps. With the inputs held, the nominal translational subsystem has constant
    acceleration (no drag in the nominal model), which RK4 integrates exactly with any
    step; the nominal rotational subsystem's only nonlinearity is the product of two
    rates (at most 1 rad/s by Table 2) times ``(I_a - I_b)/I_c`` <= 1, so one RK4 step of
    0.25 s is accurate to ~1e-4 rad over a period (see ``tests/unit/test_predictors.py``).
    The default ``n_substeps=1`` therefore costs the least (the MPC evaluates ~250
    candidates x 3 periods per DE generation) at no visible accuracy loss; raise it for
    controllers running at a much lower rate.

    Args:
        config: the env's public configuration (nominal parameters, control period).
        n_substeps: RK4 steps per period (>= 1).
        periods: ``{subsystem: period [s]}`` each predicted input is held for (the multi-rate
            hierarchy: 0.25 s translational, e.g. 0.05 s rotational); default both the env's
            control period.
    """

    name = "nominal"

    def __init__(self, config: PublicConfig, n_substeps: int = 1, periods: dict[str, float] | None = None) -> None:
        if int(n_substeps) != n_substeps or n_substeps < 1:
            raise ValueError(f"n_substeps must be a positive integer, got {n_substeps}")
        self.config = config
        self.n_substeps = int(n_substeps)
        self.dt_s = float(config.control_dt_s)
        self.periods = {s: float((periods or {}).get(s, self.dt_s)) for s in SUBSYSTEMS}
        """Period [s] of each subsystem's predictions."""
        if not all(v > 0 for v in self.periods.values()) or set(periods or {}) - set(SUBSYSTEMS):
            raise ValueError(f"periods must map {list(SUBSYSTEMS)} to positive seconds, got {periods}")
        self.compiled_params = pack(config.params)
        """(15,) packed nominal parameters: the MPC's fused compiled path reads them."""
        self.compiled_params.setflags(write=False)

    def predict(
        self, subsystem: str, x0: np.ndarray, u_seq: np.ndarray, agents: np.ndarray | None = None
    ) -> np.ndarray:
        """``(B, H, 6)`` nominal states at the end of each period; ``agents`` is ignored."""
        sub = check_subsystem(subsystem)
        x0, u_seq = check_batch(x0, u_seq)
        rollout = dynamics.translational_rollout if sub is Subsystem.TRANSLATIONAL else dynamics.rotational_rollout
        return rollout(x0, u_seq, self.compiled_params, self.periods[sub], self.n_substeps)

    def reset(self) -> None:
        """Nothing to reset: the nominal model does not adapt."""

    def observe(self, subsystem, x_prev, u_prev, x_now, agents) -> None:
        """Ignored: the nominal model does not learn."""

    def update(self) -> None:
        """No-op."""
