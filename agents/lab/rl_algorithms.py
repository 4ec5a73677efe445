"""The RL algorithm table, its hyperparameter files, and the run folder every training run writes.

**The table.** ``ALGORITHMS`` maps a name (``quad-formation train-rl --algo NAME``, ``rl-benchmark
--algos``) to an ``Algorithm``: its train function (``"module:function"``, imported when a run
starts), its hyperparameter file (``agents/hyperparams/<file>``), the modules it needs beyond the
default install and the extra that brings them. The stable-baselines3 rows (``ppo``, ``a2c``,
``sac``, ``td3``, and ``tqc`` from sb3-contrib) train through ``agents.lab.rl_training.train_run``;
another library adds its rows with ``register_algorithm`` (e.g. ``"mappo"`` with
``"agents.lab.marl_training:train_run"``, ``"mappo.yml"``, ``requires=("torchrl",)``,
``extra="torchrl"``, ``check="agents.lab.marl_training:check_spec"``). A train function takes one
``RunSpec`` and returns the run's summary (the ``run.json`` it wrote, see below); it must honour
the run folder's contract (``RunFolder``, ``LearningCurve``, ``Clock``, ``curve_row`` and
``evaluate_policy`` are the pieces to write it with). ``check`` raises ``ValueError`` for a spec that
cannot start, before any training.

**Hyperparameter files** (the rl-baselines3-zoo layout): one YAML mapping per file with a
``defaults`` block that lists every key with its type (the schema), then one block per scenario
(``paper:``) that overrides some of them. ``load_hyperparams(algo, scenario, overrides)`` merges
defaults, the scenario block (a scenario without a block takes the defaults) and ``KEY=VALUE``
overrides (``parse_overrides``: the value is read as YAML, e.g. ``net_arch=[128,128]``), and
raises ``HyperparamError`` (one line) for an unknown key, a value of the wrong type or a file that
is not such a mapping. Types: an int is accepted where the default is a float, a number written as
text (``1e-3``, ``6e6``: YAML 1.1 reads them as text) where the default is a number; lists must be
lists of the default's element type. Keys every file has: ``n_timesteps`` (train-rl's default
RL budget), ``benchmark_steps`` (one rl-benchmark run's budget) and ``eval_every`` (agent-steps
between learning-curve points). What the other keys mean is the train function's business (SB3
rows: the project's env and network keys, everything else a keyword of the SB3 class).

**Seeds.** The learning curve flies ``CURVE_SEEDS`` (10-19), the final evaluation
``FINAL_SEEDS`` (0-9), tuning uses seeds >= 100: the three never overlap.

**The run folder** (``RunFolder``; one run per folder):

- ``run.json``: the run's settings and fingerprint (``RunSpec.fingerprint``), ``status``
  ("running", then "done"), and when done: ``weights`` (the stem of ``<stem>.safetensors`` +
  ``<stem>.json`` in the project's weights format, loaded by ``agents.rl.RLPolicy`` or
  ``RunPolicy``), ``agent_steps``, ``cpu_seconds``, ``wall_seconds``, ``final`` (per-seed IAE,
  violations and crashes on ``FINAL_SEEDS`` and their means).
- ``curve.csv`` (``LearningCurve``): one row per evaluation, columns ``CURVE_COLUMNS`` then
  ``iae_seed<k>`` per curve seed. ``agent_steps`` counts every env agent-step the run took
  (a behaviour-cloning warm start's included); ``cpu_seconds`` is the CPU time of the training
  process and ``wall_seconds`` its wall time, both without evaluation and checkpointing
  (``Clock``), summed over resumes.
- ``resume/ckpt_<steps>/``: what the train function needs to continue (model, optimizer,
  replay buffer, normalization statistics), committed by writing ``state.json`` last
  (``RunFolder.commit_checkpoint``); the newest committed one is resumed from
  (``latest_checkpoint``), older ones are removed once a newer one is committed. Rows of
  ``curve.csv`` past the checkpoint are dropped on resume (they are evaluated again).
  A resumed run continues from its checkpoint, not bit-identically to an uninterrupted run
  (the env's episodes restart).

A finished run (``status`` "done" with the same fingerprint) is never trained again
(``finished``); a folder holding another run (a different fingerprint) is refused
(``RunConflictError``) unless the caller starts it over (``RunFolder.clear``).
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import importlib
import importlib.util
import json
import math
import os
import shutil
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.rl import RLPolicy, load_policy

from .executors import MissingExtraError
from .files import atomic_write, jsonable

HYPERPARAMS_DIR = Path(__file__).resolve().parents[1] / "hyperparams"
"""The hyperparameter files shipped with the package (``agents/hyperparams/<algo>.yml``)."""

CURVE_SEEDS: tuple[int, ...] = tuple(range(10, 20))
"""Seeds of the learning-curve evaluations (apart from the final 0-9 and tuning's >= 100)."""
FINAL_SEEDS: tuple[int, ...] = tuple(range(10))
"""Seeds of the final evaluation (the report's)."""
BUDGET_KEYS = ("n_timesteps", "benchmark_steps", "eval_every")
"""Keys every hyperparameter file has (see the module docstring)."""

CURVE_COLUMNS = ("agent_steps", "rl_steps", "cpu_seconds", "wall_seconds", "eval_seconds", "iae_mean", "iae_std",
                 "iae_min", "iae_max", "violations", "crashes")
"""The fixed columns of ``curve.csv``, then ``iae_seed<k>`` per curve seed. ``rl_steps``: SB3's
``num_timesteps`` (without a warm start's steps); ``eval_seconds``: wall time of that evaluation;
``violations`` and ``crashes``: means over the curve seeds (Table 2 violations per episode,
crashed quads per episode)."""


class HyperparamError(ValueError):
    """A hyperparameter file or override that does not fit the schema; the message is one line."""


class RunConflictError(ValueError):
    """A run folder that holds another run (other settings)."""


# ---------------------------------------------------------------- the table


@dataclass(frozen=True)
class Algorithm:
    """One row of ``ALGORITHMS`` (see the module docstring)."""

    name: str
    train: str
    """``"module:function"``: ``function(spec: RunSpec) -> dict`` (the finished ``run.json``)."""
    hyperparams: str
    """File name in ``HYPERPARAMS_DIR``."""
    summary: str
    requires: tuple[str, ...] = ()
    """Importable modules it needs beyond the default install."""
    extra: str = ""
    """The extra of ``pip install 'quad-formation[<extra>]'`` that installs ``requires``."""
    on_policy: bool = True
    check: str = ""
    """``"module:function"``: ``function(spec: RunSpec)`` raises ``ValueError`` (one line) for a run
    that cannot start (bad hyperparameter values, a budget too small); called before any training."""

    def check_spec(self, spec: RunSpec) -> None:
        """Run the row's ``check`` on ``spec`` (when it has one and its library is installed)."""
        if self.check and self.missing() is None:
            module, _, attr = self.check.partition(":")
            getattr(importlib.import_module(module), attr)(spec)

    def missing(self) -> str | None:
        """The ``pip install`` line to run when a required module is absent, else None."""
        for module in self.requires:
            if importlib.util.find_spec(module) is None:
                return f"pip install 'quad-formation[{self.extra}]'" if self.extra else f"pip install {module}"
        return None

    def check_installed(self) -> None:
        """``MissingExtraError`` naming the ``pip install`` when a required module is absent."""
        pip = self.missing()
        if pip:
            raise MissingExtraError(f"algorithm {self.name!r} needs {', '.join(self.requires)}: {pip}")

    def train_function(self) -> Callable[[RunSpec], dict[str, Any]]:
        module, _, attr = self.train.partition(":")
        return getattr(importlib.import_module(module), attr)

    def hyperparams_path(self) -> Path:
        return HYPERPARAMS_DIR / self.hyperparams


ALGORITHMS: dict[str, Algorithm] = {}
"""Every trainable algorithm, in table order."""


def register_algorithm(name: str, train: str, hyperparams: str, *, summary: str, requires: tuple[str, ...] = (),
                       extra: str = "", on_policy: bool = True, check: str = "") -> Algorithm:
    """Add a row to ``ALGORITHMS`` (``ValueError`` for a taken name or a bad entry point)."""
    if name in ALGORITHMS:
        raise ValueError(f"algorithm {name!r} is already registered")
    if train.count(":") != 1:
        raise ValueError(f"train entry point {train!r} must be 'package.module:function'")
    ALGORITHMS[name] = Algorithm(name, train, hyperparams, summary, tuple(requires), extra, on_policy, check)
    return ALGORITHMS[name]


_SB3, _SB3_CHECK = "agents.lab.rl_training:train_run", "agents.lab.rl_training:check_spec"
register_algorithm("ppo", _SB3, "ppo.yml", summary="stable-baselines3 PPO", check=_SB3_CHECK)
register_algorithm("a2c", _SB3, "a2c.yml", summary="stable-baselines3 A2C", check=_SB3_CHECK)
register_algorithm("sac", _SB3, "sac.yml", summary="stable-baselines3 SAC", on_policy=False, check=_SB3_CHECK)
register_algorithm("td3", _SB3, "td3.yml", summary="stable-baselines3 TD3", on_policy=False, check=_SB3_CHECK)
register_algorithm("tqc", _SB3, "tqc.yml", summary="sb3-contrib TQC", requires=("sb3_contrib",), extra="tqc",
                   on_policy=False, check=_SB3_CHECK)


def get_algorithm(name: str) -> Algorithm:
    """The row of ``name``; ``ValueError`` (one line, listing the valid names) when there is none."""
    _load_plugins()
    if name not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {name!r}; valid: {', '.join(ALGORITHMS)}")
    return ALGORITHMS[name]


def algorithm_names() -> list[str]:
    _load_plugins()
    return list(ALGORITHMS)


def _load_plugins() -> None:
    """Import the modules that register more rows (``PLUGIN_MODULES``) when they exist."""
    for module in PLUGIN_MODULES:
        if importlib.util.find_spec(module) is not None:
            importlib.import_module(module)


PLUGIN_MODULES: tuple[str, ...] = ("agents.lab.marl_training",)
"""Modules imported by ``get_algorithm`` that add rows with ``register_algorithm`` at import (they must
import without their optional library, declaring it in ``requires``)."""


# ---------------------------------------------------------------- hyperparameters


def _read_file(path: Path) -> dict[str, Any]:
    import yaml

    try:
        data = yaml.safe_load(path.read_text())
    except OSError as e:
        raise HyperparamError(f"hyperparameter file {path}: {e.strerror or e}") from None
    except yaml.YAMLError as e:
        raise HyperparamError(f"hyperparameter file {path} is not valid YAML: {' '.join(str(e).split())}") from None
    if not isinstance(data, dict) or not isinstance(data.get("defaults"), dict):
        raise HyperparamError(f"hyperparameter file {path} must be a mapping with a 'defaults' block")
    for key, block in data.items():
        if block is not None and not isinstance(block, dict):
            raise HyperparamError(f"hyperparameter file {path}: block {key!r} must be a mapping")
    missing = [k for k in BUDGET_KEYS if k not in data["defaults"]]
    if missing:
        raise HyperparamError(f"hyperparameter file {path}: 'defaults' lacks {', '.join(missing)}")
    return data


def _type_name(value: Any) -> str:
    if isinstance(value, list):
        return f"list of {_type_name(value[0])}" if value else "list"
    return {bool: "bool", int: "int", float: "float", str: "str"}.get(type(value), type(value).__name__)


def check_value(key: str, value: Any, default: Any, where: str) -> Any:
    """``value`` in the type of ``default`` (an int for a float becomes a float); ``HyperparamError``
    otherwise."""
    ok = False
    if isinstance(value, str) and isinstance(default, (int, float)) and not isinstance(default, bool):
        with contextlib.suppress(ValueError):  # YAML 1.1 reads 1e-3 and 6e6 as text
            number = float(value)
            value = int(number) if isinstance(default, int) and number.is_integer() else number
    if isinstance(default, bool):
        ok = isinstance(value, bool)
    elif isinstance(default, int):
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif isinstance(default, float):
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        value = float(value) if ok else value
    elif isinstance(default, str):
        ok = isinstance(value, str)
    elif isinstance(default, list):
        ok = isinstance(value, list)
        if ok and default:
            value = [check_value(f"{key}[{i}]", v, default[0], where) for i, v in enumerate(value)]
    if not ok:
        raise HyperparamError(f"{where}: {key} must be {_type_name(default)} (like the default "
                              f"{default!r}), got {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise HyperparamError(f"{where}: {key} must be finite, got {value!r}")
    return value


def parse_overrides(texts: Sequence[str]) -> dict[str, Any]:
    """``["key=value", ...]`` -> ``{key: value}`` with each value read as YAML (``HyperparamError``
    for an item without ``=``)."""
    import yaml

    out: dict[str, Any] = {}
    for text in texts:
        key, sep, raw = str(text).partition("=")
        if not sep or not key.strip():
            raise HyperparamError(f"--hyperparams takes KEY=VALUE, got {text!r}")
        try:
            out[key.strip()] = yaml.safe_load(raw) if raw.strip() else raw
        except yaml.YAMLError:
            out[key.strip()] = raw
    return out


def load_hyperparams(algo: str, scenario: str = "paper", overrides: Mapping[str, Any] | Sequence[str] = (),
                     path: str | Path | None = None) -> dict[str, Any]:
    """The hyperparameters of ``algo`` on ``scenario``: the file's defaults, its scenario block, then
    ``overrides`` (a mapping, or ``KEY=VALUE`` strings), each checked against the defaults' schema.

    Args:
        algo: a name in ``ALGORITHMS`` (``ValueError`` otherwise).
        path: another file of the same layout instead of the algorithm's own.
    Raises:
        HyperparamError: one line naming the file, the key and what it must be.
    """
    row = get_algorithm(algo)
    path = Path(path) if path is not None else row.hyperparams_path()
    data = _read_file(path)
    defaults = data["defaults"]
    out = {k: check_value(k, v, v, f"{path.name} defaults") for k, v in defaults.items()}
    if not isinstance(overrides, Mapping):
        overrides = parse_overrides(overrides)
    for where, block in ((f"{path.name} {scenario}", data.get(scenario) or {}), ("--hyperparams", overrides)):
        for key, value in block.items():
            if key not in defaults:
                raise HyperparamError(f"{where}: unknown hyperparameter {key!r} for {algo}; valid: "
                                      f"{', '.join(defaults)}")
            out[key] = check_value(key, value, defaults[key], where)
    for key in BUDGET_KEYS:
        if out[key] < 0 or (key != "eval_every" and out[key] < 1):
            raise HyperparamError(f"{path.name}: {key} must be {'>= 0' if key == 'eval_every' else '>= 1'}, "
                                  f"got {out[key]}")
    return out


# ---------------------------------------------------------------- one run


@dataclass(frozen=True)
class RunSpec:
    """One training run: what a train function gets (picklable, for executor tasks).

    ``total_steps``: RL agent-steps; ``eval_every``: agent-steps between curve points (0: no
    curve, only the final evaluation); ``checkpoint_evals``: a resume checkpoint every this many
    curve points (0: never); ``final_seeds`` empty: no final evaluation; ``name``: the weights stem
    in ``out``; ``resume``: continue a checkpointed run in ``out`` (False: start it over)."""

    algo: str
    out: str
    scenario: str = "paper"
    seed: int = 0
    total_steps: int = 1
    hyperparams: Mapping[str, Any] = field(default_factory=dict)
    eval_every: int = 0
    curve_seeds: tuple[int, ...] = CURVE_SEEDS
    final_seeds: tuple[int, ...] = FINAL_SEEDS
    checkpoint_evals: int = 2
    name: str = "policy"
    command: str | None = None
    progress: bool = False
    threads: int = 1
    resume: bool = True
    snapshot_every: int = 0
    """Also save a weights snapshot ``checkpoints/<name>_<steps>`` every this many agent-steps (0: never)."""

    def settings(self) -> dict[str, Any]:
        """What makes the run what it is (the fingerprint's content): not the output folder, the
        command, progress, threads, resume or the checkpoint cadence."""
        return jsonable({"algo": self.algo, "scenario": self.scenario, "seed": int(self.seed),
                         "total_steps": int(self.total_steps), "hyperparams": dict(sorted(self.hyperparams.items())),
                         "eval_every": int(self.eval_every), "curve_seeds": list(self.curve_seeds),
                         "final_seeds": list(self.final_seeds), "name": self.name})

    def fingerprint(self) -> str:
        """16 hex digits of the SHA-256 of ``settings``."""
        return hashlib.sha256(json.dumps(self.settings(), sort_keys=True).encode()).hexdigest()[:16]


class RunFolder:
    """The files of one run (see the module docstring)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    @property
    def run_json(self) -> Path:
        return self.path / "run.json"

    @property
    def curve_csv(self) -> Path:
        return self.path / "curve.csv"

    @property
    def resume_dir(self) -> Path:
        return self.path / "resume"

    def read(self) -> dict[str, Any] | None:
        """``run.json`` (None when absent or unreadable)."""
        try:
            data = json.loads(self.run_json.read_text())
        except (OSError, ValueError):
            return None
        return data if isinstance(data, dict) else None

    def write(self, data: Mapping[str, Any]) -> None:
        self.path.mkdir(parents=True, exist_ok=True)
        text = json.dumps(jsonable(dict(data)), indent=2) + "\n"
        atomic_write(self.run_json, lambda p: p.write_text(text))

    def finished(self, spec: RunSpec) -> dict[str, Any] | None:
        """The ``run.json`` of a finished run of ``spec`` (same fingerprint) whose weights exist, else None."""
        data = self.read()
        if not data or data.get("status") != "done" or data.get("fingerprint") != spec.fingerprint():
            return None
        stem = data.get("weights")
        if not stem or not (self.path / f"{stem}.json").is_file() or not (self.path / f"{stem}.safetensors").is_file():
            return None
        return data

    def check(self, spec: RunSpec) -> None:
        """``RunConflictError`` when the folder holds a run with other settings (``spec.resume`` only)."""
        data = self.read()
        if spec.resume and data and data.get("fingerprint") not in (None, spec.fingerprint()):
            old = data.get("settings") or {}
            new = spec.settings()
            diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
            raise RunConflictError(f"{self.path} holds another run (settings differ in {', '.join(diff) or '?'}); "
                                   f"give another output folder, or --no-resume to train it again there")

    def start(self, spec: RunSpec) -> None:
        """Check the folder (``check``), clear it when not resuming, write ``run.json`` status "running"."""
        self.check(spec)
        if not spec.resume:
            self.clear()
        data = self.read() or {}
        self.write({**data, "status": "running", "fingerprint": spec.fingerprint(), "settings": spec.settings(),
                    "command": spec.command})

    def clear(self) -> None:
        """Remove what a run writes here (run.json, curve.csv, resume/)."""
        for p in (self.run_json, self.curve_csv):
            p.unlink(missing_ok=True)
        shutil.rmtree(self.resume_dir, ignore_errors=True)

    # --------------------------------------------------------- checkpoints

    def latest_checkpoint(self) -> tuple[Path, dict[str, Any]] | None:
        """``(folder, state)`` of the newest committed checkpoint, or None."""
        best = None
        for d in self.resume_dir.glob("ckpt_*") if self.resume_dir.is_dir() else []:
            try:
                state = json.loads((d / "state.json").read_text())
                steps = int(d.name.split("_", 1)[1])
            except (OSError, ValueError, IndexError):
                continue
            if best is None or steps > best[0]:
                best = (steps, d, state)
        return None if best is None else (best[1], best[2])

    def commit_checkpoint(self, steps: int, write: Callable[[Path], None], state: Mapping[str, Any]) -> Path:
        """``write(folder)`` into ``resume/ckpt_<steps>/``, then ``state.json`` (the commit), then remove
        the older checkpoints. A kill before ``state.json`` leaves an uncommitted folder, ignored and
        replaced later."""
        d = self.resume_dir / f"ckpt_{int(steps)}"
        shutil.rmtree(d, ignore_errors=True)
        d.mkdir(parents=True)
        write(d)
        text = json.dumps(jsonable(dict(state)), indent=2)
        atomic_write(d / "state.json", lambda p: p.write_text(text))
        for old in self.resume_dir.glob("ckpt_*"):
            if old != d:
                shutil.rmtree(old, ignore_errors=True)
        return d

    def weights_prefix(self) -> Path | None:
        data = self.read()
        return self.path / data["weights"] if data and data.get("weights") else None


# ---------------------------------------------------------------- clock and curve


class Clock:
    """CPU time of this process and wall time, with ``paused()`` sections left out; ``offset``
    (cpu, wall) adds what earlier sessions of a resumed run spent."""

    def __init__(self, cpu0: float = 0.0, wall0: float = 0.0) -> None:
        self._cpu0, self._wall0 = time.process_time() - cpu0, time.perf_counter() - wall0
        self._paused_cpu = self._paused_wall = 0.0

    @property
    def cpu(self) -> float:
        return time.process_time() - self._cpu0 - self._paused_cpu

    @property
    def wall(self) -> float:
        return time.perf_counter() - self._wall0 - self._paused_wall

    @contextlib.contextmanager
    def paused(self) -> Iterator[None]:
        c, w = time.process_time(), time.perf_counter()
        try:
            yield
        finally:
            self._paused_cpu += time.process_time() - c
            self._paused_wall += time.perf_counter() - w


class LearningCurve:
    """``curve.csv`` (see ``CURVE_COLUMNS``): rows appended as evaluations finish, each flushed."""

    def __init__(self, path: str | Path, seeds: Sequence[int]) -> None:
        self.path = Path(path)
        self.seeds = [int(s) for s in seeds]
        self.columns = [*CURVE_COLUMNS, *(f"iae_seed{s}" for s in self.seeds)]

    def rows(self) -> list[dict[str, float]]:
        """The rows written so far (numbers: an integer cell as an int; an empty list without a file)."""
        if not self.path.is_file():
            return []
        with self.path.open(newline="") as f:
            return [{k: int(v) if v.lstrip("-").isdigit() else float(v) for k, v in row.items() if v not in (None, "")}
                    for row in csv.DictReader(f)]

    def keep_until(self, agent_steps: int) -> list[dict[str, float]]:
        """Drop the rows past ``agent_steps`` (a resumed checkpoint's); returns the rows kept."""
        kept = [r for r in self.rows() if r["agent_steps"] <= agent_steps]
        self._rewrite(kept)
        return kept

    def _rewrite(self, rows: list[dict[str, float]]) -> None:
        def write(p: Path) -> None:
            with p.open("w", newline="") as f:
                w = csv.DictWriter(f, self.columns, extrasaction="ignore")
                w.writeheader()
                for r in rows:
                    w.writerow(self._cells(r))

        self.path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(self.path, write)

    def append(self, row: Mapping[str, float]) -> None:
        if not self.path.is_file():
            self._rewrite([])
        with self.path.open("a", newline="") as f:
            csv.DictWriter(f, self.columns, extrasaction="ignore").writerow(self._cells(row))

    def _cells(self, row: Mapping[str, Any]) -> dict[str, str]:
        return {k: _cell(int(row[k]) if k in ("agent_steps", "rl_steps") and row.get(k) is not None else row.get(k))
                for k in self.columns}


def _cell(x: Any) -> str:
    if x is None:
        return ""
    if isinstance(x, (int, np.integer)) and not isinstance(x, bool):
        return str(int(x))
    return repr(float(x))


def evaluate_policy(factory: Any, scenario: str, seeds: Sequence[int], overrides: Mapping[str, Any] | None = None
                    ) -> dict[str, Any]:
    """Fly ``factory`` (a ``(public_config) -> Policy`` or a policy spec) on ``seeds`` through the
    harness (``agents.lab.evaluation.evaluate``, in this process): ``{"seeds", "iae", "violations",
    "crashes"}`` per seed (lists; IAE of eq. 48, Table 2 violations and crashed quads per episode)
    plus ``summary`` (means of the headline metrics) and ``seconds`` (wall time)."""
    from .evaluation import evaluate

    t = time.perf_counter()
    result = evaluate(factory, scenario, seeds=list(seeds), overrides=dict(overrides or {}), record=False)
    by_seed = {e.seed: e.metrics for e in result.episodes}
    seeds = [int(s) for s in seeds]
    nan = float("nan")
    out = {"seeds": seeds, **{k: [float(by_seed.get(s, {}).get(k, nan)) for s in seeds]
                              for k in ("iae", "violations", "crashes")}}
    out["summary"] = {k: float(v["mean"]) for k, v in result.summary.items()
                      if isinstance(v, dict) and "mean" in v and k in SUMMARY_METRICS}
    out["seconds"] = time.perf_counter() - t
    return out


SUMMARY_METRICS = ("iae", "iae_position", "iae_attitude", "formation_rmse_m", "path_rmse_m", "min_pair_distance_m",
                   "collisions", "comm_losses", "violations", "crashes")


def curve_row(agent_steps: int, rl_steps: int, clock: Clock, point: Mapping[str, Any]) -> dict[str, float]:
    """One ``curve.csv`` row from an ``evaluate_policy`` result at ``agent_steps``."""
    iae = np.asarray(point["iae"], dtype=float)
    finite = iae[np.isfinite(iae)]
    row = {"agent_steps": int(agent_steps), "rl_steps": int(rl_steps), "cpu_seconds": round(clock.cpu, 3),
           "wall_seconds": round(clock.wall, 3), "eval_seconds": round(float(point["seconds"]), 3),
           "iae_mean": float(finite.mean()) if finite.size else float("nan"),
           "iae_std": float(finite.std(ddof=1)) if finite.size > 1 else 0.0,
           "iae_min": float(finite.min()) if finite.size else float("nan"),
           "iae_max": float(finite.max()) if finite.size else float("nan"),
           "violations": float(np.nanmean(point["violations"])), "crashes": float(np.nanmean(point["crashes"]))}
    row.update({f"iae_seed{s}": float(v) for s, v in zip(point["seeds"], point["iae"], strict=True)})
    return row


def touch_tree(folder: str | Path) -> None:
    """Set the modification time of every file under ``folder`` to now (contents unchanged): a reused
    output is an output of this run too, so the command's manifest lists it (``agents.lab.manifest``
    moves the files a previous manifest listed and this run did not write)."""
    for p in Path(folder).rglob("*"):
        if p.is_file():
            os.utime(p)


def run_training(spec: RunSpec, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Run ``spec`` through its algorithm's train function, or return the ``run.json`` of the
    finished run already in ``spec.out`` (``log`` says it is reused). ``MissingExtraError``,
    ``RunConflictError``, ``ValueError`` as the row and the folder decide."""
    row = get_algorithm(spec.algo)
    folder = RunFolder(spec.out)
    if spec.resume:
        done = folder.finished(spec)
        if done is not None:
            touch_tree(folder.path)
            log(f"{spec.algo} seed {spec.seed}: finished run reused ({folder.path})")
            return {**done, "reused": True}
    folder.check(spec)
    row.check_installed()
    return row.train_function()(spec)


# ---------------------------------------------------------------- a finished run as a policy


def run_weights(run: str | Path) -> Path:
    """The weights prefix of a finished run folder (``ValueError``, one line, otherwise)."""
    folder = RunFolder(run)
    data = folder.read()
    if data is None:
        raise ValueError(f"{run} is not a training run folder (no readable run.json)")
    if data.get("status") != "done" or not data.get("weights"):
        raise ValueError(f"the run in {run} has not finished (status {data.get('status')!r}); resume it first")
    return folder.path / data["weights"]


class RunPolicy(RLPolicy):
    """The trained policy of a finished run folder (``run``), as an ``agents.rl.RLPolicy`` (the
    policy spec ``run:PATH``, or the folder itself). ``sha256``, when given, must be the weights'
    (a policy spec pins it, so a retrained folder is not mistaken for the old one)."""

    name = "run"

    def __init__(self, config, run: str, sha256: str | None = None, deterministic: bool = True) -> None:
        prefix = run_weights(run)
        policy, meta = load_policy(prefix)
        if sha256 is not None and meta.get("sha256") != sha256:
            raise ValueError(f"the weights in {run} changed since the policy spec was resolved")
        super().__init__(config, deterministic=deterministic, _loaded=(policy, meta))

    @classmethod
    def env_overrides(cls, run: str | None = None, **kwargs: Any) -> dict[str, Any]:
        from agents.weights_io import read_policy_metadata

        return {"action_mode": read_policy_metadata(run_weights(run))["action"]["mode"]}


__all__ = ["ALGORITHMS", "Algorithm", "CURVE_COLUMNS", "CURVE_SEEDS", "Clock", "FINAL_SEEDS", "HYPERPARAMS_DIR",
           "HyperparamError", "LearningCurve", "RunConflictError", "RunFolder", "RunPolicy", "RunSpec",
           "algorithm_names", "check_value", "curve_row", "evaluate_policy", "get_algorithm",
           "load_hyperparams", "parse_overrides", "register_algorithm", "run_training", "touch_tree",
           "run_weights"]
