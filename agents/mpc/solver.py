"""One subsystem's DE-MPC at its own period (used twice by ``agents.mpc.HierarchicalMPC``).

``SubsystemMPC`` holds what one MPC of the hierarchy carries from one of its periods to the
next, per agent: the input applied last (``u_prev``, for the move term), the previous plan
(warm start, eq. 35: shifted by one period, last input repeated, plus "hold the applied input"),
and the model's prediction of the current output (feedback compensation, eq. 10). ``solve`` makes
one batched ``agents.de.minimize`` call for all live agents' problems, ``(n_agents, NP, 3 H_u)``,
with the compiled cost of ``agents.mpc.cost``. The translational MPC (eqs. 11, 13, 16) and the
rotational one (eqs. 12, 15) differ only in their settings vector, limits and period.
"""

from __future__ import annotations

import numpy as np

from quad_formation_env.dynamics import Subsystem
from quad_formation_env.state import SUB_OUTPUT, wrap_angle
from quad_formation_env.warmup import compile_in_background, wait_for_background

from .. import de
from .cost import SubsystemCost

TRANS, ROT = Subsystem.TRANSLATIONAL, Subsystem.ROTATIONAL


class SubsystemMPC:
    """The DE-MPC of one subsystem.

    Args:
        subsystem: which one (``dynamics.Subsystem``; the predictor and the cost get it as is).
        n_agents: team size (per-agent memories).
        predictor: the prediction model (``agents.predictors.Predictor``); its period for this
            subsystem must be ``period_s``.
        period_s: this MPC's sampling period [s] (each planned input is held that long).
        horizon, control_horizon: H_p, H_u in periods of ``period_s``.
        de_config: DE settings of each solve.
        w: settings vector (``cost.settings_vector``); ``xlim``, ``ulim``, ``dulim`` limits.
        box: ``(low (3,), high (3,))`` DE bounds of one input.
        compensation: ``(3,)`` diagonal of E (eq. 10).
        infeasible_penalty: a best candidate whose penalty exceeds this is infeasible.
        tilt_sin: translational tilt disc radius (plans are projected onto it); ignored otherwise.
        warm_start, fused: ``MPCConfig`` switches.
        hover_input: ``(3,)`` the input remembered as "applied" before the first solve.
    """

    def __init__(self, subsystem: Subsystem, n_agents: int, predictor, period_s: float, horizon: int,
                 control_horizon: int, de_config: de.DEConfig, w: np.ndarray, xlim: np.ndarray, ulim: np.ndarray,
                 dulim: np.ndarray, box: tuple[np.ndarray, np.ndarray], compensation, infeasible_penalty: float,
                 tilt_sin: float, warm_start: bool, fused: bool, hover_input) -> None:
        self.subsystem = Subsystem(subsystem)
        self.n, self.predictor, self.period_s = int(n_agents), predictor, float(period_s)
        self.horizon, self.control_horizon = int(horizon), int(control_horizon)
        self.de_config, self.w, self.xlim, self.ulim, self.dulim = de_config, w, xlim, ulim, dulim
        self.box = box
        self.comp_gain = np.asarray(compensation, dtype=float)
        self.infeasible_penalty, self.tilt_sin = float(infeasible_penalty), float(tilt_sin)
        self.warm_start, self.fused = bool(warm_start), bool(fused)
        self.hover_input = np.asarray(hover_input, dtype=float)
        self.dim = 3 * self.control_horizon
        self.kernel_groups = ("mpc",) if hasattr(predictor, "compiled_params") and self.fused else ("rnn",)
        """The warm-up groups this MPC's solves use (``quad_formation_env.warmup``)."""
        compile_in_background(self.kernel_groups)  # first run only: on the other core while the env compiles
        self.last_problem: tuple | None = None
        """The latest DE problem ``(cost, low, high, init)`` (for benchmarks and debugging)."""
        self.refine = None
        """None, or ``refine(cost, low, high, init, result) -> (n, D)``: called after the DE with its
        ``de.DEResult``, returns the solutions used instead of ``result.x`` (a second solver, e.g. the
        exact-solver reference ``agents.mpc.reference``)."""
        self.reset()

    def reset(self) -> None:
        """New episode: clear warm starts, compensation and the applied inputs."""
        n = self.n
        self.has_prev = np.zeros(n, dtype=bool)
        self.prev_x = np.zeros((n, 6))
        self.prev_u = np.tile(self.hover_input, (n, 1))
        self.prev_u_eff = self.prev_u.copy()
        self.pred_y = np.zeros((n, 3))
        self.warm_rows = np.zeros((n, self.dim))
        self.n_infeasible = 0
        self.n_solves = 0

    def compensation(self, idx: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Eq. (10): ``E (y(k) - y_m(k | k-1))`` per live agent, ``(n, 3)``; zero before the first solve."""
        err = x[:, SUB_OUTPUT] - self.pred_y[idx]
        if self.subsystem is ROT:
            err[:, 2] = wrap_angle(err[:, 2])
        return np.where(self.has_prev[idx, None], self.comp_gain * err, 0.0)

    def observe(self, idx: np.ndarray, x: np.ndarray) -> None:
        """Hand the measured transitions since this MPC's last solve to the predictor's learning hook."""
        wait_for_background(self.kernel_groups)
        rows = self.has_prev[idx]
        known = idx[rows]
        if known.size:
            self.predictor.observe(self.subsystem, self.prev_x[known], self.prev_u_eff[known], x[rows], known)

    def solve(self, idx, x0, lag, ref, comp, nb_pos, coll, comm, rng) -> tuple[np.ndarray, dict]:
        """One batched DE call for the live agents ``idx (n,)``.

        ``x0 (n, 6)`` measured states, ``lag (n, 3)`` the inputs acting now (tilt lag), ``ref
        (n, H_p, 6)`` reference states, ``comp (n, 3)``, ``nb_pos (n, M, H_p, 3)``, ``coll, comm (n, M)``.
        Returns the plan ``(n, H_u, 3)`` (translational tilts projected onto the tilt disc) and info:
        ``cost``, ``penalty`` (n,), ``bad`` (n,) bool (infeasible or non-finite).
        """
        wait_for_background(self.kernel_groups)
        n = len(idx)
        u_prev = self.prev_u[idx]
        cost = SubsystemCost(self.subsystem, self.predictor, x0, lag, u_prev, ref, comp, nb_pos, coll, comm,
                             self.w, self.xlim, self.ulim, self.dulim, idx, self.fused, self.period_s)
        low, high = (np.broadcast_to(np.tile(b, self.control_horizon), (n, self.dim)) for b in self.box)
        init = None
        if self.warm_start:
            seeds = [np.tile(u_prev, (1, self.control_horizon))]
            if self.has_prev[idx].all():
                w = self.warm_rows[idx]
                seeds.insert(0, np.concatenate([w[:, 3:], w[:, -3:]], axis=1))
            init = np.stack(seeds, axis=1)
        self.last_problem = (cost, low, high, init)
        res = de.minimize(cost, low, high, rng, self.de_config, init=init)
        best = np.ascontiguousarray(res.x if self.refine is None else self.refine(cost, low, high, init, res))
        final = cost(best[:, None, :])[:, 0]
        penalty = cost.last_penalty[:, 0].copy()
        bad = ~np.isfinite(final) | (penalty > self.infeasible_penalty)
        self.n_infeasible += int(bad.sum())
        self.n_solves += 1
        plan = best.reshape(n, self.control_horizon, 3).copy()
        if self.subsystem is TRANS:
            norm = np.linalg.norm(plan[..., 1:], axis=-1, keepdims=True)
            plan[..., 1:] *= np.minimum(1.0, self.tilt_sin / np.maximum(norm, 1e-12))
        return plan, {"cost": final, "penalty": penalty, "bad": bad}

    def remember(self, idx: np.ndarray, x: np.ndarray, applied_eff: np.ndarray, plan: np.ndarray) -> None:
        """Store the warm start, the applied input and the one-step output prediction (eq. 10).

        ``applied_eff (n, 3)``: the input acting over the coming period as the model sees it (after
        the tilt-lag convention); ``plan (n, H_u, 3)``: the solution (its first input is applied)."""
        y_next = self.predictor.predict(self.subsystem, x, applied_eff[:, None, :], idx)[:, 0, SUB_OUTPUT]
        self.pred_y[idx] = y_next
        self.prev_u_eff[idx] = applied_eff
        self.prev_u[idx] = plan[:, 0]
        self.prev_x[idx] = x
        self.warm_rows[idx] = plan.reshape(len(idx), -1)
        self.has_prev[idx] = True
