"""The hierarchical DE-MPC policy (``HierarchicalMPC``); the package docstring describes the method."""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from quad_formation_env import dynamics
from quad_formation_env.attitude import attitude_torques
from quad_formation_env.config import ActionMode, PublicConfig
from quad_formation_env.dynamics import Subsystem
from quad_formation_env.observations import ObservationLayout, neighbor_indices
from quad_formation_env.params import AttitudeGains
from quad_formation_env.state import ATTITUDE, POSITION, ROTATIONAL, TRANSLATIONAL, VELOCITY

from .. import de  # noqa: F401 -- tests patch agents.mpc.de.minimize
from ..base import PolicyBase
from ..predictors import NominalPredictor, Predictor
from .cost import settings_vector
from .settings import (
    MPC_SETTINGS,
    MPCConfig,
    limits_pair,
    lqr_terminal,
    move_scale,
    resolve_settings,
    search_space,
    tilt_lag_weight,
)
from .solver import ROT, TRANS, SubsystemMPC

NOT_SETTINGS = ("predictor", "weights_dir", "adapt", "adapt_config", "plant")
"""Constructor keywords of the MPC policies (this module's, ``agents.rnn_mpc``'s, the harness oracle's)
that are not MPC settings (``MPC_SETTINGS``)."""


PREDICTORS = ("nominal", "rnn")
"""Named prediction models: the nominal physics ("conventional MPC") or the shipped dynamical RNN
("RNN-DE-MPC", ``agents.rnn_mpc.RNNPredictor``)."""


class HierarchicalMPC(PolicyBase):
    """The hierarchical DE-MPC above; its prediction model is an option.

    Seeded by ``reset(seed)`` (its own ``Generator``; the DE draws from it).

    Args:
        config: the env's ``public_config`` (built with ``env_overrides``: action mode, control
            rate and preview length follow the hierarchy).
        mpc_config: settings (default ``MPCConfig()``: the "builtin" hierarchy).
        predictor: ``"nominal"`` (default: the nominal physics at each subsystem's period),
            ``"rnn"`` (the dynamical RNN, ``RNNPredictor.from_dir(config, weights_dir, adapt,
            adapt_config)``) or a ready ``Predictor``.
        hierarchy: a ``HIERARCHIES`` name applied over ``mpc_config`` (``"builtin"``, ``"fast"``,
            ``"paper"``); default ``"builtin"`` when no ``mpc_config`` is given.
        weights_dir: with ``predictor="rnn"``: folder of ``rnn_*.safetensors/json`` (default: the shipped).
        adapt: with ``predictor="rnn"``: online adaptation eq. (27) on, or off (``ADAPT_DEFAULT``).
        adapt_config: with ``predictor="rnn"``: ``AdaptConfig`` of the online law.
        **overrides: settings by ``MPC_SETTINGS`` name: ``MPCConfig`` fields, a subsystem's field as
            ``translational.<field>`` / ``rotational.<field>`` (``SubsystemSettings``), or its 0.2 name
            (``FLAT_ALIASES``), e.g. ``HierarchicalMPC(cfg, **{"translational.generations": 20})`` or
            ``HierarchicalMPC(cfg, generations=20)``.

    ``diagnostics`` after each ``act``: ``infeasible`` (agent -> subsystems flagged this step),
    ``n_infeasible`` (running counts per subsystem), ``best_cost`` and ``penalty`` (per subsystem
    solved this step, ``(n_live,)``), ``attitude_reference``, ``compute_ms``.
    """

    name = "mpc"
    override_names = MPC_SETTINGS
    """What ``**overrides`` takes (``agents.cli.options.policy_arg_names`` checks ``--policy-arg`` against it)."""

    def __init__(self, config: PublicConfig, mpc_config: MPCConfig | None = None,
                 predictor: str | Predictor | None = None, hierarchy: str | None = None,
                 weights_dir: str | Path | None = None, adapt: bool | None = None, adapt_config: Any = None,
                 **overrides: Any) -> None:
        super().__init__(config)
        self.mpc = m = self.settings_for(mpc_config=mpc_config, hierarchy=hierarchy, **overrides)
        need = self._env_needs(m)
        if config.action_mode != need["action_mode"] or abs(config.control_hz - need["control_hz"]) > 1e-9:
            self.check_env(config, mpc_config=mpc_config, hierarchy=hierarchy, **overrides)
        if config.preview_steps < need["preview_steps"]:
            raise ValueError(f"the MPC needs preview_steps >= {need['preview_steps']} (horizon x steps per "
                             f"period), got {config.preview_steps}; build the env with agents.make_env(policy, "
                             f"scenario) or env_overrides()")
        self.periods = {"translational": 1.0 / m.translational.hz, "rotational": 1.0 / m.rotational.hz}
        name = predictor if isinstance(predictor, str) or predictor is None else None
        if name is not None and name not in PREDICTORS:
            raise ValueError(f"unknown predictor {name!r}; valid: {', '.join(PREDICTORS)} or a Predictor")
        if name != "rnn" and (weights_dir is not None or adapt is not None or adapt_config is not None):
            raise ValueError("weights_dir, adapt and adapt_config configure predictor='rnn'")
        if name == "rnn":
            from ..rnn_mpc import ADAPT_DEFAULT, RNNPredictor

            predictor = RNNPredictor.from_dir(config, weights_dir, ADAPT_DEFAULT if adapt is None else bool(adapt),
                                              adapt_config, periods=self.periods)
            if type(self).name == HierarchicalMPC.name:
                self.name = "rnn_mpc"
        elif name == "nominal" or predictor is None:
            predictor = NominalPredictor(config, m.n_substeps, periods=self.periods)
        own = getattr(predictor, "periods", None)
        if own is not None and any(abs(own[s] - self.periods[s]) > 1e-12 for s in self._subsystems(m)):
            raise ValueError(f"predictor periods {own} differ from the hierarchy's {self.periods}")
        self.predictor = predictor
        self.layout = ObservationLayout(config.n_quads, config.preview_steps)
        self._setup()
        self.reset()

    @staticmethod
    def _subsystems(m: MPCConfig) -> list[str]:
        return ["translational"] if m.inner_loop == "builtin" else ["translational", "rotational"]

    @staticmethod
    def _env_needs(m: MPCConfig) -> dict[str, Any]:
        return {"action_mode": ActionMode.TRANSLATIONAL if m.inner_loop == "builtin" else ActionMode.THRUST_TORQUE,
                "control_hz": m.env_control_hz, "preview_steps": m.translational.horizon * m.steps_per_period}

    @classmethod
    def settings_for(cls, **kwargs: Any) -> MPCConfig:
        """The ``MPCConfig`` that ``cls(config, **kwargs)`` runs with (``mpc_config``, ``hierarchy``,
        default ``"builtin"``, and overrides by ``MPC_SETTINGS`` name; ``NOT_SETTINGS`` are ignored)."""
        kw = {k: v for k, v in kwargs.items() if k not in NOT_SETTINGS}
        return resolve_settings(kw.pop("mpc_config", None), kw.pop("hierarchy", None), kw, "builtin")

    @classmethod
    def resolve_kwargs(cls, **kwargs: Any) -> dict[str, Any]:
        """``kwargs`` with the settings resolved into one validated ``mpc_config`` (``settings_for``)."""
        return {"mpc_config": cls.settings_for(**kwargs), **{k: v for k, v in kwargs.items() if k in NOT_SETTINGS}}

    @classmethod
    def env_overrides(cls, **kwargs: Any) -> dict[str, Any]:
        """Action mode and control rate of the hierarchy, and a reference preview covering the
        translational horizon when that exceeds the default preview (3 steps)."""
        need = cls._env_needs(cls.settings_for(**kwargs))
        out: dict[str, Any] = {"action_mode": need["action_mode"], "control_hz": need["control_hz"]}
        if need["preview_steps"] > PublicConfig.preview_steps:
            out["preview_steps"] = need["preview_steps"]
        return out

    @classmethod
    def search_space(cls, **kwargs: Any) -> dict:
        """What ``quad-formation tune`` searches around the settings these keywords give
        (``settings.search_space``: weights, terminal scale, tilt-lag weight); the same for any predictor."""
        return search_space(cls.settings_for(**kwargs))

    @classmethod
    def loops(cls, **kwargs: Any) -> str:
        """Its loops and rates, one line (e.g. for the comparison tables)."""
        m = cls.settings_for(**kwargs)
        outer = f"translational DE-MPC {m.translational.hz:g} Hz"
        if m.inner_loop == "builtin":
            return f"{outer} / built-in attitude PD 100 Hz"
        return f"{outer} / rotational DE-MPC {m.rotational.hz:g} Hz (limits: {m.rate_limits})"

    # ------------------------------------------------------------ setup

    def _setup(self) -> None:
        c, m, lim = self.config, self.mpc, self.config.limits
        mt, mr = m.translational, m.rotational
        n = c.n_quads
        self.psi_r = float(c.psi_ref_rad if m.psi_ref_rad is None else m.psi_ref_rad)
        self.hover_n = c.params.hover_thrust_n
        self.builtin = m.inner_loop == "builtin"
        self.spp = m.steps_per_period
        t_z, t_e = self.periods["translational"], self.periods["rotational"]
        self.tilt_weight = tilt_lag_weight(c, m, t_z)
        """``c1`` of the tilt lag: period 0's tilt is ``(1 - c1)`` the measured one plus ``c1`` the planned."""
        tilt = math.sin(m.max_tilt_rad)
        self.tilt_sin = tilt
        inf = np.full(6, np.inf)
        rate = lim.rate_radps if m.rate_limit_radps is None else float(m.rate_limit_radps)
        if m.rate_limits == "angles":
            rate = np.inf
        rp, yaw = lim.roll_pitch_rad, lim.yaw_rad
        rot_hi = np.array([rp, rate, rp, rate, yaw, rate])
        du = {TRANS: mt.du_max, ROT: mr.du_max}
        dulim = {k: limits_pair(-np.full(3, np.inf), np.full(3, np.inf)) if du[k] is None
                 else limits_pair(-np.asarray(du[k], float), np.asarray(du[k], float)) for k in (TRANS, ROT)}
        auto_t, auto_r = move_scale(c, m.max_tilt_rad, t_z, t_e)
        scale_t = auto_t if mt.du_scale is None else np.asarray(mt.du_scale, float)
        scale_r = auto_r if mr.du_scale is None else np.asarray(mr.du_scale, float)
        common = dict(rho=m.rho, mu=m.mu, lam=m.lam, alpha=m.alpha, s_penalty=m.s_penalty, d_safe_m=c.d_safe_m,
                      d_com_m=c.d_com_m)
        w_t = settings_vector(horizon=mt.horizon, control_horizon=mt.control_horizon, q=mt.q, r=mt.r, du_scale=scale_t,
                              q_rate=m.q_velocity, sigma=m.sigma, tilt_sin=tilt, wrap_yaw=False, has_state_limits=False,
                              has_move_limits=du[TRANS] is not None, tilt_weight=self.tilt_weight,
                              terminal=lqr_terminal(c, m, scale_t, t_z), **common)
        box_t = (np.array([lim.u1_n[0], -tilt, -tilt]), np.array([lim.u1_n[1], tilt, tilt]))
        shared = dict(n_agents=n, predictor=self.predictor, warm_start=m.warm_start, fused=m.fused,
                      tilt_sin=tilt)
        self.solvers = {TRANS: SubsystemMPC(
            TRANS, period_s=t_z, horizon=mt.horizon, control_horizon=mt.control_horizon, de_config=m.de_config(TRANS),
            w=w_t, xlim=limits_pair(-inf, inf), ulim=limits_pair(*box_t), dulim=dulim[TRANS], box=box_t,
            compensation=mt.compensation,
            infeasible_penalty=max(m.s_penalty, m.sigma) * m.feasibility_tol ** 2,
            hover_input=[self.hover_n, 0.0, 0.0], **shared)}
        if not self.builtin:
            hp_e, hu_e = mr.horizon, mr.control_horizon
            w_r = settings_vector(horizon=hp_e, control_horizon=hu_e, q=mr.q, r=mr.r,
                                  du_scale=scale_r, q_rate=m.q_rate, sigma=0.0, tilt_sin=2.0, wrap_yaw=True,
                                  has_state_limits=True, has_move_limits=du[ROT] is not None, **common)
            box_r = (lim.u_low[1:].copy(), lim.u_high[1:].copy())
            self.solvers[ROT] = SubsystemMPC(
                ROT, period_s=t_e, horizon=hp_e, control_horizon=hu_e, de_config=m.de_config(ROT),
                w=w_r, xlim=limits_pair(-rot_hi, rot_hi), ulim=limits_pair(*box_r), dulim=dulim[ROT], box=box_r,
                compensation=mr.compensation, infeasible_penalty=m.s_penalty * m.feasibility_tol ** 2,
                hover_input=np.zeros(3), **shared)
            pole = 0.3
            kp, kd = (1 - pole) ** 2 / t_e ** 2, (1 - pole) * (3 + pole) / (2 * t_e)
            self.fallback_gains = AttitudeGains(kp=(kp, kp, kp), kd=(kd, kd, kd), max_tilt_rad=m.max_tilt_rad)
        self.nb_index = neighbor_indices(n)
        adj = c.formation.adjacency
        self.nb_graph = np.array([[adj[i, r] for r in self.nb_index[i]] for i in range(n)], dtype=float).reshape(
            n, max(n - 1, 0))
        self.preview_index = np.arange(1, mt.horizon + 1) * self.spp - 1
        """Preview entries (env steps ahead - 1) at the translational horizon's times."""

    @property
    def predictor(self) -> Predictor:
        """The prediction model (replacing it here replaces it in both subsystem MPCs)."""
        return self._predictor

    @predictor.setter
    def predictor(self, value: Predictor) -> None:
        self._predictor = value
        for s in getattr(self, "solvers", {}).values():
            s.predictor = value

    @property
    def last_problem(self) -> dict[Subsystem, tuple]:
        """Per subsystem (``Subsystem``, or its name), the latest DE problem ``(cost, low, high, init)``
        (for benchmarks, debugging)."""
        return {k: s.last_problem for k, s in self.solvers.items() if s.last_problem is not None}

    @property
    def warm_rows(self) -> dict[Subsystem, np.ndarray]:
        """Per subsystem (``Subsystem``, or its name), the latest plans ``(N, 3 H_u)`` (the warm starts of eq. 35)."""
        return {k: s.warm_rows for k, s in self.solvers.items()}

    def reset(self, seed: int | None = None) -> None:
        """New episode: reseed the DE generator, clear warm starts, compensation and memories."""
        super().reset(seed)
        n, m = self.config.n_quads, max(self.config.n_quads - 1, 0)
        for s in self.solvers.values():
            s.reset()
        self.plan_z = np.tile([self.hover_n, 0.0, 0.0], (n, self.mpc.translational.control_horizon, 1))
        """(N, H_u, 3) the current translational plan (the rotational MPC's reference source)."""
        self.step_in_period = np.zeros(n, dtype=int)
        """Env steps since each agent's last translational solve (solve when it is 0)."""
        self.last_seen = np.zeros((n, m, 3))
        self.seen = np.zeros((n, m), dtype=bool)
        self.diagnostics = {"infeasible": {}, "n_infeasible": self._counts()}
        self.predictor.reset()

    def _counts(self) -> dict[str, int]:
        return {k.value: s.n_infeasible for k, s in self.solvers.items()}

    # ------------------------------------------------------------ one control step

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Actions per live agent (float32): ``[U1, u_x, u_y]`` with the built-in inner loop, else
        ``[U1..U4]``. ``ValueError`` for non-finite observations."""
        t0 = time.perf_counter()
        obs, live = self.stack_observations(observations, self.config.agents)
        if not live:
            return {}
        if obs.shape[1] != self.layout.size:
            raise ValueError(f"observations have {obs.shape[1]} entries, expected {self.layout.size} "
                             f"(n_quads={self.config.n_quads}, preview_steps={self.config.preview_steps})")
        idx = np.array([self.config.agents.index(a) for a in live])
        state = self.layout.get(obs, "state")
        x = {TRANS: np.ascontiguousarray(state[:, TRANSLATIONAL]), ROT: np.ascontiguousarray(state[:, ROTATIONAL])}
        due = self.step_in_period[idx] == 0
        if not self.builtin:
            self.solvers[ROT].observe(idx, x[ROT])
        if due.any():
            self.solvers[TRANS].observe(idx[due], x[TRANS][due])
        self.predictor.update()
        flags: dict[str, list[str]] = {a: [] for a in live}
        info: dict[str, dict] = {}
        if due.any():
            rows = np.flatnonzero(due)
            info["translational"] = self._translational(idx[rows], obs[rows], state[rows], x[TRANS][rows])
            for r in rows[info["translational"]["bad"]]:
                flags[live[r]].append("translational")
        plan_z = self.plan_z[idx]
        if self.builtin:
            u = plan_z[:, 0].copy()
            low, high = np.array([self.config.limits.u1_n[0], -1.0, -1.0]), np.array([self.config.limits.u1_n[1],
                                                                                      1.0, 1.0])
            att_ref = self._attitude_reference(plan_z[:, :1])[:, 0]
        else:
            torques, att_ref, info["rotational"] = self._rotational(idx, state, x[ROT], plan_z)
            for r in np.flatnonzero(info["rotational"]["bad"]):
                flags[live[r]].append("rotational")
            u = np.concatenate([plan_z[:, 0, :1], torques], axis=1)
            low, high = self.config.limits.u_low, self.config.limits.u_high
        self.step_in_period[idx] = (self.step_in_period[idx] + 1) % self.spp
        u = np.clip(np.nan_to_num(u, nan=0.0, posinf=0.0, neginf=0.0), low, high).astype(np.float32)
        u = np.clip(u, low.astype(np.float32), high.astype(np.float32))
        self.diagnostics = {
            "infeasible": {a: f for a, f in flags.items() if f},
            "n_infeasible": self._counts(),
            "best_cost": {k: v["cost"] for k, v in info.items()},
            "penalty": {k: v["penalty"] for k, v in info.items()},
            "attitude_reference": att_ref,
            "compute_ms": 1e3 * (time.perf_counter() - t0),
        }
        return {a: u[r] for r, a in enumerate(live)}

    def _translational(self, idx, obs, state, x_z) -> dict:
        """Solve the translational MPC for agents ``idx`` at the start of their period; store the plan."""
        lay, hp, t_z = self.layout, self.mpc.translational.horizon, self.periods["translational"]
        pos, vel = state[:, POSITION], state[:, VELOCITY]
        ref_pos = pos[:, None, :] + lay.get(obs, "preview")[:, self.preview_index]
        ref_z = np.zeros((len(idx), hp, 6))
        ref_z[..., 0::2] = ref_pos
        ref_z[..., 1::2] = np.diff(np.concatenate([lay.get(obs, "ref_position")[:, None], ref_pos], axis=1),
                                   axis=1) / t_z
        solver = self.solvers[TRANS]
        comp = solver.compensation(idx, x_z)
        nb_pos, coll, comm = self._neighbours(idx, obs, pos, vel)
        lag = np.zeros((len(idx), 3))
        lag[:, 1:] = dynamics.thrust_direction(state[:, ATTITUDE])[:, :2]
        plan, info = solver.solve(idx, x_z, lag, ref_z, comp, nb_pos, coll, comm, self.rng)
        if info["bad"].any():
            plan[info["bad"]] = self._fallback_translational(idx[info["bad"]], plan[info["bad"]])
        applied = plan[:, 0].copy()
        if self.tilt_weight != 1.0:
            applied[:, 1:] = (1.0 - self.tilt_weight) * lag[:, 1:] + self.tilt_weight * applied[:, 1:]
        solver.remember(idx, x_z, applied, plan)
        self.plan_z[idx] = plan
        return info

    def _rotational(self, idx, state, x_e, plan_z) -> tuple[np.ndarray, np.ndarray, dict]:
        """Solve the rotational MPC for agents ``idx``; returns torques ``(n, 3)``, the attitude
        reference now ``(n, 3)`` and the solve info."""
        solver = self.solvers[ROT]
        hp_e = solver.horizon
        # reference at rotational step j = 1..H_p: the tilt planned for the translational period it falls in
        ahead = self.step_in_period[idx][:, None] + np.arange(1, hp_e + 1)[None, :]
        which = np.minimum((ahead - 1) // self.spp, self.mpc.translational.control_horizon - 1)  # (n, H_p)
        att = self._attitude_reference(plan_z)  # (n, H_u, 3)
        att_ref = np.take_along_axis(att, which[..., None], axis=1)
        ref_e = np.zeros((len(idx), hp_e, 6))
        ref_e[..., 0::2] = att_ref
        comp = solver.compensation(idx, x_e)
        n = len(idx)
        empty = (np.zeros((n, 0, hp_e, 3)), np.zeros((n, 0)), np.zeros((n, 0)))
        plan, info = solver.solve(idx, x_e, np.zeros((n, 3)), ref_e, comp, *empty, self.rng)
        if info["bad"].any():
            bad = info["bad"]
            plan[bad] = self._fallback_rotational(idx[bad], state[bad], att_ref[bad, 0], plan[bad])
        solver.remember(idx, x_e, plan[:, 0].copy(), plan)
        return plan[:, 0], att_ref[:, 0], info

    def _neighbours(self, idx, obs, pos, vel):
        """``nb_pos (n, M, H_p, 3)`` predicted neighbour positions and ``coll, comm (n, M)`` flags."""
        lay, hp, dt = self.layout, self.mpc.translational.horizon, self.periods["translational"]
        n, m = len(idx), self.nb_index.shape[1]
        if m == 0:
            return np.zeros((n, 0, hp, 3)), np.zeros((n, 0)), np.zeros((n, 0))
        rel_p = lay.get(obs, "neighbor_rel_position")
        rel_v = lay.get(obs, "neighbor_rel_velocity")
        mask = lay.get(obs, "neighbor_mask") > 0.5
        p_now = pos[:, None, :] + rel_p
        v_nb = vel[:, None, :] + rel_v
        steps = dt * np.arange(1, hp + 1)
        nb_pos = p_now[:, :, None, :] + v_nb[:, :, None, :] * steps[None, None, :, None]
        seen, last = self.seen[idx], self.last_seen[idx]
        seen |= mask
        last[mask] = p_now[mask]
        self.seen[idx], self.last_seen[idx] = seen, last
        lost = ~mask & seen
        nb_pos[lost] = last[lost][:, None, :]
        graph = self.nb_graph[idx] > 0
        return nb_pos, mask.astype(float), (graph & seen).astype(float)

    def _fallback_translational(self, idx: np.ndarray, plan: np.ndarray) -> np.ndarray:
        mode = self.mpc.fallback
        if mode == "best" and np.all(np.isfinite(plan)):
            return plan
        if mode == "previous":
            return np.repeat(self.solvers[TRANS].prev_u[idx][:, None, :], plan.shape[1], axis=1)
        hover = np.array([self.hover_n, 0.0, 0.0])
        return np.broadcast_to(hover, plan.shape).copy()

    def _fallback_rotational(self, idx, state, att_ref, plan):
        mode = self.mpc.fallback
        if mode == "best" and np.all(np.isfinite(plan)):
            return plan
        if mode == "previous":
            return np.repeat(self.solvers[ROT].prev_u[idx][:, None, :], plan.shape[1], axis=1)
        pd = attitude_torques(state, att_ref, self.config.params, self.config.limits, self.fallback_gains)
        return np.repeat(pd[:, None, :], plan.shape[1], axis=1)

    def _attitude_reference(self, plan_z: np.ndarray) -> np.ndarray:
        """``(n, K, 3)`` ``[phi_r, theta_r, psi_r]`` of the planned tilts ``plan_z (n, K, 3)`` (eq. 1 inverted)."""
        u = np.ascontiguousarray(plan_z)
        psi = np.full(u.shape[:2], self.psi_r)
        phi, theta = dynamics.tilt_from_translational(np.ascontiguousarray(u[..., 1]), np.ascontiguousarray(u[..., 2]),
                                                      psi)
        return np.stack([phi, theta, psi], axis=-1)


__all__ = ["HierarchicalMPC", "NOT_SETTINGS", "PREDICTORS"]
