"""Exact-solver reference of the MPC: the DE's problem in CasADi, solved by IPOPT (harness only).

``ExactSolver`` takes the very problem a ``SubsystemMPC`` hands to ``agents.de.minimize`` (a
``cost.SubsystemCost`` with the nominal model, its box, its warm-start seeds) and solves it
again with IPOPT: the same cost (:func:`cost_expression` writes ``cost.candidate_cost`` with the
nominal RK4 rollout of ``cost.fused_cost`` as a CasADi expression: horizon, control horizon,
tilt lag and tilt disc, move units, terminal cost, state, input and move limits, the neighbours'
collision and communication terms), from several starts: the DE's best member, the warm start
(the shifted previous plan), the held applied input and ``n_random`` uniform points of the box.

The cost is continuous; its limit and neighbour terms are squared hinges (``S max(0, a)^2``),
once differentiable, which IPOPT takes as they are. Two places are not differentiable and get
a surrogate in the NLP only: the projection of the planned tilts onto the tilt disc becomes the
constraint ``u_x^2 + u_y^2 <= sin^2(max_tilt)`` on the decision tilts (the cost charges an
excess ``1e5`` per squared unit, so optima lie on or inside it), and the rotational yaw error's
wrap to ``[-pi, pi)`` becomes a reference shifted by whole turns to the current yaw. Every
candidate, the starts and IPOPT's solutions, is then scored by the project's own compiled cost
(the ``SubsystemCost`` itself) and the best is kept: both solvers are judged by one function, and
the result is never worse than the DE's.

``ExactMPC`` is ``HierarchicalMPC`` with this solver after each DE solve of both subsystems (a
harness-only reference row: presets ``mpc/exact``, ``mpc/fast-exact``). It needs CasADi, the
optional extra ``pip install 'quad-formation[solvers]'``; without it ``MissingSolverError`` (one
line naming that command).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from agents.base import MissingExtraError
from quad_formation_env import dynamics
from quad_formation_env.params import P_ARM, P_G, P_IXX, P_IYY, P_IZZ, P_MASS

from .cost import (
    W_ALPHA,
    W_DCOM,
    W_DSAFE,
    W_DULIM,
    W_HP,
    W_HU,
    W_LAG,
    W_LAM,
    W_MU,
    W_Q,
    W_R,
    W_RHO,
    W_S,
    W_SCALE,
    W_SIGMA,
    W_TERM,
    W_TILT,
    W_WRAP,
    W_XLIM,
    SubsystemCost,
)
from .policy import HierarchicalMPC

SOLVERS_EXTRA = "pip install 'quad-formation[solvers]'"


class MissingSolverError(MissingExtraError):
    """CasADi (the ``solvers`` extra) is not installed; the message names the command that installs it."""


def casadi_module():
    """The ``casadi`` module, or ``MissingSolverError`` naming the extra."""
    try:
        import casadi
    except ImportError:
        raise MissingSolverError(f"the exact-solver MPC reference needs CasADi, which is not installed: "
                                 f"{SOLVERS_EXTRA}") from None
    return casadi


def _sq_violation(ca, v, lo, hi):
    """``cost._sq_violation`` (squared distance outside ``[lo, hi]``; infinite limits give 0)."""
    out = 0
    if math.isfinite(lo):
        out = out + ca.fmax(lo - v, 0) ** 2
    if math.isfinite(hi):
        out = out + ca.fmax(v - hi, 0) ** 2
    return out


def _derivative(ca, kind: int, x, u, p: np.ndarray):
    """``dynamics.subsystem_deriv_nb`` with no wind and ``omega_r = 0`` (the fused cost's nominal model)."""
    if kind == dynamics.TRANSLATIONAL_KIND:
        m = p[P_MASS]
        uz = ca.sqrt(ca.fmax(1.0 - u[1] * u[1] - u[2] * u[2], 0.0))
        return [x[1], (u[1] * u[0] - p[8] * x[1]) / m, x[3], (u[2] * u[0] - p[9] * x[3]) / m,
                x[5], (uz * u[0] - p[10] * x[5]) / m - p[P_G]]
    ixx, iyy, izz = p[P_IXX], p[P_IYY], p[P_IZZ]
    phid, thetad, psid = x[1], x[3], x[5]
    return [phid, (thetad * psid * (iyy - izz) + p[P_ARM] * u[0] - p[11] * phid) / ixx,
            thetad, (phid * psid * (izz - ixx) + p[P_ARM] * u[1] - p[12] * thetad) / iyy,
            psid, (phid * thetad * (ixx - iyy) + u[2] - p[13] * psid) / izz]


def _rk4(ca, kind: int, x, u, p: np.ndarray, h: float):
    k1 = _derivative(ca, kind, x, u, p)
    k2 = _derivative(ca, kind, [x[j] + 0.5 * h * k1[j] for j in range(6)], u, p)
    k3 = _derivative(ca, kind, [x[j] + 0.5 * h * k2[j] for j in range(6)], u, p)
    k4 = _derivative(ca, kind, [x[j] + h * k3[j] for j in range(6)], u, p)
    return [x[j] + h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]) for j in range(6)]


def problem_parameters(cost: SubsystemCost, row: int) -> np.ndarray:
    """The per-problem data of row ``row`` of ``cost`` packed as :func:`cost_expression` reads it:
    ``x0 (6), lag (3), u_prev (3), ref (H_p x 6), comp (3), nb_pos (M x H_p x 3), coll (M), comm (M)``.
    With the yaw wrap on (rotational), each reference yaw is shifted by whole turns to within pi of the
    compensated yaw now (the NLP's stand-in for the wrap)."""
    ref = cost.ref[row].copy()
    if cost.w[W_WRAP] != 0.0:
        y_now = cost.x0[row, 4] + cost.comp[row, 2]
        ref[:, 4] += 2 * np.pi * np.round((y_now - ref[:, 4]) / (2 * np.pi))
    return np.concatenate([cost.x0[row], cost.lag[row], cost.u_prev[row], ref.ravel(), cost.comp[row],
                           cost.nb_pos[row].ravel(), cost.coll[row], cost.comm[row]])


def n_parameters(hp: int, m: int) -> int:
    """Length of :func:`problem_parameters`."""
    return 6 + 3 + 3 + 6 * hp + 3 + 3 * m * hp + 2 * m


def cost_expression(ca, cand, par, kind: int, w: np.ndarray, xlim: np.ndarray, ulim: np.ndarray,
                    dulim: np.ndarray, params: np.ndarray, h: float, n_sub: int, m: int, tilt_projection: bool = True):
    """``cost.candidate_cost`` of candidate ``cand (3 H_u)`` with the nominal rollout of ``cost.fused_cost``
    (``cost.period_input``, ``n_sub`` RK4 steps of ``h`` per period), as a CasADi expression of ``cand``
    and the parameters ``par`` (:func:`problem_parameters`); ``m`` neighbours.

    ``tilt_projection`` False leaves out the projection of the fed tilts onto the tilt disc (exact
    when they lie inside it: the NLP constrains the decision tilts to it instead)."""
    hp, hu = int(w[W_HP]), int(w[W_HU])
    trans = kind == dynamics.TRANSLATIONAL_KIND
    o = 0
    x0 = [par[o + i] for i in range(6)]
    o += 6
    lag = [par[o + i] for i in range(3)]
    o += 3
    u_prev = [par[o + i] for i in range(3)]
    o += 3
    ref = [[par[o + 6 * j + s] for s in range(6)] for j in range(hp)]
    o += 6 * hp
    comp = [par[o + i] for i in range(3)]
    o += 3
    nb = [[[par[o + 3 * (hp * r + j) + a] for a in range(3)] for j in range(hp)] for r in range(m)]
    o += 3 * m * hp
    coll = [par[o + r] for r in range(m)]
    o += m
    comm = [par[o + r] for r in range(m)]
    tilt = float(w[W_TILT])
    c1 = float(w[W_LAG]) if trans else 1.0
    bounded_tilt = trans and tilt <= 1.0
    u = [[cand[3 * j + a] for a in range(3)] for j in range(hu)]

    # the per-period inputs (cost.period_input) and the nominal rollout
    x = list(x0)
    pred = []
    for j in range(hp):
        jj = min(j, hu - 1)
        us = [u[jj][0], u[jj][1], u[jj][2]]
        if c1 != 1.0:
            start = lag if j == 0 else u[min(j - 1, hu - 1)]
            us[1] = (1.0 - c1) * start[1] + c1 * u[jj][1]
            us[2] = (1.0 - c1) * start[2] + c1 * u[jj][2]
        if bounded_tilt and tilt_projection:
            f = tilt / ca.sqrt(ca.fmax(us[1] * us[1] + us[2] * us[2], tilt * tilt))
            us[1], us[2] = us[1] * f, us[2] * f
        for _ in range(n_sub):
            x = _rk4(ca, kind, x, us, params, h)
        pred.append(x)

    check_x = w[W_XLIM] != 0.0
    check_v = w[W_Q + 1] != 0.0 or w[W_Q + 3] != 0.0 or w[W_Q + 5] != 0.0
    has_term = bool(np.any(w[W_TERM:W_TERM + 9] != 0.0))
    d_safe, d_com = float(w[W_DSAFE]), float(w[W_DCOM])
    track = pen_x = pen_l = 0
    for j in range(hp):
        y = [pred[j][0] + comp[0], pred[j][2] + comp[1], pred[j][4] + comp[2]]
        e = [y[a] - ref[j][2 * a] for a in range(3)]
        track = track + w[W_Q] * e[0] ** 2 + w[W_Q + 2] * e[1] ** 2 + w[W_Q + 4] * e[2] ** 2
        if check_v:
            for s in (1, 3, 5):
                track = track + w[W_Q + s] * (pred[j][s] - ref[j][s]) ** 2
        if j == hp - 1 and has_term:
            for a in range(3):
                ev = pred[j][2 * a + 1] - ref[j][2 * a + 1]
                track = track + w[W_TERM + 3 * a] * e[a] ** 2 + 2.0 * w[W_TERM + 3 * a + 1] * e[a] * ev \
                    + w[W_TERM + 3 * a + 2] * ev ** 2
        if check_x:
            for a in range(3):
                pen_x = pen_x + _sq_violation(ca, y[a], xlim[0, 2 * a], xlim[1, 2 * a])
            for s in (1, 3, 5):
                pen_x = pen_x + _sq_violation(ca, pred[j][s], xlim[0, s], xlim[1, s])
        for r in range(m):
            dd = sum((y[a] - nb[r][j][a]) ** 2 for a in range(3))
            d = ca.sqrt(dd + 1e-18)
            pen_l = pen_l + coll[r] * ca.fmax(d_safe - d, 0) ** 2 + comm[r] * ca.fmax(d - d_com, 0) ** 2
    move = pen_u = pen_du = 0
    check_du = w[W_DULIM] != 0.0
    for j in range(hu):
        for a in range(3):
            du = u[j][a] - (u_prev[a] if j == 0 else u[j - 1][a])
            move = move + w[W_R + a] * (du / w[W_SCALE + a]) ** 2
            pen_u = pen_u + _sq_violation(ca, u[j][a], ulim[0, a], ulim[1, a])
            if check_du:
                pen_du = pen_du + _sq_violation(ca, du, dulim[0, a], dulim[1, a])
        if bounded_tilt:
            pen_u = pen_u + (ca.sqrt(ca.fmax(u[j][1] ** 2 + u[j][2] ** 2, tilt * tilt)) - tilt) ** 2
    penalty = w[W_S] * (w[W_MU] * pen_x + w[W_ALPHA] * pen_du) + w[W_SIGMA] * pen_l
    return track + w[W_RHO] * move + w[W_S] * w[W_LAM] * pen_u + penalty


class _NLP:
    """The IPOPT solver of ``n`` problems of one structure (subsystem, settings, limits, model, neighbours),
    stacked into one NLP: the sum of their costs, which is separable (one IPOPT call solves them all)."""

    def __init__(self, ca, cost: SubsystemCost, n: int, options: dict[str, Any]) -> None:
        w = cost.w
        self.hp, hu = int(w[W_HP]), int(w[W_HU])
        self.m = cost.nb_pos.shape[1]
        self.n, self.dim = int(n), 3 * hu
        self.n_par = n_parameters(self.hp, self.m)
        trans = cost.kind == dynamics.TRANSLATIONAL_KIND
        z = ca.SX.sym("z", self.dim)  # one problem's inputs scaled to [0, 1] over its box
        par = ca.SX.sym("p", self.n_par + 2 * self.dim)
        lo, hi = par[self.n_par:self.n_par + self.dim], par[self.n_par + self.dim:]
        cand = lo + (hi - lo) * z
        j = cost_expression(ca, cand, par, cost.kind, w, cost.xlim, cost.ulim, cost.dulim, cost.params, cost.h,
                            cost.n_sub, self.m, tilt_projection=False)
        one = ca.Function("one", [z, par], [j])
        self.tilt2 = float(w[W_TILT]) ** 2
        g_one = None
        if trans and w[W_TILT] <= 1.0:
            g_one = ca.Function("tilt", [z, par], [ca.vertcat(*[cand[3 * k + 1] ** 2 + cand[3 * k + 2] ** 2
                                                                for k in range(hu)])])
        zs = ca.SX.sym("zs", self.dim, self.n)
        ps = ca.SX.sym("ps", self.n_par + 2 * self.dim, self.n)
        f = sum(one(zs[:, i], ps[:, i]) for i in range(self.n))
        nlp = {"x": ca.vec(zs), "p": ca.vec(ps), "f": f}
        self.n_g = 0
        if g_one is not None:
            nlp["g"] = ca.vertcat(*[g_one(zs[:, i], ps[:, i]) for i in range(self.n)])
            self.n_g = hu * self.n
        opts = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", **options}
        self.solver = ca.nlpsol("mpc_exact", "ipopt", nlp, opts)

    def solve(self, par: np.ndarray, low: np.ndarray, high: np.ndarray, start: np.ndarray) -> np.ndarray:
        """IPOPT from ``start (n, D)`` with ``par (n, n_par)`` and the boxes ``low, high (n, D)``; returns
        the solutions ``(n, D)`` in input units, clipped to the box (a non-finite one: its start)."""
        span = high - low
        z0 = np.clip((start - low) / span, 0.0, 1.0)
        p = np.concatenate([par, low, high], axis=1)
        kw = {"x0": z0.ravel(), "p": p.ravel(), "lbx": 0.0, "ubx": 1.0}
        if self.n_g:
            kw["lbg"], kw["ubg"] = -np.inf, self.tilt2
        sol = self.solver(**kw)
        z = np.asarray(sol["x"], dtype=float).reshape(self.n, self.dim)
        out = np.clip(low + span * z, low, high)
        ok = np.all(np.isfinite(out), axis=1)
        return np.where(ok[:, None], out, start)


def _structure_key(cost: SubsystemCost) -> tuple:
    return (cost.kind, cost.w.tobytes(), cost.xlim.tobytes(), cost.ulim.tobytes(), cost.dulim.tobytes(),
            cost.params.tobytes(), float(cost.h), int(cost.n_sub), cost.nb_pos.shape[1])


class ExactSolver:
    """IPOPT multi-start on ``SubsystemCost`` problems (see the module docstring).

    Args:
        n_random: uniform random starts per problem (besides the given ones).
        seed: seed of those starts.
        max_iter, tol: IPOPT's.

    ``n_nlp_solves`` counts IPOPT calls.
    """

    def __init__(self, n_random: int = 2, seed: int = 0, max_iter: int = 200, tol: float = 1e-8) -> None:
        self.ca = casadi_module()
        self.n_random = int(n_random)
        self.options = {"ipopt.max_iter": int(max_iter), "ipopt.tol": float(tol)}
        self._nlps: dict[tuple, _NLP] = {}
        self.reseed(seed)
        self.n_nlp_solves = 0

    def reseed(self, seed: int | None) -> None:
        """Restart the random starts' generator."""
        self.rng = np.random.default_rng(seed)

    def nlp(self, cost: SubsystemCost) -> _NLP:
        """The (cached) IPOPT solver of ``cost``'s structure and number of problems; needs the nominal
        model's fused cost."""
        if not cost.fused:
            raise ValueError("the exact solver needs the nominal model's compiled cost (fused=True, a predictor "
                             "with compiled_params)")
        key = (*_structure_key(cost), cost.x0.shape[0])
        if key not in self._nlps:
            self._nlps[key] = _NLP(self.ca, cost, cost.x0.shape[0], self.options)
        return self._nlps[key]

    def starts(self, low: np.ndarray, high: np.ndarray, seeds: np.ndarray | None) -> np.ndarray:
        """``(P, S, D)`` starts: ``seeds (P, k, D)`` (None: none) then ``n_random`` uniform points."""
        n, dim = low.shape
        rand = self.rng.uniform(low[:, None], high[:, None], (n, self.n_random, dim))
        return rand if seeds is None else np.concatenate([np.asarray(seeds, float), rand], axis=1)

    def solve(self, cost: SubsystemCost, low, high, seeds: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Solve every problem of ``cost`` from ``seeds (P, k, D)`` and the random starts.

        Returns ``x (P, D)`` the best candidate by ``cost`` (starts included), ``cost (P,)`` its cost,
        ``nlp_cost (P,)`` the best of IPOPT's solutions alone, ``from_start (P,)`` the index of the
        start whose IPOPT run gave ``x`` (-1: a start itself was best), ``start_costs``, ``solution_costs``
        ``(P, S)`` the costs of the starts and of IPOPT's solution from each."""
        n = cost.x0.shape[0]
        low, high = (np.ascontiguousarray(np.broadcast_to(b, (n, np.shape(b)[-1])), dtype=float) for b in (low, high))
        starts = np.clip(self.starts(low, high, seeds), low[:, None], high[:, None])
        nlp = self.nlp(cost)
        par = np.stack([problem_parameters(cost, p) for p in range(n)])
        sols = np.empty_like(starts)
        for s in range(starts.shape[1]):
            sols[:, s] = nlp.solve(par, low, high, starts[:, s])
            self.n_nlp_solves += 1
        cands = np.ascontiguousarray(np.concatenate([starts, sols], axis=1))
        c = cost(cands)
        c = np.where(np.isfinite(c), c, np.inf)
        best = np.argmin(c, axis=1)
        rows = np.arange(n)
        k = starts.shape[1]
        return {"x": cands[rows, best].copy(), "cost": c[rows, best], "nlp_cost": c[:, k:].min(axis=1),
                "from_start": np.where(best >= k, best - k, -1), "start_costs": c[:, :k], "solution_costs": c[:, k:]}

    def refine(self, cost: SubsystemCost, low, high, init, result) -> np.ndarray:
        """``SubsystemMPC.refine``: the best of the DE's solution and IPOPT from it, from the warm-start
        seeds ``init`` and from the random starts."""
        seeds = result.x[:, None, :]
        if init is not None:
            seeds = np.concatenate([seeds, init], axis=1)
        return self.solve(cost, low, high, seeds)["x"]


class ExactMPC(HierarchicalMPC):
    """``HierarchicalMPC`` whose subsystem MPCs follow each DE solve with ``ExactSolver`` (harness-only
    reference: the MPC as it would fly with an exact solver of its cost). Nominal model only.

    Args: as ``HierarchicalMPC`` (the predictor must be the nominal model). ``exact``: its ``ExactSolver``.
    """

    name = "mpc/exact"
    n_random = 2
    """Uniform random IPOPT starts per problem, besides the DE's best and the warm-start seeds."""

    def __init__(self, config, mpc_config=None, predictor=None, hierarchy=None, **overrides: Any) -> None:
        casadi_module()
        if predictor not in (None, "nominal"):
            raise ValueError("the exact-solver MPC reference flies the nominal model only")
        super().__init__(config, mpc_config=mpc_config, predictor=predictor, hierarchy=hierarchy, **overrides)
        self.exact = ExactSolver(n_random=self.n_random)
        for s in self.solvers.values():
            s.refine = self.exact.refine

    @classmethod
    def env_overrides(cls, **kwargs: Any) -> dict[str, Any]:
        """As ``HierarchicalMPC``'s; ``MissingSolverError`` first when CasADi is missing (before any episode)."""
        casadi_module()
        return super().env_overrides(**kwargs)

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        if hasattr(self, "exact"):
            self.exact.reseed(seed)


__all__ = ["ExactMPC", "ExactSolver", "MissingSolverError", "SOLVERS_EXTRA", "casadi_module", "cost_expression",
           "problem_parameters"]
