"""Controller comparison, model-mismatch sweep and generalization runs.

Three experiments over ``agents.lab.evaluation.evaluate`` (common random numbers: every
policy sees the same initial spread and disturbance realization for a given seed):

- ``compare``: several policies on one scenario (the paper's by default), as in the paper's
  Table 4 and Figs. 11-14.
- ``mismatch_sweep``: the paper scenario with the plant effects scaled,
  ``PlantEffects.paper().scaled(k)`` for k in ``DEFAULT_SCALES`` (k = 0: the plant equals
  the nominal model, so conventional MPC has a perfect model).
- ``generalize``: scenarios the RNN and PPO were not trained for (``GENERALIZATION_CASES``:
  other formations and team sizes, other trajectories), with the paper scenario as reference.

Each returns a ``Study``: one ``EvaluationResult`` per (condition, policy), and the
policies that were skipped with the reason (a policy whose module or shipped weights are
missing, or that cannot fly a condition, e.g. PPO trained for 5 quads on a 7-quad team).
A skipped policy never stops the run: it gets a ``warning:`` line on stdout and a note in
the tables and the JSON. ``Study.to_dict()`` is the JSON that ``scripts/make_results.py``
reads; the table and plot functions take that dict, so the docs are generated from the
saved runs. The JSON also records the package versions and the machine (``environment_info``).

- ``compare_tables``: ``compare``'s default, two tables: ``INNER_LOOP_POLICIES`` over the same
  built-in inner loop, then ``HIERARCHY_POLICIES[hierarchy]``, the full hierarchy against a PID
  whose attitude loop runs at the same rate (``agents.lab.tables.hierarchy_table``: loops and
  rates, IAE, the IAE ratio paired by seed with a 95 % interval, violations beside it).

Default sizes: ``compare`` flies 2 seeds (``COMPARE_SEEDS``), the sweep and the generalization
run 3 (``DEFAULT_SEEDS``); the paper's evaluation is ``--seeds 0-9``. Fig. 9
(``prediction_figure``) trains a feed-forward baseline, so ``compare`` computes it only when
asked (``--fig9``) and otherwise reuses a current one.

CLI: ``quad-formation compare | sweep | generalize`` (``agents.cli.compare``). Tables:
``agents.lab.tables``; figures: ``agents.lab.plots``; provenance: ``agents.lab.provenance``.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.metadata
import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import plots
from .files import run_stem
from .provenance import environment_info
from .tables import label

DEFAULT_POLICIES = ("pid", "mpc", "rnn_mpc", "ppo")
"""Policies of ``compare`` and ``generalize`` by default (presets, ``agents.presets``)."""
SWEEP_POLICIES = ("pid", "mpc", "rnn_mpc", "rnn_mpc/identified", "mpc/oracle")
"""Policies of the mismatch sweep (PID as a model-free reference, over the same built-in inner loop;
``rnn_mpc`` with the shipped weights, identified at k = 1; ``rnn_mpc/identified``, the same recipe
run on each k's plant, ``agents.lab.identified``; ``mpc/oracle``, the harness-only MPC with the true
plant model, bounds what a learned model can gain: ``agents.lab.oracle``)."""
DEFAULT_SEEDS = (0, 1, 2)
"""Seeds of the sweep and the generalization run by default."""
COMPARE_SEEDS = (0, 1)
"""Seeds of ``compare`` by default: 2 keep it within 3 minutes here (module docstring)."""
DEFAULT_SCALES = (0.0, 0.5, 1.0, 1.5, 2.0)
"""Plant-effects scale factors of the sweep (1 = the paper preset)."""
INNER_LOOP_POLICIES = ("pid", "mpc", "rnn_mpc", "ppo")
"""``compare``'s first table: every controller over the same inner loop, the env's built-in attitude
loop at the physics rate (inner loop (a)); the PID is the reference of the paired ratios."""
HIERARCHY_POLICIES = {"fast": ("pid/fast", "mpc/fast", "rnn_mpc/fast"),
                      "paper": ("pid/paper", "mpc/paper", "rnn_mpc/paper")}
"""``compare``'s second table per ``--hierarchy``: the full hierarchy (b) against a cascaded PID whose
attitude loop runs at the same rate ("fast": 20 Hz; "paper": the literal 4 Hz hierarchy)."""
@dataclass(frozen=True)
class Case:
    """One condition of a study: a label, a scenario preset and ``make_config`` overrides."""

    label: str
    scenario: str
    overrides: dict[str, Any] = field(default_factory=dict)


GENERALIZATION_CASES = (
    Case("paper (reference)", "paper"),
    Case("v, N=7", "v", {"n_quads": 7}),
    Case("grid, N=9", "grid", {"n_quads": 9}),
    Case("line, N=5", "line"),
    Case("figure_eight", "figure_eight"),
    Case("waypoints", "waypoints"),
)
"""Generalization conditions: formations, team sizes and trajectories the RNN data (PID on
random steps) and PPO (paper scenario, 5 quads) were not made for; the paper is the reference."""


@dataclass
class Study:
    """Results of one experiment: ``results[label][policy]`` and ``skipped[label][policy] = reason``."""

    kind: str
    cases: list[Case]
    policies: list[str]
    seeds: list[int]
    results: dict[str, dict[str, Any]] = field(default_factory=dict)
    skipped: dict[str, dict[str, str]] = field(default_factory=dict)
    settings: dict[str, Any] = field(default_factory=dict)
    wall_s: float = 0.0
    environment: dict[str, Any] = field(default_factory=dict)
    """``environment_info()`` taken when the run started (plus the load average at its end)."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: settings, per-condition summaries (no arrays), skips, versions and machine."""
        from .files import jsonable

        return {
            "kind": self.kind, "policies": self.policies, "seeds": self.seeds, "settings": jsonable(self.settings),
            "cases": [{"label": c.label, "scenario": c.scenario, "overrides": jsonable(c.overrides)}
                      for c in self.cases],
            "results": {lab: {p: r.to_dict() for p, r in d.items()} for lab, d in self.results.items()},
            "skipped": self.skipped, "wall_s": self.wall_s,
            "environment": self.environment or environment_info(),
        }

    def save(self, path: str | Path) -> Path:
        """Write ``to_dict()`` as JSON to ``path`` (atomic)."""
        from .files import atomic_write

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        text = json.dumps(self.to_dict(), indent=1, sort_keys=True)
        atomic_write(path, lambda p: p.write_text(text))
        return path


# ---------------------------------------------------------------- running


def probe(policy: str, scenario: str, overrides: dict[str, Any], record: bool = False):
    """``(first EpisodeTask, None)`` of ``policy`` on the scenario (seed 0, its condition resolved), or
    ``(None, why not)`` in one line: an unknown name, a module that does not import, a bad setting."""
    from .episodes import EpisodeTask

    try:
        return EpisodeTask(policy, scenario, 0, dict(overrides), {}, record), None
    except Exception as e:  # noqa: BLE001 -- any failure to resolve (missing module, bad value) means skip
        return None, _reason(e)


def _reason(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return f"{type(e).__name__}: {text[:300]}"


def run_study(kind: str, cases: Sequence[Case], policies: Sequence[str], seeds: Sequence[int] = DEFAULT_SEEDS,
              record: bool = False, progress: bool = True, settings: dict[str, Any] | None = None,
              log: Callable[[str], None] = print, executor: Any = None, store_dir: str | Path | None = None,
              resume: bool = True) -> Study:
    """Evaluate every policy on every case over ``seeds``: one ``EpisodeTask`` per (case, policy,
    seed), all through one ``executor`` (default: serial) with one progress bar.

    Tasks are ordered seed by seed (every controller of seed 0, then of seed 1, ...), which
    spreads the slow controllers over the workers. With ``store_dir`` every episode is written
    there as it finishes, and (``resume``) episodes already there with the same settings are
    read back (``agents.lab.episodes``). A policy that cannot be built for a case is skipped
    with a ``warning:`` line through ``log`` and a reason in ``Study.skipped``; so is one with
    an episode that failed (it raised, or its worker died twice), after the other episodes ran."""
    return run_studies([(kind, cases, policies, settings)], seeds, record, progress, log, executor, store_dir,
                       resume)[0]


def run_studies(plans: Sequence[tuple[str, Sequence[Case], Sequence[str], dict[str, Any] | None]],
                seeds: Sequence[int] = DEFAULT_SEEDS, record: bool = False, progress: bool = True,
                log: Callable[[str], None] = print, executor: Any = None, store_dir: str | Path | None = None,
                resume: bool = True) -> list[Study]:
    """``run_study`` of several ``(kind, cases, policies, settings)`` plans on the same seeds, as one
    task list (one progress bar, no worker idle between the studies). Every study's ``wall_s`` is
    the wall time of the whole run."""
    from .episodes import EpisodeStore, Failure, run_episodes, warm_up
    from .evaluation import EvaluationResult, aggregate

    t0 = time.perf_counter()
    studies, jobs = [], []
    for kind, cases, policies, settings in plans:
        study = Study(kind, list(cases), list(policies), [int(s) for s in seeds], settings=dict(settings or {}),
                      environment=environment_info())  # the code and versions in use when the run starts
        study.settings["executor"] = {"name": getattr(executor, "name", "serial"),
                                      "workers": int(getattr(executor, "workers", 1))}
        studies.append(study)
        for case in cases:
            study.results[case.label], study.skipped[case.label] = {}, {}
            for pol in policies:
                task, reason = probe(pol, case.scenario, case.overrides, record)
                if reason is None:
                    jobs.append((study, case, pol, task))
                else:
                    _skip(study, case, pol, reason, log)
    if hasattr(executor, "warm"):  # workers load their kernels and weights while this process goes on
        executor.warm(warm_up, [task for *_, task in jobs])
    tasks = [task.with_seed(seed) for seed in seeds for *_, task in jobs]
    store = EpisodeStore(store_dir) if store_dir is not None else None
    desc = "+".join(s.kind for s in studies)
    outcomes = run_episodes(tasks, executor, store, resume=resume, progress=progress, desc=desc, log=log)
    n = len(jobs)
    for j, (study, case, pol, task) in enumerate(jobs):
        mine = outcomes[j::n]  # this job's episodes, in seed order
        failed = [o for o in mine if isinstance(o, Failure)]
        if failed:
            _skip(study, case, pol, f"run failed: seed {failed[0].seed}: {failed[0].reason}", log)
            continue
        c = task.condition
        res = EvaluationResult(pol, case.scenario, list(study.seeds), dict(case.overrides), dict(c.needs),
                               c.grid_hz, list(mine))
        res.summary = aggregate([e.metrics for e in mine])
        res.wall_s = float(sum(e.wall_s for e in mine))
        study.results[case.label][pol] = res
    wall = time.perf_counter() - t0
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    for study in studies:
        study.wall_s = wall
        if load is not None:
            study.environment["load_average_1min_end"] = load
    return studies


def _skip(study: Study, case: Case, policy: str, reason: str, log: Callable[[str], None]) -> None:
    study.skipped[case.label][policy] = reason
    log(f"warning: skipping {policy} on {case.label}: {reason}")


def effects_overrides(scale: float | None) -> dict[str, Any]:
    """``{"effects": PlantEffects.paper().scaled(scale)}``, or nothing for ``None``."""
    from quad_formation_env.params import PlantEffects

    return {} if scale is None else {"effects": PlantEffects.paper().scaled(float(scale))}


def loop_texts(policies: Sequence[str]) -> dict[str, str]:
    """``{policy: "its loops and rates"}`` (``PolicySpec.loops``; empty for a policy that cannot say)."""
    from agents.presets import resolve

    out = {}
    for p in policies:
        try:
            out[p] = resolve(p).loops()
        except Exception:  # noqa: BLE001 -- a policy that cannot be loaded is reported when it is skipped
            out[p] = ""
    return out


def tuning_texts(policies: Sequence[str]) -> dict[str, str]:
    """``{policy: how the tuning protocol set it}`` (``agents.presets.Tuning.line``) for every preset:
    tuned or kept by the protocol, hand-tuned where its study has not been run, or outside the protocol."""
    from agents.presets import resolve

    out = {}
    for p in policies:
        try:
            spec = resolve(p)
        except Exception:  # noqa: BLE001 -- reported when it is skipped
            continue
        preset = spec.preset()
        if preset is not None:
            out[p] = (preset.tuning.line() if preset.tuning is not None
                      else "hand-tuned, its protocol study not run yet" if preset.tuned
                      else "not in the tuning protocol")
    return out


def compare(policies: Sequence[str] = DEFAULT_POLICIES, scenario: str = "paper",
            seeds: Sequence[int] = COMPARE_SEEDS, overrides: dict[str, Any] | None = None,
            record: bool = True, progress: bool = True, log: Callable[[str], None] = print,
            kind: str = "compare", **run: Any) -> Study:
    """Every policy on one scenario with the same seeds (one case, labelled with the scenario);
    ``run``: ``executor``, ``store_dir``, ``resume`` of ``run_study``."""
    case = Case(scenario, scenario, dict(overrides or {}))
    return run_study(kind, [case], policies, seeds, record=record, progress=progress, log=log,
                     settings={"scenario": scenario, "overrides": case.overrides, "loops": loop_texts(policies),
                               "tuning": tuning_texts(policies)},
                     **run)


def compare_tables(hierarchy: str = "fast", scenario: str = "paper", seeds: Sequence[int] = COMPARE_SEEDS,
                   overrides: dict[str, Any] | None = None, record: bool = True, progress: bool = True,
                   log: Callable[[str], None] = print, **run: Any) -> tuple[Study, Study]:
    """``compare``'s two tables: ``INNER_LOOP_POLICIES`` (kind "compare") and the hierarchy's
    ``HIERARCHY_POLICIES`` (kind "compare_hierarchy"), same scenario and seeds, run as one task list
    (``run_studies``); ``run`` as for ``compare``."""
    if hierarchy not in HIERARCHY_POLICIES:
        raise ValueError(f"unknown hierarchy {hierarchy!r}; valid: {sorted(HIERARCHY_POLICIES)}")
    case = Case(scenario, scenario, dict(overrides or {}))
    plans = [(kind, [case], pols, {"scenario": scenario, "overrides": case.overrides, "loops": loop_texts(pols),
                                   "tuning": tuning_texts(pols), "hierarchy": hierarchy})
             for kind, pols in (("compare", INNER_LOOP_POLICIES), ("compare_hierarchy", HIERARCHY_POLICIES[hierarchy]))]
    first, second = run_studies(plans, seeds, record, progress, log, **run)
    return first, second


def mismatch_sweep(policies: Sequence[str] = SWEEP_POLICIES, scales: Sequence[float] = DEFAULT_SCALES,
                   seeds: Sequence[int] = DEFAULT_SEEDS, scenario: str = "paper",
                   overrides: dict[str, Any] | None = None, progress: bool = True,
                   log: Callable[[str], None] = print, **run: Any) -> Study:
    """The scenario with ``PlantEffects.paper().scaled(k)`` for each k in ``scales``; ``run`` as for ``compare``."""
    cases = [Case(f"k={k:g}", scenario, {**dict(overrides or {}), **effects_overrides(k)}) for k in scales]
    return run_study("sweep", cases, policies, seeds, progress=progress, log=log,
                     settings={"scenario": scenario, "scales": [float(k) for k in scales],
                               "overrides": dict(overrides or {})}, **run)


def generalize(policies: Sequence[str] = DEFAULT_POLICIES, cases: Sequence[Case] = GENERALIZATION_CASES,
               seeds: Sequence[int] = DEFAULT_SEEDS, overrides: dict[str, Any] | None = None,
               progress: bool = True, log: Callable[[str], None] = print, **run: Any) -> Study:
    """Every policy on every generalization case; ``overrides`` (e.g. ``duration_s``) apply to all;
    ``run`` as for ``compare``."""
    extra = dict(overrides or {})
    cases = [dataclasses.replace(c, overrides={**c.overrides, **extra}) for c in cases]
    return run_study("generalize", cases, policies, seeds, progress=progress, log=log,
                     settings={"overrides": extra}, **run)


# ---------------------------------------------------------------- figures


FIG9_HOOKS = (("agents.lab.prediction_report", "prediction_comparison"),)
"""The RNN module's Fig. 9 function: ``fn(out_dir) -> list of written paths`` (or a Figure)."""
FIG9_STAMP = "fig9_stamp.json"


def _fig9_key(module: Any) -> str:
    """SHA-256 of what the Fig. 9 report depends on: the shipped RNN weights, the PID data set
    and the report's source (a change of any recomputes it)."""
    import hashlib

    root = Path(__file__).resolve().parents[1]
    files = sorted((root / "weights").glob("rnn_*")) + sorted((root / "weights").glob("fnn_*"))
    files += [Path(module.__file__)]
    files += [p for p in (Path.cwd() / "data").glob("pid_dithered.*")]
    h = hashlib.sha256()
    for f in files:
        h.update(f.name.encode() + f.read_bytes())
    return h.hexdigest()


def prediction_figure(out_dir: str | Path, dpi: int = 100, compute: bool = True) -> tuple[list[Path], str]:
    """The Fig. 9 prediction comparison (RNN vs feed-forward net vs nominal model) through the
    RNN module's function (``FIG9_HOOKS``), if it exists; returns ``(paths, note)``.

    The report trains its feed-forward baseline (1-3 minutes here): a report already in
    ``out_dir`` is reused while its stamp (``_fig9_key``: RNN weights, data set, report source)
    matches; otherwise it is computed, or with ``compute=False`` skipped with a note."""
    out = Path(out_dir)
    for module_name, name in FIG9_HOOKS:
        try:
            module = importlib.import_module(module_name)
            fn = getattr(module, name)
        except (ImportError, AttributeError):
            continue
        stamp = out / FIG9_STAMP
        try:
            key = _fig9_key(module)
            if stamp.exists():
                old = json.loads(stamp.read_text())
                paths = [out / f for f in old.get("files", [])]
                if old.get("key") == key and paths and all(p.exists() for p in paths):
                    for p in (*paths, stamp):  # outputs of this run too: the run's manifest keeps them
                        os.utime(p)
                    return paths, f"Fig. 9 from {module_name}.{name} (reused: same RNN weights, data and code)"
            if not compute:
                return [], ("Fig. 9 not computed: pass --fig9 (it trains the feed-forward baseline, 1-3 min); "
                            "later runs into the same folder reuse it")
            made = fn(out)
        except Exception as e:  # noqa: BLE001 -- the figure is optional; report why it is missing
            return [], f"Fig. 9 skipped: {module_name}.{name} failed: {_reason(e)}"
        if hasattr(made, "savefig"):
            made = plots.save_figure(made, out / "fig9_prediction.png", dpi)
        paths = [Path(p) for p in (made if isinstance(made, (list, tuple)) else [made])]
        stamp.write_text(json.dumps({"key": key, "files": [p.name for p in paths]}))
        return paths, f"Fig. 9 from {module_name}.{name}"
    return [], "Fig. 9 skipped: no prediction-comparison function found (" + \
        ", ".join(f"{m}.{n}" for m, n in FIG9_HOOKS) + ")"


def compare_figures(study: Study, out_dir: str | Path, dpi: int = 100) -> list[Path]:
    """Figs. 11-14 per controller (``plots.save_figures``) and the overlay of all controllers
    (``plots.save_overlay``), for the first seed of the first condition."""
    out, case, seed = Path(out_dir), study.cases[0].label, study.seeds[0]
    paths, records = [], {}
    for pol, res in study.results[case].items():
        rec = res.episodes[0].record
        if rec is None:
            continue
        records[label(pol)] = rec
        paths += plots.save_figures(rec, out, prefix=f"{run_stem(pol, res.scenario)}_seed{seed}_", dpi=dpi)
    if records:  # the evaluate command's scheme: <policy>_<scenario>_seed<k>_<figure>; "compare" for all policies
        name = f"compare_{study.cases[0].scenario}_seed{seed}_overlay.png"
        paths.append(plots.save_overlay(records, out / name, dpi=dpi))
    return paths


__all__ = ["Case", "Study", "compare", "compare_tables", "compare_figures", "generalize", "mismatch_sweep",
           "prediction_figure", "run_studies", "run_study"]
