"""Run policies on scenarios with common random numbers; collect trajectories and metrics.

``evaluate(policy, scenario, seeds)`` flies one episode per seed and returns an
``EvaluationResult``: per-seed ``EpisodeRecord`` s (``quad_formation_env.metrics``) and
metrics (``compute_metrics``: IAE of eq. 48, formation / path RMSE, minimum pairwise
distance, collisions, communication losses, constraint violations, crashes, controller
milliseconds per step), plus their mean / std / min / max over seeds.

**Building the env.** For each seed: ``make_config(scenario, **overrides,
**PolicyClass.env_overrides(**policy_kwargs))`` (a field that both set differently is an
error, since the policy could not fly otherwise); the policy is built from
``env.public_config`` and reset with the seed.

**Common random numbers.** The env draws every random number from its generator seeded
by ``reset(seed)``, in an order that does not depend on the actions (reset: initial spread,
gust; each step: white noise for all N quads, gust kick; see ``core.SwarmCore``), so two
policies evaluated on the same scenario and seed see the same initial state and the same
disturbance realization as long as the control rate and episode length agree
(``tests/integration/test_evaluation.py`` checks the generator state step by step). A
policy that changes ``control_hz`` or ``physics_hz`` gets a different, equally
distributed realization (the noise is drawn per physics substep); it is still **scored on
the scenario's control grid** (4 Hz for the paper): ``compute_metrics(record,
grid_hz=scenario control_hz)`` interpolates onto it.

**Recording.** ``metrics.EpisodeRecorder`` reads the true states (``env.physical_state``),
the applied inputs (``infos[a]["applied_action"]``), the references (the same values the
observations carry, in float64) and the desired path; the policy's ``act`` is timed with
``time.perf_counter``.

**Files** (``EvaluationResult.save(out_dir)``): ``<policy>_<scenario>_seed<k>.npz`` per seed
(``EpisodeRecord.save_npz``, no pickle) and ``<policy>_<scenario>_summary.json`` (settings,
per-seed metrics, aggregates).
"""

from __future__ import annotations

import dataclasses
import json
import math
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

from .formatting import fmt, seed_text

PolicySpec = str | type | Callable[[PublicConfig], Policy]
"""A registry name (``agents.base.POLICIES``), a policy class, or a factory ``config -> Policy``
(a factory may carry an ``env_overrides`` attribute like a class)."""

REPORT_METRICS = ("iae", "formation_rmse_m", "path_rmse_m", "min_pair_distance_m", "collisions", "comm_losses",
                  "violations", "crashes", "ms_per_step")
"""Metrics shown by ``EvaluationResult.table`` (all of ``compute_metrics`` are saved)."""


@dataclass
class EpisodeResult:
    """One seed: its metrics, whether every quad flew to the end, and (optionally) the record."""

    seed: int
    metrics: dict[str, float]
    completed: bool
    steps: int
    record: EpisodeRecord | None = None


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
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (no arrays)."""
        return {
            "policy": self.policy, "scenario": self.scenario, "seeds": list(self.seeds),
            "overrides": jsonable(self.overrides), "env_overrides": jsonable(self.env_overrides),
            "grid_hz": self.grid_hz, "wall_s": self.wall_s, "summary": jsonable(self.summary),
            "episodes": [{"seed": e.seed, "completed": e.completed, "steps": e.steps, "metrics": jsonable(e.metrics)}
                         for e in self.episodes],
        }

    def save(self, out_dir: str | Path) -> Path:
        """Write the per-seed ``.npz`` records and the JSON summary; returns the summary's path."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        stem = f"{_safe(self.policy)}_{_safe(self.scenario)}"
        files = []
        for e in self.episodes:
            if e.record is not None:
                path = out / f"{stem}_seed{e.seed}.npz"
                e.record.save_npz(path)
                files.append(path.name)
        summary = out / f"{stem}_summary.json"
        summary.write_text(json.dumps({**self.to_dict(), "record_files": files}, indent=2, sort_keys=True))
        return summary


def resolve_policy(policy: PolicySpec) -> tuple[str, Callable[..., Policy], Callable[..., dict]]:
    """``(display name, factory(config, **kw), env_overrides(**kw))`` for a policy spec."""
    if isinstance(policy, str):
        cls = policy_class(policy)  # ValueError listing the valid names
        return policy, cls, cls.env_overrides
    if callable(policy):
        name = getattr(policy, "name", None) or getattr(policy, "__name__", type(policy).__name__)
        overrides = getattr(policy, "env_overrides", None) or (lambda **_: {})
        return str(name), policy, overrides
    raise ValueError(f"policy must be a name from {sorted(POLICIES)}, a policy class or a factory, got {policy!r}")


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
    return EpisodeResult(int(seed), metrics, completed, steps, rec if record else None)


def evaluate(
    policy: PolicySpec,
    scenario: str = "paper",
    seeds: Sequence[int] = tuple(range(10)),
    overrides: dict[str, Any] | None = None,
    record: bool = True,
    progress: bool = False,
    policy_kwargs: dict[str, Any] | None = None,
    out_dir: str | Path | None = None,
) -> EvaluationResult:
    """Evaluate ``policy`` on ``scenario`` for each seed (see the module docstring).

    Args:
        policy: registry name, policy class or factory ``(public_config, **policy_kwargs) -> Policy``.
        scenario: a ``config.SCENARIOS`` name.
        seeds: env and policy seeds, one episode each.
        overrides: ``EnvConfig`` fields (e.g. ``{"duration_s": 5.0}``).
        record: keep the ``EpisodeRecord`` of each seed (needed for plots and ``save``).
        progress: show a tqdm bar over the seeds.
        policy_kwargs: keyword arguments of the policy's constructor and ``env_overrides``.
        out_dir: if given, ``save`` the result there.
    """
    t_start = time.perf_counter()
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("evaluate needs at least one seed")
    if out_dir is not None and not record:
        raise ValueError("saving to out_dir needs record=True")
    kwargs = dict(policy_kwargs or {})
    name, factory, env_overrides_fn = resolve_policy(policy)
    policy_overrides = dict(env_overrides_fn(**kwargs))
    config = build_config(scenario, overrides, policy_overrides)
    grid_hz = make_config(scenario, **dict(overrides or {})).control_hz  # the scenario's grid, not the policy's rate
    env = QuadFormationParallelEnv(config=config)
    pol = factory(env.public_config, **kwargs)
    episodes = []
    bar = progress_bar(len(seeds), progress, f"{name} on {scenario}")
    for seed in seeds:
        episodes.append(run_episode(env, pol, seed, record=record, grid_hz=grid_hz))
        bar.update(1)
    bar.close()
    env.close()
    result = EvaluationResult(name, scenario, seeds, dict(overrides or {}), policy_overrides, grid_hz, episodes)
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


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)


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
