"""Compiled MPC cost: eqs. (11a)/(12a) with the penalties of eqs. (13)-(16).

One DE generation hands the cost a whole population ``pop (P, NP, D)`` (``P`` agents'
problems of one subsystem, ``D = 3 H_u`` decision variables: the inputs
``u(k), ..., u(k + H_u - 1)``, held after ``H_u``). Per candidate, with predicted
subsystem states ``x_m(k+j)`` (j = 1..H_p) and outputs ``y_p = C x_m + comp`` (feedback
compensation, eq. 10)::

    J  = sum_j ||y_p(k+j) - r(k+j)||^2_Q + rho sum_{j<H_u} ||du(k+j) / s_du||^2_R     (11a, 12a)
         [+ sum_j ||rates_m(k+j) - r_rate(k+j)||^2_Qv]      (optional velocity / rate term)
         [+ sum_a [e_a, e_va](k+H_p) P_a [e_a, e_va](k+H_p)^T]   (optional terminal cost, 33e relaxed)
    Jb = J + mu     sum_j     S-penalty of the state limits on x(k+j)                (13, 15)
           + lambda sum_{j<H_u} S-penalty of the input limits on u(k+j)
           + alpha  sum_{j<H_u} S-penalty of the input-move limits on du(k+j)
           + L(k)                                                                    (16)

``S(a)`` of eq. (14): a violation ``a < 0`` costs ``s a^2`` with ``s = 1e5`` (Table 3
weights mu = lambda = alpha = 1). State limits apply to the compensated outputs (angles)
and to the model's rates. The translational input set also bounds the tilt,
``u_x^2 + u_y^2 <= sin^2(max_tilt)``: its violation is an input penalty, and the model
is fed the tilt projected onto that disc (as the MPC applies it). ``du(k) = u(k) - u_prev``
with ``u_prev`` the input applied last step. The rotational yaw error is wrapped to
``[-pi, pi)``.

``L(k) = sigma sum_j sum_r [coll_r max(0, D_safe - d_r) + comm_r max(0, d_r - D_com)]^2``
over the neighbours' predicted positions ``nb_pos (P, M, H_p, 3)``, with per-neighbour
flags ``coll, comm (P, M)`` in {0, 1} (which of the two terms a neighbour enters).

Input timing (:func:`period_input`). Period ``j`` (``j = 0..H_p-1``, from ``k + j`` to
``k + j + 1``) gets ``u(k + min(j, H_u - 1))``. With a tilt lag (translational,
``MPCConfig.tilt_lag``) the intermediate inputs ``(u_x, u_y)`` planned for ``k + j`` are the
tilt the rotational loop reaches *at* ``k + j + 1``, and period ``j`` is fed
``(1 - c1) t_start + c1 u(k+j)``, ``t_start`` the tilt at its start (the measured one, ``lag (P, 3)``
entries 1, 2, for period 0): "delay" ``c1 = 0``, "trapezoid" 1/2, "step_response" the attitude
loop's period-mean step response (``settings.tilt_lag_weight``). ``U1`` acts at once.

Two kernels: :func:`fused_cost` integrates the nominal model inline with
``dynamics.subsystem_rk4_nb`` (the fast path); :func:`prediction_cost` takes states
predicted outside (any ``Predictor``) after :func:`decode` expanded the population into
the per-period input sequences. Both share :func:`candidate_cost`, so they agree.

``w`` packs the scalar settings (indices ``W_*``); ``xlim (2, 6)``, ``ulim (2, 3)``,
``dulim (2, 3)`` are lower/upper limits (``+-inf`` where there is none). The returned
``penalty`` counts the state, move and L terms (the constraints that survive the input
projection); it decides feasibility.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from quad_formation_env import dynamics
from quad_formation_env.jit import JIT, LEAF, inner
from quad_formation_env.state import wrap_angle_nb

from ..de import select_nb, trials_nb

if (dynamics.TRANSLATIONAL_KIND, dynamics.ROTATIONAL_KIND) != (0, 1):  # fused_cost's literal call sites
    raise ImportError("agents.mpc.cost expects dynamics.TRANSLATIONAL_KIND == 0 and ROTATIONAL_KIND == 1")

(W_HP, W_HU, W_RHO, W_MU, W_LAM, W_ALPHA, W_S, W_SIGMA, W_DSAFE, W_DCOM, W_TILT, W_WRAP, W_XLIM, W_DULIM,
 W_LAG) = range(15)
W_Q = 15
"""w[15:21]: state weights in subsystem order: Q on the outputs (0, 2, 4), the rate weights on 1, 3, 5."""
W_R = 21
"""w[21:24]: diagonal of R."""
W_SCALE = 24
"""w[24:27]: input-move normalization s_du (R applies to du / s_du)."""
W_TERM = 27
"""w[27:36]: terminal cost per output axis a, ``(P11, P12, P22)`` of ``[e_a, e_va] P [e_a, e_va]^T`` on the
error of the last predicted state (position or angle and its rate) to the reference; zeros = none."""
N_W = 36


def settings_vector(
    horizon: int, control_horizon: int, q, r, du_scale, q_rate, rho: float, mu: float, lam: float, alpha: float,
    s_penalty: float, sigma: float, d_safe_m: float, d_com_m: float, tilt_sin: float, wrap_yaw: bool,
    has_state_limits: bool = True, has_move_limits: bool = True, tilt_weight: float = 1.0, terminal=None,
) -> np.ndarray:
    """``(N_W,)`` float64 settings for the kernels; ``tilt_sin > 1`` disables the tilt bound.

    ``has_state_limits`` / ``has_move_limits`` False skip those checks (all limits infinite);
    ``tilt_weight`` in [0, 1]: ``c1`` of the tilt lag (:func:`period_input`; 1: none, 0: one-period
    delay, 1/2: trapezoid);
    ``terminal (3, 3)``: per axis ``(P11, P12, P22)`` of the terminal cost (None: none)."""
    w = np.zeros(N_W)
    w[[W_HP, W_HU, W_RHO, W_MU, W_LAM, W_ALPHA, W_S, W_SIGMA, W_DSAFE, W_DCOM, W_TILT, W_WRAP, W_XLIM, W_DULIM,
       W_LAG]] = [horizon, control_horizon, rho, mu, lam, alpha, s_penalty, sigma, d_safe_m, d_com_m, tilt_sin,
                  float(wrap_yaw), float(has_state_limits), float(has_move_limits), float(tilt_weight)]
    w[W_Q:W_Q + 6:2] = q
    w[W_Q + 1:W_Q + 6:2] = q_rate
    w[W_R:W_R + 3] = r
    w[W_SCALE:W_SCALE + 3] = du_scale
    if terminal is not None:
        w[W_TERM:W_TERM + 9] = np.asarray(terminal, dtype=float).reshape(9)
    return w


@njit(inline="always", **JIT)
def _sq_violation(v, lo, hi):
    """Squared distance of v outside [lo, hi] (the ``||a||^2_S(a) / s`` term of eq. 14)."""
    if v < lo:
        return (lo - v) * (lo - v)
    if v > hi:
        return (v - hi) * (v - hi)
    return 0.0


@njit(inline="always", **JIT)
def candidate_cost(kind, cand, u_prev, ref, comp, pred, nb_pos, coll, comm, w, xlim, ulim, dulim):
    """``(cost, penalty)`` of one candidate ``cand (3 H_u,)``; ``pred (H_p, 6)`` its predicted states.

    ``u_prev (3,)``, ``ref (H_p, 6)`` reference states (subsystem order), ``comp (3,)``,
    ``nb_pos (M, H_p, 3)``, ``coll, comm (M,)``. ``penalty`` is the state, move and L part
    (see the module docstring); ``cost`` includes it and the input penalties. Inlined into
    the kernels (a call with a dozen array views costs more than the arithmetic here).
    """
    hp = int(w[W_HP])
    hu = int(w[W_HU])
    check_x = w[W_XLIM] != 0.0
    check_v = w[W_Q + 1] != 0.0 or w[W_Q + 3] != 0.0 or w[W_Q + 5] != 0.0
    has_term = False
    for t in range(9):
        if w[W_TERM + t] != 0.0:
            has_term = True
    d_safe2 = w[W_DSAFE] * w[W_DSAFE]
    d_com2 = w[W_DCOM] * w[W_DCOM]
    track = 0.0
    pen_x = 0.0
    pen_l = 0.0
    for j in range(hp):
        y0 = pred[j, 0] + comp[0]
        y1 = pred[j, 2] + comp[1]
        y2 = pred[j, 4] + comp[2]
        e0 = y0 - ref[j, 0]
        e1 = y1 - ref[j, 2]
        e2 = y2 - ref[j, 4]
        if w[W_WRAP] != 0.0:
            e2 = wrap_angle_nb(e2)
        track += w[W_Q] * e0 * e0 + w[W_Q + 2] * e1 * e1 + w[W_Q + 4] * e2 * e2
        if check_v:
            for s in range(1, 6, 2):
                ev = pred[j, s] - ref[j, s]
                track += w[W_Q + s] * ev * ev
        if j == hp - 1 and has_term:
            for a in range(3):
                ea = e0 if a == 0 else (e1 if a == 1 else e2)
                ev = pred[j, 2 * a + 1] - ref[j, 2 * a + 1]
                track += w[W_TERM + 3 * a] * ea * ea + 2.0 * w[W_TERM + 3 * a + 1] * ea * ev \
                    + w[W_TERM + 3 * a + 2] * ev * ev
        if check_x:
            pen_x += _sq_violation(y0, xlim[0, 0], xlim[1, 0]) + _sq_violation(y1, xlim[0, 2], xlim[1, 2])
            pen_x += _sq_violation(y2, xlim[0, 4], xlim[1, 4])
            for s in range(1, 6, 2):
                pen_x += _sq_violation(pred[j, s], xlim[0, s], xlim[1, s])
        for m in range(nb_pos.shape[0]):
            if coll[m] == 0.0 and comm[m] == 0.0:
                continue
            d0 = y0 - nb_pos[m, j, 0]
            d1 = y1 - nb_pos[m, j, 1]
            d2 = y2 - nb_pos[m, j, 2]
            dd = d0 * d0 + d1 * d1 + d2 * d2
            if (coll[m] != 0.0 and dd < d_safe2) or (comm[m] != 0.0 and dd > d_com2):
                d = math.sqrt(dd)
                v = coll[m] * max(0.0, w[W_DSAFE] - d) + comm[m] * max(0.0, d - w[W_DCOM])
                pen_l += v * v
    move = 0.0
    pen_u = 0.0
    pen_du = 0.0
    check_du = w[W_DULIM] != 0.0
    for j in range(hu):
        tilt2 = 0.0
        for a in range(3):
            u = cand[3 * j + a]
            prev = u_prev[a] if j == 0 else cand[3 * (j - 1) + a]
            du = u - prev
            s = du / w[W_SCALE + a]
            move += w[W_R + a] * s * s
            pen_u += _sq_violation(u, ulim[0, a], ulim[1, a])
            if check_du:
                pen_du += _sq_violation(du, dulim[0, a], dulim[1, a])
            if a > 0:
                tilt2 += u * u
        if kind == dynamics.TRANSLATIONAL_KIND and w[W_TILT] <= 1.0 and tilt2 > w[W_TILT] * w[W_TILT]:
            excess = math.sqrt(tilt2) - w[W_TILT]
            pen_u += excess * excess
    penalty = w[W_S] * (w[W_MU] * pen_x + w[W_ALPHA] * pen_du) + w[W_SIGMA] * pen_l
    return track + w[W_RHO] * move + w[W_S] * w[W_LAM] * pen_u + penalty, penalty


@njit(inline="always", **JIT)
def period_input(kind, cand, j, hu, lag, w, us):
    """Write the input ``us (3,)`` held over period ``j`` of candidate ``cand (3 H_u,)``.

    Translational tilts are projected onto the disc ``|(u_x, u_y)| <= w[W_TILT]``. Tilt lag
    (translational only): period ``j`` takes ``(1 - c1) t_start + c1 u(k+j)`` with ``c1 = w[W_LAG]``
    and ``t_start`` the tilt at its start: ``lag (3,)`` (measured) for period 0, else the planned
    ``u(k+j-1)``. ``c1`` 1: no lag; 0: one-period delay; 1/2: trapezoid (the mean of the tilts at
    the period's start and end).
    """
    jj = min(j, hu - 1)
    us[0] = cand[3 * jj]
    c1 = w[W_LAG] if kind == dynamics.TRANSLATIONAL_KIND else 1.0
    if c1 == 1.0:
        us[1] = cand[3 * jj + 1]
        us[2] = cand[3 * jj + 2]
    else:
        if j == 0:
            a1, a2 = lag[1], lag[2]
        else:
            jt = min(j - 1, hu - 1)
            a1, a2 = cand[3 * jt + 1], cand[3 * jt + 2]
        us[1] = (1.0 - c1) * a1 + c1 * cand[3 * jj + 1]
        us[2] = (1.0 - c1) * a2 + c1 * cand[3 * jj + 2]
    if kind == dynamics.TRANSLATIONAL_KIND and w[W_TILT] <= 1.0:
        n2 = us[1] * us[1] + us[2] * us[2]
        if n2 > w[W_TILT] * w[W_TILT]:
            f = w[W_TILT] / math.sqrt(n2)
            us[1] *= f
            us[2] *= f


@njit(inline="always", **JIT)
def decode(kind, pop, lag, w, out):
    """Per-period input sequences ``out (P * NP, H_p, 3)`` of ``pop (P, NP, 3 H_u)`` (see :func:`period_input`)."""
    _decode_leaf(kind, pop, lag, w, out, np.empty(3))


@inner
def _decode_leaf(kind, pop, lag, w, out, us):
    n_prob, n_pop, dim = pop.shape
    hp = int(w[W_HP])
    hu = dim // 3
    for p in range(n_prob):
        for i in range(n_pop):
            b = p * n_pop + i
            for j in range(hp):
                period_input(kind, pop[p, i], j, hu, lag[p], w, us)
                out[b, j, 0] = us[0]
                out[b, j, 1] = us[1]
                out[b, j, 2] = us[2]


@njit(**LEAF)
def prediction_cost(kind, pop, pred, u_prev, ref, comp, nb_pos, coll, comm, w, xlim, ulim, dulim, out, pen):
    """Costs ``out, pen (P, NP)`` from states ``pred (P * NP, H_p, 6)`` predicted by any model."""
    n_prob, n_pop, _ = pop.shape
    for p in range(n_prob):
        for i in range(n_pop):
            c, q = candidate_cost(kind, pop[p, i], u_prev[p], ref[p], comp[p], pred[p * n_pop + i], nb_pos[p],
                                  coll[p], comm[p], w, xlim, ulim, dulim)
            out[p, i] = c
            pen[p, i] = q


@njit(inline="always", **JIT)
def rollout(kind, x0, u_seq, n_pop, params, h, n_sub, pred):
    """Nominal-model states ``pred (P * NP, H_p, 6)`` for the per-period inputs ``u_seq (P * NP, H_p, 3)``
    (:func:`decode`), row ``b`` starting from ``x0[b // n_pop] (6,)``.

    Each horizon period is ``n_sub`` RK4 steps of ``h`` [s] of ``dynamics.subsystem_rk4_nb``
    with ``params`` (packed, nominal), no wind, ``omega_r = 0``.
    """
    _rollout_leaf(kind, x0, u_seq, n_pop, params, h, n_sub, pred, np.empty(6), np.empty((5, 6)), np.empty(3),
                  np.zeros(3))


@inner
def _rollout_leaf(kind, x0, u_seq, n_pop, params, h, n_sub, pred, x, k, us, wind):
    hp = u_seq.shape[1]
    for b in range(u_seq.shape[0]):
        p = b // n_pop
        for s in range(6):
            x[s] = x0[p, s]
        for j in range(hp):
            for a in range(3):
                us[a] = u_seq[b, j, a]
            # One call site per subsystem with the kind as a compile-time constant (literal 0 / 1
            # = dynamics.TRANSLATIONAL_KIND / ROTATIONAL_KIND, asserted at import; a module
            # constant is typed as a plain int64): numba then specializes subsystem_rk4_nb and
            # prunes the other subsystem's branch, ~5x faster than a run-time kind. The loop
            # body is kept this small on purpose: more code here (e.g. decoding the inputs
            # inline) makes it ~1.7x slower (measured).
            if kind == 0:
                for _ in range(n_sub):
                    dynamics.subsystem_rk4_nb(0, x, us, params, h, 0.0, wind, x, k)
            else:
                for _ in range(n_sub):
                    dynamics.subsystem_rk4_nb(1, x, us, params, h, 0.0, wind, x, k)
            for s in range(6):
                pred[b, j, s] = x[s]


@njit(**JIT)
def fused_cost(kind, pop, x0, lag, params, h, n_sub, u_prev, ref, comp, nb_pos, coll, comm, w, xlim, ulim, dulim,
               out, pen):
    """Costs ``out, pen (P, NP)`` with the nominal model rolled out in the same compiled call:
    :func:`decode`, :func:`rollout`, :func:`prediction_cost`."""
    n_prob, n_pop, _ = pop.shape
    hp = int(w[W_HP])
    u_seq = np.empty((n_prob * n_pop, hp, 3))
    decode(kind, pop, lag, w, u_seq)
    pred = np.empty((n_prob * n_pop, hp, 6))
    rollout(kind, x0, u_seq, n_pop, params, h, n_sub, pred)
    prediction_cost(kind, pop, pred, u_prev, ref, comp, nb_pos, coll, comm, w, xlim, ulim, dulim, out, pen)


@njit(**JIT)
def fused_evolve(st, n_gen, kind, x0, lag, params, h, n_sub, u_prev, ref, comp, nb_pos, coll, comm, w, xlim, ulim,
                 dulim):
    """``agents.de.minimize``'s generation loop over :func:`fused_cost` in one compiled call (the
    ``evolve`` hook, same results bit for bit); ``st`` a ``de.DEState``; returns the generations run."""
    trial = np.empty_like(st.pop)
    trial_costs = np.empty(st.costs.shape)
    pen = np.empty(st.costs.shape)
    g = 0
    while g < n_gen:
        trials_nb(st, trial)
        fused_cost(kind, trial, x0, lag, params, h, n_sub, u_prev, ref, comp, nb_pos, coll, comm, w, xlim, ulim,
                   dulim, trial_costs, pen)
        g += 1
        if select_nb(st, trial, trial_costs, g):
            break
    return g


class SubsystemCost:
    """The DE cost callback of one subsystem for one control step: ``cost(pop (P, NP, D)) -> (P, NP)``.

    Holds the per-step problem data (all float64 C arrays): ``x0 (P, 6)`` measured states,
    ``lag (P, 3)`` the inputs acting now (see the tilt lag), ``u_prev (P, 3)``, ``ref (P, H_p, 6)``
    reference states, ``comp (P, 3)``, ``nb_pos (P, M, H_p, 3)``, ``coll, comm (P, M)``. With a
    predictor offering ``compiled_params`` it uses :func:`fused_cost`; otherwise it calls
    ``predictor.predict`` once per generation on the whole ``(P * NP)`` batch and scores with
    :func:`prediction_cost`. ``last_penalty`` keeps the penalty part of the latest evaluation.
    ``period_s``: the subsystem's MPC period (each input held that long; default the predictor's ``dt_s``).
    """

    def __init__(self, subsystem, predictor, x0, lag, u_prev, ref, comp, nb_pos, coll, comm, w, xlim, ulim,
                 dulim, agents, fused: bool, period_s: float | None = None) -> None:
        c = np.ascontiguousarray
        self.subsystem, self.predictor = dynamics.Subsystem(subsystem), predictor
        self.kind = self.subsystem.kind
        self.x0, self.lag, self.u_prev, self.ref, self.comp = c(x0), c(lag), c(u_prev), c(ref), c(comp)
        self.nb_pos, self.coll, self.comm = c(nb_pos), c(coll), c(comm)
        self.w, self.xlim, self.ulim, self.dulim = w, xlim, ulim, dulim
        self.agents = np.asarray(agents)
        self.hp = int(w[W_HP])
        self.fused = fused and hasattr(predictor, "compiled_params")
        self.period_s = period_s
        self.evolve = self._fused_evolve if self.fused else None
        """``agents.de.minimize``'s hook: its loop in compiled code (fused path), else None (the Python loop)."""
        self.scoring = (self.u_prev, self.ref, self.comp, self.nb_pos, self.coll, self.comm, w, xlim, ulim, dulim)
        """The arguments after the predicted states of :func:`prediction_cost` (and of the fused kernels)."""
        if self.fused:
            self.params = dynamics.readonly(predictor.compiled_params)  # read-only: one specialization
            self.n_sub = int(predictor.n_substeps)
            self.h = float(predictor.dt_s if period_s is None else period_s) / self.n_sub
            self.model = (self.x0, self.lag, self.params, self.h, self.n_sub)
            """The arguments of the fused kernels before :attr:`scoring`."""
        self._x0_rep = None
        self.last_penalty = np.zeros(0)

    def subset(self, rows) -> SubsystemCost:
        """The same cost restricted to the problems ``rows`` (e.g. one agent's problem, for benchmarks)."""
        rows = np.atleast_1d(np.asarray(rows))
        return SubsystemCost(self.subsystem, self.predictor, self.x0[rows], self.lag[rows],
                             self.u_prev[rows], self.ref[rows], self.comp[rows], self.nb_pos[rows], self.coll[rows],
                             self.comm[rows], self.w, self.xlim, self.ulim, self.dulim, self.agents[rows], self.fused,
                             self.period_s)

    def _fused_evolve(self, st, n_gen: int) -> int:
        return fused_evolve(st, n_gen, self.kind, *self.model, *self.scoring)

    def kernel_specs(self, n_prob: int, n_pop: int, st=None) -> list[tuple]:
        """``[(dispatcher, args)]`` of the kernels this cost calls for a ``(n_prob, n_pop, D)`` population
        (and ``st``, a ``de.DEState``, for the fused ``evolve``): ``quad_formation_env.warmup``."""
        pop, out = np.zeros((n_prob, n_pop, 3 * int(self.w[W_HU]))), np.zeros((n_prob, n_pop))
        if self.fused:
            specs = [(fused_cost, (self.kind, pop, *self.model, *self.scoring, out, out))]
            return specs + ([(fused_evolve, (st, 0, self.kind, *self.model, *self.scoring))] if st is not None else [])
        u_seq, pred = np.zeros((n_prob * n_pop, self.hp, 3)), np.zeros((n_prob * n_pop, self.hp, 6))
        return [(decode, (self.kind, pop, self.lag, self.w, u_seq)),
                (prediction_cost, (self.kind, pop, pred, *self.scoring, out, out))]

    def __call__(self, pop: np.ndarray) -> np.ndarray:
        n_prob, n_pop, _ = pop.shape
        out = np.empty((n_prob, n_pop))
        pen = np.empty((n_prob, n_pop))
        if self.fused:
            fused_cost(self.kind, pop, *self.model, *self.scoring, out, pen)
        else:
            if self._x0_rep is None or self._x0_rep.shape[0] != n_prob * n_pop:
                self._x0_rep = np.repeat(self.x0, n_pop, axis=0)
                self._agents_rep = np.repeat(self.agents, n_pop)
            u_seq = np.empty((n_prob * n_pop, self.hp, 3))
            decode(self.kind, pop, self.lag, self.w, u_seq)
            pred = np.ascontiguousarray(
                self.predictor.predict(self.subsystem, self._x0_rep, u_seq, self._agents_rep), dtype=np.float64)
            if pred.shape != (n_prob * n_pop, self.hp, 6):
                raise ValueError(f"predictor {getattr(self.predictor, 'name', self.predictor)!r} returned shape "
                                 f"{pred.shape}, expected {(n_prob * n_pop, self.hp, 6)}")
            prediction_cost(self.kind, pop, pred, *self.scoring, out, pen)
        self.last_penalty = pen
        return out
