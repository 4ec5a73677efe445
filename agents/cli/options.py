"""Shared pieces of the ``quad-formation`` commands: the ``Subcommand`` row, the errors, option groups.

Option groups: ``add_policy_options``, ``add_scenario_options`` (scenario, ``--duration``,
``--set KEY=VALUE``), ``add_progress_option``; ``scenario_overrides(args)`` and
``policy_kwargs(args)`` turn them into ``make_config`` / constructor keywords;
``checked_setup(args)`` checks a whole policy + scenario setup before anything runs.
"""

from __future__ import annotations

import argparse
import importlib.util
import inspect
import json
import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class Subcommand:
    """One subcommand: ``add_arguments(parser)`` declares its options, ``run(args) -> exit code``.

    ``output``: what ``--out`` names, checked before ``run`` starts: ``"dir"`` (a folder; the run
    records ``manifest.json`` there), ``"file"`` (a file; ``suffixes`` the allowed endings) or
    ``""`` (no ``--out``). ``needs``: ``(module, extra)`` pairs the command cannot run without.
    ``stem(args)``: the name of the run's manifest, ``<stem>_manifest.json`` (default: the command name)."""

    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]
    output: str = ""
    suffixes: tuple[str, ...] = ()
    needs: tuple[tuple[str, str], ...] = ()
    stem: Callable[[argparse.Namespace], str] | None = None


class UsageError(ValueError):
    """A bad argument found after parsing; one line on stderr, exit code 2."""


class LoadError(RuntimeError):
    """A registered policy whose module or class cannot be loaded, or a missing extra; exit code 1."""


class OneLineParser(argparse.ArgumentParser):
    """argparse with one-line errors (``prog: error: message; see prog --help``), exit code 2."""

    def error(self, message: str) -> None:
        self.exit(2, f"{self.prog}: error: {message}; see {self.prog} --help\n")


def require_extra(module: str, extra: str, what: str) -> None:
    """``LoadError`` naming the ``pip install`` to run when ``module`` is not installed."""
    if importlib.util.find_spec(module) is None:
        raise LoadError(f"{what} needs the {module!r} package: pip install 'quad-formation[{extra}]'")


def check_output(path: Path, kind: str, suffixes: tuple[str, ...] = (), option: str = "--out") -> None:
    """``UsageError`` unless ``path`` can be written as a folder (``kind="dir"``) or a file: the
    wrong kind, a bad suffix, or a location where nothing can be created. Creates nothing: it
    writes and removes a probe file in the nearest existing folder."""
    if kind == "dir" and path.exists() and not path.is_dir():
        raise UsageError(f"{option} {path} is an existing file, not a folder; give a folder name")
    if kind == "file":
        if path.is_dir():
            raise UsageError(f"{option} {path} is a folder; give a file name")
        if suffixes and path.suffix.lower() not in suffixes:
            raise UsageError(f"{option} must end in {' or '.join(suffixes)}, got {path.name!r}")
    folder = path if kind == "dir" else path.parent
    anchor = folder.absolute()
    while not anchor.exists():
        anchor = anchor.parent
    if not anchor.is_dir():
        raise UsageError(f"{option} {path}: {anchor} is a file, so no folder can be made below it")
    try:
        fd, probe = tempfile.mkstemp(prefix=".quad-formation-probe-", dir=anchor)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise UsageError(f"{option} {path}: cannot write in {anchor} ({e.strerror or e})") from None
    if kind == "file" and path.exists() and not os.access(path, os.W_OK):
        raise UsageError(f"{option} {path}: the existing file is not writable")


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
    """``--policy`` (a policy spec) and ``--policy-arg KEY=VALUE``."""
    from agents.presets import public_presets

    p.add_argument("--policy", default=default, metavar="SPEC",
                   help=f"policy to run: a preset ({', '.join(x.name for x in public_presets())}; see "
                        f"'quad-formation policies'), package.module:attr, an installed entry point or "
                        f"sb3:PATH.zip (default: {default})")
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


def add_executor_options(p: argparse.ArgumentParser) -> None:
    """``--workers``, ``--ray``, ``--ray-address`` and ``--resume`` / ``--no-resume`` (``agents.lab.executors``)."""
    from agents.lab.executors import default_workers

    p.add_argument("--workers", type=positive_int, default=None, metavar="N",
                   help=f"local worker processes, one episode each at a time (default: the number of cores, "
                        f"{default_workers()} here; 1 runs in this process); results do not depend on it")
    p.add_argument("--ray", action="store_true",
                   help="run the episodes as Ray tasks on a local Ray instance (--workers CPUs; needs "
                        "pip install 'quad-formation[ray]')")
    p.add_argument("--ray-address", default=None, metavar="ADDRESS",
                   help="run the episodes on an existing Ray cluster (e.g. auto, ray://head:10001); implies --ray")
    p.add_argument("--resume", action=argparse.BooleanOptionalAction, default=True,
                   help="reuse the episodes already written in the output folder whose settings match "
                        "(default; --no-resume flies every episode again)")


def executor_from_args(args: argparse.Namespace):
    """The executor the ``add_executor_options`` ask for; a missing Ray is a ``LoadError`` naming the extra."""
    from agents.lab.executors import MissingExtraError, make_executor

    try:
        return make_executor(args.workers, ray=args.ray, ray_address=args.ray_address)
    except MissingExtraError as e:
        raise LoadError(str(e)) from None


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
    """Constructor keywords from ``--policy-arg``; checks the policy spec and the keyword names."""
    from agents.presets import PolicySpecError, resolve

    try:
        spec = resolve(args.policy)
        factory = spec.factory()
    except (PolicySpecError, ValueError) as e:
        raise UsageError(str(e)) from None
    except (ImportError, AttributeError) as e:
        raise LoadError(f"policy {args.policy!r} ({spec.target}) cannot be loaded: {e}") from e
    kwargs = dict(args.policy_arg)
    valid = policy_arg_names(factory) if isinstance(factory, type) else None
    unknown = [] if valid is None else sorted(set(kwargs) - set(valid))
    if unknown:
        raise UsageError(f"policy {args.policy!r} takes no --policy-arg {', '.join(unknown)}; "
                         f"valid: {', '.join(valid) or 'none'}")
    return kwargs


def policy_arg_names(cls: type) -> list[str] | None:
    """Keyword arguments a policy class accepts after the config, following ``**kwargs`` up
    the class hierarchy until a class that takes none, or that names what its ``**kwargs`` take
    (``override_names``, e.g. the MPCs' ``MPCConfig`` fields); None if a class takes arbitrary
    keywords all the way up."""
    names: list[str] = []
    for klass in cls.__mro__:
        init = klass.__dict__.get("__init__")
        if init is None:
            continue
        params = list(inspect.signature(init).parameters.values())[2:]  # self, config
        names += [p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
        if not any(p.kind is p.VAR_KEYWORD for p in params):
            return sorted(set(names))
        if "override_names" in klass.__dict__:
            return sorted({*names, *klass.override_names})
    return None


def checked_setup(args: argparse.Namespace):
    """``(overrides, policy kwargs, Condition)`` for the policy and scenario options, resolved once
    (``agents.lab.episodes.resolve_condition``), with every configuration problem (unknown names or
    fields, invalid values, conflicts with the policy's needs, bad constructor arguments) raised as
    ``UsageError`` before anything runs."""
    from agents.lab.episodes import resolve_condition

    overrides, kwargs = scenario_overrides(args), policy_kwargs(args)
    try:
        condition = resolve_condition(args.policy, args.scenario, overrides, kwargs)
    except (ValueError, TypeError) as e:
        raise UsageError(str(e)) from e
    return overrides, kwargs, condition
