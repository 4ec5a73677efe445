"""Closed-loop check of the identified RNN: MPC, RNN-DE-MPC (online law off / on), oracle MPC.

The closed-loop table of the design notes (what the RNN learns) comes from::

    python scripts/rnn_closed_loop.py --seeds 0-9 --scales 0,1,2 --identify 0,2 --out results/rnn_closed_loop.json

For every plant-effects scale k (``PlantEffects.paper().scaled(k)``) it flies, on the same seeds and
disturbance realizations, the conventional MPC, RNN-DE-MPC with the shipped RNN (law off and on),
the harness-only oracle MPC (``agents.lab.oracle``) and, for the scales in ``--identify``, RNN-DE-MPC
with an RNN identified on that plant (``rnn_mpc_identified``, ``agents.lab.identified``: the shipped
recipe run on data generated with those effects; cached). It prints IAE (mean +- std), violations,
and the paired ratio to the MPC with a 95 % t interval, and writes the per-seed values as JSON.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from agents.cli.options import parse_seeds
from agents.lab.compare import effects_overrides
from agents.lab.evaluation import evaluate
from agents.presets import resolve
from agents.rnn import AdaptConfig


def rnn_factory(adapt: bool, weights_dir: Path | None = None, name: str = "rnn_mpc"):
    """A policy factory for ``evaluate``: RNN-DE-MPC with the given weights and online-law switch."""
    rnn_mpc = resolve("rnn_mpc")

    def make(config, **kw):
        return rnn_mpc(config, weights_dir=weights_dir, adapt=adapt, adapt_config=AdaptConfig(), **kw)

    make.env_overrides, make.name = rnn_mpc.env_overrides, name
    return make


def paired(rows: dict, ref: str, name: str) -> str:
    """``ratio [lo, hi]`` of ``name`` over ``ref``, paired by seed, 95 % t interval."""
    from scipy import stats

    ratio = np.asarray(rows[name]["iae"]) / np.asarray(rows[ref]["iae"])
    if len(ratio) < 2:
        return f"{ratio.mean():.3f}"
    half = stats.t.ppf(0.975, len(ratio) - 1) * ratio.std(ddof=1) / math.sqrt(len(ratio))
    return f"{ratio.mean():.3f} [{ratio.mean() - half:.3f}, {ratio.mean() + half:.3f}]"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=parse_seeds, default=list(range(10)))
    p.add_argument("--scales", type=lambda t: [float(x) for x in t.split(",")], default=[0.0, 1.0, 2.0])
    p.add_argument("--identify", type=lambda t: [float(x) for x in t.split(",") if x], default=[])
    p.add_argument("--duration", type=float, default=50.0)
    p.add_argument("--out", type=Path, default=Path("results/rnn_closed_loop.json"))
    args = p.parse_args(argv)
    results: dict[str, dict] = {}
    for k in args.scales:
        specs = {"mpc": "mpc", "rnn_mpc (law off)": rnn_factory(False), "rnn_mpc (law on)": rnn_factory(True),
                 "oracle_mpc": "oracle_mpc"}
        if k in args.identify:
            specs["rnn_mpc (identified at this k)"] = "rnn_mpc_identified"
        rows = {}
        for name, spec in specs.items():
            r = evaluate(spec, "paper", args.seeds, {**effects_overrides(k), "duration_s": args.duration},
                         record=False)
            rows[name] = {"iae": r.metric("iae").tolist(), "violations": r.metric("violations").tolist()}
            iae = r.metric("iae")
            std = iae.std(ddof=1) if len(iae) > 1 else 0.0
            print(f"k={k:g} {name:32s} IAE {iae.mean():.3f} +- {std:.3f}  violations "
                  f"{r.metric('violations').mean():.0f}  / MPC {paired(rows, 'mpc', name)}", flush=True)
        results[f"k={k:g}"] = rows
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"seeds": args.seeds, "duration_s": args.duration, "results": results}, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
