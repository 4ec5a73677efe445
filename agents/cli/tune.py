"""``quad-formation tune``: one tuning protocol for every baseline (``agents.lab.tuning``).

``quad-formation tune --policy pid --trials 60 --seeds 100-119 --workers 2`` runs Optuna's TPE over the
search space the preset's family declares (``--param NAME=LOW:HIGH[:log]`` re-ranges or adds one,
``--space FILE.json`` replaces it), each trial one episode per seed through the executors, the study in
SQLite (``--storage``, default ``<out>/<policy>@<scenario>_study.db``). Running the same command again
continues the study until ``--trials`` are complete. It writes ``<policy>@<scenario>_tuned.json`` (the
tuned preset: ``quad-formation evaluate --policy PATH.json`` or ``tuned:PATH.json``), the trials CSV, the
study JSON (importances included) and the optimization history PNG into ``--out``.

Exit codes: 0 with a feasible trial, 1 without one (or optuna missing: ``pip install
'quad-formation[tune]'``), 2 for bad input (before any episode), 130 / 143 interrupted (finished trials
and episodes kept; the line names the command that resumes).
"""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path

from .options import (
    Subcommand,
    UsageError,
    add_executor_options,
    add_progress_option,
    add_scenario_options,
    check_output,
    executor_from_args,
    parse_seeds,
    positive_int,
    scenario_overrides,
)

DEFAULT_SEEDS = tuple(range(100, 120))
"""Tuning seeds: not the evaluation seeds 0-9."""


def _add_tune(p: argparse.ArgumentParser) -> None:
    p.add_argument("--policy", required=True, metavar="PRESET",
                   help="the preset to tune (pid, pid/fast, mpc, mpc/fast, rnn_mpc, rnn_mpc/fast, ...; see "
                        "'quad-formation policies'); its family declares the search space")
    p.add_argument("--trials", type=positive_int, default=60, metavar="N",
                   help="trial budget: complete trials the study ends with, those already in the storage "
                        "included (default: 60)")
    p.add_argument("--seeds", type=parse_seeds, default=list(DEFAULT_SEEDS), metavar="SEEDS",
                   help="tuning seeds, one episode each per trial (default: 100-119, not the evaluation seeds)")
    add_scenario_options(p)
    p.add_argument("--param", action="append", default=[], metavar="NAME=LOW:HIGH[:log]",
                   help="re-range a parameter of the search space (e.g. position.kp=0.5:3:log, "
                        "'position.ki[0,1]=0:1') or add a scalar setting the family takes; repeatable")
    p.add_argument("--space", type=Path, default=None, metavar="FILE.json",
                   help='replace the search space: a JSON list of {"name", "low", "high", "log", "type", '
                        '"index", "base"} objects')
    p.add_argument("--storage", type=Path, default=None, metavar="PATH.db",
                   help="SQLite file of the study (default: <out>/<policy>@<scenario>_study.db); each finished "
                        "trial is kept there")
    p.add_argument("--study-name", default=None, metavar="NAME",
                   help="study name in the storage (default: <policy>@<scenario>); without it the storage may "
                        "hold no study of another setup")
    p.add_argument("--sampler-seed", type=int, default=0, metavar="SEED",
                   help="seed of the TPE sampler (default: 0)")
    p.add_argument("--out", type=Path, default=Path("results/tune"), metavar="DIR",
                   help="output folder: tuned preset, trials CSV, study JSON, history PNG, finished episodes "
                        "(default: results/tune)")
    p.add_argument("--train-steps", type=positive_int, default=None, metavar="N",
                   help="a trained family (ppo): RL agent-steps each trial trains before it flies the seeds "
                        "(default: the family's reduced budget, 500000 for ppo)")
    p.add_argument("--no-plots", action="store_true", help="skip the optimization history figure")
    add_executor_options(p)
    add_progress_option(p)


def _setup(args: argparse.Namespace):
    from agents.lab import tuning
    from agents.lab.files import run_stem

    overrides = scenario_overrides(args)
    try:
        space = tuning.build_space(args.policy, args.param, args.space, args.scenario)
        _, preset_kwargs = tuning.preset_space(args.policy, args.scenario)
        algorithm, train_steps = tuning.training_of(args.policy)
    except tuning.TuningError as e:
        raise UsageError(str(e)) from None
    if args.train_steps is not None and algorithm is None:
        raise UsageError(f"--train-steps: {args.policy!r} trains nothing per trial (only a trained family, e.g. ppo)")
    stem = run_stem(args.policy, args.scenario)
    storage = args.storage or args.out / f"{stem}_study.db"
    if args.storage is not None:
        check_output(storage, "file", (".db", ".sqlite", ".sqlite3"), option="--storage")
    setup = tuning.TuneSetup(args.policy, args.scenario, overrides, list(args.seeds), space, args.trials, storage,
                             args.study_name or stem, args.out, args.sampler_seed, preset_kwargs, algorithm,
                             args.train_steps or train_steps)
    try:
        tuning.check_setup(setup)
        done = tuning.check_storage(setup, args.resume, args.study_name is not None)
    except tuning.TuningError as e:
        raise UsageError(str(e)) from None
    return setup, done


def _run_tune(args: argparse.Namespace) -> int:
    from agents.kernels import prepare as prepare_kernels
    from agents.lab import tuning

    setup, done = _setup(args)
    print(f"tuning {args.policy} on {args.scenario!r}: {len(setup.space)} parameters ({', '.join(setup.space)}), "
          f"{args.trials} trials x {len(setup.seeds)} seeds; study {setup.study_name!r} in {setup.storage}"
          + (f" ({done} complete)" if done else ""), flush=True)
    if setup.algorithm is not None:
        print(f"each trial trains {setup.algorithm} for {setup.train_steps} agent-steps first (in this process)",
              flush=True)
    if done < args.trials:
        if not args.ray_address:
            prepare_kernels([args.policy], args.workers)
        with executor_from_args(args) as executor:
            study = tuning.run_study(setup, executor, progress=not args.quiet, log=lambda m: print(m, flush=True))
    else:
        study = tuning.open_study(setup, print)
    command = shlex.join(t for t in shlex.split(args._command_line) if t != "--no-resume")
    paths = tuning.write_outputs(study, setup, command, plots=not args.no_plots)
    best = tuning.best_trial(study)
    for kind, path in paths.items():
        print(f"{kind}: {path}")
    if best is None:
        print(f"no feasible trial (Table 2 violations <= {tuning.VIOLATION_LIMIT:.0%} and no crash): no tuned "
              "preset written")
        return 1
    shipped = next((t for t in study.trials if t.user_attrs.get("shipped") and t.value is not None), None)
    ref = f" (shipped preset {shipped.value:.4g})" if shipped is not None else ""
    print(f"best: trial {best.number}, mean IAE {best.value:.4g}{ref}, violations "
          f"{100 * best.user_attrs['violation_share']:.1f} %; evaluate it with: quad-formation evaluate --policy "
          f"{paths['tuned']}")
    return 0


COMMANDS = (
    Subcommand("tune", "tune a preset's settings with Optuna TPE on tuning seeds under the tables' rule "
               "(least IAE, Table 2 violations under 5 %%); resumable SQLite study, tuned preset file",
               _add_tune, _run_tune, output="dir", needs=(("optuna", "tune"),),
               stem=lambda args: f"tune_{args.policy.replace('/', '+')}"),
)
