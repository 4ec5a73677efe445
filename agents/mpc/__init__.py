"""The hierarchical MPC with adaptive DE (paper sections 3 and 5, Table 3): settings, cost, solver, policy.

Modules: ``settings`` (``MPCConfig`` with a ``SubsystemSettings`` per subsystem, ``HIERARCHIES``, the setting
names, move units, the LQR terminal cost), ``cost`` (the
compiled cost kernels, eqs. 11-16), ``solver`` (one subsystem's DE-MPC), ``policy`` (``HierarchicalMPC``,
the policy over both subsystems; its predictor is an option: ``"nominal"`` physics or the ``"rnn"``).

The multi-rate hierarchy (``agents.mpc.settings``: ``MPCConfig.inner_loop``, ``HIERARCHIES``):

1. **Translational DE-MPC** at f_s = 4 Hz (``translational.hz``; eqs. 11a, 13, 16): decision
   ``U^zeta = [u(k), u(k+1)]``, ``u = [U1, u_x, u_y]`` (H_u = 2, held over the rest of H_p = 3);
   the predicted positions track the references ``r_i(k+j)`` read from the observation's preview
   (the leader: its trajectory; followers: the leader's position plus offset, Remark 1).
2. The inner loop closes the rotational subsystem:

   - ``inner_loop="builtin"`` (default, hierarchy "builtin"): the env's built-in attitude loop at
     the physics rate (``translational`` action mode); the MPC outputs ``[U1, u_x, u_y]``.
   - ``inner_loop="mpc"``: ``phi_r, theta_r`` from eq. (1) inverted with ``psi_r``
     (``dynamics.tilt_from_translational``) for the planned tilts; a **rotational DE-MPC**
     (eqs. 12a, 15) at ``rotational.hz`` (hierarchy "fast": 20 Hz, H_p 3, H_u 2, NP 20, NC 15, Q^eta 1.25 I,
     warm started every period) tracks them with ``[U2, U3, U4]``. The env runs at that rate;
     the translational MPC solves every ``rotational.hz / translational.hz`` steps and its ``U1``
     is held over its period. The reference of rotational step ``j`` (time ``t + j T_eta``) is the
     tilt planned for the translational period it falls in (``u(k)`` up to ``t_{k+1}``, then
     ``u(k+1)``): under the default "delay" tilt-lag model the translational MPC expects the tilt
     ``u(k)`` to be reached at ``k+1``. Hierarchy "paper" is the paper's literal scheme: both MPCs
     at 4 Hz with Table 3's budget and horizons.

The per-subsystem solver (DE call, warm start eq. 35, feedback compensation eq. 10) is
``agents.mpc.solver.SubsystemMPC``; the cost and its compiled kernels are ``agents.mpc.cost``
(eqs. 11a-16, S(a) of eq. 14); the prediction model is any ``agents.predictors.Predictor``
(default: the nominal physics at each subsystem's period).

Feedback compensation (eq. 10, E = I): per subsystem we keep the model's prediction
``y_m(k | k-1)`` of the current output made at that MPC's last solve for the applied input; the
error ``y(k) - y_m(k | k-1)`` is added to every predicted output of the horizon.

Neighbours (eq. 16): each agent knows only its observation. A neighbour in range
(``neighbor_mask``) is extrapolated at constant velocity from its observed relative
position and velocity: ``p_r(k+j) = p_i + dp + (v_i + dv) j T``; it enters the collision
term, and the communication term when it is a neighbour in the formation's communication
graph. A graph neighbour beyond ``D_com`` (masked) is held at its last observed position for the
communication term only; one never seen is ignored.

Infeasibility. The DE box is the input set (so the input penalties vanish; the tilt disc
is enforced by projection); a solve is *infeasible* for an agent when its best candidate
still violates a state, move or distance constraint by more than ``feasibility_tol``
(penalty > ``s tol^2``) or has a non-finite cost. Then ``MPCConfig.fallback`` applies:
``"hover"`` (default: translational ``[m g, 0, 0]``; rotational a PD attitude law with both
sampled poles at 0.3 of the rotational period towards the attitude reference, which damps the
rates), ``"previous"`` (the last applied input) or ``"best"`` (the least violating candidate), and
``diagnostics["infeasible"]`` flags the agent and subsystem.

Deviations from Table 3 / the paper's literal scheme (``MPCConfig`` settings; the literal cost is
``tilt_lag="none", q_velocity=q_rate=(0, 0, 0), terminal_scale=0,
translational.du_scale=rotational.du_scale=(1, 1, 1)``):

- *Multi-rate hierarchy* (default "builtin", or "fast"): the paper runs both loops at 4 Hz; a 4 Hz
  rotational DE-MPC realizes too little of a commanded tilt change per period, which alone puts the
  MPC behind a PID (Design notes, docs/design.md). The translational MPC keeps f_s, H_p and H_u.
- *Rate limits* (``rate_limits="angles"``): eqs. (12b)/(15) constrain the angles only;
  ``"table2"`` also penalizes Table 2's rates (an option, and the "paper" hierarchy's).
- *Terminal cost* (``terminal_scale = 0.3``): LQR cost-to-go of the final translational error,
  eq. (33e) relaxed (``settings.lqr_terminal``): without it the cost is knife-edge in
  ``q_velocity`` and ``rho``.
- *Move units* (``du_scale``). With R = I on raw inputs a 10 N m torque move costs as much as a
  3 rad attitude error: the rotational MPC barely moves. Default: moves measured by the output
  change they cause in one period of their MPC (``move_scale``); Q = R = I, rho = 0.5 unchanged.
- *Tilt lag* (``tilt_lag``): the translational model feeds period ``j`` a blend of the tilt at
  its start (period 0: the measured tilt, eq. 1 of the observed attitude) and the tilt planned for
  it: over the built-in loop by that loop's step response ("step_response"), over the 20 Hz
  rotational MPC the mean ("trapezoid"), in the paper hierarchy the start ("delay"). Assuming the
  tilt at once makes the 4 Hz hierarchy a deadbeat loop with an actuator delay, which is unstable.
- *Velocity and rate terms* (``q_velocity = 0.3``, ``q_rate = 0.02``): tracking the reference
  velocity damps the 3-step position loop under the section 7.2 noise; a small rate weight
  damps the rotational MPC.
- ``max_tilt_rad = 0.6`` bounds the commanded tilt (Table 2 only bounds the angles by pi/2).

Outputs are always finite, float32, inside the env's action space.
"""

from __future__ import annotations

from .. import de  # noqa: F401 -- tests patch agents.mpc.de.minimize
from .policy import NOT_SETTINGS, PREDICTORS, HierarchicalMPC
from .settings import (
    FALLBACKS,
    FLAT_ALIASES,
    HIERARCHIES,
    MPC_SETTINGS,
    TILT_LAGS,
    MPCConfig,
    SubsystemSettings,
    hierarchy_config,
    move_scale,
)

__all__ = ["FALLBACKS", "FLAT_ALIASES", "HIERARCHIES", "MPC_SETTINGS", "NOT_SETTINGS", "PREDICTORS", "TILT_LAGS",
           "HierarchicalMPC", "MPCConfig", "SubsystemSettings", "hierarchy_config", "move_scale"]
