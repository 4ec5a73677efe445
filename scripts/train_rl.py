"""Train a shared-parameter RL policy (PPO / SAC): the same as ``quad-formation train-rl``.

The shipped policy ``agents/weights/ppo_paper`` was trained with::

    python scripts/train_rl.py --steps 6000000 --pretrain-steps 100000 --checkpoint-every 500000 \\
        --final-eval-seeds 10 --seed 1000 --out /tmp/rl_new2 --name ppo_paper --threads 1 --no-progress

(seed 1000: the training swarms start from seeds 1000-1015, away from the evaluation seeds 0-9;
twice on this machine the run gave bit-identical weights.)

(``agents/weights/ppo_paper.json`` records the command, steps, seed, wall time and metrics.)
"""

from __future__ import annotations

import sys

from agents.cli import main

if __name__ == "__main__":
    sys.exit(main(["train-rl", *sys.argv[1:]]))
