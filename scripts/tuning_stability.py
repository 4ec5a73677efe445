"""Stability of the tuning protocol: the tuned presets of two studies on other tuning seeds, flown on the
evaluation seeds.

    python scripts/tuning_stability.py --studies results/tune/s100-119 results/tune/s120-139 \
        --presets pid,mpc,rnn_mpc --seeds 0-9 --workers 2 --out results/tuning_stability.json

For each preset it flies, on the same evaluation seeds (common random numbers), the preset as it resolves
now and the tuned preset file ``<policy>@<scenario>_tuned.json`` of each study folder (a study that kept the
preset has no better trial: its file holds the preset's own values). It prints each one's mean IAE and Table 2
violations (share of the rate samples), the paired IAE ratio to the preset with its 95 % t interval, and the
paired difference between the two studies' tuned presets with its 95 % t interval: the protocol is stable for
a preset when that interval holds 0 (the studies' results differ by less than the half-width). Per-seed
values go to ``--out`` as JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
from scipy import stats

from agents.cli.options import parse_seeds
from agents.lab.evaluation import evaluate
from agents.lab.executors import make_executor
from agents.lab.files import run_stem


def _per_seed(result) -> dict[str, dict[int, float]]:
    return {"iae": {e.seed: float(e.metrics["iae"]) for e in result.episodes},
            "violations": {e.seed: float(e.metrics["violations"]) for e in result.episodes},
            "rate_samples": {e.seed: float(e.metrics["rate_samples"]) for e in result.episodes}}


def _interval(values: np.ndarray) -> tuple[float, float]:
    """Mean and 95 % t half-width."""
    half = stats.t.ppf(0.975, values.size - 1) * values.std(ddof=1) / math.sqrt(values.size) if values.size > 1 \
        else math.nan
    return float(values.mean()), float(half)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--studies", nargs=2, type=Path, required=True, metavar="DIR", help="two tune --out folders")
    ap.add_argument("--presets", default="pid,mpc,rnn_mpc", help="comma-separated preset names")
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--seeds", type=parse_seeds, default=list(range(10)), help="evaluation seeds (default 0-9)")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--out", type=Path, default=None, help="JSON of the per-seed values")
    args = ap.parse_args()
    report: dict = {"seeds": list(args.seeds), "studies": [str(s) for s in args.studies], "presets": {},
                    "command": " ".join(["python scripts/tuning_stability.py", *sys.argv[1:]])}
    with make_executor(args.workers) as executor:
        for preset in args.presets.split(","):
            rows = {"preset": evaluate(preset, args.scenario, args.seeds, record=False, executor=executor)}
            for i, folder in enumerate(args.studies):
                tuned = folder / f"{run_stem(preset, args.scenario)}_tuned.json"
                if not tuned.is_file():
                    raise SystemExit(f"{tuned}: no tuned preset (run the study first)")
                rows[f"study {i + 1}"] = evaluate(str(tuned), args.scenario, args.seeds, record=False,
                                                  executor=executor)
            data = {k: _per_seed(v) for k, v in rows.items()}
            base = np.array([data["preset"]["iae"][s] for s in args.seeds])
            print(f"\n{preset} on {args.scenario!r}, seeds {args.seeds[0]}-{args.seeds[-1]}")
            for name, d in data.items():
                iae = np.array([d["iae"][s] for s in args.seeds])
                share = sum(d["violations"].values()) / sum(d["rate_samples"].values())
                ratio, half = _interval(iae / base)
                print(f"  {name:8s} IAE {iae.mean():.4f}  violations {100 * share:.2f} %  "
                      f"ratio to the preset {ratio:.4f} +- {half:.4f}")
            diff = np.array([data["study 1"]["iae"][s] - data["study 2"]["iae"][s] for s in args.seeds])
            mean, half = _interval(diff)
            verdict = "stable" if abs(mean) <= half else "NOT stable"
            print(f"  study 1 - study 2: IAE {mean:+.4f} +- {half:.4f} (95 % paired t): {verdict}")
            report["presets"][preset] = {"per_seed": data, "difference": {"mean": mean, "half_width": half,
                                                                          "stable": abs(mean) <= half}}
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(report, indent=1))
        print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
