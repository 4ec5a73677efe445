"""The RL benchmark, ``quad-formation rl-benchmark``: algorithms x seeds x scenarios, then rliable statistics.

**Runs.** Every (algorithm, scenario, training seed) is one ``agents.lab.rl_algorithms.RunSpec``,
trained in its own run folder ``<out>/<algo>_<scenario>_seed<k>/`` as one task of the executor
seam (``agents.lab.executors``: local processes, one core each, or Ray tasks). A run is resumable
after a SIGKILL at any moment: it continues from its last committed checkpoint (model, optimizer
and replay state, the curve so far; every ``checkpoint_evals`` curve points and at the end of
training), and a finished run (``run.json`` status "done", same settings) is never trained again:
the log says it is reused. Each run folder is also a policy spec (``run:PATH`` or the folder
itself, ``agents.presets.resolve``), so ``quad-formation compare --policies pid,mpc,<out>/ppo_paper_seed0``
flies it beside the controllers.

**Budgets.** Without ``--steps`` every run gets its algorithm's ``benchmark_steps`` (the
hyperparameter files). The rule behind them: an **equal training CPU budget per run**
(``CPU_BUDGET_S``, about 18 CPU-minutes: 5 algorithms x 3 seeds on 2 workers then fit in about
3 h of wall time with the evaluations), converted to agent-steps with each algorithm's measured
training throughput on this machine (agent-steps per CPU-second of the training process, under
the load of two concurrent runs; ``THROUGHPUT``). On-policy and off-policy algorithms thus get the
same compute, not the same samples; the table reports both.

**References.** The first of ``--references`` (default the same-loop PID, preset ``pid``) and the
others (default the nominal-model MPC, preset ``mpc``) fly the final seeds (default 0-9) and the
curve seeds (10-19) of every scenario once (``references.json``, reused when its settings match).

**Statistics** (rliable, extra ``bench``): the **PID-normalized score** of an episode is
``score = IAE_PID(seed) / IAE(seed)``: the reference's IAE (eq. 48) on the same scenario and seed
divided by the policy's, so 1 is the PID, above 1 better (a non-finite IAE scores 0). A run gives
one score per final seed (the tasks, per scenario); an algorithm's score matrix is (runs x tasks).
Reported: the IQM (interquartile mean over all runs and tasks) with a 95 % stratified bootstrap
interval (runs resampled within each task; ``BOOTSTRAP_REPS``), performance profiles (the
fraction of run-task scores above tau, with intervals), and the probability of improvement
``P(X > Y)`` of each algorithm over each reference (per task the Mann-Whitney statistic over the
runs, averaged over tasks, with its interval). A deterministic reference is one "run": its
interval reflects the algorithm's runs only. **Sample efficiency**: the agent-steps at which a
run's curve (mean IAE over the curve seeds) first reaches the reference's mean IAE on those seeds
(median over the runs that reach it; "not reached" otherwise). **Compute**: CPU-seconds and wall
seconds of training (evaluations excluded), per run.

Outputs in ``<out>``: ``benchmark.md`` and ``benchmark.json`` (the table), ``curves.png`` (IQM of
the normalized curve score over runs and curve seeds with its 95 % band, against agent-steps and
against CPU-seconds, one column per scenario), ``profiles.png`` (performance profiles), and
``invocations.json``, the benchmark's wall time over its invocations (``agents.lab.invocations``).
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import math
import os
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .executors import MissingExtraError
from .files import atomic_write, jsonable
from .invocations import Invocation
from .rl_algorithms import (
    CURVE_SEEDS,
    FINAL_SEEDS,
    HyperparamError,
    LearningCurve,
    RunFolder,
    RunSpec,
    get_algorithm,
    load_hyperparams,
    parse_overrides,
    run_training,
)

BENCH_EXTRA = "pip install 'quad-formation[bench]'"
BOOTSTRAP_REPS = 2000
"""Bootstrap replications of the final-score intervals (300 per point of the curves, 500 for the profiles)."""
REFERENCE_GRAYS = ("black", "dimgray", "darkgray", "silver")
"""Line colours of the references in ``curves.png`` (the first normalizes the scores)."""
CPU_BUDGET_S = 1080.0
"""Training CPU-seconds per run that the files' ``benchmark_steps`` are sized for (see the module docstring)."""
THROUGHPUT = {"ppo": 10000.0, "a2c": 12000.0, "sac": 1600.0, "td3": 2600.0, "tqc": 650.0, "mappo": 20000.0,
              "ippo": 12600.0}
"""Measured training agent-steps per CPU-second on the 2-core development machine (two runs at a time
beside other jobs, load 4-9; the paper scenario, the files' hyperparameters; PPO 8.3k-13.5k, A2C 14k,
SAC 1.75k, TD3 2.7k, TQC 0.7k, the off-policy ones including their ``learning_starts``; MAPPO and IPPO
from their rates measured beside SB3 PPO, 2.0x and 1.26x PPO's):
``benchmark_steps`` = ``CPU_BUDGET_S`` x this, rounded. On an idle machine a CPU-second goes further
(the shipped PPO: 27.6k agent-steps/s), so a run then spends less than its budget, in proportion for
every algorithm. Re-measure with ``quad-formation train-rl --algo NAME --steps N --eval-every 0``
(its ``run.json`` has ``rl_steps`` and ``cpu_seconds``)."""


@dataclass(frozen=True)
class BenchmarkPlan:
    """What ``run_benchmark`` does (``plan_from_args``): the runs and the references."""

    out: Path
    algos: tuple[str, ...]
    seeds: tuple[int, ...]
    scenarios: tuple[str, ...]
    specs: tuple[RunSpec, ...]
    references: tuple[str, ...] = ("pid", "mpc")
    final_seeds: tuple[int, ...] = FINAL_SEEDS
    curve_seeds: tuple[int, ...] = CURVE_SEEDS
    command: str | None = None
    resume: bool = True
    budgets: Mapping[str, int] = field(default_factory=dict)
    """``"<algo>@<scenario>"`` -> RL agent-steps of each of its runs."""
    reps: int = BOOTSTRAP_REPS
    """Bootstrap replications of the final-score intervals."""


def run_folder_name(algo: str, scenario: str, seed: int) -> str:
    return f"{algo}_{scenario}_seed{int(seed)}"


def split_overrides(texts: Sequence[str], algos: Sequence[str]) -> dict[str, dict[str, Any]]:
    """``--hyperparams`` of the benchmark: ``ALGO.KEY=VALUE`` for one algorithm, ``KEY=VALUE`` for all."""
    out: dict[str, dict[str, Any]] = {a: {} for a in algos}
    for key, value in parse_overrides(texts).items():
        algo, dot, name = key.partition(".")
        if dot:
            if algo not in out:
                raise HyperparamError(f"--hyperparams {key}: {algo!r} is not among --algos ({', '.join(algos)})")
            out[algo][name] = value
        else:
            for a in algos:
                out[a][key] = value
    return out


def plan(out: str | Path, algos: Sequence[str], seeds: Sequence[int], scenarios: Sequence[str] = ("paper",),
         steps: int | None = None, evals: int = 20, hyperparams: Sequence[str] = (),
         references: Sequence[str] = ("pid", "mpc"), final_seeds: Sequence[int] = FINAL_SEEDS,
         curve_seeds: Sequence[int] = CURVE_SEEDS, checkpoint_evals: int = 2, resume: bool = True,
         command: str | None = None, reps: int = BOOTSTRAP_REPS) -> BenchmarkPlan:
    """A checked ``BenchmarkPlan``: ``ValueError`` (one line) for an unknown algorithm, scenario or
    reference, a bad hyperparameter, overlapping seed sets, a budget too small for one evaluation, a
    run folder that holds another run; ``MissingExtraError`` (naming the ``pip install``) for a
    missing library. Nothing is trained or written."""
    from agents.presets import PolicySpecError, resolve
    from quad_formation_env.config import SCENARIOS

    algos = [a.strip() for a in algos if a.strip()]
    if not algos:
        raise ValueError("--algos names no algorithm")
    if len(set(algos)) < len(algos):
        raise ValueError(f"--algos lists an algorithm twice: {','.join(algos)}")
    rows = [get_algorithm(a) for a in algos]
    for row in rows:
        row.check_installed()
    if importlib.util.find_spec("rliable") is None:
        raise MissingExtraError(f"rl-benchmark needs the 'rliable' package: {BENCH_EXTRA}")
    scenarios = [s.strip() for s in scenarios if s.strip()]
    for s in scenarios:
        if s not in SCENARIOS:
            raise ValueError(f"unknown scenario {s!r}; valid: {', '.join(sorted(SCENARIOS))}")
    references = [r.strip() for r in references if r.strip()]
    if not references:
        raise ValueError("--references names no controller (the first one normalizes the scores)")
    for r in references:
        try:
            resolve(r)
        except PolicySpecError as e:
            raise ValueError(str(e)) from None
    both = sorted(set(final_seeds) & set(curve_seeds))
    if both:
        raise ValueError(f"--final-seeds and --curve-seeds overlap in {both}; keep the curve apart from the final "
                         f"evaluation")
    if evals < 1:
        raise ValueError(f"--evals must be >= 1, got {evals}")
    if reps < 100:
        raise ValueError(f"--bootstrap-reps must be >= 100, got {reps}")
    overrides = split_overrides(hyperparams, algos)
    specs, budgets = [], {}
    for scenario in scenarios:
        for row in rows:
            hp = load_hyperparams(row.name, scenario, overrides[row.name])
            total = int(steps or hp["benchmark_steps"])
            every = total // int(evals)
            if every < 1:
                raise ValueError(f"--steps {total} is too small for {evals} evaluations ({row.name}); give more "
                                 f"steps or fewer --evals")
            budgets[f"{row.name}@{scenario}"] = total
            for seed in seeds:
                spec = RunSpec(algo=row.name, out=str(Path(out) / run_folder_name(row.name, scenario, seed)),
                               scenario=scenario, seed=int(seed), total_steps=total, hyperparams=hp, eval_every=every,
                               curve_seeds=tuple(int(s) for s in curve_seeds),
                               final_seeds=tuple(int(s) for s in final_seeds), checkpoint_evals=int(checkpoint_evals),
                               name="policy", command=command, resume=resume)
                row.check_spec(spec)
                RunFolder(spec.out).check(spec)
                specs.append(spec)
    return BenchmarkPlan(Path(out), tuple(algos), tuple(int(s) for s in seeds), tuple(scenarios), tuple(specs),
                         tuple(references), tuple(int(s) for s in final_seeds), tuple(int(s) for s in curve_seeds),
                         command, resume, budgets, int(reps))


def plan_from_args(args: Any) -> BenchmarkPlan:
    """``plan`` from the parsed ``quad-formation rl-benchmark`` options (``agents.cli.rl``)."""
    return plan(args.out, args.algos.split(","), args.seeds, args.scenarios.split(","), args.steps, args.evals,
                args.hyperparams, args.references.split(","), args.final_seeds, args.curve_seeds,
                args.checkpoint_evals, args.resume, getattr(args, "_command_line", None), args.bootstrap_reps)


# ---------------------------------------------------------------- running


def run_task(spec: RunSpec) -> dict[str, Any]:
    """One run (an executor task, in a worker): ``run_training`` with its log lines returned."""
    import torch

    torch.set_num_threads(max(1, int(spec.threads)))
    lines: list[str] = []
    data = run_training(spec, log=lines.append)
    return {"run": data, "log": lines}


def run_benchmark(plan: BenchmarkPlan, executor: Any, log: Callable[[str], None] | None = print) -> int:
    """Train the plan's runs through ``executor`` (finished ones reused), fly the references, aggregate.
    Returns 0, or 1 when a run failed (the others are aggregated all the same)."""
    from . import interrupts

    say = log or (lambda _: None)
    plan.out.mkdir(parents=True, exist_ok=True)
    for key, total in plan.budgets.items():
        say(f"{key}: {len(plan.seeds)} runs x {total} RL agent-steps")
    results: dict[int, dict[str, Any]] = {}
    failed: list[str] = []
    invocation = Invocation(plan.out, plan.command)

    def handle(outcome: Any) -> None:
        spec = plan.specs[outcome.index]
        what = f"{spec.algo} seed {spec.seed} on {spec.scenario}"
        if outcome.error is not None:
            failed.append(f"{what}: {outcome.error}")
            say(f"{what}: failed: {outcome.error}")
            invocation.count("failed")
            return
        run = outcome.value["run"]
        results[outcome.index] = run
        for line in outcome.value["log"]:
            say(line)
        if run.get("reused"):
            invocation.count("reused")
        else:
            resumed = [s for s in run.get("sessions", [])[1:]]
            note = f", resumed from {resumed[-1]} agent-steps" if resumed else ""
            say(f"{what}: trained, {run['agent_steps']} agent-steps in {run['cpu_seconds']:.0f} CPU-s{note}")
            invocation.count("resumed" if resumed else "trained")

    interrupts.run_tasks(executor, run_task, plan.specs, handle)
    refs = reference_results(plan, executor, say)
    runs = [results[i] for i in sorted(results)]
    table = aggregate(plan, runs, refs)
    invocation.count("finished")
    table["invocations"] = invocation.entries()
    table["markdown"] = markdown(table, table["references"])
    write_outputs(plan, table, runs, refs)
    say(table["markdown"])
    say(f"wrote {plan.out / 'benchmark.md'}, benchmark.json, curves.png, profiles.png")
    if failed:
        say(f"{len(failed)} run(s) failed: " + "; ".join(failed))
        return 1
    return 0


def reference_results(plan: BenchmarkPlan, executor: Any = None, log: Callable[[str], None] = print
                      ) -> dict[str, dict[str, dict[str, Any]]]:
    """``{reference: {scenario: {"final": point, "curve": point}}}`` (``evaluate_policy`` points), read from
    ``references.json`` when its settings match, else flown (through ``executor``) and written there."""
    from .evaluation import evaluate

    path = plan.out / "references.json"
    key = {"references": list(plan.references), "scenarios": list(plan.scenarios),
           "final_seeds": list(plan.final_seeds), "curve_seeds": list(plan.curve_seeds)}
    try:
        cached = json.loads(path.read_text())
    except (OSError, ValueError):
        cached = None
    if isinstance(cached, dict) and cached.get("settings") == key:
        os.utime(path)  # a reused output (the command's manifest lists it)
        log(f"references reused ({path.name})")
        return cached["results"]
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for ref in plan.references:
        out[ref] = {}
        for scenario in plan.scenarios:
            out[ref][scenario] = {}
            for part, seeds in (("final", plan.final_seeds), ("curve", plan.curve_seeds)):
                res = evaluate(ref, scenario, seeds=list(seeds), record=False, executor=executor)
                by_seed = {e.seed: e.metrics for e in res.episodes}
                out[ref][scenario][part] = {"seeds": list(seeds), **{
                    k: [float(by_seed.get(s, {}).get(k, float("nan"))) for s in seeds]
                    for k in ("iae", "violations", "crashes")}}
            log(f"reference {ref} on {scenario}: IAE {np.nanmean(out[ref][scenario]['final']['iae']):.4g} "
                f"(final seeds), {np.nanmean(out[ref][scenario]['curve']['iae']):.4g} (curve seeds)")
    text = json.dumps(jsonable({"settings": key, "results": out}), indent=2)
    atomic_write(path, lambda p: p.write_text(text))
    return out


# ---------------------------------------------------------------- statistics


def normalized_scores(iae: Sequence[float], reference_iae: Sequence[float]) -> np.ndarray:
    """``IAE_ref / IAE`` per episode (0 where the policy's IAE is not finite or not positive)."""
    x = np.asarray(iae, dtype=float)
    ref = np.asarray(reference_iae, dtype=float)
    ok = np.isfinite(x) & (x > 0)
    return np.where(ok, ref / np.where(ok, x, 1.0), 0.0)


@contextlib.contextmanager
def _quiet_arch() -> Iterator[None]:
    """rliable hands ``random_state`` to arch, which warns that the keyword is deprecated."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*random_state is deprecated.*")
        warnings.filterwarnings("ignore", category=FutureWarning, module="arch")
        yield


def _iqm_ci(score_dict: Mapping[str, np.ndarray], reps: int, seed: int = 0) -> tuple[dict, dict]:
    """rliable's IQM with its stratified bootstrap percentile interval (95 %), seeded."""
    from rliable import library, metrics

    with _quiet_arch():
        return library.get_interval_estimates(dict(score_dict), lambda s: np.array([metrics.aggregate_iqm(s)]),
                                              reps=reps, random_state=np.random.RandomState(seed))


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """``P(X > Y)`` of rliable (``rliable.metrics.probability_of_improvement``): per task (column) the
    Mann-Whitney statistic over the runs (rows), ``P(x > y) + P(x = y) / 2`` over all run pairs, averaged
    over tasks."""
    return float(_poi(np.asarray(x, dtype=float)[None], np.asarray(y, dtype=float)[None])[0])


def _poi(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``probability_of_improvement`` of each of ``B`` resamples: ``x (B, n, T)``, ``y (B, m, T)`` -> ``(B,)``."""
    gt = (x[:, :, None, :] > y[:, None, :, :]).mean(axis=(1, 2))
    eq = (x[:, :, None, :] == y[:, None, :, :]).mean(axis=(1, 2))
    return (gt + 0.5 * eq).mean(axis=-1)


def poi_interval(x: np.ndarray, y: np.ndarray, reps: int = BOOTSTRAP_REPS, seed: int = 1,
                 size: float = 0.95) -> tuple[float, tuple[float, float]]:
    """``(P(X > Y), (lo, hi))`` with rliable's stratified bootstrap (runs of ``x`` and of ``y`` resampled
    with replacement within each task, independently) and its percentile interval. Computed here, in
    one vectorized pass: rliable's own loop (a scipy Mann-Whitney test per task and replication) took
    about 40 s per pair at 2000 replications on the development machine."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    rng = np.random.default_rng(seed)
    cols_x, cols_y = np.arange(x.shape[1])[None, None, :], np.arange(y.shape[1])[None, None, :]
    point = probability_of_improvement(x, y)
    draws = []
    for start in range(0, reps, 500):
        b = min(500, reps - start)
        xi = rng.integers(0, x.shape[0], (b, x.shape[0], x.shape[1]))
        yi = rng.integers(0, y.shape[0], (b, y.shape[0], y.shape[1]))
        draws.append(_poi(x[xi, cols_x], y[yi, cols_y]))
    est = np.concatenate(draws)
    tail = 100.0 * (1.0 - size) / 2.0
    return point, (float(np.percentile(est, tail)), float(np.percentile(est, 100.0 - tail)))


def steps_to_reach(rows: Sequence[Mapping[str, float]], threshold: float) -> float | None:
    """Agent-steps of the first curve row whose ``iae_mean`` is <= ``threshold`` (None: never)."""
    for r in rows:
        if math.isfinite(r.get("iae_mean", math.nan)) and r["iae_mean"] <= threshold:
            return float(r["agent_steps"])
    return None


def aggregate(plan: BenchmarkPlan, runs: Sequence[Mapping[str, Any]], refs: Mapping[str, Any]) -> dict[str, Any]:
    """The benchmark table (JSON-ready, with its ``markdown``) from finished runs and the references."""
    base = plan.references[0]
    label = reference_labels(plan)
    scores: dict[str, np.ndarray] = {}
    rows: list[dict[str, Any]] = []
    by_algo: dict[str, list[Mapping[str, Any]]] = {a: [] for a in plan.algos}
    for r in runs:
        if r.get("final") and r.get("algo") in by_algo and r.get("scenario") in plan.scenarios:
            by_algo[r["algo"]].append(r)
    for name in plan.references:
        tasks = [normalized_scores(refs[name][s]["final"]["iae"], refs[base][s]["final"]["iae"])
                 for s in plan.scenarios]
        scores[label[name]] = np.concatenate(tasks)[None, :]
    for algo, rs in by_algo.items():
        mats = []
        for seed in plan.seeds:
            per = [next((r for r in rs if r["seed"] == seed and r["scenario"] == s), None) for s in plan.scenarios]
            if any(p is None for p in per):
                continue
            mats.append(np.concatenate([normalized_scores(p["final"]["iae"], refs[base][s]["final"]["iae"])
                                        for p, s in zip(per, plan.scenarios, strict=True)]))
        if mats:
            scores[algo] = np.stack(mats)
    point, ci = _iqm_ci(scores, plan.reps)
    poi = {f"{a}>{label[ref]}": poi_interval(scores[a], scores[label[ref]], plan.reps) for a in plan.algos
           if a in scores for ref in plan.references}
    ref_curve = {s: float(np.nanmean(refs[base][s]["curve"]["iae"])) for s in plan.scenarios}
    for name, is_ref in [*((r, True) for r in plan.references), *((a, False) for a in plan.algos)]:
        key = label[name] if is_ref else name
        if key not in scores:
            rows.append({"name": key, "runs": 0})
            continue
        row: dict[str, Any] = {"name": key, "reference": is_ref, "runs": int(scores[key].shape[0]),
                               "iqm_score": float(point[key][0]),
                               "iqm_ci": [float(ci[key][0][0]), float(ci[key][1][0])],
                               "mean_score": float(np.mean(scores[key]))}
        if is_ref:
            finals = [refs[name][s]["final"] for s in plan.scenarios]
            row.update(iae=float(np.nanmean([np.nanmean(f["iae"]) for f in finals])),
                       violations=float(np.nanmean([np.nanmean(f["violations"]) for f in finals])),
                       crashes=float(np.nanmean([np.nanmean(f["crashes"]) for f in finals])))
        else:
            rs = by_algo[name]
            row.update(iae=float(np.nanmean([np.nanmean(r["final"]["iae"]) for r in rs])),
                       violations=float(np.nanmean([np.nanmean(r["final"]["violations"]) for r in rs])),
                       crashes=float(np.nanmean([np.nanmean(r["final"]["crashes"]) for r in rs])),
                       agent_steps=float(np.mean([r["agent_steps"] for r in rs])),
                       cpu_seconds=float(np.mean([r["cpu_seconds"] for r in rs])),
                       wall_seconds=float(np.mean([r["wall_seconds"] for r in rs])))
            for ref in map(label.get, plan.references):
                k = f"{name}>{ref}"
                row[f"p_improve_{ref}"], row[f"p_improve_{ref}_ci"] = poi[k][0], list(poi[k][1])
            reach = []
            for r in rs:
                curve = LearningCurve(Path(plan.out) / run_folder_name(name, r["scenario"], r["seed"]) / "curve.csv",
                                      plan.curve_seeds).rows()
                reach.append(steps_to_reach(curve, ref_curve[r["scenario"]]))
            got = [x for x in reach if x is not None]
            row["steps_to_reference"] = float(np.median(got)) if got else None
            row["reached_reference"] = f"{len(got)}/{len(reach)}"
        rows.append(row)
    table = {"command": plan.command, "reference": base, "scenarios": list(plan.scenarios),
             "final_seeds": list(plan.final_seeds),
             "curve_seeds": list(plan.curve_seeds), "training_seeds": list(plan.seeds), "budgets": dict(plan.budgets),
             "score": f"IAE_{base} / IAE per final-seed episode (1 = {base}, higher is better)",
             "bootstrap_reps": plan.reps, "rows": rows, "references": [label[r] for r in plan.references],
             "scores": {k: v.tolist() for k, v in scores.items()}}
    table["markdown"] = markdown(table, table["references"])
    return table


def reference_labels(plan: BenchmarkPlan) -> dict[str, str]:
    """Each reference's row name: the preset's name, or ``"<name> preset"`` when it is also one of the
    algorithms (``--references pid,ppo`` compares the benchmark's PPO runs with the shipped ``ppo``)."""
    return {r: f"{r} preset" if r in plan.algos else r for r in plan.references}


def _fmt(x: Any, digits: int = 3) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.{digits}g}" if abs(x) < 1e5 else f"{x:.3g}"
    return str(x)


def _wall_text(table: Mapping[str, Any]) -> str:
    runs = table.get("invocations") or []
    if not runs:
        return ""
    wall = sum(float(e.get("wall_s", 0.0)) for e in runs)
    killed = sum(not e.get("finished") for e in runs)
    return (f" Wall time of the benchmark: {wall:.0f} s over {len(runs)} invocation(s)"
            + (f", {killed} of them interrupted (counted to its last record, at most 30 s before the end)"
               if killed else "") + ".")


def markdown(table: Mapping[str, Any], references: Sequence[str]) -> str:
    """The table as markdown (one row per reference and algorithm)."""
    base = table["reference"]
    head = ["policy", "runs", "IQM score [95% CI]", "IAE", "violations", "crashes",
            *(f"P(> {r}) [95% CI]" for r in references), f"agent-steps to {base} IAE", "agent-steps", "CPU-s",
            "wall-s"]
    lines = [f"Scenarios {', '.join(table['scenarios'])}; final seeds {table['final_seeds']}, curve seeds "
             f"{table['curve_seeds']}, training seeds {table['training_seeds']}. Score = {table['score']}; IQM "
             f"and probability of improvement with 95 % stratified bootstrap intervals (rliable, "
             f"{table['bootstrap_reps']} reps). IAE, violations (Table 2, per episode), crashes: means over runs and "
             f"final seeds. CPU-s / wall-s: training, evaluations excluded.{_wall_text(table)}", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in table["rows"]:
        if not r.get("runs"):
            lines.append(f"| {r['name']} | 0 | no finished run |" + " |" * (len(head) - 3))
            continue
        cells = [r["name"] + (" (reference)" if r.get("reference") else ""), str(r["runs"]),
                 f"{r['iqm_score']:.3f} [{r['iqm_ci'][0]:.3f}, {r['iqm_ci'][1]:.3f}]", _fmt(r["iae"], 4),
                 _fmt(r["violations"]), _fmt(r["crashes"])]
        for ref in references:
            p = r.get(f"p_improve_{ref}")
            cells.append("-" if p is None else
                         f"{p:.2f} [{r[f'p_improve_{ref}_ci'][0]:.2f}, {r[f'p_improve_{ref}_ci'][1]:.2f}]")
        if r.get("reference"):
            cells += ["-", "-", "-", "-"]
        else:
            reach = "not reached" if r["steps_to_reference"] is None else f"{r['steps_to_reference']:.3g}"
            cells += [f"{reach} ({r['reached_reference']})", f"{r['agent_steps']:.3g}", f"{r['cpu_seconds']:.0f}",
                      f"{r['wall_seconds']:.0f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


# ---------------------------------------------------------------- figures and files


def curve_bands(plan: BenchmarkPlan, algo: str, scenario: str, refs: Mapping[str, Any], reps: int = 300
                ) -> dict[str, np.ndarray] | None:
    """IQM and 95 % band over runs x curve seeds of the normalized curve score at each evaluation:
    ``{"steps", "cpu", "iqm", "lo", "hi"}`` (evaluations common to every run), or None without curves."""
    ref_iae = np.asarray(refs[plan.references[0]][scenario]["curve"]["iae"], dtype=float)
    curves = []
    for seed in plan.seeds:
        rows = LearningCurve(plan.out / run_folder_name(algo, scenario, seed) / "curve.csv", plan.curve_seeds).rows()
        if rows:
            curves.append(rows)
    if not curves:
        return None
    n = min(len(c) for c in curves)
    steps = np.array([np.median([c[i]["agent_steps"] for c in curves]) for i in range(n)])
    cpu = np.array([np.mean([c[i]["cpu_seconds"] for c in curves]) for i in range(n)])
    mats = {str(i): np.stack([normalized_scores([c[i].get(f"iae_seed{s}", math.nan) for s in plan.curve_seeds],
                                                ref_iae) for c in curves]) for i in range(n)}
    point, ci = _iqm_ci(mats, reps)
    return {"steps": steps, "cpu": cpu, "iqm": np.array([point[str(i)][0] for i in range(n)]),
            "lo": np.array([ci[str(i)][0][0] for i in range(n)]), "hi": np.array([ci[str(i)][1][0] for i in range(n)])}


def write_outputs(plan: BenchmarkPlan, table: Mapping[str, Any], runs: Sequence[Mapping[str, Any]],
                  refs: Mapping[str, Any]) -> None:
    """``benchmark.json``, ``benchmark.md``, ``curves.png`` and ``profiles.png`` in the plan's folder."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from rliable import library

    out = plan.out
    js = json.dumps(jsonable({**{k: v for k, v in table.items() if k != "markdown"},
                              "runs": [{k: r.get(k) for k in ("algo", "scenario", "seed", "agent_steps", "cpu_seconds",
                                                              "wall_seconds", "final", "reused")} for r in runs]}),
                    indent=2)
    atomic_write(out / "benchmark.json", lambda p: p.write_text(js + "\n"))
    atomic_write(out / "benchmark.md", lambda p: p.write_text(table["markdown"] + "\n"))
    base = plan.references[0]
    ns = len(plan.scenarios)
    fig, axes = plt.subplots(2, ns, figsize=(5.5 * ns, 7.5), squeeze=False)
    for j, scenario in enumerate(plan.scenarios):
        for algo in plan.algos:
            band = curve_bands(plan, algo, scenario, refs, min(300, plan.reps))
            if band is None:
                continue
            for i, x in enumerate((band["steps"], band["cpu"])):
                (line,) = axes[i, j].plot(x, band["iqm"], label=algo)
                axes[i, j].fill_between(x, band["lo"], band["hi"], color=line.get_color(), alpha=0.2)
        for i, xlabel in enumerate(("agent-steps", "training CPU-seconds")):
            ax = axes[i, j]
            for k, ref in enumerate(plan.references):
                level = float(np.mean(normalized_scores(refs[ref][scenario]["curve"]["iae"],
                                                        refs[base][scenario]["curve"]["iae"])))
                ax.axhline(level, ls=("--", ":", "-.")[min(k, 2)], color=REFERENCE_GRAYS[k % len(REFERENCE_GRAYS)],
                           lw=1, label=f"{reference_labels(plan)[ref]} (reference)")
            ax.set_xlabel(xlabel)
            ax.set_ylabel(f"IQM of IAE_{base} / IAE, curve seeds")
            ax.set_title(f"{scenario}: learning curves (IQM, 95 % band over runs x seeds)", fontsize=9)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "curves.png", dpi=120)
    plt.close(fig)
    score_dict = {k: np.asarray(v) for k, v in table["scores"].items()}
    top = max([1.5, *(float(np.max(v)) for v in score_dict.values() if v.size)])
    taus = np.linspace(0.0, top, 61)
    with _quiet_arch():
        profiles, profile_cis = library.create_performance_profile(score_dict, taus, reps=min(500, plan.reps))
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, prof in profiles.items():
        (line,) = ax.plot(taus, prof, label=name, ls="--" if name in table["references"] else "-")
        ax.fill_between(taus, profile_cis[name][0], profile_cis[name][1], color=line.get_color(), alpha=0.15)
    ax.set_xlabel(f"normalized score tau (IAE_{base} / IAE)")
    ax.set_ylabel("fraction of runs x final seeds with score > tau")
    ax.set_title("performance profiles (95 % stratified bootstrap bands)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "profiles.png", dpi=120)
    plt.close(fig)


__all__ = ["BENCH_EXTRA", "BOOTSTRAP_REPS", "CPU_BUDGET_S", "THROUGHPUT", "BenchmarkPlan", "aggregate",
           "curve_bands", "markdown", "normalized_scores", "plan", "plan_from_args", "poi_interval",
           "probability_of_improvement", "reference_labels", "reference_results", "run_benchmark", "run_folder_name",
           "run_task", "split_overrides", "steps_to_reach", "write_outputs"]
