"""``quad-formation train-rl``: train a PPO / SAC policy shared by all quads (``agents.lab.rl_training``)."""

from __future__ import annotations

import argparse
import sys

from .options import Subcommand, UsageError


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
    import shlex

    from agents.lab.rl_training import train_from_args

    argv = sys.argv[sys.argv.index("train-rl"):] if "train-rl" in sys.argv else ["train-rl"]
    try:
        train_from_args(args, command=shlex.join(["quad-formation", *argv]))
    except ValueError as e:
        raise UsageError(str(e)) from e
    return 0


COMMANDS = (Subcommand("train-rl", "train a PPO / SAC policy shared by all quads (stable-baselines3)",
                       _add_train_rl, _run_train_rl, output="dir"),)
