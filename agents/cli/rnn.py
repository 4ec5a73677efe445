"""``quad-formation train-rnn`` and ``quad-formation predict-report`` (issue #5).

``train-rnn`` fits one ``DynamicalRNN`` per subsystem (``agents.lab.rnn_training.train_rnn``)
on the PID data set and writes ``<out>/rnn_translational.{safetensors,json}`` and
``<out>/rnn_rotational.{safetensors,json}`` (safetensors + JSON metadata: architecture,
shapes, training-data hash, package version, training report with val/test RMSE,
command line and wall time). The shipped weights in ``agents/weights`` come from::

    quad-formation train-rnn --data data/pid_steps.npz --out agents/weights --seed 0

(``scripts/train_rnn.py`` runs exactly that). ``predict-report`` writes the Fig. 9
comparison (``agents.lab.prediction_report.fig9_report``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from agents.lab.datagen import DEFAULT_DATA, ensure_data

from .options import Subcommand, positive_float

DEFAULT_MAX_TIME_S = 240.0
"""Per-subsystem wall-clock budget of ``train-rnn`` [s]: both together stay under 10 minutes."""


def train_subsystem(data: Path, subsystem: str, out_dir: Path, seed: int, max_time_s: float,
                    quiet: bool = False, command: str = "") -> dict[str, Any]:
    """Train and save one subsystem's RNN; returns its ``TrainReport`` dict (plus paths)."""
    from agents.lab.rnn_training import RNNTrainConfig, data_sha256, load_sequences, save_weights, train_rnn

    states, inputs, split = load_sequences(data, subsystem)
    cfg = RNNTrainConfig(subsystem=subsystem, max_time_s=max_time_s)
    bar = None
    if not quiet:
        from tqdm import tqdm

        bar = tqdm(total=len(cfg.curriculum) * cfg.max_epochs_per_stage, desc=f"train {subsystem}", unit="epoch",
                   file=sys.stderr)

    def progress(info: dict[str, Any]) -> None:
        if bar is not None:
            bar.update(1)
            bar.set_postfix(window=info["window"], val=f"{info['val_loss']:.3g}", best=f"{info['best_val_loss']:.3g}")

    t0 = time.perf_counter()
    model, report = train_rnn(states, inputs, split, cfg, seed=seed, progress=progress)
    wall = time.perf_counter() - t0
    if bar is not None:
        bar.close()
    rep = report.to_dict()
    rep.pop("history", None)
    meta = {"training": rep, "training_data": {"path": str(data), "sha256": data_sha256(states, inputs, split),
                                               "n_episodes": int(len(states))},
            "seed": int(seed), "wall_time_s": wall, "command": command}
    st, js = save_weights(Path(out_dir) / f"rnn_{subsystem}", model, meta)
    rep.update(paths=[str(st), str(js)], wall_time_s=wall)
    return rep


def add_train_rnn(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", type=Path, default=DEFAULT_DATA, metavar="PATH",
                   help="PID data set (.npz from generate-data); if the file does not exist, the default data set "
                        f"(generate-data with --data-seed) is generated there first (default: {DEFAULT_DATA})")
    p.add_argument("--out", type=Path, default=Path("agents/weights"), metavar="DIR",
                   help="folder for rnn_translational.* and rnn_rotational.* (default: agents/weights)")
    p.add_argument("--seed", type=int, default=0, help="training seed (init, shuffling; default: 0)")
    p.add_argument("--data-seed", type=int, default=0, help="seed of the generated data set if --data is missing")
    p.add_argument("--max-time", type=positive_float, default=DEFAULT_MAX_TIME_S, metavar="SECONDS",
                   help=f"wall-clock budget per subsystem (default: {DEFAULT_MAX_TIME_S:g})")
    p.add_argument("--subsystem", choices=("both", "translational", "rotational"), default="both",
                   help="which subsystem(s) to train (default: both)")
    p.add_argument("--quiet", action="store_true", help="no progress bars (they go to stderr)")


def run_train_rnn(args: argparse.Namespace) -> int:
    import shlex

    command = " ".join(["quad-formation", *map(shlex.quote, sys.argv[1:])])
    data = ensure_data(args.data, args.data_seed, args.quiet)
    subs = ("translational", "rotational") if args.subsystem == "both" else (args.subsystem,)
    t0 = time.perf_counter()
    for sub in subs:
        rep = train_subsystem(data, sub, args.out, args.seed, args.max_time, args.quiet, command)
        h1, h3 = rep["test_rmse"].get("h1", []), rep["test_rmse"].get("h3", [])
        print(f"{sub}: {rep['epochs']} epochs, {rep['wall_time_s']:.1f} s ({rep['stop_reason']}); "
              f"test RMSE 1-step {[round(v, 4) for v in h1]}, 3-step {[round(v, 4) for v in h3]}")
        print(f"  wrote {', '.join(rep['paths'])}")
    print(f"total {time.perf_counter() - t0:.1f} s")
    return 0


def add_predict_report(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=Path("results/fig9"), metavar="DIR",
                   help="folder for fig9_table.md, fig9_prediction.png, fig9_report.json (default: results/fig9)")
    p.add_argument("--weights", type=Path, default=None, metavar="DIR",
                   help="folder with rnn_*.safetensors/json (default: the shipped agents/weights)")
    p.add_argument("--data", type=Path, default=DEFAULT_DATA, metavar="PATH",
                   help=f"PID data set; generated if missing (default: {DEFAULT_DATA})")


def run_predict_report(args: argparse.Namespace) -> int:
    from agents.lab.prediction_report import fig9_report

    data = ensure_data(args.data)
    rep = fig9_report(args.out, weights_dir=args.weights, data=data)
    print(rep["table_markdown"])
    print(f"wrote {', '.join(rep['files'])}")
    return 0


COMMANDS = (
    Subcommand("train-rnn", "train the dynamical RNN predictors of both subsystems (RNN-DE-MPC)",
               add_train_rnn, run_train_rnn),
    Subcommand("predict-report", "Fig. 9: RNN vs feed-forward net vs nominal model prediction RMSE",
               add_predict_report, run_predict_report),
)
