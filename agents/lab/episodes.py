"""Episodes as independent tasks: run them through an executor, write each one as it finishes, resume.

An ``EpisodeTask`` is everything that determines one episode: the policy (a registry name
or a class, so that it pickles to worker processes and Ray), its constructor keywords, the
scenario, the ``make_config`` overrides and the seed. ``fly(task)`` builds a fresh env and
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

One episode itself (``run_episode``, ``EpisodeResult``, ``build_config``, ``resolve_policy``)
and the small helpers it writes with (``jsonable``, ``progress_bar``) live here too, below
``agents.lab.evaluation``, which uses and re-exports them (no import cycle).
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.base import POLICIES, Policy, policy_class
from quad_formation_env.config import SCENARIOS, PublicConfig, make_config
from quad_formation_env.metrics import EpisodeRecord, EpisodeRecorder, compute_metrics
from quad_formation_env.parallel_env import QuadFormationParallelEnv

from . import interrupts
from .executors import Executor, SerialExecutor
from .provenance import code_fingerprint

PolicySpec = str | type | Callable[[PublicConfig], Policy]
"""A registry name (``agents.base.POLICIES``), a policy class, or a factory ``config -> Policy``
(a factory may carry an ``env_overrides`` attribute like a class)."""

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


HARNESS_POLICIES = {"oracle_mpc": "agents.lab.oracle:OracleMPC",
                    "rnn_mpc_identified": "agents.lab.identified:IdentifiedRNNMPC"}
"""Reference rows only the harness builds (they receive the plant), as ``"module:Class"`` entry points
imported on first use (as Gymnasium registers envs): ``agents.lab.identified`` flies episodes itself,
so importing it here would close a cycle."""


def resolve_policy(policy: PolicySpec) -> tuple[str, Callable[..., Policy], Callable[..., dict]]:
    """``(display name, factory(config, **kw), env_overrides(**kw))`` for a policy spec."""
    if isinstance(policy, str) and policy in HARNESS_POLICIES:
        module, _, attr = HARNESS_POLICIES[policy].partition(":")
        cls = getattr(importlib.import_module(module), attr)
        return policy, cls, cls.env_overrides
    if isinstance(policy, str):
        cls = policy_class(policy)  # ValueError listing the valid names
        return policy, cls, cls.env_overrides
    if callable(policy):
        name = getattr(policy, "name", None) or getattr(policy, "__name__", type(policy).__name__)
        overrides = getattr(policy, "env_overrides", None) or (lambda **_: {})
        return str(name), policy, overrides
    raise ValueError(f"policy must be a name from {sorted(POLICIES)}, a policy class or a factory, got {policy!r}")


def build_policy(factory: Callable[..., Policy], config, kwargs: dict[str, Any]) -> Policy:
    """``factory(config.public(), **kwargs)``; a harness-only reference (``harness_plant``, e.g. the oracle
    MPC) also gets the full ``EnvConfig`` as ``plant``: no shipped policy ever sees the plant effects."""
    if getattr(factory, "harness_plant", False):
        kwargs = {**kwargs, "plant": config}
    return factory(config.public(), **kwargs)


def build_config(scenario: str, overrides: dict[str, Any] | None, policy_overrides: dict[str, Any]):
    """``make_config(scenario, **overrides, **policy_overrides)``; conflicting values raise ``ValueError``."""
    if scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}; valid: {sorted(SCENARIOS)}")
    overrides = dict(overrides or {})
    clash = {k for k in set(overrides) & set(policy_overrides) if overrides[k] != policy_overrides[k]}
    if clash:
        raise ValueError(f"overrides {sorted(clash)} conflict with what the policy needs: "
                         f"{ {k: policy_overrides[k] for k in sorted(clash)} }")
    return make_config(scenario, **{**overrides, **policy_overrides})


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


def jsonable(x: Any) -> Any:
    """``x`` with dataclasses, arrays, numpy scalars and non-finite floats turned into JSON values."""
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return {"type": type(x).__name__, **jsonable(dataclasses.asdict(x))}
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return str(x)
    if isinstance(x, (str, int, float, bool)) or x is None:
        return x
    return repr(x)


class _NoBar:
    def update(self, n: int = 1) -> None:
        pass

    def close(self) -> None:
        pass


def progress_bar(total: int, enabled: bool, desc: str, unit: str = "seed"):
    """A tqdm bar (imported lazily) or a do-nothing stand-in."""
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit)


STORE_FORMAT = "quad-formation-episode/2"


def is_timing(metric: str) -> bool:
    """Whether a ``compute_metrics`` key is a measured compute time (``ms_*``: ``ms_per_step``,
    ``ms_per_period``), the only figures that differ between runs, executors and workers."""
    return metric.startswith("ms_")


@dataclass(frozen=True)
class EpisodeTask:
    """One episode to fly: ``policy`` (registry name or class), its ``policy_kwargs``, the
    ``scenario`` with ``overrides`` (``make_config`` fields), the env / policy ``seed``, and
    whether to keep the ``EpisodeRecord`` (``record``)."""

    policy: Any
    scenario: str
    seed: int
    overrides: dict[str, Any] = field(default_factory=dict)
    policy_kwargs: dict[str, Any] = field(default_factory=dict)
    record: bool = True
    grid_hz: float | None = None
    """Scoring grid [Hz] (``None``: the scenario's control rate with ``overrides``)."""

    def policy_id(self) -> str:
        p = self.policy
        if isinstance(p, str):
            return p
        if isinstance(p, type):
            return f"{p.__module__}:{p.__qualname__}"
        raise ValueError(f"an EpisodeTask needs a registry name or a policy class (picklable), got {p!r}")

    def settings(self) -> dict[str, Any]:
        """JSON-ready: everything the task says about the episode (see the module docstring); the code that
        flies it is ``provenance.code_fingerprint``."""
        return jsonable({"policy": self.policy_id(), "policy_kwargs": self.policy_kwargs, "scenario": self.scenario,
                         "overrides": self.overrides, "seed": int(self.seed), "grid_hz": self.grid_hz})

    def key(self) -> str:
        """12 hex digits of the SHA-256 of the settings without the seed (one per condition)."""
        s = {k: v for k, v in self.settings().items() if k != "seed"}
        return hashlib.sha256(json.dumps(s, sort_keys=True).encode()).hexdigest()[:12]

    def stem(self) -> str:
        name = self.policy if isinstance(self.policy, str) else getattr(self.policy, "name", self.policy.__name__)
        return f"{safe_name(str(name))}_{safe_name(self.scenario)}_{self.key()}_seed{int(self.seed)}"


@dataclass
class Failure:
    """A task that did not give a result: its seed and why (one line)."""

    seed: int
    reason: str


def safe_name(name: str) -> str:
    """``name`` with every character but letters, digits, ``-`` and ``_`` replaced by ``_``."""
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)


def _env_and_policy(task: EpisodeTask) -> tuple[QuadFormationParallelEnv, Callable[[], Policy]]:
    """A fresh env for ``task`` and a builder of its fresh policy (called after the env exists)."""
    _, factory, env_overrides = resolve_policy(task.policy)
    kwargs = dict(task.policy_kwargs)
    config = build_config(task.scenario, task.overrides, dict(env_overrides(**kwargs)))
    return QuadFormationParallelEnv(config=config), lambda: build_policy(factory, config, kwargs)


def fly(task: EpisodeTask):
    """Fly one episode from scratch (fresh env and policy); returns an ``EpisodeResult``."""
    grid_hz = task.grid_hz or make_config(task.scenario, **dict(task.overrides)).control_hz
    env, policy = _env_and_policy(task)
    try:
        return run_episode(env, policy(), task.seed, record=task.record, grid_hz=grid_hz)
    finally:
        env.close()


def warm_up(tasks: Sequence[EpisodeTask]) -> None:
    """Build each task's env and policy and fly two steps, once per (policy, scenario): loads the
    compiled kernels and the weights a worker needs before its first episode (``ProcessExecutor.warm``).
    Changes no result: every episode builds its own env and policy. Failures are left to the episode."""
    seen = set()
    for task in tasks:
        key = (repr(task.policy), task.scenario)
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


def atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    """``write(tmp)`` then rename ``tmp`` to ``path`` (same folder, so the rename is atomic)."""
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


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


__all__ = ["atomic_write", "EpisodeResult", "EpisodeTask", "EpisodeStore", "Failure", "PolicySpec", "build_config",
           "fly", "jsonable", "is_timing", "progress_bar", "resolve_policy", "run_episode", "run_episodes", "safe_name",
           "warm_up"]
