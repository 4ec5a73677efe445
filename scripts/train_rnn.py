"""Train the dynamical RNN predictors of RNN-DE-MPC: the same as ``quad-formation train-rnn``.

The shipped weights ``agents/weights/rnn_{translational,rotational}`` and the Fig. 9 feed-forward
baseline ``agents/weights/fnn_*`` were made with::

    quad-formation generate-data --seed 0              # data/pid_dithered.npz, the identification set
    python scripts/train_rnn.py --data data/pid_dithered.npz --out agents/weights --seed 0

(one-step prediction-error loss; RNN 1.8 s CPU for both subsystems, FNN ~55 s CPU, on the shared
2-core CPU; each ``agents/weights/*.json`` records the command, seed, data hash, CPU and wall time
and the validation / test RMSE.)
"""

from __future__ import annotations

import sys

from agents.cli import main

if __name__ == "__main__":
    sys.exit(main(["train-rnn", *sys.argv[1:]]))
