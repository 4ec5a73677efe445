"""Shared pieces of the ``quad-formation`` commands: the ``Subcommand`` row, the errors, option groups.

Option groups: ``add_policy_options``, ``add_scenario_options`` (scenario, ``--duration``,
``--set KEY=VALUE``), ``add_progress_option``; ``scenario_overrides(args)`` and
``policy_kwargs(args)`` turn them into ``make_config`` / constructor keywords;
``checked_setup(args)`` checks a whole policy + scenario setup before anything runs.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Subcommand:
    """One subcommand: ``add_arguments(parser)`` declares its options, ``run(args) -> exit code``."""

    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


class UsageError(ValueError):
    """A bad argument found after parsing; reported with the subcommand's usage, exit code 2."""


class LoadError(RuntimeError):
    """A registered policy whose module or class cannot be loaded; exit code 1."""


def parse_seeds(text: str) -> list[int]:
    """``"0-9"``, ``"0,3,5"``, ``"7"`` or mixes like ``"0-2,10"`` -> list of ints."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            part = part.strip()
            if "-" in part[1:]:
                lo, hi = part.split("-", 1) if not part.startswith("-") else (part, "")
                a, b = int(lo), int(hi)
                if b < a:
                    raise ValueError
                seeds.extend(range(a, b + 1))
            elif part:
                seeds.append(int(part))
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid seeds {text!r}; use e.g. 0-9, 0,3,5 or 7") from None
    if not seeds or min(seeds) < 0:
        raise argparse.ArgumentTypeError(f"invalid seeds {text!r}; need at least one non-negative integer")
    return seeds


def _positive(cast: type) -> Callable[[str], Any]:
    """An argparse type: ``cast(text)`` that must be > 0."""

    def parse(text: str):
        try:
            value = cast(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not {'an integer' if cast is int else 'a number'}: {text!r}") from None
        if not value > 0:
            raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
        return value

    parse.__name__ = cast.__name__
    return parse


positive_float = _positive(float)
positive_int = _positive(int)


def key_value(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` with VALUE read as JSON when it parses (numbers, true/false, lists), else a string."""
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    key, raw = text.split("=", 1)
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    return key.strip(), value


def add_policy_options(p: argparse.ArgumentParser, default: str = "pid") -> None:
    """``--policy`` (a registry name) and ``--policy-arg KEY=VALUE``."""
    from agents.base import POLICIES

    p.add_argument("--policy", default=default, metavar="NAME",
                   help=f"policy to run, one of: {', '.join(sorted(POLICIES))} (default: {default})")
    p.add_argument("--policy-arg", action="append", type=key_value, default=[], metavar="KEY=VALUE",
                   help="keyword argument of the policy constructor, repeatable; VALUE is read as JSON when it "
                        "parses (e.g. --policy-arg gains=tuned)")


def add_scenario_options(p: argparse.ArgumentParser) -> None:
    """``--scenario``, ``--duration`` and ``--set KEY=VALUE``."""
    from quad_formation_env.config import SCENARIOS

    p.add_argument("--scenario", default="paper", metavar="NAME",
                   help=f"scenario preset, one of: {', '.join(sorted(SCENARIOS))} (default: paper)")
    p.add_argument("--duration", type=positive_float, default=None, metavar="SECONDS",
                   help="episode length in seconds (overrides the scenario's duration_s; the paper's is 50)")
    p.add_argument("--set", action="append", type=key_value, default=[], metavar="KEY=VALUE", dest="overrides",
                   help="any other EnvConfig field, repeatable, VALUE read as JSON when it parses "
                        "(e.g. --set control_hz=10 --set initial_position_std_m=0)")


def add_progress_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quiet", action="store_true", help="no progress bars (they go to stderr)")


def scenario_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """``make_config`` keywords from ``--set`` and ``--duration``; checks the scenario name."""
    from quad_formation_env.config import SCENARIOS

    if args.scenario not in SCENARIOS:
        raise UsageError(f"unknown scenario {args.scenario!r}; valid: {', '.join(sorted(SCENARIOS))}")
    out = dict(args.overrides)
    if args.duration is not None:
        out["duration_s"] = args.duration
    return out


def policy_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    """Constructor keywords from ``--policy-arg``; checks the policy name and that it loads."""
    from agents.base import POLICIES, policy_class

    if args.policy not in POLICIES:
        raise UsageError(f"unknown policy {args.policy!r}; valid: {', '.join(sorted(POLICIES))}")
    try:
        policy_class(args.policy)
    except (ImportError, AttributeError) as e:
        raise LoadError(f"policy {args.policy!r} ({POLICIES[args.policy]}) cannot be loaded: {e}") from e
    return dict(args.policy_arg)


def checked_setup(args: argparse.Namespace):
    """``(overrides, policy kwargs, env config)`` for the policy and scenario options, with every
    configuration problem (unknown names or fields, invalid values, conflicts with the policy's
    needs, bad constructor arguments) raised as ``UsageError`` before anything runs."""
    from agents.lab.evaluation import build_config, resolve_policy

    overrides, kwargs = scenario_overrides(args), policy_kwargs(args)
    _, factory, env_overrides = resolve_policy(args.policy)
    try:
        config = build_config(args.scenario, overrides, dict(env_overrides(**kwargs)))
        factory(config.public(), **kwargs)
    except (ValueError, TypeError) as e:
        raise UsageError(str(e)) from e
    return overrides, kwargs, config
