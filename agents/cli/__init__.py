"""The ``quad-formation`` console script (also ``python -m agents.cli``).

Subcommands are rows of ``SUBCOMMANDS``: ``Subcommand(name, help, add_arguments, run)``.
To add one (``train-rnn``, ``train-rl``, ``compare``...), write two functions and append a row::

    def _add_train_rnn(p: argparse.ArgumentParser) -> None:
        p.add_argument("--data", required=True, help="...")   # every option gets a help text

    def _run_train_rnn(args: argparse.Namespace) -> int:
        ...  # call library functions; return the exit code (0 = success)

    SUBCOMMANDS.append(Subcommand("train-rnn", "train the RNN predictors", _add_train_rnn, _run_train_rnn))

(or do the same from another module before ``main`` runs). Shared option groups are
ready-made: ``add_policy_options``, ``add_scenario_options`` (scenario, ``--duration``,
``--set KEY=VALUE``), ``add_progress_option``; ``scenario_overrides(args)`` and
``policy_kwargs(args)`` turn them into ``make_config`` / constructor keywords.

Exit codes: 0 success; 2 bad arguments (argparse errors, unknown policy / scenario /
configuration names, all listing the valid values); 1 a run that could not finish
(e.g. a registered policy whose module is not available).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class Subcommand:
    """One subcommand: ``add_arguments(parser)`` declares its options, ``run(args) -> exit code``."""

    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


class UsageError(ValueError):
    """A bad argument found after parsing; reported with the subcommand's usage, exit code 2."""


class LoadError(RuntimeError):
    """A registered policy whose module or class cannot be loaded; exit code 1."""


# ---------------------------------------------------------------- shared options and parsing helpers


def parse_seeds(text: str) -> list[int]:
    """``"0-9"``, ``"0,3,5"``, ``"7"`` or mixes like ``"0-2,10"`` -> list of ints."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            part = part.strip()
            if "-" in part[1:]:
                lo, hi = part.split("-", 1) if not part.startswith("-") else (part, "")
                a, b = int(lo), int(hi)
                if b < a:
                    raise ValueError
                seeds.extend(range(a, b + 1))
            elif part:
                seeds.append(int(part))
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid seeds {text!r}; use e.g. 0-9, 0,3,5 or 7") from None
    if not seeds or min(seeds) < 0:
        raise argparse.ArgumentTypeError(f"invalid seeds {text!r}; need at least one non-negative integer")
    return seeds


def _positive(cast: type) -> Callable[[str], Any]:
    """An argparse type: ``cast(text)`` that must be > 0."""

    def parse(text: str):
        try:
            value = cast(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not {'an integer' if cast is int else 'a number'}: {text!r}") from None
        if not value > 0:
            raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
        return value

    parse.__name__ = cast.__name__
    return parse


_positive_float = _positive(float)
_positive_int = _positive(int)


def _key_value(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` with VALUE read as JSON when it parses (numbers, true/false, lists), else a string."""
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    key, raw = text.split("=", 1)
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    return key.strip(), value


def add_policy_options(p: argparse.ArgumentParser, default: str = "pid") -> None:
    """``--policy`` (a registry name) and ``--policy-arg KEY=VALUE``."""
    from .base import POLICIES

    p.add_argument("--policy", default=default, metavar="NAME",
                   help=f"policy to run, one of: {', '.join(sorted(POLICIES))} (default: {default})")
    p.add_argument("--policy-arg", action="append", type=_key_value, default=[], metavar="KEY=VALUE",
                   help="keyword argument of the policy constructor, repeatable; VALUE is read as JSON when it "
                        "parses (e.g. --policy-arg gains=tuned)")


def add_scenario_options(p: argparse.ArgumentParser) -> None:
    """``--scenario``, ``--duration`` and ``--set KEY=VALUE``."""
    from quad_formation_env.config import SCENARIOS

    p.add_argument("--scenario", default="paper", metavar="NAME",
                   help=f"scenario preset, one of: {', '.join(sorted(SCENARIOS))} (default: paper)")
    p.add_argument("--duration", type=_positive_float, default=None, metavar="SECONDS",
                   help="episode length in seconds (overrides the scenario's duration_s; the paper's is 50)")
    p.add_argument("--set", action="append", type=_key_value, default=[], metavar="KEY=VALUE", dest="overrides",
                   help="any other EnvConfig field, repeatable, VALUE read as JSON when it parses "
                        "(e.g. --set control_hz=10 --set initial_position_std_m=0)")


def add_progress_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quiet", action="store_true", help="no progress bars (they go to stderr)")


def scenario_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """``make_config`` keywords from ``--set`` and ``--duration``; checks the scenario name."""
    from quad_formation_env.config import SCENARIOS

    if args.scenario not in SCENARIOS:
        raise UsageError(f"unknown scenario {args.scenario!r}; valid: {', '.join(sorted(SCENARIOS))}")
    out = dict(args.overrides)
    if args.duration is not None:
        out["duration_s"] = args.duration
    return out


def policy_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    """Constructor keywords from ``--policy-arg``; checks the policy name and that it loads."""
    from .base import POLICIES, policy_class

    if args.policy not in POLICIES:
        raise UsageError(f"unknown policy {args.policy!r}; valid: {', '.join(sorted(POLICIES))}")
    try:
        policy_class(args.policy)
    except (ImportError, AttributeError) as e:
        raise LoadError(f"policy {args.policy!r} ({POLICIES[args.policy]}) cannot be loaded: {e}") from e
    return dict(args.policy_arg)


def checked_setup(args: argparse.Namespace):
    """``(overrides, policy kwargs, env config)`` for the policy and scenario options, with every
    configuration problem (unknown names or fields, invalid values, conflicts with the policy's
    needs, bad constructor arguments) raised as ``UsageError`` before anything runs."""
    from .evaluation import build_config, resolve_policy

    overrides, kwargs = scenario_overrides(args), policy_kwargs(args)
    _, factory, env_overrides = resolve_policy(args.policy)
    try:
        config = build_config(args.scenario, overrides, dict(env_overrides(**kwargs)))
        factory(config.public(), **kwargs)
    except (ValueError, TypeError) as e:
        raise UsageError(str(e)) from e
    return overrides, kwargs, config


# ---------------------------------------------------------------- evaluate


def _add_evaluate(p: argparse.ArgumentParser) -> None:
    add_policy_options(p)
    add_scenario_options(p)
    p.add_argument("--seeds", type=parse_seeds, default=list(range(10)), metavar="SEEDS",
                   help="env and policy seeds, one episode each: 0-9 (default), 0,3,5 or 7")
    p.add_argument("--out", type=Path, default=Path("results"), metavar="DIR",
                   help="folder for the per-seed .npz records, the JSON summary, table.txt and the figures "
                        "(default: results)")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.add_argument("--plot-seed", type=int, default=None, metavar="SEED",
                   help="seed whose episode is plotted (default: the first of --seeds)")
    add_progress_option(p)


def _run_evaluate(args: argparse.Namespace) -> int:
    from . import plots
    from .evaluation import evaluate

    overrides, kwargs, _ = checked_setup(args)
    if args.plot_seed is not None and args.plot_seed not in args.seeds:
        raise UsageError(f"--plot-seed {args.plot_seed} is not among --seeds {args.seeds}")
    result = evaluate(args.policy, args.scenario, args.seeds, overrides, record=True, progress=not args.quiet,
                      policy_kwargs=kwargs, out_dir=args.out)
    table = result.table()
    print(table)
    stem = f"{args.policy}_{args.scenario}"
    (args.out / f"{stem}_table.txt").write_text(table + "\n")
    if not args.no_plots:
        seed = args.seeds[0] if args.plot_seed is None else args.plot_seed
        record = result.episodes[args.seeds.index(seed)].record
        paths = plots.save_figures(record, args.out, prefix=f"{stem}_seed{seed}_")
        print("figures: " + ", ".join(str(p) for p in paths))
    print(f"results in {args.out}/")
    return 0


# ---------------------------------------------------------------- generate-data


def _add_generate_data(p: argparse.ArgumentParser) -> None:
    from .datagen import DataConfig
    from .pid import GAIN_SETS

    d = DataConfig()
    p.add_argument("--out", type=Path, default=Path("data/pid_steps.npz"), metavar="PATH",
                   help="output .npz; the metadata goes next to it as .json (default: data/pid_steps.npz)")
    p.add_argument("--seed", type=int, default=0, help="seed of the whole data set (default: 0)")
    p.add_argument("--episodes", type=_positive_int, default=d.n_episodes,
                   help=f"number of episodes, each one train/val/test sequence (default: {d.n_episodes})")
    p.add_argument("--episode-seconds", type=_positive_float, default=d.episode_s, metavar="SECONDS",
                   help=f"length of one episode in seconds (default: {d.episode_s:g}; "
                        f"total = episodes x this, >= 1000 s for the paper)")
    p.add_argument("--hold", type=_positive_float, nargs=2, default=list(d.hold_s), metavar=("MIN", "MAX"),
                   help=f"range of the hold time of each step reference in seconds (default: {d.hold_s[0]:g} "
                        f"{d.hold_s[1]:g})")
    p.add_argument("--max-step", type=_positive_float, default=d.max_step_m, metavar="METRES",
                   help=f"largest change of one target coordinate between steps (default: {d.max_step_m:g})")
    p.add_argument("--gains", choices=sorted(GAIN_SETS), default=d.gains,
                   help=f"PID gain set that flies (default: {d.gains})")
    add_progress_option(p)


def _run_generate_data(args: argparse.Namespace) -> int:
    from .datagen import DataConfig, generate, save

    lo, hi = args.hold
    if lo > hi:
        raise UsageError(f"--hold needs MIN <= MAX, got {lo} {hi}")
    try:
        cfg = DataConfig(n_episodes=args.episodes, episode_s=args.episode_seconds, hold_s=(lo, hi),
                         max_step_m=args.max_step, gains=args.gains)
    except ValueError as e:
        raise UsageError(str(e)) from e
    arrays, meta = generate(cfg, seed=args.seed, progress=not args.quiet)
    npz, js = save(arrays, meta, args.out)
    print(f"{meta['n_episodes']} episodes x {meta['steps_per_episode']} steps = {meta['total_s']:g} s of flight, "
          f"splits {meta['split_counts']}, {100 * meta['fraction_in_limits']:.1f} % of samples inside Table 2, "
          f"generated in {meta['generation_s']:.1f} s")
    print(f"wrote {npz} and {js} (content sha256 {meta['content_sha256'][:16]}...)")
    return 0


# ---------------------------------------------------------------- render


def _add_render(p: argparse.ArgumentParser) -> None:
    add_policy_options(p)
    add_scenario_options(p)
    p.add_argument("--seed", type=int, default=0, help="env and policy seed (default: 0)")
    p.add_argument("--out", type=Path, default=Path("results/episode.gif"), metavar="PATH",
                   help="animation file, .gif (works without ffmpeg) or .mp4 (needs imageio-ffmpeg) "
                        "(default: results/episode.gif)")
    p.add_argument("--fps", type=_positive_float, default=None,
                   help="frames per second of the animation (default: the control rate divided by --every)")
    p.add_argument("--every", type=_positive_int, default=1, metavar="N",
                   help="keep every N-th control step as a frame (default: 1)")
    add_progress_option(p)


def _run_render(args: argparse.Namespace) -> int:
    from quad_formation_env.parallel_env import QuadFormationParallelEnv

    from . import plots
    from .evaluation import progress_bar, resolve_policy, run_episode

    if args.out.suffix.lower() not in (".gif", ".mp4"):
        raise UsageError(f"--out must end in .gif or .mp4, got {args.out.name!r}")
    plots.check_animation_path(args.out)  # MP4 without ffmpeg fails here, before the episode
    _, kwargs, config = checked_setup(args)
    name, factory, _ = resolve_policy(args.policy)
    env = QuadFormationParallelEnv(config=config, render_mode="rgb_array")
    policy = factory(env.public_config, **kwargs)
    frames: list = []
    bar = progress_bar(config.n_steps + 1, not args.quiet, "frames", unit="step")
    count = [0]

    def grab(e) -> None:
        if count[0] % args.every == 0:
            frames.append(e.render())
        count[0] += 1
        bar.update(1)

    result = run_episode(env, policy, args.seed, record=False, on_step=grab)
    bar.close()
    env.close()
    fps = args.fps or config.control_hz / args.every
    path = plots.write_animation(frames, args.out, fps)
    print(f"{name} on {args.scenario!r}, seed {args.seed}: {result.steps} steps, IAE {result.metrics['iae']:.4g}; "
          f"wrote {len(frames)} frames to {path}")
    return 0


SUBCOMMANDS: list[Subcommand] = [
    Subcommand("evaluate", "run a policy on a scenario over seeds: metrics table, figures and files",
               _add_evaluate, _run_evaluate),
    Subcommand("generate-data", "fly the PID on random step references and write the RNN training data",
               _add_generate_data, _run_generate_data),
    Subcommand("render", "fly one episode and write it as a GIF or MP4 animation", _add_render, _run_render),
]
"""The subcommands of ``quad-formation``, in help order (see the module docstring to add one)."""


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with one subparser per ``SUBCOMMANDS`` row."""
    parser = argparse.ArgumentParser(
        prog="quad-formation",
        description="Multi-quadrotor formation flight: evaluate controllers, generate training data, render episodes.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for cmd in SUBCOMMANDS:
        p = sub.add_parser(cmd.name, help=cmd.help, description=cmd.help[:1].upper() + cmd.help[1:] + ".")
        cmd.add_arguments(p)
        p.set_defaults(_run=cmd.run, _parser=p)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` (default: ``sys.argv[1:]``), run the subcommand, return its exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args._run(args)
    except UsageError as e:
        args._parser.error(str(e))  # prints the usage and the message, exits with code 2
    except (LoadError, RuntimeError) as e:
        print(f"quad-formation {args.command}: error: {e}", file=sys.stderr)
        return 1
    return 1


# ---------------------------------------------------------------- train-rl (agents.rl)


def _add_train_rl(p: argparse.ArgumentParser) -> None:
    p.add_argument("--algorithm", choices=["ppo", "sac"], default=None, help="RL algorithm (default ppo)")
    p.add_argument("--scenario", default=None, help="training scenario preset (default paper)")
    p.add_argument("--action-mode", choices=["translational", "thrust_torque"], default=None,
                   help="env action mode (default translational)")
    p.add_argument("--steps", type=int, default=None, help="agent-steps to train (one quad, one control step)")
    p.add_argument("--swarms", type=int, default=None, help="swarms simulated together (M; SB3 sees M*N slots)")
    p.add_argument("--seed", type=int, default=None, help="SB3 and env seed (default 0)")
    p.add_argument("--pretrain-steps", type=int, default=None,
                   help="PPO: agent-steps of PD-teacher behaviour cloning before RL (default 0)")
    p.add_argument("--lr", type=float, default=None, help="learning rate (default 3e-4)")
    p.add_argument("--log-std-init", type=float, default=None, help="PPO initial log std (default -1)")
    p.add_argument("--eval-every", type=int, default=None,
                   help="agent-steps between evaluations through agents.evaluation (default 0: none)")
    p.add_argument("--checkpoint-every", type=int, default=None,
                   help="agent-steps between safetensors checkpoints (default 0: none)")
    p.add_argument("--final-eval-seeds", type=int, default=10,
                   help="evaluate on seeds 0..K-1 at the end and store it in the metadata (0: skip)")
    p.add_argument("--out", default="runs/rl", help="output folder (weights, checkpoints/, tb/)")
    p.add_argument("--name", default=None, help="weights file stem (default <algorithm>_<scenario>)")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    p.add_argument("--quiet", "--no-progress", action="store_true", help="no progress bar")


def _run_train_rl(args: argparse.Namespace) -> int:
    import shlex

    from .rl import train_from_args

    argv = sys.argv[sys.argv.index("train-rl"):] if "train-rl" in sys.argv else ["train-rl"]
    try:
        train_from_args(args, command=shlex.join(["quad-formation", *argv]))
    except ValueError as e:
        raise UsageError(str(e)) from e
    return 0


SUBCOMMANDS.append(Subcommand("train-rl", "train a PPO / SAC policy shared by all quads (stable-baselines3)",
                              _add_train_rl, _run_train_rl))
SUBCOMMANDS.extend(__import__("agents.rnn_cli", fromlist=["subcommands"]).subcommands())  # train-rnn, predict-report


# ---------------------------------------------------------------- compare, sweep, generalize (agents.compare_cli)

from .compare_cli import subcommands as _compare_subcommands  # noqa: E402  (after SUBCOMMANDS exists)

SUBCOMMANDS.extend(_compare_subcommands())


if __name__ == "__main__":
    sys.exit(main())
