"""Benchmark driver: ``python scripts/benchmark.py SECTION [--json PATH]``.

Sections live in sibling modules ``scripts/bench_<name>.py``, each with
``run(args) -> dict`` (figures: medians of repeats, ratios against a reference
measured in the same run) and ``rows(result) -> list[tuple[str, str]]`` (table
rows); an optional ``add_arguments(parser)`` adds section options. ``all`` runs
every section whose module exists in one go and prints one table (rows prefixed by
the section's name). The JSON file holds the figures (for one section at the top
level, for ``all`` under each section's name) and the machine.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from pathlib import Path

SECTIONS = {"env": "bench_env", "mpc": "bench_mpc", "vector": "bench_vector", "scale": "bench_scale",
            "policy": "bench_policy"}
"""Section name -> module in scripts/."""

HERE = Path(__file__).resolve().parent


def _load(name: str):
    module = SECTIONS[name]
    if not (HERE / f"{module}.py").exists():
        return None
    if str(HERE) not in sys.path:
        sys.path.insert(0, str(HERE))
    return importlib.import_module(module)


def machine() -> dict:
    """What the figures were measured on (these machines are shared: the load matters):
    ``agents.lab.provenance.environment_info``, the same record the studies keep."""
    from agents.lab.provenance import environment_info

    return environment_info()


def print_table(title: str, rows: list[tuple[str, str]]) -> None:
    width = max((len(k) for k, _ in rows), default=10)
    print(f"\n{title}")
    print(f"| {'figure'.ljust(width)} | value |")
    print(f"|{'-' * (width + 2)}|-------|")
    for key, value in rows:
        print(f"| {key.ljust(width)} | {value} |")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("section", choices=[*SECTIONS, "all"], help="what to measure")
    parser.add_argument("--json", type=Path, help="write the figures to this JSON file")
    parser.add_argument("--repeats", type=int, default=7, help="timed repeats (the median is reported)")
    parser.add_argument("--quick", action="store_true", help="fewer steps, for smoke tests")
    names = list(SECTIONS) if "all" in (argv or sys.argv[1:]) else None
    requested = names or [a for a in (argv or sys.argv[1:]) if a in SECTIONS]
    modules = {}
    for name in requested:
        module = _load(name)
        if module is None:
            if names is None:  # asked for explicitly
                parser.error(f"section {name!r} is not available: scripts/{SECTIONS[name]}.py does not exist yet")
            continue
        modules[name] = module
        if hasattr(module, "add_arguments"):
            module.add_arguments(parser)
    args = parser.parse_args(argv)
    results, combined = {}, []
    for name, module in modules.items():
        result = module.run(args)
        results[name] = result
        if args.section == "all":  # one table for all sections, each row prefixed with its section
            combined += [(f"{name}: {key}", value) for key, value in module.rows(result)]
        else:
            print_table(f"## {name} ({SECTIONS[name]}.py)", module.rows(result))
    if args.section == "all":
        print_table(f"## all sections ({', '.join(modules)})", combined)
    skipped = [n for n in SECTIONS if n not in modules]
    if args.section == "all" and skipped:
        print(f"\n(skipped, module not present: {', '.join(skipped)})")
    if args.json:
        payload = {**results[args.section], "section": args.section} if args.section != "all" else {"sections": results}
        payload["machine"] = machine()
        args.json.write_text(json.dumps(payload, indent=2, default=float))
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
