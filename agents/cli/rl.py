"""``quad-formation train-rl`` and ``rl-benchmark``: RL policies shared by all quads.

``train-rl --algo NAME`` (``--algorithm`` is an alias): one run of a row of
``agents.lab.rl_algorithms.ALGORITHMS`` (stable-baselines3 PPO, A2C, SAC, TD3, TQC from sb3-contrib,
and the rows other libraries register) with the hyperparameters of ``agents/hyperparams/<algo>.yml``
(``--hyperparams KEY=VALUE ...`` on top, typed by the file's schema), a learning curve
(``curve.csv``) and resume checkpoints in ``--out``. ``--backend rllib``: PPO on RLlib / Ray,
locally or on a cluster (``agents.lab.rllib_training``). Both write the same weights format, which
``evaluate`` and ``compare`` run without Ray.

``rl-benchmark``: every (algorithm, seed, scenario) one run through the executor (local processes
or Ray), resumable after a kill, then the rliable statistics (``agents.lab.rl_benchmark``).
Every check (algorithm names, hyperparameters, budgets, seeds, output folders, extras) runs
before any training."""

from __future__ import annotations

import argparse

from .options import (
    LoadError,
    Subcommand,
    UsageError,
    add_executor_options,
    executor_from_args,
    parse_seeds,
    positive_int,
)


def _add_algorithm_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--hyperparams", nargs="+", action="extend", default=[], metavar="KEY=VALUE",
                   help="hyperparameters over the algorithm's YAML file (agents/hyperparams/<algo>.yml), VALUE read "
                        "as YAML and checked against the file's types (e.g. --hyperparams learning_rate=1e-4 "
                        "net_arch=[128,128])")


def _add_train_rl(p: argparse.ArgumentParser) -> None:
    p.add_argument("--backend", choices=["sb3", "rllib"], default="sb3",
                   help="sb3: stable-baselines3 on this machine (default); rllib: PPO on RLlib (Ray) with "
                        "--num-env-runners sampling processes, on a cluster with --ray-address (needs "
                        "pip install 'quad-formation[rllib]'); both write the same weights format")
    p.add_argument("--num-env-runners", type=int, default=None, metavar="N",
                   help="rllib: sampling processes (default 2; 0 samples in the driver)")
    p.add_argument("--envs-per-runner", type=int, default=None, metavar="M",
                   help="rllib: swarms each env runner steps together (default 8)")
    p.add_argument("--ray-address", default=None, metavar="ADDRESS",
                   help="rllib: an existing Ray cluster (e.g. auto); default: a local instance")
    p.add_argument("--algo", "--algorithm", dest="algo", default=None, metavar="NAME",
                   help="RL algorithm: ppo (default), a2c, sac, td3, tqc (sb3-contrib) or another registered row")
    _add_algorithm_options(p)
    p.add_argument("--hyperparams-file", default=None, metavar="PATH",
                   help="another hyperparameter file of the same layout instead of agents/hyperparams/<algo>.yml")
    p.add_argument("--scenario", default=None, help="training scenario preset (default paper)")
    p.add_argument("--action-mode", choices=["translational", "thrust_torque"], default=None,
                   help="env action mode (hyperparameter action_mode; default translational)")
    p.add_argument("--steps", type=positive_int, default=None,
                   help="RL agent-steps to train (one quad, one control step; default: the file's n_timesteps)")
    p.add_argument("--swarms", type=int, default=None, help="swarms simulated together (hyperparameter num_swarms)")
    p.add_argument("--seed", type=int, default=None, help="SB3 and env seed (default 0)")
    p.add_argument("--pretrain-steps", type=int, default=None,
                   help="PPO / A2C: agent-steps of PD-teacher behaviour cloning before RL (hyperparameter "
                        "pretrain_steps)")
    p.add_argument("--lr", type=float, default=None, help="learning rate (hyperparameter learning_rate)")
    p.add_argument("--log-std-init", type=float, default=None, help="PPO / A2C initial log std (log_std_init)")
    p.add_argument("--eval-every", type=int, default=None,
                   help="agent-steps between learning-curve evaluations on seeds 10-19 (hyperparameter eval_every; "
                        "0: none)")
    p.add_argument("--curve-seeds", type=parse_seeds, default=None, metavar="SEEDS",
                   help="seeds of the learning-curve evaluations (default 10-19, apart from the final 0-9)")
    p.add_argument("--checkpoint-every", type=int, default=None,
                   help="agent-steps between weights snapshots in checkpoints/ (default 0: none)")
    p.add_argument("--checkpoint-evals", type=int, default=2, metavar="K",
                   help="a resume checkpoint every K curve evaluations and at the end of training (default 2; "
                        "0: none)")
    p.add_argument("--final-eval-seeds", type=int, default=10,
                   help="evaluate on seeds 0..K-1 at the end and store it in the metadata (0: skip)")
    p.add_argument("--out", default="runs/rl",
                   help="the run folder (weights, run.json, curve.csv, resume/, checkpoints/, tb/)")
    p.add_argument("--name", default=None, help="weights file stem (default <algorithm>_<scenario>)")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    p.add_argument("--resume", action=argparse.BooleanOptionalAction, default=True,
                   help="continue the run in --out from its last checkpoint, or reuse it when finished (default); "
                        "--no-resume trains it again from scratch")
    p.add_argument("--quiet", "--no-progress", action="store_true", help="no progress bar")


def _invalid_algorithm(e: ValueError, option: str) -> UsageError:
    text = str(e)
    if text.startswith("unknown algorithm"):
        name, _, valid = text[len("unknown algorithm "):].partition("; valid: ")
        return UsageError(f"argument {option}: invalid choice: {name} (choose from {valid})")
    return UsageError(text)


def _run_train_rl(args: argparse.Namespace) -> int:
    from agents.lab.executors import MissingExtraError

    sb3_only = [o for o in ("swarms", "pretrain_steps", "eval_every", "hyperparams", "hyperparams_file", "curve_seeds")
                if getattr(args, o)]
    if args.backend == "rllib" and sb3_only:
        raise UsageError(f"--{sb3_only[0].replace('_', '-')} is an sb3 option; --backend rllib does not take it")
    if args.backend == "sb3" and (args.num_env_runners is not None or args.envs_per_runner is not None
                                  or args.ray_address):
        raise UsageError("--num-env-runners, --envs-per-runner and --ray-address need --backend rllib")
    if args.backend == "rllib":
        args.algorithm = args.algo
        try:
            from agents.lab.rllib_training import import_rllib, train_from_args

            import_rllib()
            train_from_args(args, command=args._command_line)
        except MissingExtraError as e:
            raise LoadError(str(e)) from None
        except ValueError as e:
            raise UsageError(str(e)) from e
        return 0
    from agents.lab import rl_algorithms as ra
    from agents.lab.rl_training import spec_from_args

    try:
        spec = spec_from_args(args, command=args._command_line)
        row = ra.get_algorithm(spec.algo)
        row.check_installed()
        ra.RunFolder(spec.out).check(spec)
    except MissingExtraError as e:
        raise LoadError(str(e)) from None
    except ValueError as e:
        raise _invalid_algorithm(e, "--algo") from e
    from agents.lab.rl_training import train_from_args

    train_from_args(args, command=args._command_line, spec=spec)
    return 0


def _add_rl_benchmark(p: argparse.ArgumentParser) -> None:
    p.add_argument("--algos", default="ppo,sac,td3,a2c", metavar="LIST",
                   help="comma-separated algorithms (rows of agents.lab.rl_algorithms.ALGORITHMS: ppo, a2c, sac, td3, "
                        "tqc, and mappo / ippo where registered; default ppo,sac,td3,a2c)")
    p.add_argument("--seeds", type=parse_seeds, default=[0, 1, 2], metavar="SEEDS",
                   help="training seeds, e.g. 0-2 (default) or 0,3,5: one run per algorithm and seed")
    p.add_argument("--steps", type=positive_int, default=None, metavar="N",
                   help="RL agent-steps of every run (default: each file's benchmark_steps, the per-algorithm budgets)")
    p.add_argument("--evals", type=positive_int, default=20, metavar="K",
                   help="learning-curve evaluations per run (every steps/K agent-steps, on --curve-seeds; default 20)")
    p.add_argument("--scenarios", default="paper", metavar="LIST",
                   help="comma-separated training and evaluation scenarios (default paper)")
    p.add_argument("--final-seeds", type=parse_seeds, default=list(range(10)), metavar="SEEDS",
                   help="seeds of the final evaluation and the normalized scores (default 0-9)")
    p.add_argument("--curve-seeds", type=parse_seeds, default=list(range(10, 20)), metavar="SEEDS",
                   help="seeds of the learning-curve evaluations (default 10-19; keep them apart from --final-seeds)")
    p.add_argument("--references", default="pid,mpc", metavar="LIST",
                   help="controllers the runs are compared with: the first normalizes the scores (default pid,mpc)")
    p.add_argument("--bootstrap-reps", type=positive_int, default=2000, metavar="N",
                   help="bootstrap replications of the intervals (default 2000; the curves use at most 300)")
    _add_algorithm_options(p)
    p.add_argument("--checkpoint-evals", type=int, default=2, metavar="K",
                   help="a resume checkpoint every K curve evaluations and at the end of training (default 2)")
    add_executor_options(p)
    p.add_argument("--out", default="runs/rl-benchmark",
                   help="output folder: one run folder per (algorithm, scenario, seed), benchmark.md / .json, "
                        "curves.png, profiles.png")
    p.add_argument("--quiet", action="store_true", help="no per-run log lines")


def _run_rl_benchmark(args: argparse.Namespace) -> int:
    from agents.lab.executors import MissingExtraError
    from agents.lab.rl_benchmark import plan_from_args, run_benchmark

    try:
        plan = plan_from_args(args)
    except MissingExtraError as e:
        raise LoadError(str(e)) from None
    except ValueError as e:
        raise _invalid_algorithm(e, "--algos") from e
    with executor_from_args(args) as executor:
        return run_benchmark(plan, executor, log=None if args.quiet else print)


COMMANDS = (Subcommand("train-rl", "train an RL policy shared by all quads (stable-baselines3 PPO / A2C / SAC / TD3 / "
                                   "TQC with YAML hyperparameters, or PPO on RLlib / Ray with --backend rllib)",
                       _add_train_rl, _run_train_rl, output="dir"),
            Subcommand("rl-benchmark", "train several RL algorithms x seeds (resumable, local processes or Ray) and "
                                       "compare them with rliable: IQM of PID-normalized scores, curves, profiles",
                       _add_rl_benchmark, _run_rl_benchmark, output="dir"))
