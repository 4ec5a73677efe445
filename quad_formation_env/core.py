"""``SwarmCore``: the batched simulator of M independent swarms of N quads.

Arrays only (no dicts, no agent names): the ParallelEnv drives it with M = 1 and
the vector env with M > 1. All leading shapes are ``(M, N, ...)``.

One control step (``step``) is one compiled call, per swarm (swarms in parallel
over threads for large batches, see ``num_threads``):

1. Actions ``(M, N, A)`` in physical units are checked (non-finite values of live
   quads raise ``ValueError`` before anything changes) and clipped to the action
   box; agents already done keep their previous action and their state is frozen.
2. Disturbances are common random numbers (``disturbances``): each episode of a
   swarm has a 64-bit key drawn from the swarm's ``numpy.random.Generator`` at reset
   (after the initial-position spread ``(N, 3)``), and the white noise of quad q and
   the swarm's gust at physics substep t are pure functions of (key, q, t). So a seed
   gives the same realization at any batch size, control rate and thread count.
3. The physics: the compiled zero-order hold of ``dynamics`` (``thrust_torque``) or
   the closed attitude loop of ``attitude`` (``translational``), the same per-quad
   functions as the front ends ``dynamics.step`` / ``attitude.step_translational``
   (tests check they agree bit for bit); then crash predicates
   (``rewards.crash_reasons_nb``), per-agent references (Remark 1: the leader tracks
   the trajectory; follower i tracks ``p_leader(k) + offset_i``, preview
   ``p_leader(k) + offset_i + p_traj(k+j) - p_traj(k)``; once the leader is done the
   followers trace ``p_traj(k)`` instead of its frozen position), the reward terms
   (``rewards.reward_terms_nb``) and the observations
   (``observations.write_obs_nb``, equal to ``build_observations``).

The trajectory, its derivatives and the eq. (1) attitude reference are tabulated once on
the control grid ``t_k = k / control_hz``, ``k = 0 .. n_steps + preview_steps``; every
agent's reference velocity and acceleration are the trajectory's. Threads: ``num_threads``
or ``$QUAD_FORMATION_THREADS`` (``threads``); batches under ``PARALLEL_MIN_QUADS`` quads
run on the calling thread; results never depend on it.

The kernels live in ``step_kernels``; they compile at the first reset or step (the parallel one at
the first step of a batch that runs in parallel), announced once when the cache lacks them
(``warmup``). Developers: numba's on-disk cache keys a kernel on its own module's source only;
``numba_cache`` drops the stale caches of the modules whose imports changed.
"""

from __future__ import annotations

from collections.abc import Sequence

import numba
import numpy as np

from . import rewards
from .actions import action_bounds, from_normalized, hover_action  # noqa: F401 (re-exported)
from .attitude import AttitudeGains
from .config import EnvConfig, RewardWeights
from .disturbances import episode_key, spec
from .formation import attitude_reference
from .observations import OBS_BOUND, OBS_ORDER, ObservationLayout
from .params import Disturbance, Limits, PlantEffects, QuadParams, pack
from .state import INPUT_DIM, STATE_DIM
from .step_kernels import (  # noqa: F401 (Consts, Swarms, Outputs: re-exported)
    ONE_MODE_SECONDS,
    OP_OBSERVE,
    OP_RESET,
    OP_STEP,
    PHYSICS,
    Consts,
    Outputs,
    Swarms,
    core_kernel,
    step_parallel,
)
from .threads import PARALLEL_LOCK, PARALLEL_MIN_QUADS, THREADS_ENV, entry_point, resolve_threads  # noqa: F401
from .warmup import announce_if_cold, compile_callees_in_background, stop_callee_helpers


class SwarmCore:
    """Batched simulator of ``batch_size`` swarms of ``config.n_quads`` quads.

    Attributes (read them, do not rebind): ``states (M, N, 12)`` float64 [m, m/s, rad,
    rad/s]; ``step_count (M,)`` control steps since reset; ``alive (M, N)`` quads not
    done; ``prev_actions (M, N, A)`` last clipped actions (hover command after reset);
    ``rngs`` one ``numpy.random.Generator`` per swarm; ``keys (M,)`` episode keys;
    ``num_threads`` threads of the batched step (module docstring).
    """

    def __init__(self, config: EnvConfig, batch_size: int = 1, num_threads: int | None = None) -> None:
        if not isinstance(config, EnvConfig):
            raise ValueError(f"SwarmCore needs an EnvConfig (see make_config), got {type(config).__name__}")
        for name, cls in (("params", QuadParams), ("limits", Limits), ("effects", PlantEffects),
                          ("disturbance", Disturbance), ("rewards", RewardWeights), ("attitude_gains", AttitudeGains)):
            if not isinstance(getattr(config, name), cls):
                raise ValueError(f"config.{name} must be a {cls.__name__}, got {getattr(config, name)!r}")
        if int(batch_size) != batch_size or batch_size < 1:
            raise ValueError(f"batch_size must be a positive integer, got {batch_size}")
        self.num_threads = resolve_threads(num_threads)
        self.config = config
        self.batch_size = m = int(batch_size)
        self.n_quads = n = config.n_quads
        self.layout = ObservationLayout(n, config.preview_steps)
        if list(self.layout.sizes) != list(OBS_ORDER):
            raise RuntimeError("ObservationLayout changed; update observations.OBS_ORDER and write_obs_nb")
        self.obs_dim = self.layout.size
        self.action_low, self.action_high, self.action_names = action_bounds(config)
        self.action_dim = len(self.action_low)
        self.translational = config.action_mode == "translational"
        # first run only: the kernel's callees compile on another core while this process compiles the kernel
        compile_callees_in_background(f"{__package__}.step_kernels:callee_specs", config.action_mode)
        self.n_substeps = config.n_substeps
        self.dt_s = config.control_dt_s
        self.n_steps = config.n_steps
        self._h = 1.0 / config.physics_hz  # not dt / n_substeps: the same bits at every control rate
        self._hover = hover_action(config)
        self._plant = pack(config.params, config.effects)
        times = np.arange(self.n_steps + config.preview_steps + 1) * self.dt_s
        p, v, acc = config.trajectory.evaluate(times)
        att = attitude_reference(acc, config.psi_ref_rad, config.params.gravity_mps2)
        self.reference_table = np.ascontiguousarray(np.concatenate([p, v, acc, att], axis=-1), dtype=np.float64)
        """(n_steps + H + 1, 12): trajectory position, velocity, acceleration, attitude reference per control step."""
        f = config.formation
        # Own copies of the config's arrays (which may or may not be read-only, e.g. after pickling): the
        # kernels' argument types, and so their compiled specializations, do not depend on where a config came from.
        self._offsets = np.array(f.offsets_m, dtype=np.float64)
        self._init_pos = np.array(f.initial_positions_m, dtype=np.float64)
        self._consts = Consts(
            self.translational, self.action_low, self.action_high, self._plant, pack(config.params),
            config.attitude_gains.vector(), float(config.psi_ref_rad), config.limits.u_low.astype(np.float64),
            config.limits.u_high.astype(np.float64), self._h, self.n_substeps, self.n_steps, self.reference_table,
            self._offsets, int(f.leader), np.array(f.adjacency, dtype=np.bool_),
            2.0 / (self.action_high - self.action_low), rewards.settings_vector(config),
            rewards.weights_vector(config.rewards),
            np.array([self.layout.slices[name].start for name in OBS_ORDER], dtype=np.int64), float(OBS_BOUND),
            self._hover, self._init_pos, float(config.initial_position_std_m),
            *spec(config.disturbance, config.effects, self._h),
        )
        self.states = np.zeros((m, n, STATE_DIM))
        self.step_count = np.zeros(m, dtype=np.int64)
        self.alive = np.zeros((m, n), dtype=bool)
        self.prev_actions = np.tile(self._hover, (m, n, 1))
        self.keys = np.zeros(m, dtype=np.uint64)
        self._gust = np.zeros((m, 3))
        self._swarms = Swarms(self.states, self.step_count, self.alive, self.prev_actions, self.keys, self._gust)
        self.rngs: list[np.random.Generator | None] = [None] * m
        self._was_reset = np.zeros(m, dtype=bool)
        self._all_reset = False
        self._alive_next, self._clipped_actions = np.zeros((m, n), dtype=bool), np.zeros_like(self.prev_actions)
        self._scratch: Outputs | None = None  # observe(zero_others=False)'s reused outputs
        self._last_step: tuple[Outputs, dict] | None = None
        self._parallel = self.num_threads > 1 and m * n >= PARALLEL_MIN_QUADS
        self._bind_kernels()

    _ENTRY_POINTS = ("_kernel", "_parallel_kernel")

    def _bind_kernels(self) -> None:
        """Scratch of the kernels; their compiled entry points bind at first use (``_serial``, ``step``)."""
        c, n = self._consts, self.n_quads
        self._physics = PHYSICS[self.translational]
        self._work = (np.empty((c.n_sub, 3)), np.empty((n, c.n_sub if c.noisy else 0, 6)), np.empty((n, 3)),
                      np.empty(3))  # _step_scratch of the serial kernel
        self._no_outputs = self._outputs(shape=(0, 0))  # what a reset passes as the (unused) outputs
        self._kernel = self._parallel_kernel = None

    def kernel_specs(self, parallel: bool | None = None) -> list[tuple]:
        """``[(dispatcher, args)]`` of the compiled kernels this core calls (the serial one, and with
        ``parallel`` (default: whether this core steps in parallel) the parallel step), for
        ``quad_formation_env.warmup``."""
        args = (OP_STEP, self._consts, self._swarms, self.prev_actions, self._was_reset, self._no_outputs, self._work,
                *self._physics, 0, self.batch_size)
        specs = [(core_kernel, args)]
        if self._parallel if parallel is None else parallel:
            specs.append((step_parallel, args))
        return specs

    def _serial(self):
        """The compiled entry point of ``core_kernel`` for this core's types (compiled or loaded now)."""
        if self._kernel is None:
            specs = self.kernel_specs(parallel=False)
            announce_if_cold("translational" if self.translational else "env", specs, seconds=ONE_MODE_SECONDS)
            dispatcher, args = specs[0]
            self._kernel = entry_point(dispatcher, *args)
            stop_callee_helpers()
        return self._kernel

    def _run(self, op: int, data: np.ndarray, mask: np.ndarray, out: Outputs) -> None:
        kernel = self._kernel if self._kernel is not None else self._serial()
        kernel(op, self._consts, self._swarms, data, mask, out, self._work, *self._physics, 0, self.batch_size)

    def __getstate__(self) -> dict:
        """Picklable (process pools, Ray, SuperSuit copy envs): compiled entry points are rebound on load."""
        return {k: (None if k in ("_scratch", "_last_step") else v) for k, v in self.__dict__.items()
                if k not in self._ENTRY_POINTS}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._bind_kernels()

    # ------------------------------------------------------------ reset / observe

    def reset(self, rngs: Sequence[np.random.Generator | None], mask: np.ndarray | None = None,
              zero_others: bool = True, into_step: bool = False) -> dict:
        """Start new episodes for the swarms in ``mask`` (default all), each with its generator.

        Each generator gives the initial-position spread ``(N, 3)``, then the episode key.
        Args:
            rngs: M entries; ``rngs[m]`` is used (and kept for the episode) where ``mask[m]``.
            mask: (M,) bool.
            zero_others: as for ``observe``.
            into_step: write the new episodes' rows into the arrays the last ``step`` returned
                instead (an autoreset): ``obs``, the references, zero reward terms, counts and
                crash codes, no termination; ``time_s`` of the result is fresh.
        Returns:
            ``observe(mask, zero_others)``, or with ``into_step`` the last step's dict.
        """
        mask = self._mask(mask)
        if len(rngs) != self.batch_size:
            raise ValueError(f"need {self.batch_size} generators, got {len(rngs)}")
        spread = np.zeros((self.batch_size, self.n_quads, 3))
        for m in np.flatnonzero(mask).tolist():
            rng = rngs[m]
            if not isinstance(rng, np.random.Generator):
                raise ValueError(f"reset of swarm {m} needs a numpy.random.Generator, got {type(rng).__name__}")
            rng.standard_normal(out=spread[m])  # the same draws as standard_normal((N, 3)), no temporary
            self.keys[m] = episode_key(rng)
            self.rngs[m] = rng
        self._run(OP_RESET, spread, mask, self._no_outputs)
        self._was_reset |= mask
        self._all_reset = bool(self._was_reset.all())
        if into_step:
            if self._last_step is None:
                raise RuntimeError("reset(into_step=True) needs a step() before it")
            out, result = self._last_step
            self._run(OP_OBSERVE, self.prev_actions, mask, out)
            result["time_s"] = self.step_count * self.dt_s
            return result
        return self.observe(mask, zero_others)

    def observe(self, mask: np.ndarray | None = None, zero_others: bool = True) -> dict[str, np.ndarray]:
        """Observations and references of the current states (no rewards, nothing advances).

        Returns ``obs (M, N, D)`` float32, ``ref_position``, ``path_position``,
        ``attitude_ref`` ``(M, N, 3)`` and ``time_s (M,)``; rows of swarms outside ``mask``
        (default: all swarms) are zero. With ``zero_others=False`` (for callers that copy the
        masked rows out, e.g. an autoreset) the other rows are undefined and the arrays are
        scratch the next such call overwrites: no M-sized allocation (fresh pages cost page
        faults) and no fill."""
        mask = self._mask(mask)
        if zero_others:
            out = self._outputs(np.zeros if not mask.all() else np.empty)  # no other rows: no fill
        else:
            if self._scratch is None:
                self._scratch = self._outputs()
            out = self._scratch
        self._run(OP_OBSERVE, self.prev_actions, mask, out)  # writes only ``out``
        return {"obs": out.obs, "ref_position": out.ref_position, "path_position": out.path_position,
                "attitude_ref": out.attitude_ref, "time_s": self.step_count * self.dt_s}

    # ------------------------------------------------------------ step

    def step(self, actions: np.ndarray) -> dict[str, np.ndarray]:
        """Advance every swarm by one control period.

        Args:
            actions: (M, N, A) physical units (``action_bounds``); entries of done quads are ignored.
        Returns:
            dict of fresh arrays: ``obs (M, N, D)`` float32; ``rewards (M, N)``;
            ``reward_terms (M, N, 8)`` (``rewards.TERMS``); ``terminated``, ``truncated``,
            ``clipped`` ``(M, N)`` bool; ``applied (M, N, 4)`` [U1..U4] actually applied
            (mean over the period in translational mode); ``counts (M, N, 3)``
            (``rewards.COUNTS``); ``crash_reason (M, N)`` codes (``rewards.CRASH_REASONS``);
            ``ref_position``, ``path_position``, ``attitude_ref`` ``(M, N, 3)``;
            ``time_s (M,)``; ``stepped (M, N)`` quads live at the start of the step
            (only their entries are meaningful).
        Raises:
            RuntimeError: a swarm was never reset. ValueError: bad shape, non-numeric, or a
            non-finite action of a live quad (nothing changes).
        """
        if not self._all_reset:
            never = np.flatnonzero(~self._was_reset).tolist()
            raise RuntimeError(f"swarm(s) {never} were never reset; call reset() first")
        shape = (self.batch_size, self.n_quads, self.action_dim)
        try:
            acts = np.asarray(actions, dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise ValueError(f"actions must be numeric with shape {shape}: {e}") from e
        if acts.shape != shape:
            raise ValueError(f"actions must have shape {shape}, got {acts.shape}")
        live = self.alive.copy()
        if not np.isfinite(acts.sum()):  # one reduction; a finite sum means every action is finite
            self._check_finite(acts, live)
        out = self._outputs()
        acts = np.ascontiguousarray(acts)
        if self._parallel:
            args = (OP_STEP, self._consts, self._swarms, acts, self._was_reset, out, self._work, *self._physics, 0,
                    self.batch_size)
            if self._parallel_kernel is None:  # compiled (or loaded) at the first batched step
                announce_if_cold("vector", [(step_parallel, args)])
                self._parallel_kernel = entry_point(step_parallel, *args)
            with PARALLEL_LOCK:
                if numba.get_num_threads() != self.num_threads:
                    numba.set_num_threads(self.num_threads)
                self._parallel_kernel(*args)
        else:
            self._run(OP_STEP, acts, self._was_reset, out)
        self.alive[:] = out.alive_out
        result = {
            "obs": out.obs, "rewards": out.rewards, "reward_terms": out.reward_terms, "terminated": out.terminated,
            "truncated": out.truncated, "counts": out.counts, "crash_reason": out.crash_reason,
            "ref_position": out.ref_position, "path_position": out.path_position, "attitude_ref": out.attitude_ref,
            "preview_position": out.preview_position, "time_s": self.step_count * self.dt_s,
            "clipped": out.clipped, "applied": out.applied, "stepped": live,
        }
        self._last_step = (out, result)  # reset(into_step=True) writes into these
        return result

    # ------------------------------------------------------------ internals

    def _check_finite(self, acts: np.ndarray, live: np.ndarray) -> None:
        """Raise ValueError for the first non-finite action of a live quad (done quads' actions are ignored)."""
        bad = ~np.isfinite(acts) & live[..., None]
        if bad.any():
            m, i, j = np.argwhere(bad)[0]
            where = f"swarm {m}: " if self.batch_size > 1 else ""
            raise ValueError(
                f"{where}action of quad_{i} has a non-finite value ({acts[m, i, j]}) in component {j} "
                f"({self.action_names[j]}); give a finite value in [{self.action_low[j]}, {self.action_high[j]}]"
            )

    def _mask(self, mask: np.ndarray | None) -> np.ndarray:
        """``(M,)`` C-contiguous bool: the kernels' entry point reads it with exactly that layout."""
        if mask is None:
            return np.ones(self.batch_size, dtype=bool)
        return np.ascontiguousarray(mask, dtype=bool).reshape(self.batch_size)

    def _outputs(self, e=np.empty, shape: tuple[int, int] | None = None) -> Outputs:
        """Fresh output arrays; the clipped actions and the next alive mask (internal) reuse scratch.
        ``shape``: ``(M, N)`` of the fresh arrays instead of the core's (a reset's unused outputs: ``(0, 0)``)."""
        m, n = (self.batch_size, self.n_quads) if shape is None else shape
        f64, b = np.float64, np.bool_
        return Outputs(
            e((m, n, self.obs_dim), np.float32), e((m, n), f64), e((m, n, rewards.N_TERMS), f64), e((m, n), b),
            e((m, n), b), e((m, n, len(rewards.COUNTS)), np.int64), e((m, n), np.int64), e((m, n, 3), f64),
            e((m, n, 3), f64), e((m, n, 3), f64), e((m, n, self.config.preview_steps, 3), f64), self._alive_next,
            e((m, n), b), self._clipped_actions, e((m, n, INPUT_DIM), f64),
        )

    def path_table(self) -> np.ndarray:
        """(n_steps + 1, N, 3) desired path ``p_traj(t_k) + offset_i`` over the whole scenario [m]."""
        return self.reference_table[: self.n_steps + 1, None, 0:3] + self._offsets


def warmup_specs(mode: str = "thrust_torque") -> list[tuple]:
    """``warmup``'s ``env`` group: the serial kernel of a core in the ``thrust_torque`` action mode (the
    env's default) and the reference table's tilt kernel (``formation.attitude_reference``)."""
    from .dynamics import tilt_specs

    return tilt_specs() + SwarmCore(EnvConfig(action_mode=mode)).kernel_specs(parallel=False)


def translational_specs() -> list[tuple]:
    """``warmup``'s ``translational`` group: the serial kernel of a core in the ``translational`` mode."""
    return SwarmCore(EnvConfig(action_mode="translational")).kernel_specs(parallel=False)
