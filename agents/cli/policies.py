"""``quad-formation policies``: every preset with its loops and rates, and what it needs installed.

One row per preset of ``agents.presets.PRESETS`` (the harness-only reference rows with
``--all``), then the other spec forms a policy option takes. ``--json`` prints the same as JSON.
"""

from __future__ import annotations

import argparse
import importlib.util
import json

from .options import Subcommand


def _add(p: argparse.ArgumentParser) -> None:
    p.add_argument("--all", action="store_true", help="also the harness-only reference rows (they see the plant)")
    p.add_argument("--json", action="store_true", help="print the table as JSON")


def rows(include_harness: bool = False) -> list[dict[str, str]]:
    """``{name, label, loops, summary, needs}`` per preset, in table order."""
    from agents.presets import PRESETS, resolve

    out = []
    for p in PRESETS.values():
        if p.harness_only and not include_harness:
            continue
        missing = [m for m in p.requires if importlib.util.find_spec(m) is None]
        needs = ", ".join(f"{m} ({'missing' if m in missing else 'installed'})" for m in p.requires) or "-"
        try:
            loops = resolve(p.name).loops()
        except Exception as e:  # noqa: BLE001 -- a preset whose module is not there still gets its row
            loops = f"cannot be loaded: {type(e).__name__}"
        out.append({"name": p.name, "label": p.label, "loops": loops, "summary": p.summary, "needs": needs,
                    "harness_only": p.harness_only})
    return out


def _run(args: argparse.Namespace) -> int:
    from agents.presets import DEPRECATED

    table = rows(args.all)
    if args.json:
        print(json.dumps({"presets": table, "deprecated": DEPRECATED}, indent=1))
        return 0
    print("| name | loops (rates) | what it is | needs |")
    print("|---|---|---|---|")
    for r in table:
        print(f"| `{r['name']}` | {r['loops']} | {r['summary']} | {r['needs']} |")
    print("\nAny policy option also takes package.module:attr (a Policy class or a factory (public_config, **kwargs)), "
          "an entry point of the group quad_formation.policies, or sb3:PATH.zip (a stable-baselines3 model).")
    print("Deprecated names (until the next minor version): "
          + ", ".join(f"{old} -> {new}" for old, new in DEPRECATED.items()))
    return 0


COMMANDS = (Subcommand("policies", "list the policy presets: loops, rates and what each needs installed", _add, _run),)
