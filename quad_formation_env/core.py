"""``SwarmCore``: the batched simulator of M independent swarms of N quads.

Arrays only (no dicts, no agent names): the ParallelEnv drives it with M = 1 and
the vector env with M > 1. All leading shapes are ``(M, N, ...)``.

One control step (``step``):

1. Actions ``(M, N, A)`` in physical units are checked (non-finite values of live
   quads raise ``ValueError`` before anything changes) and clipped to the action
   box; agents already done keep their previous action and their state is frozen.
2. Each swarm draws its disturbances from its own ``numpy.random.Generator``
   (``DisturbanceProcess``: white-noise velocity increments per physics substep and
   the held wind), so swarm m of a batch produces exactly what a single env seeded
   with the same generator produces: one generator per swarm, consumed in the same
   order (reset: initial-position spread ``(N, 3)`` then gust ``(3,)``; step: noise
   ``(N, n_substeps, 6)`` then gust kick ``(3,)``), and the physics loops quad by
   quad, so batching changes no bit.
3. One compiled kernel call then does the rest: clipping; the physics, i.e. the
   compiled RK4 zero-order-hold kernel behind ``dynamics.step`` (``thrust_torque``)
   or the closed attitude loop behind ``attitude.step_translational``
   (``translational``), called on flat arrays without the front ends' broadcasting
   (tests check both paths agree bit for bit); then per swarm: crash predicates
   (``rewards.crash_reasons_nb``), per-agent references (Remark 1: the leader tracks
   the trajectory; follower i tracks ``p_leader(k) + offset_i``, preview
   ``p_leader(k) + offset_i + p_traj(k+j) - p_traj(k)``; once the leader is done the
   followers trace ``p_traj(k)`` instead of its frozen position), the reward terms
   (``rewards.reward_terms_nb``) and the observations (the layout and sanitization
   of ``observations.build_observations``, which tests check it equals exactly).
   One call keeps the Python overhead per step to a few microseconds.

The trajectory, its derivatives and the eq. (1) attitude reference are tabulated
once on the control grid ``t_k = k / control_hz``, ``k = 0 .. n_steps + preview_steps``.
The reference velocity and acceleration of every agent are the trajectory's
(followers fly parallel to the leader's path).

Note for developers: numba's on-disk cache keys a kernel on its own module's source
only, so after editing a compiled function these kernels call (``rewards``,
``dynamics``, ``attitude``) the cached core kernels are stale until ``core.py``
changes too; ``tests/conftest.py`` drops such stale caches before every test run.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import njit

from . import rewards
from .attitude import AttitudeGains, _closed_loop_kernel
from .config import EnvConfig, RewardWeights
from .disturbances import DisturbanceProcess
from .dynamics import _zoh_kernel
from .formation import attitude_reference
from .observations import OBS_BOUND, ObservationLayout
from .params import Disturbance, Limits, PlantEffects, QuadParams, pack
from .state import INPUT_DIM, INPUT_NAMES, STATE_DIM, Y, Z

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}

OBS_ORDER = (
    "state", "ref_position", "ref_velocity", "ref_acceleration", "position_error", "preview", "attitude_ref",
    "neighbor_rel_position", "neighbor_rel_velocity", "neighbor_mask", "leader_flag", "offset", "time_left",
)
"""Observation parts in layout order (the compiled writer checks it against ``ObservationLayout``)."""

TRANSLATIONAL_NAMES = ("U1", "u_x", "u_y")


def action_bounds(config) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    """(low (A,), high (A,), component names) of the per-agent action box in physical units."""
    lim = config.limits
    if config.action_mode == "thrust_torque":
        return lim.u_low.astype(np.float64), lim.u_high.astype(np.float64), INPUT_NAMES
    low = np.array([lim.u1_n[0], -1.0, -1.0])
    high = np.array([lim.u1_n[1], 1.0, 1.0])
    return low, high, TRANSLATIONAL_NAMES


def from_normalized(a: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Normalized actions ``(..., A)`` in [-1, 1] -> physical ``mid + half * clip(a, -1, 1)``
    (``mid, half`` of the box ``[low, high]``), float64. Non-finite entries pass through
    unchanged, so the core's finiteness check names them instead of the clip hiding an inf."""
    a = np.asarray(a, dtype=np.float64)
    phys = (high + low) / 2 + (high - low) / 2 * np.clip(a, -1.0, 1.0)
    bad = ~np.isfinite(a)
    if bad.any():
        phys[bad] = a[bad]
    return phys


def hover_action(config) -> np.ndarray:
    """(A,) the nominal hover command (``U1 = m g``, no torque / no tilt): the 'previous action' at reset."""
    a = np.zeros(INPUT_DIM if config.action_mode == "thrust_torque" else 3)
    a[0] = config.params.hover_thrust_n
    return a


@njit(**_JIT)
def _f32(x, bound):
    """float32 cast + ``nan_to_num`` + clip to [-bound, bound], as ``build_observations`` does."""
    y = np.float32(x)
    if y != y:
        return np.float32(0.0)
    if y > bound:
        return np.float32(bound)
    if y < -bound:
        return np.float32(-bound)
    return y


@njit(**_JIT)
def _write_obs_nb(states, i, ref_pos, ref_vel, ref_acc, preview, att_ref, offsets, leader, d_com, time_left,
                  st, bound, o):
    """Observation of quad i of one swarm into o (D,) float32; layout offsets st (13,)."""
    n = states.shape[0]
    s = states[i]
    for j in range(STATE_DIM):
        o[st[0] + j] = _f32(s[j], bound)
    pos = (s[0], s[Y], s[Z])
    vel = (s[1], s[3], s[5])
    for c in range(3):
        o[st[1] + c] = _f32(ref_pos[c], bound)
        o[st[2] + c] = _f32(ref_vel[c], bound)
        o[st[3] + c] = _f32(ref_acc[c], bound)
        o[st[4] + c] = _f32(ref_pos[c] - pos[c], bound)
        o[st[6] + c] = _f32(att_ref[c], bound)
        o[st[11] + c] = _f32(offsets[i, c], bound)
    for j in range(preview.shape[0]):
        for c in range(3):
            o[st[5] + 3 * j + c] = _f32(preview[j, c] - pos[c], bound)
    q = 0
    for r in range(n):
        if r == i:
            continue
        dx, dy, dz = states[r, 0] - pos[0], states[r, Y] - pos[1], states[r, Z] - pos[2]
        scale = 1.0 if np.sqrt(dx * dx + dy * dy + dz * dz) <= d_com else 0.0
        o[st[7] + 3 * q] = _f32(dx * scale, bound)
        o[st[7] + 3 * q + 1] = _f32(dy * scale, bound)
        o[st[7] + 3 * q + 2] = _f32(dz * scale, bound)
        o[st[8] + 3 * q] = _f32((states[r, 1] - vel[0]) * scale, bound)
        o[st[8] + 3 * q + 1] = _f32((states[r, 3] - vel[1]) * scale, bound)
        o[st[8] + 3 * q + 2] = _f32((states[r, 5] - vel[2]) * scale, bound)
        o[st[9] + q] = np.float32(scale)
        q += 1
    o[st[10]] = np.float32(1.0 if i == leader else 0.0)
    o[st[12]] = _f32(time_left, bound)


@njit(**_JIT)
def _post_step_kernel(states, old_states, applied, alive, evaluate, step_count, table, offsets, leader, adjacency,
                      actions, prev_actions, inv_half_range, settings, weights, obs_starts, n_steps, bound,
                      reasons, alive_out, terminated, truncated, reward, terms, counts, ref_pos, path_pos, att_ref,
                      preview, obs):
    """One control step's bookkeeping for M swarms (see the module docstring).

    For swarms in ``evaluate`` (stepped): freeze done quads (state from ``old_states``,
    zero ``applied``), advance ``step_count``, crash codes, termination / truncation and
    the new alive mask, reward terms and their sum. For all swarms: references and
    observations. ``alive_out`` is the alive mask after the step."""
    n_env, n = states.shape[0], states.shape[1]
    h = preview.shape[2]
    d_com = settings[rewards.S_D_COM]
    ref_vel = np.empty((n, 3))
    ref_acc = np.empty(3)
    trace = np.empty(3)
    for m in range(n_env):
        if evaluate[m]:
            step_count[m] += 1
            for i in range(n):
                if not alive[m, i]:
                    states[m, i, :] = old_states[m, i, :]
                    applied[m, i, :] = 0.0
            rewards.crash_reasons_nb(states[m], alive[m], settings, reasons[m])
        else:
            reasons[m, :] = 0
        k = min(step_count[m], table.shape[0] - 1 - h)
        time_up = evaluate[m] and step_count[m] >= n_steps
        for i in range(n):
            ok = alive[m, i] and reasons[m, i] == 0
            terminated[m, i] = alive[m, i] and reasons[m, i] != 0
            truncated[m, i] = ok and time_up
            alive_out[m, i] = ok and not time_up
        if alive[m, leader] and reasons[m, leader] == 0:
            trace[0], trace[1], trace[2] = states[m, leader, 0], states[m, leader, Y], states[m, leader, Z]
        else:
            trace[0], trace[1], trace[2] = table[k, 0], table[k, 1], table[k, 2]
        for c in range(3):
            ref_vel[:, c] = table[k, 3 + c]
            ref_acc[c] = table[k, 6 + c]
        for i in range(n):
            for c in range(3):
                now = table[k, c]
                path_pos[m, i, c] = now + offsets[i, c]
                att_ref[m, i, c] = table[k, 9 + c]
                if i == leader:
                    ref_pos[m, i, c] = now
                    for j in range(h):
                        preview[m, i, j, c] = table[k + 1 + j, c]
                else:
                    base = trace[c] + offsets[i, c]
                    ref_pos[m, i, c] = base
                    for j in range(h):
                        preview[m, i, j, c] = base + (table[k + 1 + j, c] - now)
        if evaluate[m]:
            rewards.reward_terms_nb(states[m], alive[m], reasons[m], ref_pos[m], ref_vel,
                                    att_ref[m], actions[m], prev_actions[m], inv_half_range, adjacency, settings,
                                    weights, terms[m], counts[m])
        else:
            terms[m, :, :] = 0.0
            counts[m, :, :] = 0
        for i in range(n):
            total = 0.0
            for t in range(terms.shape[2]):
                total += terms[m, i, t]
            reward[m, i] = total
        time_left = max(n_steps - step_count[m], 0) / n_steps
        for i in range(n):
            _write_obs_nb(states[m], i, ref_pos[m, i], ref_vel[i], ref_acc, preview[m, i], att_ref[m, i], offsets,
                          leader, d_com, time_left, obs_starts, bound, obs[m, i])


@njit(**_JIT)
def _step_kernel(translational, acts, alive, active, low, high, prev, clipped, was_clipped, old, new, applied,
                 plant, nominal, gains, psi, u_low, u_high, wind, noise, h, n_sub,
                 step_count, table, offsets, leader, adjacency, inv_half_range, settings, weights, obs_starts,
                 n_steps, bound, reasons, alive_out, terminated, truncated, reward, terms, counts, ref_pos, path_pos,
                 att_ref, preview, obs):
    """Clip, integrate and evaluate M swarms in one call (actions of live quads are finite).

    Done quads keep their previous action (``prev``) and, after the physics, their old state."""
    n_env, n, a = acts.shape
    for m in range(n_env):
        for i in range(n):
            was_clipped[m, i] = False
            if not alive[m, i]:
                for j in range(a):
                    clipped[m, i, j] = prev[m, i, j]
                continue
            for j in range(a):
                x = acts[m, i, j]
                c = min(max(x, low[j]), high[j])
                clipped[m, i, j] = c
                if c != x:
                    was_clipped[m, i] = True
    mn = n_env * n
    if translational:
        _closed_loop_kernel(old.reshape((mn, STATE_DIM)), clipped.reshape((mn, a)), psi, gains, plant, nominal, u_low,
                            u_high, wind.reshape((mn, 3)), noise, h, n_sub, new.reshape((mn, STATE_DIM)),
                            applied.reshape((mn, INPUT_DIM)))
    else:
        _zoh_kernel(old.reshape((mn, STATE_DIM)), clipped.reshape((mn, a)), plant, wind.reshape((mn, 3)), noise, h,
                    n_sub, new.reshape((mn, STATE_DIM)))
        applied[:] = clipped
    _post_step_kernel(new, old, applied, alive, active, step_count, table, offsets, leader, adjacency, clipped, prev,
                      inv_half_range, settings, weights, obs_starts, n_steps, bound, reasons, alive_out, terminated,
                      truncated, reward, terms, counts, ref_pos, path_pos, att_ref, preview, obs)


class SwarmCore:
    """Batched simulator of ``batch_size`` swarms of ``config.n_quads`` quads.

    Attributes (read them, do not rebind): ``states (M, N, 12)`` float64 [m, m/s, rad,
    rad/s]; ``step_count (M,)`` control steps since reset; ``alive (M, N)`` quads not
    done; ``prev_actions (M, N, A)`` last clipped actions (hover command after reset);
    ``rngs`` one ``numpy.random.Generator`` per swarm.
    """

    def __init__(self, config: EnvConfig, batch_size: int = 1) -> None:
        if not isinstance(config, EnvConfig):
            raise ValueError(f"SwarmCore needs an EnvConfig (see make_config), got {type(config).__name__}")
        for name, cls in (("params", QuadParams), ("limits", Limits), ("effects", PlantEffects),
                          ("disturbance", Disturbance), ("rewards", RewardWeights), ("attitude_gains", AttitudeGains)):
            if not isinstance(getattr(config, name), cls):
                raise ValueError(f"config.{name} must be a {cls.__name__}, got {getattr(config, name)!r}")
        if int(batch_size) != batch_size or batch_size < 1:
            raise ValueError(f"batch_size must be a positive integer, got {batch_size}")
        self.config = config
        self.batch_size = m = int(batch_size)
        self.n_quads = n = config.n_quads
        self.layout = ObservationLayout(n, config.preview_steps)
        if list(self.layout.sizes) != list(OBS_ORDER):
            raise RuntimeError("ObservationLayout changed; update core.OBS_ORDER and _write_obs_nb")
        self.obs_dim = self.layout.size
        self.action_low, self.action_high, self.action_names = action_bounds(config)
        self.action_dim = a = len(self.action_low)
        self.translational = config.action_mode == "translational"
        self.n_substeps = config.n_substeps
        self.dt_s = config.control_dt_s
        self.n_steps = config.n_steps
        self._h = self.dt_s / self.n_substeps
        self._hover = hover_action(config)
        self._inv_half_range = 2.0 / (self.action_high - self.action_low)
        self._plant = pack(config.params, config.effects)
        self._nominal = pack(config.params)
        self._gains = config.attitude_gains.vector()
        self._u_low, self._u_high = config.limits.u_low, config.limits.u_high
        self._psi = np.full(m * n, float(config.psi_ref_rad))
        self._offsets = np.ascontiguousarray(config.formation.offsets_m, dtype=np.float64)
        self._init_pos = np.asarray(config.formation.initial_positions_m, dtype=np.float64)
        self._leader = int(config.formation.leader)
        self._adjacency = np.ascontiguousarray(config.formation.adjacency, dtype=np.bool_)
        self._settings = rewards.settings_vector(config)
        self._weights = rewards.weights_vector(config.rewards)
        self._obs_starts = np.array([self.layout.slices[name].start for name in OBS_ORDER], dtype=np.int64)
        times = np.arange(self.n_steps + config.preview_steps + 1) * self.dt_s
        p, v, acc = config.trajectory.evaluate(times)
        att = attitude_reference(acc, config.psi_ref_rad, config.params.gravity_mps2)
        self.reference_table = np.ascontiguousarray(np.concatenate([p, v, acc, att], axis=-1), dtype=np.float64)
        """(n_steps + H + 1, 12): trajectory position, velocity, acceleration, attitude reference per control step."""
        self.states = np.zeros((m, n, STATE_DIM))
        self.step_count = np.zeros(m, dtype=np.int64)
        self.alive = np.zeros((m, n), dtype=bool)
        self.prev_actions = np.tile(self._hover, (m, n, 1))
        self.rngs: list[np.random.Generator | None] = [None] * m
        self._was_reset = np.zeros(m, dtype=bool)
        self._dist = [
            DisturbanceProcess(config.disturbance, config.effects, n, self.dt_s, self.n_substeps) for _ in range(m)
        ]
        self._noise = np.zeros((m, n, self.n_substeps, 6))
        self._no_noise = np.zeros((m * n, 0, 6))
        self._wind = np.zeros((m, n, 3))
        self._no_eval = np.zeros(m, dtype=bool)
        self._dummy_actions = np.zeros((m, n, a))
        self._dummy_applied = np.zeros((m, n, INPUT_DIM))

    # ------------------------------------------------------------ reset / observe

    def reset(self, rngs: Sequence[np.random.Generator | None], mask: np.ndarray | None = None) -> dict:
        """Start new episodes for the swarms in ``mask`` (default all), each with its generator.

        Args:
            rngs: M entries; ``rngs[m]`` is used (and kept for the episode) where ``mask[m]``.
            mask: (M,) bool.
        Returns:
            ``observe()`` of all swarms.
        """
        mask = np.ones(self.batch_size, bool) if mask is None else np.asarray(mask, dtype=bool).reshape(self.batch_size)
        if len(rngs) != self.batch_size:
            raise ValueError(f"need {self.batch_size} generators, got {len(rngs)}")
        for m in np.flatnonzero(mask):
            rng = rngs[m]
            if not isinstance(rng, np.random.Generator):
                raise ValueError(f"reset of swarm {m} needs a numpy.random.Generator, got {type(rng).__name__}")
            spread = rng.standard_normal((self.n_quads, 3)) * self.config.initial_position_std_m
            state = self.states[m]
            state[:] = 0.0
            state[:, [0, Y, Z]] = self._init_pos + spread
            self._dist[m].reset(rng)
            self.rngs[m] = rng
        self.step_count[mask] = 0
        self.alive[mask] = True
        self.prev_actions[mask] = self._hover
        self._was_reset |= mask
        return self.observe()

    def observe(self) -> dict[str, np.ndarray]:
        """Observations and references of the current states (no rewards, nothing advances).

        Returns ``obs (M, N, D)`` float32, ``ref_position``, ``path_position``,
        ``attitude_ref`` ``(M, N, 3)`` and ``time_s (M,)``."""
        out = self._post(self._no_eval, self._dummy_actions, self.states, self._dummy_applied)
        return {k: out[k] for k in ("obs", "ref_position", "path_position", "attitude_ref", "time_s")}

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
        if not self._was_reset.all():
            never = np.flatnonzero(~self._was_reset).tolist()
            raise RuntimeError(f"swarm(s) {never} were never reset; call reset() first")
        shape = (self.batch_size, self.n_quads, self.action_dim)
        try:
            acts = np.asarray(actions, dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise ValueError(f"actions must be numeric with shape {shape}: {e}") from e
        if acts.shape != shape:
            raise ValueError(f"actions must have shape {shape}, got {acts.shape}")
        live = self.alive
        if not np.isfinite(acts).all():
            self._check_finite(acts, live)
        m_env, n = self.batch_size, self.n_quads
        active = live.any(-1)
        noisy = False
        for m in range(m_env):
            if active[m]:
                noise, wind = self._dist[m].sample(self.rngs[m])
                self._wind[m] = wind
                if noise is not None:
                    noisy = True
                    if m_env == 1:
                        self._noise = noise
                    else:
                        self._noise[m] = noise
        noise = self._noise.reshape(m_env * n, self.n_substeps, 6) if noisy else self._no_noise
        old = self.states
        out = self._outputs()
        new, applied = np.empty_like(old), np.empty((m_env, n, INPUT_DIM))
        clipped, was_clipped = np.empty(shape), np.empty((m_env, n), dtype=np.bool_)
        _step_kernel(
            self.translational, acts, live, active, self.action_low, self.action_high, self.prev_actions, clipped,
            was_clipped, old, new, applied, self._plant, self._nominal, self._gains, self._psi, self._u_low,
            self._u_high, self._wind, noise, self._h, self.n_substeps, self.step_count, self.reference_table,
            self._offsets, self._leader, self._adjacency, self._inv_half_range, self._settings, self._weights,
            self._obs_starts, self.n_steps, OBS_BOUND, out["crash_reason"], out["alive_out"], out["terminated"],
            out["truncated"], out["rewards"], out["reward_terms"], out["counts"], out["ref_position"],
            out["path_position"], out["attitude_ref"], out["preview_position"], out["obs"],
        )
        self.states = new
        self.prev_actions = clipped
        self.alive = out.pop("alive_out")
        out["time_s"] = self.step_count * self.dt_s
        out["clipped"] = was_clipped
        out["applied"] = applied
        out["stepped"] = live
        return out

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

    def _outputs(self) -> dict[str, np.ndarray]:
        m, n = self.batch_size, self.n_quads
        empty, f64, b = np.empty, np.float64, np.bool_
        return {
            "obs": empty((m, n, self.obs_dim), dtype=np.float32),
            "rewards": empty((m, n), dtype=f64),
            "reward_terms": empty((m, n, rewards.N_TERMS), dtype=f64),
            "terminated": empty((m, n), dtype=b),
            "truncated": empty((m, n), dtype=b),
            "counts": empty((m, n, len(rewards.COUNTS)), dtype=np.int64),
            "crash_reason": empty((m, n), dtype=np.int64),
            "ref_position": empty((m, n, 3), dtype=f64),
            "path_position": empty((m, n, 3), dtype=f64),
            "attitude_ref": empty((m, n, 3), dtype=f64),
            "preview_position": empty((m, n, self.config.preview_steps, 3), dtype=f64),
            "alive_out": empty((m, n), dtype=b),
        }

    def _post(self, evaluate: np.ndarray, actions: np.ndarray, old: np.ndarray, applied: np.ndarray) -> dict:
        """References and observations (and, for swarms in ``evaluate``, the step bookkeeping) without physics."""
        out = self._outputs()
        _post_step_kernel(
            self.states, old, applied, self.alive, evaluate, self.step_count, self.reference_table, self._offsets,
            self._leader, self._adjacency, actions, self.prev_actions, self._inv_half_range, self._settings,
            self._weights, self._obs_starts, self.n_steps, OBS_BOUND, out["crash_reason"], out["alive_out"],
            out["terminated"], out["truncated"], out["rewards"], out["reward_terms"], out["counts"],
            out["ref_position"], out["path_position"], out["attitude_ref"], out["preview_position"], out["obs"],
        )
        out["time_s"] = self.step_count * self.dt_s
        return out

    def path_table(self) -> np.ndarray:
        """(n_steps + 1, N, 3) desired path ``p_traj(t_k) + offset_i`` over the whole scenario [m]."""
        return self.reference_table[: self.n_steps + 1, None, 0:3] + self._offsets
