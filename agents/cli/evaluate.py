"""``quad-formation evaluate``, ``generate-data`` and ``render``: fly a policy, write what it did.

- ``evaluate``: one episode per seed; metrics table, per-seed ``.npz``, JSON summary,
  ``<policy>_<scenario>_table.txt`` and figures in ``--out`` (``agents.lab.evaluation``).
- ``generate-data``: the PID on random step references, the RNN training set (``agents.lab.datagen``).
- ``render``: one episode as a GIF or MP4 (``agents.lab.plots.write_animation``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from agents.kernels import prepare as prepare_kernels

from .options import (
    Subcommand,
    UsageError,
    add_executor_options,
    add_policy_options,
    add_progress_option,
    add_scenario_options,
    checked_setup,
    executor_from_args,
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
    add_executor_options(p)
    add_progress_option(p)


def _run_evaluate(args: argparse.Namespace) -> int:
    from agents.lab import plots
    from agents.lab.evaluation import evaluate
    from agents.lab.files import atomic_write, run_stem

    overrides, kwargs, condition = checked_setup(args)
    if args.plot_seed is not None and args.plot_seed not in args.seeds:
        raise UsageError(f"--plot-seed {args.plot_seed} is not among --seeds {args.seeds}")
    if not args.ray_address:  # compile the cold kernels once, in parallel, before the workers start
        prepare_kernels([args.policy], args.workers)
    with executor_from_args(args) as executor:
        result = evaluate(args.policy, args.scenario, args.seeds, overrides, record=True, progress=not args.quiet,
                          policy_kwargs=kwargs, out_dir=args.out, executor=executor, resume=args.resume, log=print,
                          condition=condition)
    table = result.table()
    print(table)
    stem = run_stem(result.policy, args.scenario)
    atomic_write(args.out / f"{stem}_table.txt", lambda p: p.write_text(table + "\n"))
    seed = args.seeds[0] if args.plot_seed is None else args.plot_seed
    if not args.no_plots and seed in result.seeds:
        record = result.episodes[result.seeds.index(seed)].record
        paths = plots.save_figures(record, args.out, prefix=f"{stem}_seed{seed}_")
        print("figures: " + ", ".join(str(p) for p in paths))
    print(f"results in {args.out}/")
    return 1 if result.failed else 0


# ---------------------------------------------------------------- generate-data


def _add_generate_data(p: argparse.ArgumentParser) -> None:
    from agents.lab.datagen import DITHERS, PRESETS, DataConfig
    from agents.pid import GAIN_SETS

    d, dd = DataConfig(), DataConfig.dithered()
    p.add_argument("--preset", choices=sorted(PRESETS), default="dithered",
                   help="'dithered': the identification set (PRBS dither independent of the noise, tilts to 0.6 rad, "
                        "noise x0.5/1/1.5, open-loop segments; 24 x 100 s); 'plain': the first release's set "
                        "(default: dithered). The options below override the preset's values")
    p.add_argument("--out", type=Path, default=None, metavar="PATH",
                   help="output .npz; the metadata goes next to it as .json (default: data/pid_dithered.npz, "
                        "data/pid_steps.npz for --preset plain)")
    p.add_argument("--seed", type=int, default=0, help="seed of the whole data set (default: 0)")
    p.add_argument("--episodes", type=positive_int, default=None,
                   help=f"number of episodes, each one train/val/test sequence (default: {dd.n_episodes}, "
                        f"plain {d.n_episodes})")
    p.add_argument("--episode-seconds", type=positive_float, default=None, metavar="SECONDS",
                   help=f"length of one episode in seconds (default: {d.episode_s:g}; "
                        f"total = episodes x this, >= 1000 s for the paper)")
    p.add_argument("--hold", type=positive_float, nargs=2, default=None, metavar=("MIN", "MAX"),
                   help=f"range of the hold time of each step reference in seconds (default: {d.hold_s[0]:g} "
                        f"{d.hold_s[1]:g})")
    p.add_argument("--max-step", type=positive_float, default=None, metavar="METRES",
                   help=f"largest change of one target coordinate between steps (default: {d.max_step_m:g})")
    p.add_argument("--gains", choices=sorted(GAIN_SETS), default=None,
                   help=f"PID gain set that flies (default: {d.gains})")
    p.add_argument("--max-tilt", type=positive_float, default=None, metavar="RAD",
                   help=f"tilt cap of the flying PID (default: {dd.max_tilt_rad:g}, plain: the gain set's)")
    p.add_argument("--noise-scales", type=float, nargs="+", default=None, metavar="SCALE",
                   help="white-noise intensities, x the paper's 0.5 m/s / 0.3 rad/s, cycled over the episodes "
                        f"(default: {' '.join(f'{v:g}' for v in dd.noise_scales)}, plain 1)")
    p.add_argument("--dither", choices=DITHERS, default=None,
                   help=f"excitation added to thrust, tilt set points and torques (default: {dd.dither}, plain none)")
    p.add_argument("--dither-fraction", type=float, default=None, metavar="F",
                   help=f"dither amplitude as a fraction of each channel's range, 0-0.5 (default: "
                        f"{dd.dither_fraction:g})")
    p.add_argument("--open-loop-every", type=int, default=None, metavar="PERIODS",
                   help=f"start an open-loop segment every this many periods, 0 = none (default: "
                        f"{dd.open_loop_every}, plain 0)")
    p.add_argument("--open-loop-periods", type=positive_int, default=None, metavar="PERIODS",
                   help=f"length of an open-loop segment (default: {dd.open_loop_periods})")
    add_executor_options(p)
    add_progress_option(p)


_DATA_OPTIONS = {"episodes": "n_episodes", "episode_seconds": "episode_s", "max_step": "max_step_m",
                 "gains": "gains", "max_tilt": "max_tilt_rad", "dither": "dither",
                 "dither_fraction": "dither_fraction", "open_loop_every": "open_loop_every",
                 "open_loop_periods": "open_loop_periods"}


def _run_generate_data(args: argparse.Namespace) -> int:
    from agents.lab.datagen import DEFAULT_DATA, PLAIN_DATA, PRESETS, generate, save

    fields: dict = {f: getattr(args, a) for a, f in _DATA_OPTIONS.items() if getattr(args, a) is not None}
    if args.hold is not None:
        lo, hi = args.hold
        if lo > hi:
            raise UsageError(f"--hold needs MIN <= MAX, got {lo} {hi}")
        fields["hold_s"] = (lo, hi)
    if args.noise_scales is not None:
        fields["noise_scales"] = tuple(args.noise_scales)
    try:
        cfg = PRESETS[args.preset](**fields)
    except ValueError as e:
        raise UsageError(str(e)) from e
    out = args.out or (PLAIN_DATA if args.preset == "plain" else DEFAULT_DATA)
    store = out.with_name(f"{out.with_suffix('').name}_episodes")  # each finished episode, for --resume
    with executor_from_args(args) as executor:
        arrays, meta = generate(cfg, seed=args.seed, progress=not args.quiet, executor=executor, store_dir=store,
                                resume=args.resume, log=print)
    npz, js = save(arrays, meta, out)
    print(f"{meta['n_episodes']} episodes x {meta['steps_per_episode']} steps = {meta['total_s']:g} s of flight, "
          f"splits {meta['split_counts']}, {100 * meta['fraction_in_limits']:.1f} % of samples inside Table 2, "
          f"{100 * float(arrays['open_loop'].mean()):.1f} % open loop, {meta['rejected_episodes']} episodes "
          f"redrawn, generated in {meta['generation_s']:.1f} s")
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
    from agents.lab.evaluation import run_episode
    from agents.lab.progress import progress_bar
    from quad_formation_env.parallel_env import QuadFormationParallelEnv

    if args.out.suffix.lower() not in (".gif", ".mp4"):
        raise UsageError(f"--out must end in .gif or .mp4, got {args.out.name!r}")
    plots.check_animation_path(args.out)  # MP4 without ffmpeg fails here, before the episode
    _, _, condition = checked_setup(args)
    config, name = condition.config, condition.policy.name
    env = QuadFormationParallelEnv(config=config, render_mode="rgb_array")
    policy = condition.policy.build(env.public_config, plant=config)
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


def _run_stem(args: argparse.Namespace) -> str:
    from agents.lab.files import run_stem

    return run_stem(args.policy, args.scenario)


COMMANDS = (
    Subcommand("evaluate", "run a policy on a scenario over seeds: metrics table, figures and files",
               _add_evaluate, _run_evaluate, output="dir", stem=_run_stem),
    Subcommand("generate-data", "fly the PID on random step references and write the RNN training data",
               _add_generate_data, _run_generate_data, output="file", suffixes=(".npz",)),
    Subcommand("render", "fly one episode and write it as a GIF or MP4 animation", _add_render, _run_render,
               output="file", suffixes=(".gif", ".mp4"), needs=(("imageio", "video"),)),
)
