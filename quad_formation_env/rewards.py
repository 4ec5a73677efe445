"""Reward terms and termination predicates: batched pure functions of arrays.

Every agent's reward is the sum of the weighted terms below (each <= 0); every
term is also reported separately (``infos[agent]["reward_<term>"]``, ``INFO_REWARD_KEYS``). Weights come
from ``config.RewardWeights``. Per agent i at control step k (after the physics):

==============  =================================================================  ======
term            raw value (reward = -weight * raw)                                 weight
==============  =================================================================  ======
position        ``||r_i(k) - p_i(k)||^2``, r_i the per-agent reference (Remark 1)  1.0
velocity        ``||v_r(k) - v_i(k)||^2``, v_r the trajectory velocity             0.05
attitude        ``||eta_r(k) - eta_i(k)||^2``, eta_r from eq. (1) (no wrapping)    0.5
action_change   ``||(a_i(k) - a_i(k-1)) * 2 / (high - low)||^2`` (normalized)      0.01
collision       ``sum_{r: d_ir < D_safe} 1 + (D_safe - d_ir)^2`` (eq. 8)           100
communication   ``sum_{r ~ i: d_ir > D_com} 1 + (d_ir - D_com)^2`` (eq. 9/16)      10
violation       number of Table 2 state-constraint components violated              1.0
crash           1 on the step the agent crashes                                    100
==============  =================================================================  ======

``r ~ i`` are the neighbours of i in the formation's communication graph (its
adjacency); collisions count every other quad. Only agents live at the start of
the step take part (done quads are removed from the world). ``a_i`` is the agent's
action after clipping, in its own action space (``a_i(-1)`` is the hover command).
The constraint components are ``|phi|, |theta| <= roll_pitch_rad``,
``|psi| <= yaw_rad`` and the three Euler rates ``<= rate_radps``.

Termination predicates (first match wins, codes in ``CRASH_REASONS``): a state
entry non-finite or beyond ``STATE_BOUND`` ("non_finite"); ``|phi|`` or ``|theta|``
beyond ``limits.tilt_crash_rad`` ("tilt"); leaving the arena cube
``|x|, |y|, |z| <= arena_half_size_m`` ("out_of_arena"); two live quads closer
than ``contact_radius_m`` when ``terminate_on_contact`` ("contact"). A quad whose
state blew up ("non_finite") gets no tracking, pair or violation terms on that step
(they would be meaningless or infinite), only the crash term, so rewards stay finite,
and it does not count as anyone's neighbour.

The compiled ``*_nb`` functions work on one swarm and are the building blocks of
the env's fused step kernel (``core.py``); ``evaluate`` is the batched front end.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .jit import JIT, LEAF, inner
from .state import PHI, PHIDOT, PSI, PSIDOT, RATES, STATE_DIM, THETA, THETADOT, XDOT, YDOT, ZDOT, X, Y, Z

TERMS = ("position", "velocity", "attitude", "action_change", "collision", "communication", "violation", "crash")
"""Names of the reward terms, in the order of the last axis of ``reward_terms`` arrays."""
INFO_REWARD_KEYS = tuple(f"reward_{t}" for t in TERMS)
"""Flat info keys of the reward terms, ``infos[agent]["reward_position"]`` ... (same order as ``TERMS``)."""
T_POSITION, T_VELOCITY, T_ATTITUDE, T_ACTION_CHANGE, T_COLLISION, T_COMMUNICATION, T_VIOLATION, T_CRASH = range(8)
N_TERMS = len(TERMS)

COUNTS = ("collisions", "comm_losses", "violations")
"""Names of the per-agent event counts, in the order of the last axis of ``counts`` arrays."""
C_COLLISIONS, C_COMM_LOSSES, C_VIOLATIONS = range(3)

CRASH_REASONS = (None, "non_finite", "tilt", "out_of_arena", "contact")
"""Crash reason by code, the name table of ``infos[agent]["crash_reason"]`` (an int; 0 = no crash)."""
R_NONE, R_NON_FINITE, R_TILT, R_ARENA, R_CONTACT = range(5)

STATE_BOUND = 1.0e5
"""Any state entry beyond this magnitude counts as a physics blow-up."""

# settings vector layout
(S_D_SAFE, S_D_COM, S_CONTACT, S_ARENA, S_TILT, S_ROLL_PITCH, S_YAW, S_RATE, S_STATE_BOUND,
 S_TERMINATE_CONTACT) = range(10)
N_SETTINGS = 10


def settings_vector(config) -> np.ndarray:
    """(10,) float64 scalars of an ``EnvConfig`` the compiled kernels read (distances [m], angles [rad])."""
    lim = config.limits
    v = np.zeros(N_SETTINGS)
    v[S_D_SAFE] = config.d_safe_m
    v[S_D_COM] = config.d_com_m
    v[S_CONTACT] = config.contact_radius_m
    v[S_ARENA] = config.arena_half_size_m
    v[S_TILT] = lim.tilt_crash_rad
    v[S_ROLL_PITCH] = lim.roll_pitch_rad
    v[S_YAW] = lim.yaw_rad
    v[S_RATE] = lim.rate_radps
    v[S_STATE_BOUND] = STATE_BOUND
    v[S_TERMINATE_CONTACT] = 1.0 if config.terminate_on_contact else 0.0
    return v


def weights_vector(weights) -> np.ndarray:
    """(8,) float64 weights of a ``RewardWeights`` in ``TERMS`` order."""
    return np.array([getattr(weights, name) for name in TERMS], dtype=np.float64)


# ---------------------------------------------------------------- compiled building blocks


@inner
def crash_reasons_nb(states, alive, settings, out):
    """Crash code per quad of one swarm: states (N, 12), alive (N,) bool -> out (N,) int64.

    Only quads in ``alive`` are checked (others get 0)."""
    n = states.shape[0]
    bound, tilt, arena = settings[S_STATE_BOUND], settings[S_TILT], settings[S_ARENA]
    for i in range(n):
        out[i] = R_NONE
        if not alive[i]:
            continue
        s = states[i]
        finite = True
        for j in range(STATE_DIM):
            if not abs(s[j]) <= bound:  # also catches NaN
                finite = False
        if not finite:
            out[i] = R_NON_FINITE
        elif abs(s[PHI]) > tilt or abs(s[THETA]) > tilt:
            out[i] = R_TILT
        elif abs(s[0]) > arena or abs(s[Y]) > arena or abs(s[Z]) > arena:
            out[i] = R_ARENA
    if settings[S_TERMINATE_CONTACT] != 0.0:
        radius = settings[S_CONTACT]
        for i in range(n):
            if not alive[i] or out[i] == R_NON_FINITE:
                continue
            for r in range(i + 1, n):
                if not alive[r] or out[r] == R_NON_FINITE:
                    continue
                dx, dy, dz = states[r, 0] - states[i, 0], states[r, Y] - states[i, Y], states[r, Z] - states[i, Z]
                if math.sqrt(dx * dx + dy * dy + dz * dz) < radius:
                    if out[i] == R_NONE:
                        out[i] = R_CONTACT
                    if out[r] == R_NONE:
                        out[r] = R_CONTACT


@njit(inline="always", **LEAF)
def pair_terms_nb(states, alive, reasons, adjacency, settings, raw, counts):
    """Collision (eq. 8) and communication (eq. 9) raw terms of one swarm.

    states (N, 12), alive (N,) bool, reasons (N,) crash codes, adjacency (N, N) bool;
    adds into raw (N, 8) columns T_COLLISION / T_COMMUNICATION and counts (N, 3) columns
    C_COLLISIONS / C_COMM_LOSSES. Pairs with a dead or blown-up quad are skipped."""
    n = states.shape[0]
    d_safe, d_com = settings[S_D_SAFE], settings[S_D_COM]
    for i in range(n):
        if not alive[i] or reasons[i] == R_NON_FINITE:
            continue
        for r in range(n):
            if r == i or not alive[r] or reasons[r] == R_NON_FINITE:
                continue
            dx, dy, dz = states[r, 0] - states[i, 0], states[r, Y] - states[i, Y], states[r, Z] - states[i, Z]
            d = math.sqrt(dx * dx + dy * dy + dz * dz)
            if d < d_safe:
                raw[i, T_COLLISION] += 1.0 + (d_safe - d) ** 2
                counts[i, C_COLLISIONS] += 1
            if adjacency[i, r] and d > d_com:
                raw[i, T_COMMUNICATION] += 1.0 + (d - d_com) ** 2
                counts[i, C_COMM_LOSSES] += 1


def team_reward(per_agent) -> np.ndarray:
    """Team total of per-agent values ``(..., N) -> (...)``: float64 additions left to right in agent
    order, so the single env, the Gymnasium team env and the vector env agree bit for bit on every
    Python version (``sum()`` of floats is compensated from Python 3.12 on)."""
    r = np.asarray(per_agent, dtype=np.float64)
    total = np.zeros(r.shape[:-1])
    for i in range(r.shape[-1]):
        total = total + r[..., i]
    return total


def violation_count(states: np.ndarray, limits) -> np.ndarray:
    """Table 2 state-constraint components violated, ``(...,)`` int in 0..6, for ``states (..., 12)``:
    ``|phi|, |theta| > roll_pitch_rad``, ``|psi| > yaw_rad``, each ``|rate| > rate_radps``
    (``limits``: ``params.Limits``). Numpy; ``violation_count_nb`` is its compiled twin."""
    s = np.asarray(states)
    return ((np.abs(s[..., [PHI, THETA]]) > limits.roll_pitch_rad).sum(-1)
            + (np.abs(s[..., PSI]) > limits.yaw_rad)
            + (np.abs(s[..., RATES]) > limits.rate_radps).sum(-1))


@njit(inline="always", **JIT)
def violation_count_nb(s, roll_pitch_rad, yaw_rad, rate_radps):
    """Compiled twin of ``violation_count`` for one state ``s (12,)``."""
    v = 0
    v += abs(s[PHI]) > roll_pitch_rad
    v += abs(s[THETA]) > roll_pitch_rad
    v += abs(s[PSI]) > yaw_rad
    v += abs(s[PHIDOT]) > rate_radps
    v += abs(s[THETADOT]) > rate_radps
    v += abs(s[PSIDOT]) > rate_radps
    return v


@njit(inline="always", **LEAF)
def agent_terms_nb(s, ref_pos, ref_vel, att_ref, action, prev_action, inv_half_range, settings, raw, counts):
    """Tracking, action-change and violation raw terms of one quad.

    s (12,) state, ref_pos / ref_vel / att_ref (3,), action / prev_action (A,),
    inv_half_range (A,) = 2 / (high - low); writes raw (8,) columns 0-3 and
    T_VIOLATION, and counts[C_VIOLATIONS]."""
    ep = (ref_pos[0] - s[X]) ** 2 + (ref_pos[1] - s[Y]) ** 2 + (ref_pos[2] - s[Z]) ** 2
    ev = (ref_vel[0] - s[XDOT]) ** 2 + (ref_vel[1] - s[YDOT]) ** 2 + (ref_vel[2] - s[ZDOT]) ** 2
    ea = (att_ref[0] - s[PHI]) ** 2 + (att_ref[1] - s[THETA]) ** 2 + (att_ref[2] - s[PSI]) ** 2
    du = 0.0
    for j in range(action.shape[0]):
        du += ((action[j] - prev_action[j]) * inv_half_range[j]) ** 2
    v = violation_count_nb(s, settings[S_ROLL_PITCH], settings[S_YAW], settings[S_RATE])
    raw[T_POSITION] = ep
    raw[T_VELOCITY] = ev
    raw[T_ATTITUDE] = ea
    raw[T_ACTION_CHANGE] = du
    raw[T_VIOLATION] = v
    counts[C_VIOLATIONS] = v


@inner
def reward_terms_nb(states, alive, reasons, ref_pos, ref_vel, att_ref, actions, prev_actions, inv_half_range,
                    adjacency, settings, weights, terms, counts):
    """Weighted reward terms of one swarm.

    states (N, 12); alive (N,) bool (live at the start of the step); reasons (N,)
    crash codes of this step; ref_pos, ref_vel, att_ref (N, 3); actions,
    prev_actions (N, A); weights (8,). Writes terms (N, 8) (each <= 0, zero for
    dead quads) and counts (N, 3) int64."""
    n = states.shape[0]
    terms[:] = 0.0
    counts[:] = 0
    pair_terms_nb(states, alive, reasons, adjacency, settings, terms, counts)
    for i in range(n):
        if not alive[i]:
            continue
        if reasons[i] != R_NON_FINITE:
            agent_terms_nb(states[i], ref_pos[i], ref_vel[i], att_ref[i], actions[i], prev_actions[i],
                           inv_half_range, settings, terms[i], counts[i])
        if reasons[i] != R_NONE:
            terms[i, T_CRASH] = 1.0
        for t in range(N_TERMS):
            v = 0.0 - weights[t] * terms[i, t]  # 0.0 - 0.0 keeps +0.0
            terms[i, t] = v if math.isfinite(v) else -1.0e300  # unreachable with finite inputs


@njit(**JIT)
def _evaluate_kernel(states, alive, ref_pos, ref_vel, att_ref, actions, prev_actions, inv_half_range, adjacency,
                     settings, weights, terms, counts, reasons):
    for b in range(states.shape[0]):
        crash_reasons_nb(states[b], alive[b], settings, reasons[b])
        reward_terms_nb(states[b], alive[b], reasons[b], ref_pos[b], ref_vel[b], att_ref[b], actions[b],
                        prev_actions[b], inv_half_range, adjacency, settings, weights, terms[b], counts[b])


# ---------------------------------------------------------------- batched front end


def evaluate(
    config,
    states: np.ndarray,
    ref_pos: np.ndarray,
    ref_vel: np.ndarray,
    att_ref: np.ndarray,
    actions: np.ndarray,
    prev_actions: np.ndarray,
    action_low: np.ndarray,
    action_high: np.ndarray,
    alive: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Reward terms, counts and crash codes for ``(..., N)`` swarms of an ``EnvConfig``.

    Args:
        states: (..., N, 12) states after the step [m, m/s, rad, rad/s].
        ref_pos, ref_vel, att_ref: (..., N, 3) per-agent references at the same time.
        actions, prev_actions: (..., N, A) clipped actions of this and the previous step.
        action_low, action_high: (A,) action bounds (for the normalization).
        alive: (..., N) bool, quads live at the start of the step (default all).
    Returns:
        ``{"reward_terms": (..., N, 8), "reward": (..., N), "counts": (..., N, 3) int,
        "crash_reason": (..., N) int}``; term order ``TERMS``, count order ``COUNTS``,
        codes ``CRASH_REASONS``.
    """
    states = np.asarray(states, dtype=np.float64)
    batch, n = states.shape[:-2], states.shape[-2]
    a_dim = np.shape(actions)[-1]

    def flat(x, width):
        x = np.broadcast_to(np.asarray(x, dtype=np.float64), batch + (n, width))
        return np.ascontiguousarray(x).reshape(-1, n, width)

    m = int(np.prod(batch))
    alive_ = np.ones(batch + (n,), bool) if alive is None else np.asarray(alive, bool)
    alive_ = np.ascontiguousarray(np.broadcast_to(alive_, batch + (n,))).reshape(m, n)
    low, high = np.asarray(action_low, np.float64), np.asarray(action_high, np.float64)
    terms = np.zeros((m, n, N_TERMS))
    counts = np.zeros((m, n, len(COUNTS)), dtype=np.int64)
    reasons = np.zeros((m, n), dtype=np.int64)
    _evaluate_kernel(
        flat(states, STATE_DIM), alive_, flat(ref_pos, 3), flat(ref_vel, 3), flat(att_ref, 3), flat(actions, a_dim),
        flat(prev_actions, a_dim), 2.0 / (high - low), np.ascontiguousarray(config.formation.adjacency),
        settings_vector(config), weights_vector(config.rewards), terms, counts, reasons,
    )
    terms = terms.reshape(batch + (n, N_TERMS))
    return {
        "reward_terms": terms,
        "reward": terms.sum(-1),
        "counts": counts.reshape(batch + (n, len(COUNTS))),
        "crash_reason": reasons.reshape(batch + (n,)),
    }
