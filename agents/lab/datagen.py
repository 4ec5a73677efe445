"""PID-driven training data for the RNN predictors (paper section 7.1).

A single quadrotor (the ``tracking`` scenario's plant: the paper's ``PlantEffects`` and
white-noise disturbances on) is flown by ``agents.pid.CascadedPID`` (gain set ``"datagen"``:
gentler than ``"tuned"`` and rate-limited, so that most samples stay inside Table 2) in the
env's ``thrust_torque`` mode, so every input is
constant over its control period (the cleanest case for a discrete-time model). The
reference is a **random step sequence** (``RandomSteps``): each target position is held for
``U(5, 15)`` s, the next target is the previous one plus ``U(-max_step_m, max_step_m)`` per
axis, clipped to a box; each episode also draws its own reference yaw ``psi_r`` so that U4
and the yaw dynamics are excited. Episodes of ``episode_s`` seconds are recorded at the
control rate (4 Hz) and assigned to ``train`` / ``val`` / ``test`` by episode (a seeded
permutation), so no sequence leaks across splits.

Arrays written by ``save`` (``.npz``, E episodes of T control steps, float64)::

    translational_states   (E, T+1, 6)  [x, xdot, y, ydot, z, zdot]           [m, m/s]
    translational_inputs   (E, T, 3)    [U1, u_x, u_y] over period k           [N, -, -]
    rotational_states      (E, T+1, 6)  [phi, phidot, theta, thetadot, psi, psidot] [rad, rad/s]
    rotational_inputs      (E, T, 3)    [U2, U3, U4] applied (constant over the period)
    translational_commands (E, T, 3)    the PID's commanded [U1, u_x, u_y] (for reference)
    state_in_limits        (E, T+1)     bool: every Table 2 state constraint holds at the sample
    split                  (E,)         "train" / "val" / "test"
    times_s                (T+1,)       sample times [s]
    psi_ref_rad            (E,)         the episode's reference yaw

**Which u_x, u_y.** In ``thrust_torque`` mode the attitude, hence eq. (1)'s
``u_x, u_y``, changes within a period. ``translational_inputs`` holds the **trapezoidal
period mean** ``0.5 (u(k) + u(k+1))`` of eq. (1) evaluated at the measured attitudes at
the start and the end of the period (the attitude is a rotational-subsystem quantity, so
this is no leak of the translational target). It predicts the next translational state
best: ``metadata["one_step_rmse"]`` compares the nominal model's one-step prediction error
for this choice, for the attitude at the start of the step only, and for the PID's
commanded values (the latter includes the attitude loop's lag, so it mixes the PID's inner
loop into the "plant"). U1 is the applied thrust.

**Limits (Table 2).** Inputs are always inside (the PID saturates, the env clips). State
constraints: an episode that crashes is rejected and redrawn with the next seed
(``metadata["rejected_episodes"]``); angles stay far inside ``pi/2`` by the PID's tilt cap.
The rates cannot be held below 1 rad/s at every sample by any controller under the paper's
white noise (0.3 rad/s std kick per period), so they are **not clipped** (clipping would
make the sequences disagree with the dynamics); ``state_in_limits`` flags the samples and
``metadata["fraction_in_limits"]`` reports the share. Filter on it if needed.

Default size of the plain set (``--preset plain``): 12 episodes x 400 steps = 1200 s, splits
8 / 2 / 2.

**The identification set** (``DataConfig.dithered()``, ``generate-data`` default, written to
``data/pid_dithered.npz``): the same PID (``excitation.DitheredPID``) plus a PRBS-like
dither at 20 % of range on thrust, tilt set points and torques, drawn from its own generator
(independent of the noise), tilts up to the MPC's 0.6 rad, noise at 0.5 / 1 / 1.5 x the paper's
(``noise_scale (E,)``), and open-loop segments (``open_loop (E, T)``: 3 periods every 3 s from a calm
state) whose inputs do not react to the noise inside them; ``dither (E, T, 6)`` holds the dither
applied. 24 x 100 s, splits 16 / 4 / 4. The plain set (``--preset plain``, ``data/pid_steps.npz``) stays for
comparison.

Determinism: everything follows from ``seed`` through ``numpy.random.SeedSequence``; the
same seed and configuration give bit-identical arrays and the same ``content_sha256``
(a hash of the array names, dtypes, shapes and bytes, independent of zip timestamps).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.pid import CascadedPID
from quad_formation_env import dynamics
from quad_formation_env.config import make_config
from quad_formation_env.formation import Formation
from quad_formation_env.parallel_env import QuadFormationParallelEnv
from quad_formation_env.params import Disturbance
from quad_formation_env.rewards import violation_count
from quad_formation_env.state import ATTITUDE, ROTATIONAL, TRANSLATIONAL, U1

from .episodes import run_episode
from .excitation import DitheredPID
from .files import jsonable
from .progress import progress_bar

Vec3 = tuple[float, float, float]
SPLITS = ("train", "val", "test")
FORMAT_VERSION = 2
DITHERS = ("none", "prbs")
DITHER_CHANNELS = ("U1", "phi_cmd", "theta_cmd", "U2", "U3", "U4")
"""Columns of the ``dither`` array: thrust [N], tilt set points [rad], torques [N m]."""


@dataclass(frozen=True)
class RandomSteps:
    """Piecewise-constant position reference: ``points_m[j]`` from ``times_s[j]`` on.

    ``evaluate(t)`` -> ``(p, v, a)`` each ``(..., 3)``; velocity and acceleration are zero
    (a step reference). ``times_s`` starts at 0 and increases strictly.
    """

    times_s: tuple[float, ...]
    points_m: tuple[Vec3, ...]

    def __post_init__(self) -> None:
        t = np.asarray(self.times_s, dtype=float)
        p = np.asarray(self.points_m, dtype=float)
        if t.ndim != 1 or len(t) < 1 or p.shape != (len(t), 3) or t[0] != 0 or np.any(np.diff(t) <= 0):
            raise ValueError(f"RandomSteps needs K increasing times from 0 and (K, 3) points, got {t.shape}, {p.shape}")

    def evaluate(self, t):
        t = np.asarray(t, dtype=float)
        idx = np.clip(np.searchsorted(np.asarray(self.times_s), t, side="right") - 1, 0, len(self.times_s) - 1)
        p = np.asarray(self.points_m, dtype=float)[idx]
        return p, np.zeros_like(p), np.zeros_like(p)


@dataclass(frozen=True)
class DataConfig:
    """What ``generate`` produces. Defaults: 12 episodes x 100 s = 1200 s at 4 Hz."""

    n_episodes: int = 12
    """Episodes E (each becomes one train/val/test sequence)."""
    episode_s: float = 100.0
    """Length of one episode [s]."""
    hold_s: tuple[float, float] = (5.0, 15.0)
    """Range of the hold time of each step [s] (section 7.1: 5 to 15 s)."""
    box_low_m: Vec3 = (-10.0, -10.0, 0.0)
    """Lower corner of the box the targets stay in [m]."""
    box_high_m: Vec3 = (10.0, 10.0, 15.0)
    """Upper corner of that box [m]."""
    max_step_m: float = 6.0
    """Largest change of one target coordinate between two steps [m]."""
    yaw_range_rad: tuple[float, float] = (-math.pi / 3, math.pi / 3)
    """Range of the per-episode reference yaw psi_r [rad]."""
    gains: str = "datagen"
    """``agents.pid.GAIN_SETS`` name of the PID that flies (``"datagen"``: gentle, rate-limited)."""
    split_fractions: tuple[float, float, float] = (0.7, 0.15, 0.15)
    """Shares of episodes for train / val / test (each split gets at least one when E >= 3)."""
    max_attempts: int = 5
    """Redraws of a crashed episode before giving up."""
    max_tilt_rad: float | None = None
    """Tilt cap of the flying PID's thrust direction [rad] (``None``: the gain set's, 0.4 for ``"datagen"``)."""
    noise_scales: tuple[float, ...] = (1.0,)
    """White-noise intensity of episode ``e``: ``noise_scales[e % len]`` x the paper's 0.5 m/s, 0.3 rad/s."""
    dither: str = "none"
    """``"prbs"``: random binary dither, independent of the noise, on U1, the tilt set points and U2..U4."""
    dither_fraction: float = 0.25
    """Dither amplitude as a fraction of each channel's working range: torques ``f`` x the torque that moves
    a rate across its Table 2 bound (1 rad/s) in one period (``I / l / T``: 20.8 N m for U2, U3, 10 N m for
    U4; Table 2's 50 N m would tip the quad over), tilt set points ``f`` x the tilt cap, thrust ``f m g / 2``."""
    dither_max_hold: int = 3
    """Each dither level is held for ``U{1..dither_max_hold}`` control periods (a random telegraph / PRBS)."""
    open_loop_every: int = 0
    """Every this many periods an open-loop segment starts (0: none)."""
    open_loop_periods: int = 3
    """Length of an open-loop segment: the PID's U1 is held, its torques act in the first period only, then
    zero torque; the dither goes on. Inside a segment the inputs do not react to the noise (the windows that
    may carry a multi-step loss)."""
    env_overrides: dict[str, Any] = field(default_factory=dict)
    """Extra ``make_config`` fields for the plant (e.g. ``effects``, ``physics_hz``); a ``disturbance`` here
    replaces the paper intensities before ``noise_scales`` multiplies them."""

    @classmethod
    def dithered(cls, **overrides: Any) -> DataConfig:
        """The identification set: PRBS dither at 20 % of range, tilts up to the MPC's 0.6 rad,
        noise at 0.5/1/1.5 x the paper's, open-loop segments of 3 periods every 3 s, 24 x 100 s."""
        base = {"n_episodes": 24, "max_tilt_rad": 0.6, "noise_scales": (0.5, 1.0, 1.5), "dither": "prbs",
                "dither_fraction": 0.2,
                "open_loop_every": 12, "open_loop_periods": 3}
        return cls(**{**base, **overrides})

    def __post_init__(self) -> None:
        if int(self.n_episodes) != self.n_episodes or self.n_episodes < 1:
            raise ValueError(f"n_episodes must be a positive integer, got {self.n_episodes}")
        if not self.episode_s > 0:
            raise ValueError(f"episode_s must be > 0, got {self.episode_s}")
        lo, hi = self.hold_s
        if not 0 < lo <= hi:
            raise ValueError(f"hold_s must satisfy 0 < low <= high, got {self.hold_s}")
        if not np.all(np.asarray(self.box_low_m) < np.asarray(self.box_high_m)):
            raise ValueError(f"box_low_m must be below box_high_m, got {self.box_low_m}, {self.box_high_m}")
        if not self.max_step_m > 0:
            raise ValueError(f"max_step_m must be > 0, got {self.max_step_m}")
        fr = np.asarray(self.split_fractions, dtype=float)
        if fr.shape != (3,) or np.any(fr < 0) or not np.isclose(fr.sum(), 1.0):
            raise ValueError(f"split_fractions must be 3 non-negative shares summing to 1, got {self.split_fractions}")
        if self.max_attempts < 1:
            raise ValueError(f"max_attempts must be >= 1, got {self.max_attempts}")
        if self.max_tilt_rad is not None and not 0 < self.max_tilt_rad < math.pi / 2:
            raise ValueError(f"max_tilt_rad must be in (0, pi/2) or None, got {self.max_tilt_rad}")
        if not self.noise_scales or min(self.noise_scales) < 0:
            raise ValueError(f"noise_scales must be a non-empty tuple of scales >= 0, got {self.noise_scales}")
        if self.dither not in DITHERS:
            raise ValueError(f"dither must be one of {DITHERS}, got {self.dither!r}")
        if not 0 <= self.dither_fraction <= 0.5 or int(self.dither_max_hold) < 1:
            raise ValueError(f"need 0 <= dither_fraction <= 0.5 and dither_max_hold >= 1, got "
                             f"{self.dither_fraction}, {self.dither_max_hold}")
        if self.open_loop_every < 0 or self.open_loop_periods < 1 or (
                self.open_loop_every and self.open_loop_every <= self.open_loop_periods):
            raise ValueError(f"need open_loop_every = 0 or > open_loop_periods >= 1, got {self.open_loop_every}, "
                             f"{self.open_loop_periods}")

    @property
    def total_s(self) -> float:
        return self.n_episodes * self.episode_s


def random_steps(rng: np.random.Generator, duration_s: float, cfg: DataConfig, start_m: np.ndarray) -> RandomSteps:
    """A ``RandomSteps`` reference over ``duration_s`` whose first target is ``start_m`` plus a step."""
    lo, hi = np.asarray(cfg.box_low_m), np.asarray(cfg.box_high_m)
    times, points, t, p = [], [], 0.0, np.asarray(start_m, dtype=float)
    while t < duration_s:
        p = np.clip(p + rng.uniform(-cfg.max_step_m, cfg.max_step_m, 3), lo, hi)
        times.append(t)
        points.append(tuple(float(x) for x in p))
        t += float(rng.uniform(*cfg.hold_s))
    return RandomSteps(tuple(times), tuple(points))


def eq1_inputs(u1_n: np.ndarray, attitude_rad: np.ndarray) -> np.ndarray:
    """``[U1, u_x, u_y] (..., 3)`` from thrust ``(...,)`` and attitude ``(..., 3)`` via eq. (1)."""
    direction = dynamics.thrust_direction(attitude_rad)
    return np.stack([u1_n, direction[..., 0], direction[..., 1]], -1)


def split_assignment(n: int, fractions: tuple[float, float, float], rng: np.random.Generator) -> np.ndarray:
    """``(n,)`` split names, a seeded permutation with ``round`` shares (val and test get at
    least one episode each when ``n >= 3`` and their share is positive)."""
    n_val = int(round(fractions[1] * n))
    n_test = int(round(fractions[2] * n))
    if n >= 3:
        n_val = max(n_val, 1 if fractions[1] > 0 else 0)
        n_test = max(n_test, 1 if fractions[2] > 0 else 0)
    n_train = max(n - n_val - n_test, 0)
    labels = np.array(["train"] * n_train + ["val"] * n_val + ["test"] * n_test)[:n]
    return labels[rng.permutation(n)]


def _episode_config(cfg: DataConfig, steps: RandomSteps, psi_ref: float, start_m: np.ndarray, noise_scale: float):
    formation = Formation(np.zeros((1, 3)), start_m[None, :], 0, np.zeros((1, 1), bool), "single")
    base = cfg.env_overrides.get("disturbance", Disturbance())
    noise = dataclasses.replace(base, translational_mps=base.translational_mps * noise_scale,
                                rotational_radps=base.rotational_radps * noise_scale)
    return make_config("tracking", **{
        **cfg.env_overrides, "formation": formation, "trajectory": steps, "duration_s": cfg.episode_s,
        "psi_ref_rad": psi_ref, "disturbance": noise, **CascadedPID.env_overrides(hierarchy="paper"),
    })


def _fly(env_cfg, cfg: DataConfig, seed: int, dither_seed: int) -> dict[str, np.ndarray] | None:
    """One episode (``evaluation.run_episode``); ``None`` if the quad crashed."""
    env = QuadFormationParallelEnv(config=env_cfg)
    pid = DitheredPID(env.public_config, cfg, dither_seed)
    commands: list[np.ndarray] = []

    def grab(_env) -> None:  # after each step: the [U1, u_x, u_y] the PID commanded for it
        if "u_translational" in pid.diagnostics:
            commands.append(pid.diagnostics["u_translational"][0].copy())

    result = run_episode(env, pid, seed, on_step=grab)
    if not result.completed:
        return None
    rec = result.record
    return {"states": rec.states[:, 0], "applied": rec.actions[:, 0], "commands": np.array(commands),
            "dither": np.array(pid.log["dither"]), "open_loop": np.array(pid.log["open_loop"], dtype=bool)}


def one_step_rmse(states: np.ndarray, inputs: np.ndarray, params, dt_s: float, n_substeps: int) -> float:
    """RMSE of the nominal translational model's one-step prediction, ``states (E, T+1, 6)``,
    ``inputs (E, T, 3)`` (no wind, no drag: the model the RNN must beat)."""
    pred = dynamics.translational_rollout(states[:, :-1], inputs[:, :, None, :], params, dt_s, n_substeps)[:, :, 0]
    return float(np.sqrt(np.mean((pred - states[:, 1:]) ** 2)))


def fly_episode(task: tuple[DataConfig, int, int]) -> dict[str, Any]:
    """Episode ``e`` of the data set ``(config, seed, e)``: its arrays (``_fly``), ``psi`` and the
    number of crashed attempts redrawn before it (``rejected``). Depends on nothing else, so the
    episodes can run in any order, on any executor (``agents.lab.executors``)."""
    cfg, seed, e = task
    seq = np.random.SeedSequence(seed).spawn(cfg.n_episodes + 1)[e + 1]
    for rejected, attempt_seq in enumerate(seq.spawn(cfg.max_attempts)):
        rng = np.random.default_rng(attempt_seq)
        start = rng.uniform(cfg.box_low_m, cfg.box_high_m)
        steps = random_steps(rng, cfg.episode_s, cfg, start)
        psi = float(rng.uniform(*cfg.yaw_range_rad))
        env_cfg = _episode_config(cfg, steps, psi, start, cfg.noise_scales[e % len(cfg.noise_scales)])
        run = _fly(env_cfg, cfg, int(rng.integers(2**31)), int(rng.integers(2**31)))
        if run is not None:
            return {**run, "psi": np.array(psi), "rejected": np.array(rejected)}
    raise RuntimeError(f"episode {e} crashed in all {cfg.max_attempts} attempts; use gentler DataConfig "
                       "settings (smaller max_step_m, gains='datagen')")


def _episode_settings(cfg: DataConfig, seed: int, e: int) -> str:
    return json.dumps({"data_config": jsonable(dataclasses.asdict(cfg)), "seed": int(seed), "episode": int(e),
                       "format_version": FORMAT_VERSION}, sort_keys=True)


def _stored(path: Path, settings: str, code: str) -> tuple[dict[str, Any] | None, str]:
    """``(arrays, "reused")`` of a stored episode, or ``(None, why)`` (``"other code"``: same settings,
    another ``code_fingerprint``)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            if str(data["settings"]) != settings:
                return None, "other settings"
            if "code" not in data.files or str(data["code"]) != code:
                return None, "other code"
            return {k: data[k] for k in data.files if k not in ("settings", "code")}, "reused"
    except FileNotFoundError:
        return None, "missing"
    except (OSError, ValueError, KeyError):
        return None, "unreadable"


def generate(config: DataConfig | None = None, seed: int = 0, progress: bool = False, executor: Any = None,
             store_dir: str | Path | None = None, resume: bool = True,
             log: Any = None) -> tuple[dict, dict]:
    """Fly the episodes; returns ``(arrays, metadata)`` (see the module docstring).

    ``executor`` (``agents.lab.executors``; default serial) flies the episodes (``fly_episode``),
    with the same arrays whatever the executor. With ``store_dir`` each episode is written there
    as it finishes (``episode_<e>_<key>.npz``, atomic, with the ``code_fingerprint``) and, with
    ``resume``, episodes already there with the same settings and code are read back; ``log``
    gets one line about them, and one about those made by other code (flown again). A signal
    never cuts an episode's writing (``interrupts.run_tasks``; ``interrupts.KEPT`` counts them)."""
    from . import interrupts
    from .executors import SerialExecutor
    from .files import atomic_write
    from .provenance import code_fingerprint

    cfg = config or DataConfig()
    t0 = time.perf_counter()
    split_seq = np.random.SeedSequence(seed).spawn(1)[0]
    settings = [_episode_settings(cfg, seed, e) for e in range(cfg.n_episodes)]
    store = Path(store_dir) if store_dir is not None else None
    paths = [store / f"episode_{e:04d}_{hashlib.sha256(s.encode()).hexdigest()[:12]}.npz" if store else None
             for e, s in enumerate(settings)]
    code = json.dumps(code_fingerprint(), sort_keys=True)
    episodes: list[Any] = [None] * cfg.n_episodes
    stale = 0
    if store is not None:
        interrupts.KEPT.watch(store)
    if store is not None and resume:
        for p in paths:  # kept unless read back as something else
            if p.exists():
                interrupts.KEPT.add(store, p.name)
        for e, (p, s) in enumerate(zip(paths, settings, strict=True)):
            episodes[e], why = _stored(p, s, code)
            if episodes[e] is None:
                interrupts.KEPT.discard(store, p.name)
                stale += why == "other code"
    todo = [e for e, r in enumerate(episodes) if r is None]
    if log is not None and stale:
        log(f"{stale} stored episode{'s were' if stale > 1 else ' was'} made by other code: flying "
            f"{'them' if stale > 1 else 'it'} again")
    if log is not None and store is not None and len(todo) < cfg.n_episodes:
        log(f"resuming: {cfg.n_episodes - len(todo)} of {cfg.n_episodes} episodes read from {store}")
    bar = progress_bar(cfg.n_episodes, progress, "episodes", unit="ep")
    bar.update(cfg.n_episodes - len(todo))
    ex = executor if executor is not None and len(todo) > 1 else SerialExecutor()
    errors = []

    def finished(o) -> None:
        e = todo[o.index]
        bar.update(1)
        if o.error is not None:
            errors.append(f"episode {e}: {o.error}")
            return
        episodes[e] = o.value
        if store is not None:
            store.mkdir(parents=True, exist_ok=True)
            atomic_write(paths[e], lambda p, v=o.value, s=settings[e]: np.savez(p, settings=np.array(s),
                                                                                code=np.array(code), **v))
            interrupts.KEPT.add(store, paths[e].name)

    try:
        interrupts.run_tasks(ex, fly_episode, [(cfg, seed, e) for e in todo], finished)
    finally:
        bar.close()
    if errors:
        raise RuntimeError(f"{len(errors)} of {cfg.n_episodes} episodes failed ({'; '.join(errors[:3])})"
                           + ("; the others are stored: rerun to resume" if store is not None else ""))
    psis = [float(r["psi"]) for r in episodes]
    rejected = int(sum(int(r["rejected"]) for r in episodes))
    env_cfg = _episode_config(cfg, RandomSteps((0.0,), ((0.0, 0.0, 0.0),)), 0.0, np.zeros(3), 1.0)  # shared fields
    states = np.stack([r["states"] for r in episodes])
    applied = np.stack([r["applied"] for r in episodes])
    att = states[..., ATTITUDE]
    u_start = eq1_inputs(applied[..., U1], att[:, :-1])
    u_end = eq1_inputs(applied[..., U1], att[:, 1:])
    trans_inputs = 0.5 * (u_start + u_end)
    n_steps = applied.shape[1]
    arrays = {
        "translational_states": states[..., TRANSLATIONAL],
        "translational_inputs": trans_inputs,
        "rotational_states": states[..., ROTATIONAL],
        "rotational_inputs": applied[..., 1:4],
        "translational_commands": np.stack([r["commands"] for r in episodes]),
        "state_in_limits": violation_count(states, env_cfg.limits) == 0,
        "split": split_assignment(cfg.n_episodes, cfg.split_fractions, np.random.default_rng(split_seq)),
        "times_s": np.arange(n_steps + 1) / env_cfg.control_hz,
        "psi_ref_rad": np.array(psis),
        "noise_scale": np.array([cfg.noise_scales[e % len(cfg.noise_scales)] for e in range(cfg.n_episodes)]),
        "dither": np.stack([r["dither"] for r in episodes]),
        "open_loop": np.stack([r["open_loop"] for r in episodes]),
    }
    xs, p, dt, ns = arrays["translational_states"], env_cfg.params, env_cfg.control_dt_s, env_cfg.n_substeps
    metadata = {
        "format_version": FORMAT_VERSION,
        "seed": seed,
        "data_config": jsonable(dataclasses.asdict(cfg)),
        "plant": {**{k: jsonable(dataclasses.asdict(getattr(env_cfg, k))) for k in ("params", "limits", "effects")},
                  "disturbance": jsonable(dataclasses.asdict(cfg.env_overrides.get("disturbance", Disturbance())))},
        "noise_scales": list(cfg.noise_scales),
        "control_hz": env_cfg.control_hz,
        "physics_hz": env_cfg.physics_hz,
        "action_mode": env_cfg.action_mode,
        "n_episodes": cfg.n_episodes,
        "steps_per_episode": int(n_steps),
        "total_s": float(cfg.n_episodes * n_steps / env_cfg.control_hz),
        "split_counts": {s: int(np.sum(arrays["split"] == s)) for s in SPLITS},
        "rejected_episodes": rejected,
        "fraction_in_limits": float(arrays["state_in_limits"].mean()),
        "one_step_rmse": {
            "trapezoid (stored)": one_step_rmse(xs, trans_inputs, p, dt, ns),
            "start_of_step": one_step_rmse(xs, u_start, p, dt, ns),
            "commanded": one_step_rmse(xs, arrays["translational_commands"], p, dt, ns),
        },
        "generation_s": time.perf_counter() - t0,
        "content_sha256": content_sha256(arrays),
    }
    return arrays, metadata


DEFAULT_DATA = Path("data/pid_dithered.npz")
"""Where ``train-rnn`` and ``predict-report`` look for the identification set (``DataConfig.dithered``)."""
PLAIN_DATA = Path("data/pid_steps.npz")
"""The plain (undithered) set, kept for comparison."""
PRESETS = {"plain": DataConfig, "dithered": DataConfig.dithered}
"""``generate-data --preset``: named ``DataConfig`` factories."""


def ensure_data(path: str | Path, preset: str = "dithered", seed: int = 0, progress: bool = False) -> Path:
    """``path`` (``.npz``) if it exists, else the ``preset`` data set (``seed``) generated and saved there."""
    path = Path(path).with_suffix(".npz")
    if path.exists():
        return path
    if preset not in PRESETS:
        raise ValueError(f"unknown data preset {preset!r}; valid: {sorted(PRESETS)}")
    print(f"{path} not found: generating the {preset!r} PID data set (seed {seed}) first", file=sys.stderr)
    arrays, meta = generate(PRESETS[preset](), seed=seed, progress=progress)
    save(arrays, meta, path)
    return path


def content_sha256(arrays: dict[str, np.ndarray]) -> str:
    """sha256 over every array's name, dtype, shape and bytes, in name order."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def save(arrays: dict, metadata: dict, path: str | Path) -> tuple[Path, Path]:
    """Write ``path`` (``.npz``, no pickled objects) and ``path`` with ``.json`` (metadata)."""
    path = Path(path).with_suffix(".npz")
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **arrays)
    meta_path = path.with_suffix(".json")
    meta_path.write_text(json.dumps({**metadata, "file": path.name}, indent=2, sort_keys=True))
    return path, meta_path


def load(path: str | Path) -> tuple[dict[str, np.ndarray], dict]:
    """Read a data set written by ``save``; checks the content hash against the metadata."""
    path = Path(path).with_suffix(".npz")
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(path.with_suffix(".json").read_text())
    if content_sha256(arrays) != meta.get("content_sha256"):
        raise ValueError(f"{path}: content hash does not match {path.with_suffix('.json').name}; "
                         "the file is corrupt or stale")
    return arrays, meta
