"""The ``compare``, ``sweep`` and ``generalize`` subcommands of ``quad-formation`` (``agents.lab.compare``).

``COMMANDS`` holds their ``Subcommand`` rows (listed in ``agents.cli.COMMANDS``). Each
command prints a markdown table, writes ``<kind>.json`` (read by
``scripts/make_results.py``), ``<kind>_table.md`` and figures into ``--out``:

- ``quad-formation compare`` (paper scenario, seeds 0,1, ``results/compare``): without ``--policies``
  two tables, ``compare.json`` (``INNER_LOOP_POLICIES``: PID, MPC, RNN-DE-MPC, PPO over the same
  built-in attitude loop) and ``compare_hierarchy.json`` (``--hierarchy fast``: the MPCs over a
  20 Hz rotational DE-MPC vs a PID with a 20 Hz attitude loop; ``paper``: the literal 4 Hz
  hierarchy vs the 4 Hz PID), each row with its loops and rates, the paired IAE ratio to the PID
  and the violations; with ``--policies`` one table of those. Per-seed records and summaries
  (``EvaluationResult.save``), Figs. 11-14 per controller of the first table and their overlay for
  the first seed, and Fig. 9 (``--fig9`` computes it; otherwise a current one in ``--out`` is reused).
- ``quad-formation sweep`` (PID, MPC, RNN-DE-MPC with the shipped weights and identified on each plant,
  the oracle MPC; scales 0,0.5,1,1.5,2; seeds 0-2; ``results/sweep``): IAE table and ``sweep_iae.png``.
- ``quad-formation generalize`` (``GENERALIZATION_CASES``; seeds 0-2; ``results/generalize``): IAE table
  and ``generalize_iae.png``.

Exit code 0 when at least one policy ran, 1 when every one was skipped, 2 for bad arguments.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from agents.kernels import prepare as prepare_kernels
from agents.lab.compare import (
    COMPARE_SEEDS,
    DEFAULT_POLICIES,
    DEFAULT_SCALES,
    DEFAULT_SEEDS,
    GENERALIZATION_CASES,
    HIERARCHY_POLICIES,
    INNER_LOOP_POLICIES,
    SWEEP_POLICIES,
    Study,
    compare,
    compare_figures,
    compare_tables,
    effects_overrides,
    generalize,
    mismatch_sweep,
    prediction_figure,
)
from agents.lab.formatting import seed_text
from agents.lab.plots import plot_bars, plot_sweep
from agents.lab.tables import hierarchy_table, iae_table, metrics_table

from .options import (
    Subcommand,
    UsageError,
    add_executor_options,
    add_progress_option,
    add_scenario_options,
    executor_from_args,
    parse_seeds,
    scenario_overrides,
)


def _policy_list(text: str) -> list[str]:
    """Comma-separated policy specs (``agents.presets.resolve``: presets, the harness-only reference rows,
    ``module:attr``, entry points, ``sb3:PATH.zip``); one that names nothing is an error."""
    from agents.presets import PolicySpecError, resolve

    names = [t.strip() for t in text.split(",") if t.strip()]
    if not names:
        raise argparse.ArgumentTypeError(f"no policy in {text!r}")
    for name in names:
        try:
            resolve(name)
        except PolicySpecError as e:
            raise argparse.ArgumentTypeError(str(e)) from None
    return names


def _scale_list(text: str) -> list[float]:
    try:
        values = [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        values = []
    if not values or min(values) < 0 or not all(map(math.isfinite, values)):
        raise argparse.ArgumentTypeError(f"expected non-negative numbers like 0,0.5,1, got {text!r}")
    return values


def _add_common(p: argparse.ArgumentParser, policies: Sequence[str] | None, out: str, scenario: bool = True,
                seeds: Sequence[int] = DEFAULT_SEEDS, policies_help: str | None = None) -> None:
    p.add_argument("--policies", type=_policy_list, default=None if policies is None else list(policies),
                   metavar="A,B,...",
                   help=f"comma-separated registry names (default: {policies_help or ','.join(policies)}); a policy "
                        "that cannot be loaded (missing module or weights) or cannot fly a condition is skipped "
                        "with a warning")
    p.add_argument("--seeds", type=parse_seeds, default=list(seeds), metavar="SEEDS",
                   help=f"env and policy seeds, the same for every policy (default: {seed_text(seeds)}; "
                        "e.g. 0-9)")
    p.add_argument("--out", type=Path, default=Path(out), metavar="DIR", help=f"output folder (default: {out})")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    if scenario:
        add_scenario_options(p)
    else:
        p.add_argument("--duration", type=float, default=None, metavar="SECONDS",
                       help="episode length in seconds for every condition (default: each scenario's, 50)")
    add_executor_options(p)
    add_progress_option(p)


def _add_compare(p: argparse.ArgumentParser) -> None:
    _add_common(p, None, "results/compare", seeds=COMPARE_SEEDS,
                policies_help=f"two tables: {','.join(INNER_LOOP_POLICIES)} over the built-in attitude loop, "
                              "then the --hierarchy against a PID with an attitude loop at the same rate")
    p.add_argument("--hierarchy", choices=sorted(HIERARCHY_POLICIES), default="fast",
                   help="the second table: 'fast' (rotational DE-MPC at 20 Hz vs a PID with a 20 Hz attitude loop, "
                        "default) or 'paper' (the paper's literal hierarchy, both MPCs at 4 Hz, vs the 4 Hz PID)")
    p.add_argument("--fig9", action="store_true",
                   help="compute the Fig. 9 prediction report if --out has no current one (it trains the "
                        "feed-forward baseline: 1-3 min); without it a current report in --out is reused, if any")
    p.add_argument("--effects-scale", type=float, default=None, metavar="K",
                   help="plant effects PlantEffects.paper().scaled(K) (default: the scenario's; 0 = nominal plant)")


def _add_sweep(p: argparse.ArgumentParser) -> None:
    _add_common(p, SWEEP_POLICIES, "results/sweep")
    p.add_argument("--scales", type=_scale_list, default=list(DEFAULT_SCALES), metavar="K1,K2,...",
                   help=f"plant effects scales (default: {','.join(f'{k:g}' for k in DEFAULT_SCALES)})")


def _add_generalize(p: argparse.ArgumentParser) -> None:
    _add_common(p, DEFAULT_POLICIES, "results/generalize", scenario=False)


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    """Scenario overrides from the options, checked by building the config (``UsageError`` if bad)."""
    from quad_formation_env.config import make_config

    if hasattr(args, "scenario"):
        out = scenario_overrides(args)
        scale = getattr(args, "effects_scale", None)
        if scale is not None and not (math.isfinite(scale) and scale >= 0):
            raise UsageError(f"--effects-scale must be >= 0, got {scale}")
        out.update(effects_overrides(scale))
    else:
        if args.duration is not None and not args.duration > 0:
            raise UsageError(f"--duration must be > 0, got {args.duration}")
        out = {} if args.duration is None else {"duration_s": args.duration}
    try:
        make_config(getattr(args, "scenario", "paper"), **out)
    except (ValueError, TypeError) as e:
        raise UsageError(str(e)) from e
    return out


def command_line(args: argparse.Namespace) -> str:
    """The explicit ``quad-formation`` command equivalent to ``args`` (recorded in the JSON)."""
    parts = ["quad-formation", args.command]
    parts += ["--policies", ",".join(args.policies)] if args.policies else ["--hierarchy", args.hierarchy]
    parts += ["--seeds", seed_text(args.seeds)]
    if getattr(args, "scenario", None) is not None:
        parts += ["--scenario", args.scenario]
    if getattr(args, "scales", None) is not None:
        parts += ["--scales", ",".join(f"{k:g}" for k in args.scales)]
    if getattr(args, "effects_scale", None) is not None:
        parts += ["--effects-scale", f"{args.effects_scale:g}"]
    if args.duration is not None:
        parts += ["--duration", f"{args.duration:g}"]
    parts += [f"--set {k}={json.dumps(v)}" for k, v in getattr(args, "overrides", [])]
    parts += ["--fig9"] if getattr(args, "fig9", False) else []
    return " ".join([*parts, "--out", str(args.out), *(["--no-plots"] if args.no_plots else [])])


def _run(args: argparse.Namespace) -> dict[str, Any]:
    """The executor keywords of ``run_study``: the episodes go to ``--out/episodes`` as they finish. First
    the kernels the policies need and the cache lacks are compiled here, in parallel, and said so."""
    if not args.ray_address:  # an existing cluster's workers compile on their own machines
        prepare_kernels(args.policies or [*INNER_LOOP_POLICIES, *HIERARCHY_POLICIES[args.hierarchy]], args.workers)
    return {"executor": executor_from_args(args), "store_dir": args.out / "episodes", "resume": args.resume}


def _finish(study: Study, args: argparse.Namespace, table: str, figures: Callable[[dict], list[Path]],
            t0: float) -> int:
    """Print the table, draw the figures, write ``<kind>.json`` and ``<kind>_table.md``; exit code."""
    from agents.lab.files import atomic_write

    print(table, flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    if not args.no_plots:
        paths = figures(study.to_dict())
        print(f"figures: {len(paths)} in {args.out}/")
    study.settings["command_wall_s"] = time.perf_counter() - t0
    study.settings["command_line"] = command_line(args)
    json_path = study.save(args.out / f"{study.kind}.json")
    atomic_write(args.out / f"{study.kind}_table.md", lambda p: p.write_text(table + "\n"))
    print(f"episodes {study.wall_s:.1f} s, total wall time {study.settings['command_wall_s']:.1f} s; "
          f"results in {json_path}")
    ran = sum(len(d) for d in study.results.values())
    return 0 if ran else 1


def _run_compare(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    overrides, run = _overrides(args), _run(args)
    with run["executor"]:
        if args.policies:
            studies = [compare(args.policies, args.scenario, args.seeds, overrides, progress=not args.quiet, **run)]
        else:
            studies = list(compare_tables(args.hierarchy, args.scenario, args.seeds, overrides,
                                          progress=not args.quiet, **run))
    for study in studies:
        for res in study.results[args.scenario].values():
            res.save(args.out)
    study = studies[0]

    def figures(_: dict) -> list[Path]:
        paths = compare_figures(study, args.out)
        fig9, note = prediction_figure(args.out, compute=args.fig9)
        print(note)
        study.settings["fig9"] = note
        study.settings["fig9_files"] = [p.name for p in fig9]
        return paths + fig9

    if len(studies) == 1:
        return _finish(study, args, metrics_table(study.to_dict()), figures, t0)
    titles = ("Outer loops compared: every controller over the same inner loop (the env's built-in attitude PD "
              "at 100 Hz)",
              f"Full hierarchies compared ({args.hierarchy}): against a cascaded PID whose attitude loop runs at "
              "the same rate")
    code = 1
    for i, (s, title) in enumerate(zip(studies, titles, strict=True)):
        text = f"{title}, seeds {seed_text(args.seeds)}:\n\n{hierarchy_table(s.to_dict())}"
        code = min(code, _finish(s, args, text, figures if i == 0 else (lambda _: []), t0))
    return code


def _run_sweep(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    overrides, run = _overrides(args), _run(args)
    with run["executor"]:
        study = mismatch_sweep(args.policies, args.scales, args.seeds, args.scenario, overrides,
                               progress=not args.quiet, **run)
    return _finish(study, args, iae_table(study.to_dict(), head="effects scale"),
                   lambda d: [plot_sweep(d, args.out / "sweep_iae.png")], t0)


def _run_generalize(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    overrides, run = _overrides(args), _run(args)
    with run["executor"]:
        study = generalize(args.policies, GENERALIZATION_CASES, args.seeds, overrides, progress=not args.quiet, **run)
    return _finish(study, args, iae_table(study.to_dict(), head="scenario"),
                   lambda d: [plot_bars(d, args.out / "generalize_iae.png")], t0)


COMMANDS = (
    Subcommand("compare", "fly several controllers on one scenario with the same seeds: table, Figs. 11-14, "
               "overlay, Fig. 9", _add_compare, _run_compare, output="dir"),
    Subcommand("sweep", "IAE of the controllers as the plant effects scale from 0 to 2 (model mismatch)",
               _add_sweep, _run_sweep, output="dir"),
    Subcommand("generalize", "IAE of the controllers on formations, team sizes and trajectories they were "
               "not trained for", _add_generalize, _run_generalize, output="dir"),
)
