"""``quad-formation train-rnn`` and ``quad-formation predict-report``.

``train-rnn`` fits one ``DynamicalRNN`` per subsystem (``agents.lab.rnn_training.train_rnn``)
on the PID data set and writes ``<out>/rnn_translational.{safetensors,json}`` and
``<out>/rnn_rotational.{safetensors,json}`` (safetensors + JSON metadata: architecture,
shapes, training-data hash, package version, training report with val/test RMSE,
command line and wall time). The shipped weights in ``agents/weights`` come from::

    quad-formation train-rnn --data data/pid_steps.npz --out agents/weights --seed 0

(``scripts/train_rnn.py`` runs exactly that); by default on the dithered identification set
``data/pid_dithered.npz`` (``generate-data``) with the one-step prediction-error loss, and it
also writes the Fig. 9 feed-forward baseline ``fnn_*`` trained the same way. By default
``train-rnn`` writes to ``runs/rnn``, never into the package, and ``--data`` must exist
(``--generate-data`` makes the dithered set first). ``predict-report`` writes the Fig. 9
comparison (``agents.lab.prediction_report.fig9_report``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from agents.lab.datagen import DEFAULT_DATA, ensure_data

from .options import Subcommand, UsageError, positive_float

DEFAULT_MAX_TIME_S = 240.0
"""Per-subsystem wall-clock budget of ``train-rnn`` [s]: both together stay under 10 minutes."""


def train_subsystem(data: Path, subsystem: str, out_dir: Path, seed: int, max_time_s: float,
                    quiet: bool = False, command: str = "", open_loop_weight: float = 0.0,
                    fnn: bool = True) -> dict[str, Any]:
    """``agents.lab.rnn_training.fit_and_save`` with a progress bar; returns the RNN's report dict."""
    from agents.lab.rnn_training import RNNTrainConfig, fit_and_save

    bar = None
    if not quiet:
        from tqdm import tqdm

        cfg = RNNTrainConfig(subsystem=subsystem)
        bar = tqdm(total=len(cfg.curriculum) * cfg.max_epochs_per_stage, desc=f"train {subsystem}", unit="epoch",
                   file=sys.stderr)

    def progress(info: dict[str, Any]) -> None:
        if bar is not None:
            bar.update(1)
            bar.set_postfix(window=info["window"], val=f"{info['val_loss']:.3g}", best=f"{info['best_val_loss']:.3g}")

    try:
        return fit_and_save(data, subsystem, out_dir, seed, max_time_s, command, open_loop_weight, fnn, progress)
    finally:
        if bar is not None:
            bar.close()


def _nonnegative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}") from None
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}")
    return value


def add_data_options(p: argparse.ArgumentParser) -> None:
    """``--data`` (must exist), ``--generate-data`` and ``--data-seed``."""
    p.add_argument("--data", type=Path, default=DEFAULT_DATA, metavar="PATH",
                   help=f"PID data set, a .npz from generate-data; it must exist unless --generate-data is given "
                        f"(default: {DEFAULT_DATA})")
    p.add_argument("--generate-data", action="store_true",
                   help="if --data does not exist, generate the dithered PID data set there first (a few minutes)")
    p.add_argument("--data-seed", type=int, default=0, help="seed of the data set --generate-data makes (default: 0)")


def checked_data(args: argparse.Namespace) -> Path:
    """The ``--data`` path, generated first only when asked (``UsageError`` otherwise)."""
    path = Path(args.data)
    if path.suffix.lower() != ".npz":
        raise UsageError(f"--data must be a .npz file from generate-data, got {path.name!r}")
    if path.is_dir():
        raise UsageError(f"--data {path} is a folder; give the .npz file")
    if not path.exists():
        if not args.generate_data:
            raise UsageError(f"--data {path} does not exist; make it with 'quad-formation generate-data --out {path}' "
                             "or pass --generate-data")
        from .options import check_output

        check_output(path, "file", (".npz",), option="--data")
    return ensure_data(path, "dithered", args.data_seed, not getattr(args, "quiet", False))


def add_train_rnn(p: argparse.ArgumentParser) -> None:
    add_data_options(p)
    p.add_argument("--out", type=Path, default=Path("runs/rnn"), metavar="DIR",
                   help="folder for rnn_translational.* and rnn_rotational.* (default: runs/rnn; the shipped "
                        "weights are made with --out agents/weights)")
    p.add_argument("--seed", type=int, default=0, help="training seed (init, shuffling; default: 0)")
    p.add_argument("--max-time", type=positive_float, default=DEFAULT_MAX_TIME_S, metavar="SECONDS",
                   help=f"wall-clock budget per subsystem (default: {DEFAULT_MAX_TIME_S:g})")
    p.add_argument("--subsystem", choices=("both", "translational", "rotational"), default="both",
                   help="which subsystem(s) to train (default: both)")
    p.add_argument("--open-loop-weight", type=_nonnegative_float, default=0.0, metavar="W",
                   help="weight of the 3-step loss on the data set's open-loop segments (default: 0, one-step "
                        "prediction error only; measured not to help on the validation split)")
    p.add_argument("--no-fnn", action="store_true", help="do not train the Fig. 9 feed-forward baseline (fnn_*)")
    p.add_argument("--quiet", action="store_true", help="no progress bars (they go to stderr)")


def run_train_rnn(args: argparse.Namespace) -> int:
    import shlex

    command = " ".join(["quad-formation", *map(shlex.quote, sys.argv[1:])])
    data = checked_data(args)
    subs = ("translational", "rotational") if args.subsystem == "both" else (args.subsystem,)
    t0 = time.perf_counter()
    for sub in subs:
        rep = train_subsystem(data, sub, args.out, args.seed, args.max_time, args.quiet, command,
                              args.open_loop_weight, not args.no_fnn)
        h1, h3 = rep["test_rmse"].get("h1", []), rep["test_rmse"].get("h3", [])
        print(f"{sub}: {rep['epochs']} epochs, {rep['wall_time_s']:.1f} s wall, {rep['cpu_time_s']:.1f} s CPU "
              f"({rep['stop_reason']}); test RMSE 1-step {[round(v, 4) for v in h1]}, 3-step "
              f"{[round(v, 4) for v in h3]}")
        print(f"  wrote {', '.join(rep['paths'])}")
    print(f"total {time.perf_counter() - t0:.1f} s")
    return 0


def add_predict_report(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=Path("results/fig9"), metavar="DIR",
                   help="folder for fig9_table.md, fig9_prediction.png, fig9_report.json (default: results/fig9)")
    p.add_argument("--weights", type=Path, default=None, metavar="DIR",
                   help="folder with rnn_*.safetensors/json, optionally fnn_* (default: the shipped agents/weights)")
    add_data_options(p)
    p.add_argument("--train-fnn", action="store_true",
                   help="train the feed-forward baseline here (one-step, ~10 s) instead of loading fnn_* weights")


def run_predict_report(args: argparse.Namespace) -> int:
    from agents.lab.prediction_report import fig9_report

    data = checked_data(args)
    rep = fig9_report(args.out, weights_dir=args.weights, data=data, train_fnn=args.train_fnn)
    print(rep["table_markdown"])
    print()
    print(rep["gains_markdown"])
    bad = {s: {m: c for m, c in ms.items() if c["beats_oracle"] or c["beats_floor"]} for s, ms in rep["checks"].items()}
    if any(bad.values()):
        print(f"WARNING: a learned model beats the oracle or the noise floor beyond the sampling error: {bad}")
    print(f"wrote {', '.join(rep['files'])}")
    return 0


COMMANDS = (
    Subcommand("train-rnn", "train the dynamical RNN predictors of both subsystems (RNN-DE-MPC)",
               add_train_rnn, run_train_rnn, output="dir"),
    Subcommand("predict-report", "Fig. 9: RNN, FNN, nominal and oracle models against the noise floor",
               add_predict_report, run_predict_report, output="dir"),
)
