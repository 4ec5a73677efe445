"""The full-budget decision of a trained family's tuning study (PPO): retrain the best trial's hyperparameters on
the preset's own training recipe, fly the result and the shipped policy on the study's tuning seeds, and record
the verdict in the tuned file.

    python scripts/retrain_tuned.py results/tune/ppo@paper_tuned.json --steps 6000000 --pretrain-steps 100000 \
        --seed 1000 --out results/tune/ppo-full

A study's trials train on a reduced budget (``quad-formation tune --train-steps``), so its best trial only says
which hyperparameters to try on the full one. This script trains them (``quad-formation train-rl``; a finished
run in ``--out`` is reused), then applies the tables' rule to both policies on the same seeds (least mean IAE,
Table 2 violations at most 5 % of the rate samples, no crash) and writes ``full_budget`` into the tuned file:
``{steps, seed, pretrain_steps, run, value, shipped_value, violation_share, adopted, command}``. When adopted it
prints the copy that makes the retrained weights the preset's shipped ones (``agents.presets.Tuning`` then
reports the preset as tuned).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from agents.cli import main as cli_main
from agents.lab.evaluation import evaluate
from agents.lab.executors import make_executor
from agents.lab.tuning import score


def _fly(policy: str, kwargs: dict, record: dict, executor) -> dict:
    """The tables' rule on the record's seeds (``agents.lab.tuning.score``: value, violation share, feasible)."""
    result = evaluate(policy, record["scenario"], record["seeds"], dict(record["overrides"]), record=False,
                      policy_kwargs=kwargs, executor=executor)
    out = score(result.episodes)
    out["feasible"] = out["feasible"] and len(result.episodes) == len(record["seeds"])  # none failed
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("tuned", type=Path, help="the study's <policy>@<scenario>_tuned.json (a trained family's)")
    ap.add_argument("--steps", type=int, required=True, help="the preset's full training budget [agent-steps]")
    ap.add_argument("--pretrain-steps", type=int, default=None, help="behaviour-cloning warm start, as the preset's")
    ap.add_argument("--seed", type=int, default=0, help="training seed, as the preset's")
    ap.add_argument("--out", type=Path, required=True, help="the training run's folder")
    ap.add_argument("--workers", type=int, default=None)
    args = ap.parse_args(argv)
    record = json.loads(args.tuned.read_text())
    if "training" not in record:
        print(f"{args.tuned}: not a trained family's tuned file (no 'training' entry)", file=sys.stderr)
        return 2
    training = record["training"]
    hp = [f"{k}={json.dumps(v)}" for k, v in training["hyperparams"].items()]
    train = ["train-rl", "--algo", training["algorithm"], "--scenario", record["scenario"], "--steps",
             str(args.steps), "--seed", str(args.seed), "--eval-every", "0", "--final-eval-seeds", "0",
             "--out", str(args.out), "--quiet",
             *(["--pretrain-steps", str(args.pretrain_steps)] if args.pretrain_steps is not None else []),
             "--hyperparams", *hp]
    code = cli_main(train)
    if code != 0:
        return code
    run = json.loads((args.out / "run.json").read_text())
    weights = str((args.out / run["weights"]).resolve())
    with make_executor(args.workers) as executor:
        new = _fly(record["base"], {"weights": weights}, record, executor)
        old = _fly(record["base"], {}, record, executor)
    value, share, shipped, shipped_share = new["value"], new["violation_share"], old["value"], old["violation_share"]
    adopted = new["feasible"] and value < shipped
    record["full_budget"] = {"steps": args.steps, "seed": args.seed, "pretrain_steps": args.pretrain_steps,
                             "run": str(args.out), "value": value, "shipped_value": shipped,
                             "violation_share": share, "shipped_violation_share": shipped_share,
                             "adopted": adopted, "command": " ".join(["python scripts/retrain_tuned.py",
                                                                      *(argv if argv is not None else sys.argv[1:])])}
    args.tuned.write_text(json.dumps(record, indent=1))
    print(f"{record['base']} retrained on {args.steps} agent-steps: IAE {value:.4f} ({100 * share:.1f} % violations) "
          f"vs the shipped {shipped:.4f} ({100 * shipped_share:.1f} %) on seeds {record['seeds'][0]}-"
          f"{record['seeds'][-1]}: {'adopted' if adopted else 'kept'}; wrote {args.tuned}")
    if adopted:
        print(f"ship it: cp {weights}.safetensors {weights}.json into agents/weights/ under the preset's weight "
              f"name, and {args.tuned} to agents/tuned/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
