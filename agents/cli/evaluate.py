"""``quad-formation evaluate``, ``generate-data`` and ``render``: fly a policy, write what it did.

- ``evaluate``: one episode per seed; metrics table, per-seed ``.npz``, JSON summary,
  ``<policy>_<scenario>_table.txt`` and figures in ``--out`` (``agents.lab.evaluation``).
- ``generate-data``: the PID on random step references, the RNN training set (``agents.lab.datagen``).
- ``render``: one episode as a GIF or MP4 (``agents.lab.plots.write_animation``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from .options import (
    Subcommand,
    UsageError,
    add_policy_options,
    add_progress_option,
    add_scenario_options,
    checked_setup,
    parse_seeds,
    positive_float,
    positive_int,
)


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
    from agents.lab import plots
    from agents.lab.evaluation import evaluate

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
    from agents.lab.datagen import DataConfig
    from agents.pid import GAIN_SETS

    d = DataConfig()
    p.add_argument("--out", type=Path, default=Path("data/pid_steps.npz"), metavar="PATH",
                   help="output .npz; the metadata goes next to it as .json (default: data/pid_steps.npz)")
    p.add_argument("--seed", type=int, default=0, help="seed of the whole data set (default: 0)")
    p.add_argument("--episodes", type=positive_int, default=d.n_episodes,
                   help=f"number of episodes, each one train/val/test sequence (default: {d.n_episodes})")
    p.add_argument("--episode-seconds", type=positive_float, default=d.episode_s, metavar="SECONDS",
                   help=f"length of one episode in seconds (default: {d.episode_s:g}; "
                        f"total = episodes x this, >= 1000 s for the paper)")
    p.add_argument("--hold", type=positive_float, nargs=2, default=list(d.hold_s), metavar=("MIN", "MAX"),
                   help=f"range of the hold time of each step reference in seconds (default: {d.hold_s[0]:g} "
                        f"{d.hold_s[1]:g})")
    p.add_argument("--max-step", type=positive_float, default=d.max_step_m, metavar="METRES",
                   help=f"largest change of one target coordinate between steps (default: {d.max_step_m:g})")
    p.add_argument("--gains", choices=sorted(GAIN_SETS), default=d.gains,
                   help=f"PID gain set that flies (default: {d.gains})")
    add_progress_option(p)


def _run_generate_data(args: argparse.Namespace) -> int:
    from agents.lab.datagen import DataConfig, generate, save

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
    p.add_argument("--fps", type=positive_float, default=None,
                   help="frames per second of the animation (default: the control rate divided by --every)")
    p.add_argument("--every", type=positive_int, default=1, metavar="N",
                   help="keep every N-th control step as a frame (default: 1)")
    add_progress_option(p)


def _run_render(args: argparse.Namespace) -> int:
    from agents.lab import plots
    from agents.lab.evaluation import progress_bar, resolve_policy, run_episode
    from quad_formation_env.parallel_env import QuadFormationParallelEnv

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


COMMANDS = (
    Subcommand("evaluate", "run a policy on a scenario over seeds: metrics table, figures and files",
               _add_evaluate, _run_evaluate),
    Subcommand("generate-data", "fly the PID on random step references and write the RNN training data",
               _add_generate_data, _run_generate_data),
    Subcommand("render", "fly one episode and write it as a GIF or MP4 animation", _add_render, _run_render),
)
