"""Episodes as independent tasks: run them through an executor, write each one as it finishes, resume.

An ``EpisodeTask`` is everything that determines one episode: the policy (a policy spec,
``agents.presets``, so that it pickles to worker processes and Ray), its constructor keywords,
the scenario, the ``make_config`` overrides and the seed, with the ``Condition`` they resolve to
(policy spec, ``EnvConfig``, scoring grid), resolved once in the caller. ``fly(task)`` builds a fresh env and
a fresh policy for it and flies ``evaluation.run_episode``, so an episode's result depends
on nothing else: not on the episodes before it in the same process, not on the executor,
not on the number of workers (``tests/integration/test_executors.py`` holds serial, process
pool and Ray results bit-identical; only the measured compute times ``ms_*`` differ, ``is_timing``).

``run_episodes(tasks, executor, store)`` returns one ``EpisodeResult`` or ``Failure`` per
task, in task order, with one progress bar over all of them. With an ``EpisodeStore``:

- every finished episode is written at once (``<key>_seed<k>.json`` with its settings, the
  code fingerprint and the metrics, plus ``<key>_seed<k>.npz`` with the record when it has
  one), each file written to a temporary name and renamed (atomic), the JSON last: a run
  killed at any moment, SIGKILL included, leaves only complete episodes and loses only those
  in flight; SIGINT / SIGTERM lose none that a worker finished (``agents.lab.interrupts``);
- with ``resume=True`` an episode whose JSON is on disk with the same settings and the same
  code fingerprint (and a record when one is needed) is read back instead of flown. The
  metrics go through JSON exactly (``repr`` floats round-trip), so a resumed run's summary
  equals an uninterrupted one's. Settings = policy, constructor keywords, scenario,
  overrides, seed and scoring grid; they name the file (``EpisodeTask.key``). The
  fingerprint (``provenance.code_fingerprint``: package version, SHA-256 of the env's and the
  controllers' sources and the shipped weights, numpy / numba / torch / SB3 / Gymnasium /
  PettingZoo versions) is only stored: an episode with the same settings made by other code
  is flown again (its file overwritten), and ``log`` says how many once.

A task whose worker died twice, or that raised, is a ``Failure`` (seed and one-line reason);
the others go on, and the caller reports it.

One episode itself (``run_episode``, ``EpisodeResult``) lives here too, below
``agents.lab.evaluation``, which uses it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents.base import Policy
from agents.presets import PolicySpec, config_with_needs, resolve
from quad_formation_env.config import SCENARIOS, EnvConfig
from quad_formation_env.metrics import EpisodeRecord, EpisodeRecorder, compute_metrics
from quad_formation_env.parallel_env import QuadFormationParallelEnv

from . import interrupts
from .executors import Executor, SerialExecutor
from .files import atomic_write, jsonable, safe_name
from .progress import progress_bar
from .provenance import code_fingerprint


@dataclass
class EpisodeResult:
    """One seed: its metrics, whether every quad flew to the end, and (optionally) the record."""

    seed: int
    metrics: dict[str, float]
    completed: bool
    steps: int
    record: EpisodeRecord | None = None
    wall_s: float = 0.0
    """Wall time of the episode's flight (reset to the last step) [s]; measured, so not part of the
    bit-identical results."""


def run_episode(env: QuadFormationParallelEnv, policy: Policy, seed: int, record: bool = True,
                grid_hz: float | None = None, on_step: Callable[[QuadFormationParallelEnv], None] | None = None,
                ) -> EpisodeResult:
    """Fly one episode of ``policy`` on ``env`` from ``reset(seed)``; the policy is reset with ``seed``.

    ``on_step(env)`` is called after the reset and after every step (e.g. to grab frames)."""
    t_start = time.perf_counter()
    policy.reset(seed=seed)
    obs, _ = env.reset(seed=seed)
    recorder = EpisodeRecorder(env)
    recorder.start()
    if on_step is not None:
        on_step(env)
    steps = 0
    crashed = False
    while env.agents:
        live_obs = {a: obs[a] for a in env.agents}
        t0 = time.perf_counter()
        actions = policy.act(live_obs)
        dt = time.perf_counter() - t0
        obs, rewards, terminations, truncations, infos = env.step(actions)
        recorder.add(rewards, terminations, infos, compute_time_s=dt)
        crashed |= any(terminations.values())
        steps += 1
        if on_step is not None:
            on_step(env)
    rec = recorder.finish()
    metrics = compute_metrics(rec, grid_hz=grid_hz or env.config.control_hz)
    completed = not crashed and steps == env.config.n_steps
    return EpisodeResult(int(seed), metrics, completed, steps, rec if record else None,
                         time.perf_counter() - t_start)


STORE_FORMAT = "quad-formation-episode/2"


def is_timing(metric: str) -> bool:
    """Whether a ``compute_metrics`` key is a measured compute time (``ms_*``: ``ms_per_step``,
    ``ms_per_period``), the only figures that differ between runs, executors and workers."""
    return metric.startswith("ms_")


@dataclass(frozen=True)
class Condition:
    """What the tasks of one condition share, resolved once at the entry: the policy spec with its
    resolved keywords, the env's ``EnvConfig`` (scenario, overrides and what the policy needs) and the
    scoring grid [Hz] (the scenario's control rate with the overrides, whatever the policy's rate)."""

    policy: PolicySpec
    config: EnvConfig
    grid_hz: float
    needs: dict[str, Any] = field(default_factory=dict)
    """What the policy asked of the env (``PolicySpec.env_overrides``)."""


def resolve_condition(policy: Any, scenario: str, overrides: dict[str, Any] | None = None,
                      policy_kwargs: dict[str, Any] | None = None, grid_hz: float | None = None) -> Condition:
    """The ``Condition`` of a policy spec (``agents.presets.resolve``) on ``scenario`` with ``overrides``;
    ``ValueError`` for unknown names, bad values or overrides that contradict the policy."""
    spec = resolve(policy, **dict(policy_kwargs or {})).resolved()
    overrides = dict(overrides or {})
    needs = spec.env_overrides()
    config = config_with_needs(scenario, overrides, needs)
    if grid_hz is None:
        grid_hz = float(overrides.get("control_hz", SCENARIOS[scenario].get("control_hz", _DEFAULT_HZ)))
    return Condition(spec, config, float(grid_hz), needs)


_DEFAULT_HZ = next(f.default for f in dataclasses.fields(EnvConfig) if f.name == "control_hz")


@dataclass(frozen=True)
class EpisodeTask:
    """One episode to fly: ``policy`` (a policy spec: preset name, ``module:attr``, ``sb3:PATH.zip``,
    a ``PolicySpec`` or a policy class), its ``policy_kwargs``, the ``scenario`` with ``overrides``
    (``make_config`` fields), the env / policy ``seed``, whether to keep the ``EpisodeRecord``
    (``record``) and the scoring grid (``None``: the scenario's control rate with ``overrides``).

    The task resolves its ``Condition`` once when built; ``with_seed`` shares it, and it travels
    to workers with the task, so nothing downstream resolves or validates again."""

    policy: Any
    scenario: str
    seed: int
    overrides: dict[str, Any] = field(default_factory=dict)
    policy_kwargs: dict[str, Any] = field(default_factory=dict)
    record: bool = True
    grid_hz: float | None = None
    condition: Condition | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        if self.condition is None:
            object.__setattr__(self, "condition", resolve_condition(self.policy, self.scenario, self.overrides,
                                                                    self.policy_kwargs, self.grid_hz))

    def with_seed(self, seed: int) -> EpisodeTask:
        """The same condition with another seed (resolved once for both)."""
        return dataclasses.replace(self, seed=int(seed), condition=self.condition)

    def settings(self) -> dict[str, Any]:
        """JSON-ready: everything the task says about the episode (see the module docstring); the code that
        flies it is ``provenance.code_fingerprint``."""
        c = self.condition
        return jsonable({"policy": c.policy.id, "policy_kwargs": dict(c.policy.kwargs), "scenario": self.scenario,
                         "overrides": self.overrides, "seed": int(self.seed), "grid_hz": c.grid_hz})

    def key(self) -> str:
        """12 hex digits of the SHA-256 of the settings without the seed (one per condition)."""
        s = {k: v for k, v in self.settings().items() if k != "seed"}
        return hashlib.sha256(json.dumps(s, sort_keys=True).encode()).hexdigest()[:12]

    def stem(self) -> str:
        """``<policy>@<scenario>_<key>_seed<k>`` (``PolicySpec.file_stem``: ``/`` -> ``+``)."""
        return f"{self.condition.policy.file_stem()}@{safe_name(self.scenario)}_{self.key()}_seed{int(self.seed)}"


@dataclass
class Failure:
    """A task that did not give a result: its seed and why (one line)."""

    seed: int
    reason: str


def _env_and_policy(task: EpisodeTask) -> tuple[QuadFormationParallelEnv, Callable[[], Policy]]:
    """A fresh env for ``task`` and a builder of its fresh policy (called after the env exists)."""
    c = task.condition
    return QuadFormationParallelEnv(config=c.config), lambda: c.policy.build(c.config.public(), plant=c.config)


def fly(task: EpisodeTask):
    """Fly one episode from scratch (fresh env and policy); returns an ``EpisodeResult``."""
    env, policy = _env_and_policy(task)
    try:
        return run_episode(env, policy(), task.seed, record=task.record, grid_hz=task.condition.grid_hz)
    finally:
        env.close()


def warm_up(tasks: Sequence[EpisodeTask]) -> None:
    """Build each task's env and policy and fly two steps, once per (policy, scenario): loads the
    compiled kernels and the weights a worker needs before its first episode (``ProcessExecutor.warm``).
    Changes no result: every episode builds its own env and policy. Failures are left to the episode."""
    seen = set()
    for task in tasks:
        key = (task.condition.policy.id, task.scenario)
        if key in seen:
            continue
        seen.add(key)
        try:
            env, build = _env_and_policy(task)
            try:
                policy = build()
                obs, _ = env.reset(seed=0)
                policy.reset(seed=0)
                for _ in range(2):
                    obs, *_ = env.step(policy.act(obs))
            finally:
                env.close()
        except Exception:  # noqa: BLE001, S112 -- the episode itself reports what fails
            continue


class EpisodeStore:
    """A folder of finished episodes (see the module docstring)."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)

    def paths(self, task: EpisodeTask) -> tuple[Path, Path]:
        stem = task.stem()
        return self.folder / f"{stem}.json", self.folder / f"{stem}.npz"

    def lookup(self, task: EpisodeTask) -> tuple[EpisodeResult | None, str]:
        """``(stored EpisodeResult, "reused")``, or ``(None, why)``: ``"missing"``, ``"unreadable"``,
        ``"other settings"`` or ``"other code"`` (same settings, another ``code_fingerprint``)."""
        js, npz = self.paths(task)
        try:
            data = json.loads(js.read_text())
        except FileNotFoundError:
            return None, "missing"
        except (OSError, ValueError):
            return None, "unreadable"
        if not isinstance(data, dict) or data.get("settings") != task.settings():
            return None, "other settings"
        if data.get("format") != STORE_FORMAT or data.get("code") != code_fingerprint():
            return None, "other code"
        record = None
        if task.record:
            if not data.get("record_file"):
                return None, "other settings"
            try:
                record = EpisodeRecord.load_npz(npz)
            except (OSError, ValueError, KeyError):
                return None, "unreadable"
        try:
            return EpisodeResult(int(data["seed"]), data["metrics"], bool(data["completed"]), int(data["steps"]),
                                 record, float(data.get("wall_s", 0.0))), "reused"
        except (KeyError, TypeError, ValueError):
            return None, "unreadable"

    def load(self, task: EpisodeTask):
        """The stored ``EpisodeResult`` of ``task``, or ``None`` if missing, unreadable, different or made by
        other code (``lookup`` says which)."""
        return self.lookup(task)[0]

    def save(self, task: EpisodeTask, result) -> None:
        """Write ``result`` (record first, then the JSON that marks the episode done)."""
        self.folder.mkdir(parents=True, exist_ok=True)
        js, npz = self.paths(task)
        if result.record is not None:
            atomic_write(npz, result.record.save_npz)
        data = {"format": STORE_FORMAT, "settings": task.settings(), "code": code_fingerprint(),
                "seed": int(result.seed), "completed": bool(result.completed), "steps": int(result.steps),
                "metrics": result.metrics, "wall_s": float(result.wall_s),
                "record_file": npz.name if result.record is not None else None}
        atomic_write(js, lambda p: p.write_text(json.dumps(data, indent=1, sort_keys=True)))


def run_episodes(tasks: Sequence[EpisodeTask], executor: Executor | None = None, store: EpisodeStore | None = None,
                 resume: bool = True, progress: bool = False, desc: str = "episodes",
                 log: Callable[[str], None] | None = None) -> list:
    """One ``EpisodeResult`` or ``Failure`` per task, in task order (see the module docstring).

    ``executor`` defaults to ``SerialExecutor``; a single remaining task always runs here
    (a worker would only add its start-up). ``log`` gets one line about resumed episodes and
    one about stored episodes made by other code. ``interrupts.KEPT`` follows the store's
    finished episodes of these tasks; a signal never cuts an episode's writing."""
    tasks = list(tasks)
    out: list[Any] = [None] * len(tasks)
    stale = 0
    if store is not None:
        interrupts.KEPT.watch(store.folder)
    if store is not None and resume:
        stems = [t.stem() for t in tasks]
        for t, stem in zip(tasks, stems, strict=True):  # kept unless read back as something else
            if store.paths(t)[0].exists():
                interrupts.KEPT.add(store.folder, stem)
        for i, t in enumerate(tasks):
            out[i], why = store.lookup(t)
            if out[i] is None:
                interrupts.KEPT.discard(store.folder, stems[i])
                stale += why == "other code"
    todo = [i for i, r in enumerate(out) if r is None]
    if log is not None and stale:
        log(f"{stale} stored episode{'s were' if stale > 1 else ' was'} made by other code: flying "
            f"{'them' if stale > 1 else 'it'} again")
    if log is not None and store is not None and len(todo) < len(tasks):
        log(f"resuming: {len(tasks) - len(todo)} of {len(tasks)} episodes read from {store.folder}")
    bar = progress_bar(len(tasks), progress, desc, unit="episode")
    bar.update(len(tasks) - len(todo))
    ex = executor if executor is not None and len(todo) > 1 else SerialExecutor()

    def finished(o) -> None:
        i = todo[o.index]
        if o.error is None:
            out[i] = o.value
            if store is not None:
                store.save(tasks[i], o.value)
                interrupts.KEPT.add(store.folder, tasks[i].stem())
        else:
            out[i] = Failure(int(tasks[i].seed), o.error)
        bar.update(1)

    try:
        interrupts.run_tasks(ex, fly, [tasks[i] for i in todo], finished)
    finally:
        bar.close()
    return out


__all__ = ["Condition", "EpisodeResult", "EpisodeTask", "EpisodeStore", "Failure", "fly", "is_timing",
           "resolve_condition", "run_episode", "run_episodes", "warm_up"]
