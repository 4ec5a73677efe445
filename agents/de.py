"""Batched adaptive differential evolution (paper section 5, Table 3; see the Design notes, docs/design.md).

``minimize`` minimizes ``n_problems`` independent box-constrained problems in one
call. Every array carries the problem index first: population ``(n_problems, NP, D)``,
costs ``(n_problems, NP)``. The cost callback sees the whole batch at once, so the
MPC evaluates all agents' candidates in one (compiled) call per generation.

One generation (Steps 4-7 of the paper), per problem and per individual ``i``:

1. **Mutation** (eq. 30 and the pool below): a mutant ``v_i`` from donors
   ``r1..r5``, drawn uniformly, distinct from each other and from ``i``; ``x_b``
   is the best at the start of the generation (all trials of a generation are
   made before any selection, as the batched cost call requires).
2. **Binomial recombination** (eq. 31): component ``j`` comes from the mutant
   when ``u_j < CR`` or ``j == j_rand`` (so at least one does), else from ``x_i``
   (``u_j`` has 16-bit resolution: four per 64-bit draw).
   Components that leave the box are **reinitialised uniformly between the parent
   and the violated bound** (``low + u (x_i - low)``), so trials stay inside the
   box without piling up on it.
3. **One-to-one selection** (eq. 32): the trial replaces its parent when its
   cost is ``<=`` the parent's. NaN costs (initial or trial) are treated as ``+inf``.
4. **Elitism** (Step 6): the best individual recorded at the start of the
   generation replaces the worst of the new generation. Greedy selection keeps
   the best anyway, so this acts only when the recorded best was displaced by
   its own (better) trial: the old best then survives in place of the worst.
   (Re-inserting a best that is still present would only add a duplicate and
   shrink the difference vectors.)

Strategies. ``"rand1bin"`` is plain DE/rand/1/bin with fixed ``F`` and ``CR``.
``"adaptive"`` is a ZEPDE-style scheme (Fan & Yan, IEEE T. Cybern. 46(1), 2016),
with our own constants since the paper gives none:

- strategy pool: rand/1 ``x_r1 + F (x_r2 - x_r3)``; best/1 ``x_b + F (x_r1 - x_r2)``;
  current-to-best/1 ``x_i + F (x_b - x_i) + F (x_r1 - x_r2)``;
  rand/2 ``x_r1 + F (x_r2 - x_r3) + F (x_r4 - x_r5)``;
- parameter zones: F in [0.1, 1] split into ``N_F_ZONES = 3`` equal bands, CR in
  [0, 1] into ``N_CR_ZONES = 3``, giving a 3 x 3 grid of 9 zones (zone ``z`` has
  F band ``z // 3`` and CR band ``z % 3``);
- each individual draws a strategy and a zone by two roulette wheels, then F and
  CR uniformly inside its zone;
- the wheels are SaDE-style: the weight of a strategy (zone) is its success rate
  over a sliding window of the last ``LEARNING_PERIOD = 10`` generations, with a
  Laplace prior, ``(n_success + 1) / (n_tried + 2)``, so an arm that was not tried
  in the window keeps weight 1/2 and is never starved. A success is a trial
  strictly better than its parent. The first generation's wheels are uniform.

All adaptation state is per problem: each problem adapts independently.

Randomness and speed. The generation kernels are compiled with numba; the Python
loop runs over generations only, one kernel call before and one after each cost
call (``trials_nb``, ``select_nb``). A cost with a compiled kernel can run the whole
loop in one compiled call instead (``evolve``, see :func:`minimize`): a numba
function cannot take another as an argument and stay in the on-disk cache, so
such a cost writes its own five-line loop around the two kernels.

Random numbers come from a SplitMix64 stream per problem, seeded from the
passed ``Generator`` (``n_problems`` uint64 draws per call, nothing else). Hence:
same generator state -> bit-identical result; no global RNG is touched; and a
batched call returns exactly what calling ``minimize`` on each problem in turn
(with the same generator) returns, while one problem's result never depends on
the others.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from quad_formation_env.jit import JIT, LEAF, inner

__all__ = ["DEConfig", "DEResult", "DEState", "minimize", "trials_nb", "select_nb", "STRATEGIES", "LEARNING_PERIOD",
           "N_F_ZONES", "N_CR_ZONES"]

STRATEGIES = ("adaptive", "rand1bin")
N_MUTATIONS = 4  # rand/1, best/1, current-to-best/1, rand/2
LEARNING_PERIOD = 10  # generations in the success window of the roulette wheels
F_MIN, F_MAX = 0.1, 1.0
N_F_ZONES = 3
N_CR_ZONES = 3
N_ZONES = N_F_ZONES * N_CR_ZONES

_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S11, _S16, _S27, _S30, _S31 = (np.uint64(k) for k in (11, 16, 27, 30, 31))
_MASK16 = np.uint64(0xFFFF)
_INV_2_53 = 1.0 / 9007199254740992.0


@dataclass(frozen=True)
class DEConfig:
    """Settings of :func:`minimize`; defaults follow the paper's Table 3."""

    pop_size: int = 50
    """NP, individuals per problem (Table 3: 50). At least 6 for "adaptive" (rand/2), 4 for "rand1bin"."""
    generations: int = 50
    """NC, generations after the initial population (Table 3: 50)."""
    strategy: str = "adaptive"
    """"adaptive" (ZEPDE-style, see the module docstring) or "rand1bin" (DE/rand/1/bin, fixed F and CR)."""
    f: float = 0.5
    """Mutation factor F of "rand1bin", in (0, 2]."""
    cr: float = 0.9
    """Crossover rate CR of "rand1bin", in [0, 1]."""
    tol: float | None = None
    """Stop early once every problem has ``max(costs) - min(costs) < tol * (1 + |best|)``; None: never."""
    elitism: bool = True
    """Step 6: the best individual recorded at the start of a generation replaces the worst of the new one."""

    def __post_init__(self) -> None:
        if self.strategy not in STRATEGIES:
            raise ValueError(f"DEConfig.strategy must be one of {STRATEGIES}, got {self.strategy!r}")
        min_pop = 6 if self.strategy == "adaptive" else 4  # i and 5 (3) distinct donors
        if int(self.pop_size) != self.pop_size or self.pop_size < min_pop:
            raise ValueError(f"DEConfig.pop_size must be an integer >= {min_pop} for {self.strategy}: {self.pop_size}")
        if int(self.generations) != self.generations or self.generations < 0:
            raise ValueError(f"DEConfig.generations must be an integer >= 0, got {self.generations}")
        if not 0.0 < self.f <= 2.0:
            raise ValueError(f"DEConfig.f must lie in (0, 2], got {self.f}")
        if not 0.0 <= self.cr <= 1.0:
            raise ValueError(f"DEConfig.cr must lie in [0, 1], got {self.cr}")
        if self.tol is not None and not self.tol > 0.0:
            raise ValueError(f"DEConfig.tol must be None or > 0, got {self.tol}")


@dataclass
class DEResult:
    """Outcome of :func:`minimize`, one row per problem."""

    x: np.ndarray
    """(n_problems, D) best individual of each problem."""
    cost: np.ndarray
    """(n_problems,) its cost."""
    population: np.ndarray
    """(n_problems, NP, D) final population."""
    costs: np.ndarray
    """(n_problems, NP) final costs (NaN reported by the callback appears as +inf)."""
    generations: int
    """Generations run (fewer than ``config.generations`` when ``tol`` stopped early)."""
    n_evaluations: int
    """Cost evaluations per problem, ``NP * (generations + 1)``."""
    history: np.ndarray
    """(generations + 1, n_problems) best cost after the initial population and after each generation."""


# ---------------------------------------------------------------- compiled kernels


@njit(**LEAF)
def _raw(s):
    """SplitMix64: advance the state ``s`` (uint64); return (new state, 64 random bits)."""
    s = s + _GAMMA
    z = (s ^ (s >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    return s, z ^ (z >> _S31)


@inner
def _uniform(s):
    """(new state, U[0, 1) double with 53 random bits)."""
    s, z = _raw(s)
    return s, np.int64(z >> _S11) * _INV_2_53


@inner
def _donor(s, n, e0, e1, e2, e3, e4):
    """(new state, uniform index in [0, n) different from e0..e4), by rejection; repeat an ``e`` for unused slots."""
    while True:
        s, u = _uniform(s)
        r = int(u * n)
        if r != e0 and r != e1 and r != e2 and r != e3 and r != e4:
            return s, r


@inner
def _roulette(s, cum, p):
    """(new state, arm drawn with probabilities proportional to the increments of ``cum[p] (K,)``)."""
    n_arms = cum.shape[1]
    s, u = _uniform(s)
    u *= cum[p, n_arms - 1]
    k = 0
    for a in range(n_arms - 1):
        k += u >= cum[p, a]
    return s, k


@njit(inline="always", **LEAF)
def _arg_extreme(a, p, largest):
    """First index of the minimum (or maximum) of row ``a[p]`` (costs are never NaN here)."""
    k = 0
    for i in range(1, a.shape[1]):
        if (a[p, i] > a[p, k]) if largest else (a[p, i] < a[p, k]):
            k = i
    return k


@njit(**LEAF)
def _init_population(pop, low, high, state):
    """Fill ``pop (P, NP, D)`` uniformly in the box ``low, high (P, D)``."""
    n_prob, n_pop, dim = pop.shape
    for p in range(n_prob):
        s = state[p]
        for i in range(n_pop):
            for j in range(dim):
                s, u = _uniform(s)
                pop[p, i, j] = low[p, j] + u * (high[p, j] - low[p, j])
        state[p] = s


@inner
def _make_trials(pop, costs, low, high, cum_mut, cum_zone, adaptive, f_fixed, cr_fixed, state, trial, mut, zone):
    """Mutation (eq. 30 / pool) and recombination (eq. 31) into ``trial (P, NP, D)``.

    Writes each individual's mutation index and zone into ``mut, zone (P, NP)``.
    """
    n_prob, n_pop, dim = pop.shape
    f_width = (F_MAX - F_MIN) / N_F_ZONES
    cr_width = 1.0 / N_CR_ZONES
    for p in range(n_prob):
        b = _arg_extreme(costs, p, False)
        s = state[p]
        for i in range(n_pop):
            m, z, f, cr = 0, 0, f_fixed, cr_fixed
            if adaptive:
                s, m = _roulette(s, cum_mut, p)
                s, z = _roulette(s, cum_zone, p)
                s, u = _uniform(s)
                f = F_MIN + (z // N_CR_ZONES + u) * f_width
                s, u = _uniform(s)
                cr = (z % N_CR_ZONES + u) * cr_width
            mut[p, i] = m
            zone[p, i] = z
            s, r1 = _donor(s, n_pop, i, i, i, i, i)
            s, r2 = _donor(s, n_pop, i, r1, i, i, i)
            if m == 0:  # rand/1: v = x_r1 + F (x_r2 - x_r3)
                base, a, c, d = r1, r2, i, i
                s, e = _donor(s, n_pop, i, r1, r2, i, i)
            elif m == 1:  # best/1: v = x_b + F (x_r1 - x_r2)
                base, a, e, c, d = b, r1, r2, i, i
            elif m == 2:  # current-to-best/1: v = x_i + F (x_b - x_i) + F (x_r1 - x_r2)
                base, a, e, c, d = i, b, i, r1, r2
            else:  # rand/2: v = x_r1 + F (x_r2 - x_r3) + F (x_r4 - x_r5)
                base, a = r1, r2
                s, e = _donor(s, n_pop, i, r1, r2, i, i)
                s, c = _donor(s, n_pop, i, r1, r2, e, i)
                s, d = _donor(s, n_pop, i, r1, r2, e, c)
            s, u = _uniform(s)
            j_rand = int(u * dim)
            cr_bits = cr * 65536.0
            bits = np.uint64(0)
            for j in range(dim):
                if j % 4 == 0:
                    s, bits = _raw(s)
                take = j == j_rand or np.float64(bits & _MASK16) < cr_bits
                bits >>= _S16
                x = pop[p, i, j]
                v = pop[p, base, j] + f * ((pop[p, a, j] - pop[p, e, j]) + (pop[p, c, j] - pop[p, d, j]))
                if take and v < low[p, j]:
                    s, u = _uniform(s)
                    v = low[p, j] + u * (x - low[p, j])
                elif take and v > high[p, j]:
                    s, u = _uniform(s)
                    v = high[p, j] - u * (high[p, j] - x)
                trial[p, i, j] = v if take else x
        state[p] = s


@inner
def _select(pop, costs, trial, trial_costs, mut, zone, win_mut, win_zone, slot, adaptive, elitism, tol,
            cum_mut, cum_zone, best_row, b_x):
    """Selection (eq. 32), elitism (Step 6), roulette update; returns True when ``tol`` is met everywhere.

    ``win_mut (L, P, K, 2)``, ``win_zone (L, P, Z, 2)``: per-generation (successes, tries)
    ring buffers; row ``slot`` is overwritten. ``cum_*`` get the next generation's
    cumulative roulette weights; ``best_row (P,)`` the best cost per problem; ``b_x (D,)`` scratch.
    """
    n_prob, n_pop, dim = pop.shape
    converged = True
    for p in range(n_prob):
        b = _arg_extreme(costs, p, False)
        b_cost = costs[p, b]
        b_replaced = False
        for k in range(win_mut.shape[2]):
            win_mut[slot, p, k, 0] = win_mut[slot, p, k, 1] = 0
        for k in range(win_zone.shape[2]):
            win_zone[slot, p, k, 0] = win_zone[slot, p, k, 1] = 0
        for i in range(n_pop):
            c = trial_costs[p, i]
            if c != c:
                c = np.inf
            parent = costs[p, i]
            success = 1 if c < parent else 0
            win_mut[slot, p, mut[p, i], 0] += success
            win_mut[slot, p, mut[p, i], 1] += 1
            win_zone[slot, p, zone[p, i], 0] += success
            win_zone[slot, p, zone[p, i], 1] += 1
            if c <= parent:
                if i == b:
                    b_replaced = True
                    for j in range(dim):
                        b_x[j] = pop[p, i, j]
                costs[p, i] = c
                for j in range(dim):
                    pop[p, i, j] = trial[p, i, j]
        if elitism and b_replaced:
            w = _arg_extreme(costs, p, True)
            if costs[p, w] > b_cost:
                costs[p, w] = b_cost
                for j in range(dim):
                    pop[p, w, j] = b_x[j]
        lo = costs[p, _arg_extreme(costs, p, False)]
        best_row[p] = lo
        if not costs[p, _arg_extreme(costs, p, True)] - lo < tol * (1.0 + abs(lo)):
            converged = False
        if adaptive:
            _wheel(win_mut, p, cum_mut)
            _wheel(win_zone, p, cum_zone)
    return converged


@inner
def _wheel(window, p, cum):
    """Cumulative roulette weights ``cum[p] (K,)`` from the (successes, tries) window ``window[:, p] (L, K, 2)``."""
    total = 0.0
    for k in range(cum.shape[1]):
        succ = tried = 0.0
        for g in range(window.shape[0]):
            succ += window[g, p, k, 0]
            tried += window[g, p, k, 1]
        total += (succ + 1.0) / (tried + 2.0)
        cum[p, k] = total


class DEState(NamedTuple):
    """Everything one ``minimize`` call carries between generations (arrays updated in place).

    ``pop (P, NP, D)``, ``costs (P, NP)`` (NaN already +inf), the box ``low, high (P, D)``, the
    roulette wheels ``cum_mut (P, K)``, ``cum_zone (P, Z)`` and their windows ``win_mut (L, P, K, 2)``,
    ``win_zone (L, P, Z, 2)``, each individual's ``mut, zone (P, NP)``, the SplitMix64 states
    ``rng (P,)``, ``history (NC + 1, P)`` and the scalar settings."""

    pop: np.ndarray
    costs: np.ndarray
    low: np.ndarray
    high: np.ndarray
    cum_mut: np.ndarray
    cum_zone: np.ndarray
    win_mut: np.ndarray
    win_zone: np.ndarray
    mut: np.ndarray
    zone: np.ndarray
    rng: np.ndarray
    history: np.ndarray
    adaptive: bool
    elitism: bool
    f: float
    cr: float
    tol: float


def new_state(pop: np.ndarray, costs: np.ndarray, low: np.ndarray, high: np.ndarray, rng_state: np.ndarray,
              history: np.ndarray, config: DEConfig) -> DEState:
    """The ``DEState`` of a run: the population and its costs, the box, the SplitMix64 states
    ``(P,)`` uint64, the ``history`` rows and fresh roulette wheels (uniform) and windows."""
    n_prob, n_pop = costs.shape
    return DEState(
        pop, costs, low, high, np.tile(np.arange(1.0, N_MUTATIONS + 1.0), (n_prob, 1)),
        np.tile(np.arange(1.0, N_ZONES + 1.0), (n_prob, 1)),
        np.zeros((LEARNING_PERIOD, n_prob, N_MUTATIONS, 2), dtype=np.int64),
        np.zeros((LEARNING_PERIOD, n_prob, N_ZONES, 2), dtype=np.int64), np.zeros((n_prob, n_pop), dtype=np.int64),
        np.zeros((n_prob, n_pop), dtype=np.int64), rng_state, history, config.strategy == "adaptive",
        bool(config.elitism), float(config.f), float(config.cr), -np.inf if config.tol is None else float(config.tol))


@njit(inline="always", **JIT)
def trials_nb(st, trial):
    """Steps 4-5 of one generation: the trials ``trial (P, NP, D)`` of the population ``st.pop``."""
    _make_trials(st.pop, st.costs, st.low, st.high, st.cum_mut, st.cum_zone, st.adaptive, st.f, st.cr, st.rng,
                 trial, st.mut, st.zone)


@njit(inline="always", **JIT)
def select_nb(st, trial, trial_costs, g):
    """Steps 6-7 closing generation ``g`` (1-based) with the trials' costs; True: ``tol`` met everywhere."""
    return _select(st.pop, st.costs, trial, trial_costs, st.mut, st.zone, st.win_mut, st.win_zone,
                   g % LEARNING_PERIOD, st.adaptive, st.elitism, st.tol, st.cum_mut, st.cum_zone, st.history[g],
                   np.empty(st.pop.shape[2]))


# ---------------------------------------------------------------- public API


def _as_bounds(low, high, n_problems: int | None) -> tuple[np.ndarray, np.ndarray]:
    """Validate and broadcast the box to ``(n_problems, D)`` float64 C arrays."""
    low, high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
    if low.shape != high.shape or low.ndim not in (1, 2) or low.shape[-1] == 0:
        raise ValueError(f"low, high must have shape (D,) or (n_problems, D), D >= 1; got {low.shape}, {high.shape}")
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
        raise ValueError("low and high must be finite (no NaN or inf); a DE needs a bounded box")
    if np.any(low >= high):
        bad = np.argwhere(low >= high)[0]
        raise ValueError(f"low must be < high everywhere; violated at index {tuple(int(k) for k in bad)}: "
                         f"low={low[tuple(bad)]}, high={high[tuple(bad)]}")
    if low.ndim == 2:
        if n_problems is not None and n_problems != low.shape[0]:
            raise ValueError(f"bounds have {low.shape[0]} rows but n_problems={n_problems}")
        return low.copy(order="C"), high.copy(order="C")  # writable C arrays: one compiled signature
    shape = (1 if n_problems is None else n_problems, low.size)
    return np.broadcast_to(low, shape).copy(), np.broadcast_to(high, shape).copy()


def minimize(
    cost: Callable[[np.ndarray], np.ndarray],
    low,
    high,
    rng: np.random.Generator,
    config: DEConfig = DEConfig(),
    init: np.ndarray | None = None,
    n_problems: int | None = None,
) -> DEResult:
    """Minimize ``n_problems`` independent problems by differential evolution, in one batch.

    Args:
        cost: vectorized cost, ``cost(pop (n_problems, NP, D) float64) -> (n_problems, NP)``.
            Row ``p`` of the result must depend only on row ``p`` of the input. NaN means
            infeasible (+inf). The array passed is fresh each call; do not modify it. A cost
            may also offer ``evolve(state: DEState, generations) -> generations run``: the
            whole loop below in compiled code (``trials_nb``, its own cost, ``select_nb``, until
            ``select_nb`` says converged), which must return exactly what the loop returns
            (``agents.mpc.cost.SubsystemCost`` does for the nominal model).
        low (array_like): lower box bounds, ``(D,)`` (shared) or ``(n_problems, D)``; finite, ``low < high``.
        high (array_like): upper box bounds, ``(D,)`` (shared) or ``(n_problems, D)``; finite, ``low < high``.
        rng: the only source of randomness (``n_problems`` uint64 draws per call).
        config: algorithm settings, see :class:`DEConfig`.
        init: optional ``(n_problems, k, D)`` seeds, ``k <= NP`` (warm start, eq. 35); they
            become the first ``k`` individuals, clipped into the box; the rest is uniform.
        n_problems: number of problems; inferred from ``low``/``init`` when omitted (else 1).

    Returns:
        :class:`DEResult`.

    Raises:
        ValueError: bad bounds, ``init`` or ``n_problems``, or a cost of the wrong shape.
    """
    if not isinstance(config, DEConfig):
        raise ValueError(f"config must be a DEConfig, got {type(config).__name__}")
    if n_problems is not None and (int(n_problems) != n_problems or n_problems < 1):
        raise ValueError(f"n_problems must be a positive integer, got {n_problems}")
    if n_problems is None and init is not None and np.ndim(init) == 3:
        n_problems = np.shape(init)[0]
    low, high = _as_bounds(low, high, n_problems)
    n_prob, dim = low.shape
    n_pop = int(config.pop_size)
    state = rng.integers(0, 2**64, size=n_prob, dtype=np.uint64)
    pop = np.empty((n_prob, n_pop, dim))
    _init_population(pop, low, high, state)
    if init is not None:
        init = np.asarray(init, dtype=np.float64)
        if init.ndim != 3 or init.shape[0] != n_prob or init.shape[2] != dim or not 1 <= init.shape[1] <= n_pop:
            raise ValueError(f"init must have shape (n_problems={n_prob}, k, D={dim}) with 1 <= k <= "
                             f"pop_size={n_pop}, got {init.shape}")
        if not np.all(np.isfinite(init)):
            raise ValueError("init must be finite (no NaN or inf)")
        pop[:, : init.shape[1]] = np.clip(init, low[:, None], high[:, None])

    def evaluate(x: np.ndarray) -> np.ndarray:
        c = np.asarray(cost(x), dtype=np.float64)
        if c.shape != (n_prob, n_pop):
            raise ValueError(f"cost must return shape (n_problems, NP) = {(n_prob, n_pop)}, got {c.shape}")
        return c

    costs = evaluate(pop.copy())
    costs = np.where(np.isnan(costs), np.inf, costs)
    n_gen = int(config.generations)
    history = np.empty((n_gen + 1, n_prob))
    history[0] = costs.min(axis=1)
    st = new_state(pop, costs, low, high, state, history, config)
    evolve = getattr(cost, "evolve", None)
    if evolve is not None:
        g = int(evolve(st, n_gen))
    else:
        g = 0
        while g < n_gen:
            trial = np.empty_like(pop)
            trials_nb(st, trial)
            trial_costs = np.ascontiguousarray(evaluate(trial))
            g += 1
            if select_nb(st, trial, trial_costs, g):
                break
    best = (np.arange(n_prob), np.argmin(costs, axis=1))
    return DEResult(x=pop[best], cost=costs[best], population=pop, costs=costs,
                    generations=g, n_evaluations=n_pop * (g + 1), history=history[: g + 1].copy())
