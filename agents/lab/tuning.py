"""One tuning protocol for every baseline (``quad-formation tune``): Optuna's TPE over the family's own
search space, each trial's episodes flown through the executors, the study kept in SQLite.

**The rule** (the comparison tables'): the least mean IAE (eq. 48) over the tuning seeds whose Table 2
violations stay under ``VIOLATION_LIMIT`` (5 %) of the rate samples, pooled over the seeds, with every
quad flying to the end. Expressed as Optuna constraints, not as a penalty: each trial stores
``violation_share - 0.05`` and the number of bad episodes (a quad crashed, or the episode failed: the
policy raised, or its worker died twice) as constraints (feasible: every one <= 0; ``Trial.set_constraint``
on Optuna 5, the sampler's ``constraints_func`` on Optuna 4, both from the trial's user attributes
``constraint``). TPE ranks every infeasible trial after every feasible one, so an episode that crashed
makes its trial infeasible whatever its IAE: it can never be the result. Its value is still the mean IAE
over the seeds (a crashed quad's frozen state stays in eq. 48), a failed episode counting as the worst
IAE the trial flew (``inf`` when none flew).

**The space** is the family's: ``search_space(**preset_kwargs)`` of the preset's class
(``agents.search.Param``: the constructor keyword it sets, range, log scale, type), re-ranged or extended
by ``--param NAME=LOW:HIGH[:log]`` or replaced by a ``--space`` JSON file; every corner of it is checked
against the family before any episode. Trial 0 is the preset itself (its ``shipped`` values, when all are
inside the ranges), so the study's best is never worse than the shipped setting on the tuning seeds.

**Trained families** (``RLPolicy``: a ``tuning_algorithm``): the space names the algorithm's
hyperparameters (the ``train-rl`` file's keys, its values as the shipped point), and each trial first trains
a policy with them for ``train_steps`` RL agent-steps (a reduced budget, ``<out>/runs/<stem>-<key>``, reused
when finished), then flies the tuning seeds with it; the tuned preset names the best trial's weights and
keeps its hyperparameters, to be trained on the full budget by ``train-rl --hyperparams``.

**Resume.** Every finished trial is in the SQLite storage, every finished episode in ``<out>/episodes``
(``episodes.EpisodeStore``). Running the command again continues the study until ``trials`` trials are
complete; a trial that was interrupted (or whose process was killed: a trial still marked running) is
marked failed and its parameters queued again, so its finished episodes are read back, not flown again.
The sampler is seeded per trial with ``seed + number of complete trials``, so an interrupted and resumed
study proposes the same points as an uninterrupted one. The storage remembers what the study is (policy,
scenario, overrides, seeds, space: ``fingerprint``): one of another setup is refused, never mixed in.

**Outputs** (``write_outputs``), stem ``<policy>@<scenario>``: ``<stem>_tuned.json`` (the tuned preset:
``{"format", "base", "kwargs", "study", "value", ...}``, which ``agents.presets.resolve`` loads as
``tuned:PATH.json`` or ``PATH.json``), ``<stem>_trials.csv``, ``<stem>_study.json`` (every trial with its
parameters, value, constraints; the best; Optuna's parameter importances: fANOVA when scikit-learn is
installed, else PED-ANOVA, named in the record) and ``<stem>_history.png``.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents.presets import PRESETS, TUNED_FORMAT, PolicySpecError, resolve
from agents.search import Param, shipped_values, space_dict, space_kwargs

from . import interrupts
from .episodes import EpisodeStore, EpisodeTask, Failure, resolve_condition, run_episodes
from .files import atomic_write, jsonable, run_stem
from .formatting import seed_text

VIOLATION_LIMIT = 0.05
"""Largest share of the rate samples outside Table 2 a feasible trial may have."""
STUDY_FORMAT = "quad-formation-study/1"
FINGERPRINT_ATTR = "quad_formation"
CONSTRAINTS = ("violation_share_over_limit", "bad_episodes")
TUNE_EXTRA = "pip install 'quad-formation[tune]'"


class TuningError(ValueError):
    """A bad tuning setup (unknown preset or parameter, bad range, a storage of another study); one line."""


# ---------------------------------------------------------------- the setup


@dataclass
class TuneSetup:
    """What one study is: the preset, scenario, overrides, seeds, space and budget, and where it lives."""

    policy: str
    scenario: str
    overrides: dict[str, Any]
    seeds: list[int]
    space: dict[str, Param]
    trials: int
    storage: Path
    study_name: str
    out: Path
    seed: int = 0
    preset_kwargs: dict[str, Any] = field(default_factory=dict)
    algorithm: str | None = None
    """Trained family: the ``train-rl`` algorithm a trial trains first (None: the family flies as it is)."""
    train_steps: int = 0
    """Trained family: RL agent-steps of one trial's training."""

    @property
    def stem(self) -> str:
        return run_stem(self.policy, self.scenario)

    def fingerprint(self) -> dict[str, Any]:
        """What identifies the study in its storage (the trial budget and the output folder are not part of it)."""
        training = {"training": {"algorithm": self.algorithm, "steps": self.train_steps}} if self.algorithm else {}
        return jsonable({"format": STUDY_FORMAT, "policy": self.policy, "preset_kwargs": self.preset_kwargs,
                         "scenario": self.scenario, "overrides": self.overrides, "seeds": self.seeds,
                         "space": [p.to_dict() for p in self.space.values()], "sampler_seed": self.seed,
                         **training})

    def task(self, kwargs: Mapping[str, Any], seed: int) -> EpisodeTask:
        return EpisodeTask(self.policy, self.scenario, seed, dict(self.overrides), dict(kwargs), record=False)


def parse_param(text: str) -> tuple[str, float, float, bool | None]:
    """``NAME=LOW:HIGH[:log|:linear]`` -> ``(name, low, high, log)`` (``log`` None: the parameter's own)."""
    name, sep, rng = text.partition("=")
    parts = rng.split(":")
    scale_ok = len(parts) == 2 or (len(parts) == 3 and parts[2] in ("log", "linear"))
    if not sep or not name.strip() or not scale_ok:
        raise TuningError(f"--param {text!r}: expected NAME=LOW:HIGH or NAME=LOW:HIGH:log (or :linear)")
    try:
        low, high = float(parts[0]), float(parts[1])
    except ValueError:
        raise TuningError(f"--param {text!r}: LOW and HIGH must be numbers") from None
    return name.strip(), low, high, None if len(parts) == 2 else parts[2] == "log"


def load_space(path: Path) -> list[Param]:
    """The parameters of a ``--space`` JSON file: a list of ``Param.to_dict`` objects (or ``{"space": [...]}``)."""
    try:
        data = json.loads(Path(path).read_text())
    except OSError as e:
        raise TuningError(f"--space {path}: cannot read it ({e.strerror or e})") from None
    except ValueError as e:
        raise TuningError(f"--space {path}: not JSON ({e})") from None
    items = data.get("space") if isinstance(data, dict) else data
    if not isinstance(items, list) or not items or not all(isinstance(x, dict) for x in items):
        raise TuningError(f"--space {path}: expected a non-empty list of parameters like "
                          '{"name": "position.kp", "low": 0.5, "high": 3, "log": true}')
    try:
        return [Param.from_dict(x) for x in items]
    except (TypeError, ValueError) as e:
        raise TuningError(f"--space {path}: {e}") from None


def preset_space(policy: str, scenario: str = "paper") -> tuple[dict[str, Param], dict[str, Any]]:
    """The search space a preset's family declares for it, and the preset's keywords (a trained family's
    parameters get the algorithm's hyperparameters on ``scenario`` as their shipped values)."""
    if policy not in PRESETS:
        try:
            resolve(policy)
        except PolicySpecError as e:
            raise TuningError(str(e)) from None
        raise TuningError(f"tune takes a preset name, got {policy!r}; valid: {', '.join(_tunable())}")
    spec = resolve(policy)
    factory = spec.factory()
    declare = getattr(factory, "search_space", None)
    if declare is None or spec.harness_only:
        raise TuningError(f"preset {policy!r} declares no search space; tunable: {', '.join(_tunable())}")
    space = dict(declare(**spec.kwargs))
    algorithm = getattr(factory, "tuning_algorithm", None)
    if algorithm is not None:
        hp = _hyperparams(algorithm, scenario, {})
        space = {k: dataclasses.replace(p, shipped=float(hp[p.name])).with_range(p.low, p.high)  # in range only
                 if p.name in hp else p for k, p in space.items()}
    return space, dict(spec.kwargs)


def training_of(policy: str) -> tuple[str | None, int]:
    """``(algorithm, default trial steps)`` of a trained family's preset, ``(None, 0)`` for the others."""
    factory = resolve(policy).factory()
    algorithm = getattr(factory, "tuning_algorithm", None)
    return algorithm, int(getattr(factory, "tuning_steps", 0)) if algorithm else 0


def _hyperparams(algorithm: str, scenario: str, values: Mapping[str, Any]) -> dict[str, Any]:
    from .rl_algorithms import HyperparamError, load_hyperparams

    try:
        return load_hyperparams(algorithm, scenario, dict(values))
    except HyperparamError as e:
        what = str(e).removeprefix("--hyperparams: ")
        raise TuningError(f"search space of {algorithm}'s hyperparameters: {what} (an int one needs a --space file "
                          "with \"type\": \"int\")" if "must be int" in what else
                          f"search space of {algorithm}'s hyperparameters: {what}") from None


def _tunable() -> list[str]:
    out = []
    for p in PRESETS.values():
        if p.harness_only:
            continue
        try:
            if hasattr(resolve(p.name).factory(), "search_space"):
                out.append(p.name)
        except (ImportError, AttributeError):
            continue
    return out


def build_space(policy: str, params: Sequence[str] = (), space_file: Path | None = None,
                scenario: str = "paper") -> dict[str, Param]:
    """The preset's space, replaced by ``space_file`` and re-ranged / extended by ``--param`` texts."""
    space, _ = preset_space(policy, scenario)
    if space_file is not None:
        try:
            space = space_dict(load_space(space_file))
        except ValueError as e:
            raise TuningError(f"--space {space_file}: {e}") from None
    for text in params:
        name, low, high, log = parse_param(text)
        try:
            if name in space:
                space[name] = space[name].with_range(low, high, log)
            else:
                by_name = [k for k, p in space.items() if p.name == name]
                if by_name or "[" in name:
                    raise TuningError(f"--param {name}: not in the search space of {policy!r} (its parameters: "
                                      f"{', '.join(space)}); a vector setting is tuned by entries, e.g. "
                                      f"{by_name[0] if by_name else name}")
                space[name] = Param(name, low, high, bool(log))
        except TuningError:
            raise
        except ValueError as e:
            raise TuningError(f"--param {text}: {e}") from None
    return space


def check_setup(setup: TuneSetup) -> None:
    """Every corner of the space (all low, all high, the shipped point) resolved against the family and the
    scenario: ``TuningError`` naming the parameters for an unknown name or a value the family refuses."""
    corners = [{k: p.low for k, p in setup.space.items()}, {k: p.high for k, p in setup.space.items()}]
    shipped = shipped_values(setup.space)
    corners += [shipped] if shipped else []
    if setup.algorithm is not None and setup.train_steps < 1:
        raise TuningError(f"{setup.policy!r} trains a policy per trial: the training budget must be >= 1 "
                          f"agent-step, got {setup.train_steps}")
    for values in corners:
        kwargs = space_kwargs(setup.space, values)
        if setup.algorithm is not None:
            _hyperparams(setup.algorithm, setup.scenario, kwargs)
            continue
        try:
            resolve_condition(setup.policy, setup.scenario, setup.overrides, kwargs)
        except (ValueError, TypeError) as e:
            raise TuningError(f"search space of {setup.policy!r} ({', '.join(setup.space)}): "
                              f"{' '.join(str(e).split())}") from None


# ---------------------------------------------------------------- the storage


def _optuna():
    try:
        import optuna
    except ImportError:
        raise RuntimeError(f"quad-formation tune needs the 'optuna' package: {TUNE_EXTRA}") from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def storage_url(path: Path) -> str:
    return f"sqlite:///{Path(path).absolute()}"


def check_storage(setup: TuneSetup, resume: bool, name_given: bool) -> int:
    """Check the storage file before anything runs; the number of complete trials of this study in it (0: new).

    ``TuningError``: a file that is not SQLite; a study of the same name (or, without ``--study-name``, any
    study) made for another setup; an existing study with ``resume=False`` (never overwritten)."""
    path = setup.storage
    if not path.exists() or path.stat().st_size == 0:
        return 0
    with open(path, "rb") as f:
        if f.read(16) != b"SQLite format 3\x00":
            raise TuningError(f"--storage {path} is not an SQLite database; give a new .db file")
    optuna = _optuna()
    try:
        summaries = optuna.get_all_study_summaries(storage_url(path), include_best_trial=False)
    except Exception as e:  # noqa: BLE001 -- an SQLite file of something else
        raise TuningError(f"--storage {path} is not an Optuna storage ({type(e).__name__}); give a new .db file") \
            from None
    mine = setup.fingerprint()
    for s in summaries:
        if s.study_name != setup.study_name and name_given:
            continue
        theirs = s.user_attrs.get(FINGERPRINT_ATTR)
        if theirs != mine:
            what = _difference(theirs, mine)
            raise TuningError(f"--storage {path} holds study {s.study_name!r} of another setup ({what}); give "
                              f"another --storage{'' if name_given else ' or a --study-name'}")
    done = next((s for s in summaries if s.study_name == setup.study_name), None)
    if done is None:
        return 0
    study = optuna.load_study(study_name=setup.study_name, storage=storage_url(path))
    n = sum(t.state == optuna.trial.TrialState.COMPLETE for t in study.trials)
    if not resume:
        raise TuningError(f"--storage {path} already holds study {setup.study_name!r} ({n} complete trials); "
                          "--no-resume never overwrites it: drop --no-resume to continue it, or give another --storage")
    return n


def _difference(theirs: Any, mine: dict[str, Any]) -> str:
    if not isinstance(theirs, dict):
        return "not made by quad-formation tune"
    keys = [k for k in mine if theirs.get(k) != mine[k]]
    parts = []
    for k in keys[:3]:
        if k == "seeds":
            parts.append(f"seeds {seed_text(theirs.get(k) or [])} vs {seed_text(mine[k])}")
        elif k == "space":
            parts.append("another search space")
        else:
            parts.append(f"{k} {theirs.get(k)!r} vs {mine[k]!r}")
    return "; ".join(parts) or "another format"


def _sampler(optuna, seed: int, n_startup: int):
    kw: dict[str, Any] = {}
    if not hasattr(optuna.trial.Trial, "set_constraint"):  # Optuna 4: the sampler reads the user attributes
        kw["constraints_func"] = _constraints
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # multivariate is "experimental"
        return optuna.samplers.TPESampler(seed=seed, n_startup_trials=n_startup, multivariate=True, **kw)


def _constraints(trial) -> list[float]:
    return list(trial.user_attrs.get("constraint", [math.inf, math.inf]))


def _distributions(optuna, space: Mapping[str, Param]) -> dict[str, Any]:
    d = optuna.distributions
    return {k: (d.IntDistribution(math.ceil(p.low), math.floor(p.high), log=p.log) if p.type == "int"
                else d.FloatDistribution(p.low, p.high, log=p.log)) for k, p in space.items()}


def open_study(setup: TuneSetup, log: Callable[[str], None]):
    """The study in its storage (created with its fingerprint and trial 0 = the preset when new); trials of an
    earlier run still marked running (killed) are marked failed and queued again."""
    optuna = _optuna()
    setup.storage.parent.mkdir(parents=True, exist_ok=True)
    study = optuna.create_study(storage=storage_url(setup.storage), study_name=setup.study_name,
                                direction="minimize", load_if_exists=True,
                                sampler=_sampler(optuna, setup.seed, 1))
    if FINGERPRINT_ATTR not in study.user_attrs:
        study.set_user_attr(FINGERPRINT_ATTR, setup.fingerprint())
        shipped = shipped_values(setup.space)
        if shipped is not None:
            study.enqueue_trial(shipped, user_attrs={"shipped": True})
        else:
            log("the preset's own values are not all inside the ranges: trial 0 is sampled")
    state = optuna.trial.TrialState
    for t in study.get_trials(deepcopy=False, states=(state.RUNNING,)):
        study._storage.set_trial_state_values(t._trial_id, state.FAIL)
        study._storage.set_trial_user_attr(t._trial_id, "interrupted", True)
        study.enqueue_trial(t.params, user_attrs={"retry_of": t.number, **_carried(t.user_attrs)})
        log(f"trial {t.number} was cut short: its parameters are queued again")
    return study


def _carried(attrs: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in attrs.items() if k == "shipped"}


# ---------------------------------------------------------------- trials


def score(outcomes: Sequence[Any]) -> dict[str, Any]:
    """A trial's value and constraints from its episodes' outcomes (``EpisodeResult`` or ``Failure``)."""
    flown = [o for o in outcomes if not isinstance(o, Failure)]
    failed = [o for o in outcomes if isinstance(o, Failure)]
    crashed = [o.seed for o in flown if not o.completed]
    iae = {int(o.seed): float(o.metrics["iae"]) for o in flown}
    finite = [v for v in iae.values() if math.isfinite(v)]
    worst = max(finite) if finite else math.inf
    values = [v if math.isfinite(v) else worst for v in iae.values()] + [worst] * len(failed)
    value = sum(values) / len(values) if values and math.isfinite(worst) else math.inf
    samples = sum(float(o.metrics.get("rate_samples", 0)) for o in flown)
    share = sum(float(o.metrics.get("violations", 0)) for o in flown) / samples if samples else 1.0
    bad = len(crashed) + len(failed)
    return {"value": value, "iae_per_seed": iae, "violation_share": share, "crashed_seeds": crashed,
            "failed": {str(o.seed): o.reason for o in failed}, "constraint": [share - VIOLATION_LIMIT, float(bad)],
            "feasible": share <= VIOLATION_LIMIT and bad == 0}


def _complete(study) -> list:
    import optuna

    return [t for t in study.get_trials(deepcopy=False) if t.state == optuna.trial.TrialState.COMPLETE]


def _after_trial(study, trial) -> None:
    """Called after each trial is stored (a seam for tests)."""


def train_trial(setup: TuneSetup, values: Mapping[str, Any], log: Callable[[str], None] = print) -> dict[str, Any]:
    """A trained family's trial: train ``setup.algorithm`` with the sampled hyperparameters ``values`` for
    ``setup.train_steps`` agent-steps (in this process, one thread; a finished run of the same settings is
    reused) and return the episodes' policy keywords ``{"weights": prefix}``."""
    import hashlib

    from .rl_algorithms import RunSpec, run_training

    hp = _hyperparams(setup.algorithm, setup.scenario, values)
    spec = RunSpec(algo=setup.algorithm, out="", scenario=setup.scenario, seed=setup.seed,
                   total_steps=setup.train_steps, hyperparams=hp, final_seeds=(), checkpoint_evals=0,
                   name=f"{setup.algorithm}_{setup.scenario}")
    key = hashlib.sha256(json.dumps(spec.settings(), sort_keys=True).encode()).hexdigest()[:12]
    out = (setup.out / "runs" / f"{setup.stem}-{key}").absolute()
    spec = dataclasses.replace(spec, out=str(out))
    data = run_training(spec, log=lambda _: None)
    if not data.get("reused"):
        log(f"trained {setup.algorithm} for {data['agent_steps']} agent-steps in {data['cpu_seconds']:.0f} CPU-s "
            f"({out})")
    return {"weights": str(out / data["weights"])}


def run_study(setup: TuneSetup, executor: Any = None, progress: bool = False,
              log: Callable[[str], None] = print) -> Any:
    """Run trials until ``setup.trials`` are complete (module docstring); returns the Optuna study."""
    optuna = _optuna()
    study = open_study(setup, log)
    dists = _distributions(optuna, setup.space)
    store = EpisodeStore(setup.out / "episodes")
    interrupts.KEPT.watch(store.folder)
    interrupts.KEPT.watch(setup.storage)
    n_startup = min(10, max(2, setup.trials // 4))
    done = len(_complete(study))
    if done:
        log(f"resuming study {setup.study_name!r}: {done} of {setup.trials} trials complete in {setup.storage}")
    while done < setup.trials:
        study.sampler = _sampler(optuna, setup.seed + done, n_startup)
        trial = study.ask(dists)
        kwargs = space_kwargs(setup.space, trial.params)
        t0 = time.perf_counter()
        try:
            if setup.algorithm is not None:
                trial.set_user_attr("hyperparams", kwargs)
                kwargs = train_trial(setup, kwargs, log)
            trial.set_user_attr("kwargs", kwargs)
            tasks = [setup.task(kwargs, s) for s in setup.seeds]
            outcomes = run_episodes(tasks, executor, store, resume=True, progress=progress,
                                    desc=f"trial {trial.number} ({done + 1}/{setup.trials})", log=log)
        except BaseException:
            with interrupts.deferred():
                trial.set_user_attr("interrupted", True)
                study.tell(trial, state=optuna.trial.TrialState.FAIL)
                study.enqueue_trial(trial.params, user_attrs={"retry_of": trial.number,
                                                              **_carried(trial.user_attrs)})
            raise
        s = score(outcomes)
        with interrupts.deferred():
            for key in ("iae_per_seed", "violation_share", "crashed_seeds", "failed", "constraint", "feasible"):
                trial.set_user_attr(key, s[key])
            trial.set_user_attr("wall_s", time.perf_counter() - t0)
            if hasattr(trial, "set_constraint"):
                for key, v in zip(CONSTRAINTS, s["constraint"], strict=True):
                    trial.set_constraint(key, v)
            study.tell(trial, s["value"])
        done += 1
        best = best_trial(study)
        log(f"trial {trial.number} ({done}/{setup.trials}): IAE {s['value']:.4g}, violations "
            f"{100 * s['violation_share']:.1f} %{'' if s['feasible'] else ' (infeasible)'}"
            f"{', shipped values' if trial.user_attrs.get('shipped') else ''}, {time.perf_counter() - t0:.1f} s; "
            + (f"best {best.value:.4g} (trial {best.number})" if best else "no feasible trial yet"))
        _after_trial(study, trial)
    return study


def best_trial(study) -> Any:
    """The complete, feasible trial of least value (None if there is none)."""
    ok = [t for t in _complete(study) if t.user_attrs.get("feasible") and t.value is not None
          and math.isfinite(t.value)]
    return min(ok, key=lambda t: (t.value, t.number)) if ok else None


# ---------------------------------------------------------------- outputs


def importances(study) -> tuple[str, dict[str, float]]:
    """Optuna's parameter importances of the complete trials with a finite value: ``(evaluator, {label:
    importance})``; fANOVA when scikit-learn is installed, else PED-ANOVA (no scikit-learn); ``({}``)
    with fewer than 3 such trials."""
    import importlib.util

    import optuna

    trials = [t for t in _complete(study) if t.value is not None and math.isfinite(t.value)]
    if importlib.util.find_spec("sklearn") is not None:
        name, evaluator = "fanova", optuna.importance.FanovaImportanceEvaluator(seed=0)
    else:
        name, evaluator = "ped_anova", optuna.importance.PedAnovaImportanceEvaluator()
    if len(trials) < 3:
        return name, {}
    finite = optuna.create_study(direction="minimize")
    finite.add_trials(trials)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return name, {k: float(v) for k, v in optuna.importance.get_param_importances(
                finite, evaluator=evaluator).items()}
    except Exception as e:  # noqa: BLE001 -- too few distinct points: reported, not fatal
        return f"{name} (failed: {type(e).__name__})", {}


def trial_rows(study, space: Mapping[str, Param]) -> list[dict[str, Any]]:
    rows = []
    for t in study.get_trials(deepcopy=False):
        a = t.user_attrs
        c = a.get("constraint", [None, None])
        rows.append({"number": t.number, "state": t.state.name, "value": t.value,
                     "violation_share": a.get("violation_share"), "constraint_violation_share": c[0],
                     "constraint_bad_episodes": c[1], "feasible": a.get("feasible"),
                     "shipped": bool(a.get("shipped")), "retry_of": a.get("retry_of"), "wall_s": a.get("wall_s"),
                     **{f"param:{k}": t.params.get(k) for k in space}, "kwargs": a.get("kwargs"),
                     "hyperparams": a.get("hyperparams"),
                     "iae_per_seed": a.get("iae_per_seed"), "failed": a.get("failed")})
    return rows


def write_outputs(study, setup: TuneSetup, command: str = "", plots: bool = True) -> dict[str, Path]:
    """Write the tuned preset (when a trial is feasible), the trials CSV, the study JSON and the history
    figure into ``setup.out``; returns their paths by kind."""
    setup.out.mkdir(parents=True, exist_ok=True)
    rows = trial_rows(study, setup.space)
    best = best_trial(study)
    shipped = next((t for t in _complete(study) if t.user_attrs.get("shipped")), None)
    evaluator, imp = importances(study)
    paths: dict[str, Path] = {}
    record = {"format": STUDY_FORMAT, "study": setup.study_name, "storage": str(setup.storage),
              "setup": setup.fingerprint(), "trials_budget": setup.trials, "command": command,
              "rule": f"least mean IAE over the seeds with Table 2 violations <= {VIOLATION_LIMIT:.0%} of the rate "
                      "samples and no crashed or failed episode (Optuna constraints)",
              "best": None if best is None else {"number": best.number, "value": best.value,
                                                 "params": best.params, "kwargs": best.user_attrs.get("kwargs"),
                                                 "violation_share": best.user_attrs.get("violation_share")},
              "shipped": None if shipped is None else {"number": shipped.number, "value": shipped.value,
                                                       "violation_share": shipped.user_attrs.get("violation_share"),
                                                       "feasible": shipped.user_attrs.get("feasible")},
              "importances": {"evaluator": evaluator, "values": imp}, "trials": rows}
    paths["study"] = setup.out / f"{setup.stem}_study.json"
    text = json.dumps(jsonable(record), indent=1)
    atomic_write(paths["study"], lambda p: p.write_text(text))
    buf = io.StringIO()
    cols = [k for k in rows[0] if k not in ("kwargs", "hyperparams", "iae_per_seed", "failed")] if rows else []
    w = csv.DictWriter(buf, cols, extrasaction="ignore")
    w.writeheader()
    w.writerows(rows)
    paths["trials"] = setup.out / f"{setup.stem}_trials.csv"
    atomic_write(paths["trials"], lambda p: p.write_text(buf.getvalue()))
    if best is not None:
        tuned = {"format": TUNED_FORMAT, "base": setup.policy, "kwargs": best.user_attrs["kwargs"],
                 "study": setup.study_name, "storage": str(setup.storage), "trial": best.number,
                 "value": best.value, "violation_share": best.user_attrs.get("violation_share"),
                 "shipped_value": None if shipped is None else shipped.value, "scenario": setup.scenario,
                 "overrides": setup.overrides, "seeds": setup.seeds, "complete_trials": len(_complete(study)),
                 "command": command}
        if setup.algorithm is not None:
            tuned["training"] = {"algorithm": setup.algorithm, "steps": setup.train_steps,
                                 "hyperparams": best.user_attrs.get("hyperparams")}
        paths["tuned"] = setup.out / f"{setup.stem}_tuned.json"
        text = json.dumps(jsonable(tuned), indent=1)
        atomic_write(paths["tuned"], lambda p: p.write_text(text))
    if plots:
        paths["history"] = plot_history(study, setup.out / f"{setup.stem}_history.png",
                                        f"{setup.policy} on {setup.scenario!r}, seeds {seed_text(setup.seeds)}")
    return paths


def plot_history(study, path: Path, title: str) -> Path:
    """The optimization history: each complete trial's mean IAE (feasible dots, infeasible crosses), the
    best feasible so far, and the shipped preset's value."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    trials = [t for t in _complete(study) if t.value is not None and math.isfinite(t.value)]
    fig, ax = plt.subplots(figsize=(7, 4))
    ok = [t for t in trials if t.user_attrs.get("feasible")]
    bad = [t for t in trials if not t.user_attrs.get("feasible")]
    ax.plot([t.number for t in ok], [t.value for t in ok], "o", color="tab:blue", label="feasible")
    ax.plot([t.number for t in bad], [t.value for t in bad], "x", color="tab:red",
            label=f"infeasible (violations > {VIOLATION_LIMIT:.0%} or a crash)")
    xs, ys, best = [], [], math.inf
    for t in sorted(trials, key=lambda t: t.number):
        if t.user_attrs.get("feasible") and t.value < best:
            best = t.value
        if math.isfinite(best):
            xs.append(t.number)
            ys.append(best)
    if xs:
        ax.step(xs, ys, where="post", color="black", label="best feasible")
    shipped = next((t for t in trials if t.user_attrs.get("shipped")), None)
    if shipped is not None:
        ax.axhline(shipped.value, color="gray", ls="--", label="shipped preset")
    ax.set_xlabel("trial")
    ax.set_ylabel("mean IAE (eq. 48)")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    atomic_write(path, lambda p: fig.savefig(p, dpi=110, format="png"))
    plt.close(fig)
    return path


__all__ = ["CONSTRAINTS", "STUDY_FORMAT", "TUNED_FORMAT", "VIOLATION_LIMIT", "TuneSetup", "TuningError",
           "best_trial", "build_space", "check_setup", "check_storage", "importances", "load_space",
           "open_study", "parse_param", "plot_history", "preset_space", "run_study", "score", "trial_rows",
           "write_outputs"]
