"""Regenerate the MPC weight-robustness sweep: IAE over q_velocity x rho on seeds 100-104.

    python scripts/sweep_mpc_weights.py [--policy mpc] [--terminal-scales default,0] [--seeds 100-104]
                                        [--out results/weight_sweep]

writes ``weight_sweep.json`` and ``weight_sweep_table.md`` into ``--out`` and prints the table
(``agents.lab.weight_sweep``). A setting whose mean IAE exceeds 2x the best of its terminal scale
is marked diverged. The default (2 terminal scales x 12 settings x 5 seeds) is 120 MPC episodes;
run it under ``nice``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from agents.cli.options import parse_seeds
from agents.lab.weight_sweep import Q_VELOCITIES, RHOS, SEEDS, weight_sweep, weight_table


def _floats(text: str) -> list[float]:
    return [float(t) for t in text.split(",") if t.strip()]


def _scales(text: str) -> list[float | None]:
    return [None if t.strip() == "default" else float(t) for t in text.split(",") if t.strip()]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", default="mpc", help="registry name of an MPC (default: mpc)")
    p.add_argument("--q-velocities", type=_floats, default=list(Q_VELOCITIES), metavar="A,B,...")
    p.add_argument("--rhos", type=_floats, default=list(RHOS), metavar="A,B,...")
    p.add_argument("--terminal-scales", type=_scales, default=[None, 0.0], metavar="default,0",
                   help="terminal cost scales ('default': the policy's own); default: default,0")
    p.add_argument("--seeds", type=parse_seeds, default=list(SEEDS), metavar="SEEDS")
    p.add_argument("--duration", type=float, default=None, metavar="SECONDS", help="episode length (default 50)")
    p.add_argument("--out", type=Path, default=Path("results/weight_sweep"))
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args(argv)
    overrides = {} if args.duration is None else {"duration_s": args.duration}
    data = weight_sweep(args.policy, args.q_velocities, args.rhos, args.seeds, args.terminal_scales,
                        overrides=overrides, progress=not args.quiet)
    data["command_line"] = " ".join(["python scripts/sweep_mpc_weights.py", *sys.argv[1:]]) if argv is None else \
        " ".join(["python scripts/sweep_mpc_weights.py", *argv])
    table = weight_table(data)
    print(table)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "weight_sweep.json").write_text(json.dumps(data, indent=1, sort_keys=True))
    (args.out / "weight_sweep_table.md").write_text(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
