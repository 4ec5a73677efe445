"""Your own policy in the main comparison: `examples/my_policy.py` beside the PID and the MPC, same disturbances.

    python examples/own_policy.py                   # 2 seeds x 10 s into results/own_policy
    python examples/own_policy.py --seeds 0-9 --duration 50

The policy is named by its module path (`my_policy:PDPolicy`), so worker processes and Ray import it
themselves: the folder holding the module goes on PYTHONPATH.
"""

import argparse
import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(HERE), os.environ.get("PYTHONPATH")]))
sys.path.insert(0, str(HERE))

from agents import cli  # noqa: E402

if __name__ == "__main__":  # worker processes import this module: they must not run the study again
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0,1")
    parser.add_argument("--duration", default="10")
    parser.add_argument("--out", default="results/own_policy")
    args = parser.parse_args()
    sys.exit(cli.main(["compare", "--policies", "my_policy:PDPolicy,pid,mpc", "--seeds", args.seeds,
                       "--duration", args.duration, "--no-plots", "--out", args.out, "--quiet"]))
