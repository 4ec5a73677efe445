"""The compiled kernels of ``core.SwarmCore`` and the bundles they take.

One entry point, ``core_kernel``, steps, observes or resets a range of swarms (one wrapper and one
machine-code module to compile for the three, per action mode); ``step_parallel`` runs it over the
swarms in parallel for large batches (compiled only when such a batch steps). The action mode's
physics is chosen at compile time (``PHYSICS``), so a kernel holds only the attitude loop or only
the zero-order hold. ``core`` documents what a step does.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, prange

from . import rewards
from .attitude import closed_loop_quad_nb
from .disturbances import initial_gust_nb, realize_nb
from .dynamics import zoh_quad_nb
from .jit import JIT, LEAF
from .observations import write_obs_nb
from .state import Y, Z


class Consts(NamedTuple):
    """Everything a step needs that does not change (one bundle for the kernels)."""

    translational: bool
    low: np.ndarray  # (A,) action box
    high: np.ndarray
    plant: np.ndarray  # packed plant parameters (params.pack)
    nominal: np.ndarray  # packed nominal parameters (attitude loop)
    gains: np.ndarray  # AttitudeGains.vector()
    psi_ref: float
    u_low: np.ndarray  # (4,) Table 2 input limits
    u_high: np.ndarray
    h: float  # physics substep [s]
    n_sub: int
    n_steps: int
    table: np.ndarray  # (n_steps + H + 1, 12) reference table
    offsets: np.ndarray  # (N, 3)
    leader: int
    adjacency: np.ndarray  # (N, N) bool
    inv_half_range: np.ndarray  # (A,)
    settings: np.ndarray  # rewards.settings_vector
    weights: np.ndarray  # rewards.weights_vector
    obs_starts: np.ndarray  # (13,) layout offsets
    bound: float
    hover: np.ndarray  # (A,) the previous action after reset
    init_pos: np.ndarray  # (N, 3) formation start [m]
    spread_std: float  # initial-position spread [m]
    # the fields of disturbances.DisturbanceSpec, flat (numba's parallel loops take no nested tuples)
    scale: np.ndarray
    wind_mean: np.ndarray
    gust_std: float
    gust_decay: float
    gust_kick: float
    noisy: bool
    gusty: bool


class Swarms(NamedTuple):
    """The mutable simulator state (arrays updated in place by the kernels)."""

    states: np.ndarray  # (M, N, 12)
    step_count: np.ndarray  # (M,)
    alive: np.ndarray  # (M, N)
    prev_actions: np.ndarray  # (M, N, A)
    keys: np.ndarray  # (M,) uint64 episode keys
    gust: np.ndarray  # (M, 3) gust at the current substep [m/s]


class Outputs(NamedTuple):
    """Fresh per-step arrays (``SwarmCore.step`` returns them as a dict)."""

    obs: np.ndarray
    rewards: np.ndarray
    reward_terms: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    counts: np.ndarray
    crash_reason: np.ndarray
    ref_position: np.ndarray
    path_position: np.ndarray
    attitude_ref: np.ndarray
    preview_position: np.ndarray
    alive_out: np.ndarray
    clipped: np.ndarray  # (M, N) bool: an action component was clipped
    actions: np.ndarray  # (M, N, A) the clipped actions (previous ones for done quads)
    applied: np.ndarray  # (M, N, 4)


@njit(inline="always", **LEAF)
def _post_swarm_nb(m, c, sw, out, evaluate, ref_vel, ref_acc):
    """Bookkeeping of swarm m after its physics (``evaluate``) or for a bare observation.

    When evaluating: advance ``step_count``, crash codes, termination / truncation,
    reward terms and their sum. Always: the new alive mask, references, observations.
    ``ref_vel (N, 3)``, ``ref_acc (3,)``: scratch (a leaf allocates nothing, ``jit.LEAF``)."""
    states, alive, table = sw.states[m], sw.alive[m], c.table
    n, h = states.shape[0], out.preview_position.shape[2]
    reasons = out.crash_reason[m]
    if evaluate:
        sw.step_count[m] += 1
        rewards.crash_reasons_nb(states, alive, c.settings, reasons)
    else:
        reasons[:] = 0
    # min / max written out as numba computes them (``min(a, b)``: ``b if b < a else a``; ``max``: ``b if b > a
    # else a``; NaN kept alike): the same bits without compiling numba's min and max as functions of their own
    last = table.shape[0] - 1 - h
    k = last if last < sw.step_count[m] else sw.step_count[m]
    time_up = evaluate and sw.step_count[m] >= c.n_steps
    for i in range(n):
        ok = alive[i] and reasons[i] == 0
        out.terminated[m, i] = alive[i] and reasons[i] != 0
        out.truncated[m, i] = ok and time_up
        out.alive_out[m, i] = ok and not time_up
    ld = c.leader
    lead_ok = alive[ld] and reasons[ld] == 0
    for cc in range(3):
        ref_vel[:, cc] = table[k, 3 + cc]
        ref_acc[cc] = table[k, 6 + cc]
    trace = (states[ld, 0], states[ld, Y], states[ld, Z]) if lead_ok else (table[k, 0], table[k, 1], table[k, 2])
    ref_pos, preview = out.ref_position[m], out.preview_position[m]
    for i in range(n):
        for cc in range(3):
            now = table[k, cc]
            out.path_position[m, i, cc] = now + c.offsets[i, cc]
            out.attitude_ref[m, i, cc] = table[k, 9 + cc]
            if i == ld:
                ref_pos[i, cc] = now
                for j in range(h):
                    preview[i, j, cc] = table[k + 1 + j, cc]
            else:
                base = trace[cc] + c.offsets[i, cc]
                ref_pos[i, cc] = base
                for j in range(h):
                    preview[i, j, cc] = base + (table[k + 1 + j, cc] - now)
    terms = out.reward_terms[m]
    if evaluate:
        rewards.reward_terms_nb(states, alive, reasons, ref_pos, ref_vel, out.attitude_ref[m], out.actions[m],
                                sw.prev_actions[m], c.inv_half_range, c.adjacency, c.settings, c.weights, terms,
                                out.counts[m])
    else:
        terms[:, :] = 0.0
        out.counts[m, :, :] = 0
    for i in range(n):
        total = 0.0
        for t in range(terms.shape[1]):
            total += terms[i, t]
        out.rewards[m, i] = total
    steps_left = c.n_steps - sw.step_count[m]
    time_left = (0 if 0 > steps_left else steps_left) / c.n_steps
    d_com = c.settings[rewards.S_D_COM]
    for i in range(n):
        write_obs_nb(states, i, ref_pos[i], ref_vel[i], ref_acc, preview[i], out.attitude_ref[m, i], c.offsets, ld,
                     d_com, time_left, c.obs_starts, c.bound, out.obs[m, i])


@njit(inline="always", **JIT)
def _step_scratch(c, n):
    """Scratch of one swarm's step: wind ``(n_sub, 3)``, noise ``(N, n_sub, 6)``, ``ref_vel``, ``ref_acc``."""
    return np.empty((c.n_sub, 3)), np.empty((n, c.n_sub if c.noisy else 0, 6)), np.empty((n, 3)), np.empty(3)


PHYSICS = {True: (True, None), False: (None, True)}
"""``(loop, hold)`` of the kernels by ``translational``: attitude loop or zero-order hold."""

OP_STEP, OP_OBSERVE, OP_RESET = 0, 1, 2
"""What ``core_kernel`` does."""

ONE_MODE_SECONDS = 7.0
"""Rough first-compile time of one action mode's kernels on a small machine (the announcement's)."""


@njit(inline="always", **LEAF)
def _reset_nb(c, sw, mask, spread, lo, hi):
    """New episodes for the swarms in mask: start states (spread (M, N, 3) standard normals), gust, counters."""
    for m in range(lo, hi):
        if not mask[m]:
            continue
        sw.states[m, :, :] = 0.0
        for i in range(sw.states.shape[1]):
            sw.states[m, i, 0] = c.init_pos[i, 0] + spread[m, i, 0] * c.spread_std
            sw.states[m, i, Y] = c.init_pos[i, 1] + spread[m, i, 1] * c.spread_std
            sw.states[m, i, Z] = c.init_pos[i, 2] + spread[m, i, 2] * c.spread_std
            for j in range(c.hover.shape[0]):  # not a slice assignment: its shape check compiles error formatting
                sw.prev_actions[m, i, j] = c.hover[j]
        initial_gust_nb(sw.keys[m], c.gust_std, c.gusty, sw.gust[m])
        sw.step_count[m] = 0
        sw.alive[m, :] = True


@njit(**LEAF)
def core_kernel(op, c, sw, data, mask, out, scratch, loop, hold, lo, hi):
    """Swarms ``lo .. hi - 1``: step (``data``: the actions; those of live quads are finite), observe (the
    swarms in ``mask``) or reset (those in ``mask``; ``data``: the spread). One compiled entry point for the
    three (one wrapper and one machine-code module). ``scratch``: ``_step_scratch``'s arrays, from the
    caller (a leaf allocates nothing). ``loop, hold``: ``PHYSICS[translational]``, exactly one of them
    None: numba compiles only the other's branch (the attitude loop or the zero-order hold)."""
    if op == OP_RESET:
        _reset_nb(c, sw, mask, data, lo, hi)
        return
    evaluate = op == OP_STEP
    wind, noise, ref_vel, ref_acc = scratch
    n, a = data.shape[1], data.shape[2]
    for m in range(lo, hi):
        if not (evaluate or mask[m]):
            continue
        alive = sw.alive[m]
        active = n < 0  # False, typed as a plain bool (a literal would compile _post_swarm_nb's callees twice)
        if evaluate:
            for i in range(n):
                out.clipped[m, i] = False
                active = active or alive[i]
                for j in range(a):
                    if not alive[i]:
                        out.actions[m, i, j] = sw.prev_actions[m, i, j]
                        continue
                    x = data[m, i, j]
                    lo, hi = c.low[j], c.high[j]
                    v = lo if lo > x else x  # min(max(x, lo), hi) as numba computes it (see _post_swarm_nb)
                    v = hi if hi < v else v
                    out.actions[m, i, j] = v
                    if v != x:
                        out.clipped[m, i] = True
            out.applied[m, :, :] = 0.0
        if active:  # a swarm with every quad done is frozen: no draws, no time
            realize_nb(sw.keys[m], sw.step_count[m] * c.n_sub, c.n_sub, n, c.scale, c.wind_mean, c.gust_decay,
                       c.gust_kick, c.noisy, c.gusty, sw.gust[m], wind, noise)
            for i in range(n):
                if not alive[i]:
                    continue
                s = sw.states[m, i]
                if loop is not None:
                    closed_loop_quad_nb(s, out.actions[m, i], c.psi_ref, c.gains, c.plant, c.nominal, c.u_low,
                                        c.u_high, wind, noise[i], c.h, c.n_sub, s, out.applied[m, i])
                if hold is not None:
                    zoh_quad_nb(s, out.actions[m, i], c.plant, wind, noise[i], c.h, c.n_sub, s)
                    for j in range(a):
                        out.applied[m, i, j] = out.actions[m, i, j]
        _post_swarm_nb(m, c, sw, out, active, ref_vel, ref_acc)
        if evaluate:
            for i in range(n):
                for j in range(a):
                    sw.prev_actions[m, i, j] = out.actions[m, i, j]


def callee_specs(mode: str = "thrust_torque") -> list[tuple]:
    """``[(dispatcher, example arguments)]`` of the compiled functions ``core_kernel`` calls in action mode
    ``mode``, with the exact types it passes them, in the order its compile starts them, a function before
    those it calls (the disturbances, the action mode's physics and the RK4 pieces under it, the crash
    predicates, the reward terms, the observations), for ``warmup.compile_callees_in_background``. Builds
    arrays only (compiles nothing); a test checks these are the specializations the kernel compiles."""
    from . import dynamics
    from .attitude import closed_loop_quad_nb

    translational = mode == "translational"
    f, i, b, u = np.zeros, np.int64(0), np.bool_(False), np.uint64(0)
    v, m, t = f(1), f((1, 1)), f((1, 1, 1))
    z = 0.0
    s12 = (z,) * 12
    ints, flags = f(1, np.int64), f(1, np.bool_)
    physics = ([(closed_loop_quad_nb, (v, v, z, v, v, v, v, v, m, m, z, i, v, v))] if translational else
               [(dynamics.zoh_quad_nb, (v, v, v, m, m, z, i, v))])
    return [
        (initial_gust_nb, (u, z, b, v)),
        (realize_nb, (u, i, i, i, v, v, z, z, b, b, v, m, t)),
        *physics,
        (dynamics.load12_nb, (v,)),
        (dynamics.gyro_speed_nb, (z, z, z, z, v)),
        (dynamics.rk4_12_nb, (s12, z, z, z, z, z, v, z, z, z, z)),
        (dynamics.add_noise12_nb, (s12, m, i)),
        (dynamics.store12_nb, (s12, v)),
        (rewards.crash_reasons_nb, (m, flags, v, ints)),
        (rewards.reward_terms_nb, (m, flags, ints, m, m, m, m, m, v, f((1, 1), np.bool_), v, v, m,
                                   f((1, 1), np.int64))),
        (write_obs_nb, (m, i, v, v, v, m, v, m, i, z, z, ints, z, f(1, np.float32))),
    ]


@njit(parallel=True, **JIT)
def step_parallel(op, c, sw, data, mask, out, scratch, loop, hold, lo, hi):
    """``core_kernel`` with the swarms in parallel, one at a time per thread (each with its own scratch)."""
    for m in prange(lo, hi):
        work = _step_scratch(c, sw.states.shape[1])
        core_kernel(op, c, sw, data, mask, out, work, loop, hold, m, m + 1)
