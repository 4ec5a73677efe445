"""Run policies on scenarios with common random numbers; collect trajectories and metrics.

``evaluate(policy, scenario, seeds)`` flies one episode per seed and returns an
``EvaluationResult``: per-seed ``EpisodeRecord`` s (``quad_formation_env.metrics``) and
metrics (``compute_metrics``: IAE of eq. 48, formation / path RMSE, minimum pairwise
distance, collisions, communication losses, constraint violations, crashes, controller
milliseconds per step), plus their mean / std / min / max over seeds.

**Building the env.** Once per study: ``make_config(scenario, **overrides,
**spec.env_overrides())`` (``agents.presets``; a field that both set differently is an error,
since the policy could not fly otherwise); every seed builds a fresh env from that config and
a fresh policy from ``env.public_config``, reset with the seed.

**Common random numbers.** The env draws every random number from its generator seeded
by ``reset(seed)`` (reset: initial spread, then one 64-bit disturbance key; the white noise
and the gust are counter-based streams of that key indexed by physics substep, see
``quad_formation_env.disturbances``), so two policies evaluated on the same scenario and seed
see the same initial state and the same disturbance realization, whatever their actions,
and also when a policy changes ``control_hz`` (same ``physics_hz``:
``tests/unit/test_core_streams.py`` checks 4 Hz against 20 Hz bit for bit). A policy that
changes ``physics_hz`` gets a different, equally distributed realization. Every policy is
still **scored on the scenario's control grid** (4 Hz for the paper): ``compute_metrics(record,
grid_hz=scenario control_hz)`` interpolates onto it.

**Recording.** ``metrics.EpisodeRecorder`` reads the true states (``env.physical_state``),
the applied inputs (``infos[a]["applied_action"]``), the references (the same values the
observations carry, in float64) and the desired path; the policy's ``act`` is timed with
``time.perf_counter``.

**Files** (``EvaluationResult.save(out_dir)``): ``<policy>@<scenario>_seed<k>.npz`` per seed
(``EpisodeRecord.save_npz``, no pickle; ``/`` of a preset name is ``+``: ``mpc+fast@paper_seed0.npz``)
and ``<policy>@<scenario>_summary.json`` (settings, per-seed metrics, aggregates).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from quad_formation_env.metrics import EpisodeRecord

from .episodes import EpisodeResult, run_episode
from .files import atomic_write, jsonable, run_stem
from .formatting import fmt, seed_text

REPORT_METRICS = ("iae", "formation_rmse_m", "path_rmse_m", "min_pair_distance_m", "collisions", "comm_losses",
                  "violations", "crashes", "ms_per_step")
"""Metrics shown by ``EvaluationResult.table`` (all of ``compute_metrics`` are saved)."""


@dataclass
class EvaluationResult:
    """Results of ``evaluate``; ``summary[metric] = {"mean", "std", "min", "max"}`` over seeds
    (``std`` with ddof = 1, 0 for a single seed; non-finite values are skipped and counted in
    ``"n_finite"``)."""

    policy: str
    scenario: str
    seeds: list[int]
    overrides: dict[str, Any]
    env_overrides: dict[str, Any]
    grid_hz: float
    episodes: list[EpisodeResult]
    summary: dict[str, dict[str, float]] = field(default_factory=dict)
    wall_s: float = 0.0
    failed: dict[int, str] = field(default_factory=dict)
    """Seeds whose episode failed (the policy raised, or its worker died twice) -> reason."""

    @property
    def records(self) -> list[EpisodeRecord]:
        return [e.record for e in self.episodes if e.record is not None]

    def metric(self, name: str) -> np.ndarray:
        """(n_seeds,) values of one metric."""
        return np.array([e.metrics[name] for e in self.episodes], dtype=float)

    def table(self, metrics: Sequence[str] = REPORT_METRICS) -> str:
        """A plain-text table: one row per metric, ``mean ± std [min, max]``."""
        head = f"{self.policy} on {self.scenario!r}, seeds {seed_text(self.seeds)}"
        lines = [head, f"{'metric':<22}{'mean ± std':>26}{'min':>12}{'max':>12}"]
        for name in metrics:
            if name not in self.summary:
                continue
            s = self.summary[name]
            mean_std = f"{_cell(s['mean'])} ± {_cell(s['std'])}"
            lines.append(f"{name:<22}{mean_std:>26}{_cell(s['min']):>12}{_cell(s['max']):>12}")
        done = sum(e.completed for e in self.episodes)
        lines.append(f"completed episodes: {done}/{len(self.episodes)}; wall time {self.wall_s:.1f} s")
        lines += [f"failed: seed {s}: {why}" for s, why in sorted(self.failed.items())]
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (no arrays)."""
        return {
            "policy": self.policy, "scenario": self.scenario, "seeds": list(self.seeds),
            "overrides": jsonable(self.overrides), "env_overrides": jsonable(self.env_overrides),
            "grid_hz": self.grid_hz, "wall_s": self.wall_s, "summary": jsonable(self.summary),
            "failed": {str(s): why for s, why in sorted(self.failed.items())},
            "episodes": [{"seed": e.seed, "completed": e.completed, "steps": e.steps, "metrics": jsonable(e.metrics)}
                         for e in self.episodes],
        }

    def save(self, out_dir: str | Path) -> Path:
        """Write the per-seed ``.npz`` records and the JSON summary (each atomic); returns the summary's path."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        stem = run_stem(self.policy, self.scenario)
        files = []
        for e in self.episodes:
            if e.record is not None:
                path = out / f"{stem}_seed{e.seed}.npz"
                atomic_write(path, e.record.save_npz)
                files.append(path.name)
        summary = out / f"{stem}_summary.json"
        text = json.dumps({**self.to_dict(), "record_files": files}, indent=2, sort_keys=True)
        atomic_write(summary, lambda p: p.write_text(text))
        return summary


def evaluate(
    policy: Any,
    scenario: str = "paper",
    seeds: Sequence[int] = tuple(range(10)),
    overrides: dict[str, Any] | None = None,
    record: bool = True,
    progress: bool = False,
    policy_kwargs: dict[str, Any] | None = None,
    out_dir: str | Path | None = None,
    executor: Any = None,
    resume: bool = True,
    log: Callable[[str], None] | None = None,
    condition: Any = None,
) -> EvaluationResult:
    """Evaluate ``policy`` on ``scenario`` for each seed (see the module docstring).

    Every seed is one ``agents.lab.episodes.EpisodeTask``: a fresh env and policy, so the
    result of a seed does not depend on the others, nor on ``executor``.

    Args:
        policy: a policy spec (``agents.presets.resolve``: preset name, ``module:attr``, entry point,
            ``sb3:PATH.zip``), a policy class, or a factory ``(public_config, **policy_kwargs) -> Policy``
            (a factory runs in this process only: it does not pickle to workers).
        scenario: a ``config.SCENARIOS`` name.
        seeds: env and policy seeds, one episode each.
        overrides: ``EnvConfig`` fields (e.g. ``{"duration_s": 5.0}``).
        record: keep the ``EpisodeRecord`` of each seed (needed for plots and ``save``).
        progress: show a tqdm bar over the seeds.
        policy_kwargs: keyword arguments of the policy's constructor and ``env_overrides``.
        out_dir: if given, every episode is written to ``out_dir/episodes`` as it finishes and
            the result is ``save`` d there at the end.
        executor: an ``agents.lab.executors`` executor (default: serial, in this process).
        resume: with ``out_dir``, read episodes already in ``out_dir/episodes`` with the same
            settings instead of flying them again.
        log: gets one line when episodes are resumed from disk.
        condition: the ``episodes.Condition`` of these arguments when the caller resolved it already
            (the CLI): it is used as it is, not resolved again.

    Episodes that fail (the policy raised, or its worker died twice) are listed in
    ``EvaluationResult.failed`` and left out of the summary; if every one fails, ``RuntimeError``.
    """
    from .episodes import EpisodeStore, EpisodeTask, Failure, run_episodes

    t_start = time.perf_counter()
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("evaluate needs at least one seed")
    if out_dir is not None and not record:
        raise ValueError("saving to out_dir needs record=True")
    first = EpisodeTask(policy, scenario, seeds[0], dict(overrides or {}), dict(policy_kwargs or {}), record,
                        condition=condition)
    cond = first.condition  # resolved once: bad names and conflicts raise here
    name = cond.policy.name
    tasks = [first.with_seed(s) for s in seeds]
    local = cond.policy.obj is not None and not isinstance(cond.policy.obj, type)  # a factory does not pickle
    store = EpisodeStore(Path(out_dir) / "episodes") if out_dir is not None else None
    outcomes = run_episodes(tasks, None if local else executor, store, resume=resume, progress=progress,
                            desc=f"{name} on {scenario}", log=log)
    episodes = [o for o in outcomes if not isinstance(o, Failure)]
    failed = {o.seed: o.reason for o in outcomes if isinstance(o, Failure)}
    if not episodes:
        raise RuntimeError(f"every episode of {name} on {scenario!r} failed: {next(iter(failed.values()))}")
    result = EvaluationResult(name, scenario, [e.seed for e in episodes], dict(overrides or {}), dict(cond.needs),
                              cond.grid_hz, episodes, failed=failed)
    result.summary = aggregate([e.metrics for e in episodes])
    result.wall_s = time.perf_counter() - t_start
    if out_dir is not None:
        result.save(out_dir)
    return result


def aggregate(metrics: Sequence[dict[str, float]]) -> dict[str, dict[str, float]]:
    """Mean, std (ddof 1), min, max and number of finite values of each metric over episodes."""
    out = {}
    for key in metrics[0]:
        v = np.array([m[key] for m in metrics], dtype=float)
        f = v[np.isfinite(v)]
        n = len(f)
        out[key] = {
            "mean": float(f.mean()) if n else float("nan"),
            "std": float(f.std(ddof=1)) if n > 1 else 0.0 if n else float("nan"),
            "min": float(v.min()) if len(v) else float("nan"),
            "max": float(v.max()) if len(v) else float("nan"),
            "n_finite": n,
        }
    return out


def _cell(x: float) -> str:
    """A number of ``EvaluationResult.table`` (scientific from 1e4)."""
    return fmt(x, sci_from=1e4)


__all__ = ["EvaluationResult", "evaluate", "aggregate", "REPORT_METRICS", "EpisodeResult", "run_episode"]
