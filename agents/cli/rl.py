"""``quad-formation train-rl``: train a PPO / SAC policy shared by all quads.

``--backend sb3`` (default): stable-baselines3 on this machine (``agents.lab.rl_training``);
``--backend rllib``: PPO on RLlib / Ray, locally or on a cluster (``agents.lab.rllib_training``).
Both write the same weights format, which ``evaluate`` and ``compare`` run without Ray."""

from __future__ import annotations

import argparse

from .options import LoadError, Subcommand, UsageError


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
                   help="agent-steps between evaluations through agents.lab.evaluation (default 0: none)")
    p.add_argument("--checkpoint-every", type=int, default=None,
                   help="agent-steps between safetensors checkpoints (default 0: none)")
    p.add_argument("--final-eval-seeds", type=int, default=10,
                   help="evaluate on seeds 0..K-1 at the end and store it in the metadata (0: skip)")
    p.add_argument("--out", default="runs/rl", help="output folder (weights, checkpoints/, tb/)")
    p.add_argument("--name", default=None, help="weights file stem (default <algorithm>_<scenario>)")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    p.add_argument("--quiet", "--no-progress", action="store_true", help="no progress bar")


def _run_train_rl(args: argparse.Namespace) -> int:
    from agents.lab.executors import MissingExtraError

    sb3_only = [o for o in ("swarms", "pretrain_steps", "eval_every") if getattr(args, o) is not None]
    if args.backend == "rllib" and sb3_only:
        raise UsageError(f"--{sb3_only[0].replace('_', '-')} is an sb3 option; --backend rllib does not take it")
    if args.backend == "sb3" and (args.num_env_runners is not None or args.envs_per_runner is not None
                                  or args.ray_address):
        raise UsageError("--num-env-runners, --envs-per-runner and --ray-address need --backend rllib")
    try:
        if args.backend == "rllib":
            from agents.lab.rllib_training import import_rllib, train_from_args

            import_rllib()
        else:
            from agents.lab.rl_training import train_from_args
        train_from_args(args, command=args._command_line)
    except MissingExtraError as e:
        raise LoadError(str(e)) from None
    except ValueError as e:
        raise UsageError(str(e)) from e
    return 0


COMMANDS = (Subcommand("train-rl", "train a PPO / SAC policy shared by all quads (stable-baselines3, or PPO on "
                                   "RLlib / Ray with --backend rllib)",
                       _add_train_rl, _run_train_rl, output="dir"),)
