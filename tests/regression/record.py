"""Re-record ``recorded_episodes.json`` (deliberately, in the commit that changes behaviour).

    PYTHONPATH=. python tests/regression/record.py

Runs ``episodes.run`` for every shipped preset (``agents.presets.public_presets``) and writes the values with
the commit they were recorded at and the machine's ``floating_point_signature``.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from episodes import SCENARIO, SEED, STEPS, floating_point_signature, run  # noqa: E402


def main() -> int:
    from agents.presets import public_presets

    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=HERE, capture_output=True, text=True).stdout
    data = {"commit": commit.strip(), "scenario": SCENARIO, "seed": SEED, "steps": STEPS,
            "floating_point_signature": floating_point_signature(),
            "policies": {p.name: run(p.name) for p in public_presets()}}
    path = HERE / "recorded_episodes.json"
    path.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    print(f"wrote {path} ({len(data['policies'])} policies, commit {data['commit']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
