"""The ``quad-formation`` console script (also ``python -m agents.cli``).

``COMMANDS`` is the explicit command table, in help order: one ``Subcommand(name, help,
add_arguments, run)`` row per command, taken from the command-group modules
(``evaluate``: evaluate, generate-data, render; ``rl``: train-rl; ``rnn``: train-rnn,
predict-report; ``compare``: compare, sweep, generalize). Nothing registers itself at
import. To add a command, write ``add_arguments(parser)`` (every option with a help text)
and ``run(args) -> exit code`` in a group module, add its row to that module's ``COMMANDS``
and the group to the table below. Shared option groups live in ``agents.cli.options``.

Exit codes: 0 success; 2 bad arguments (argparse errors, unknown policy / scenario /
configuration names, all listing the valid values); 1 a run that could not finish
(e.g. a registered policy whose module is not available).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from . import compare, evaluate, rl, rnn
from .options import LoadError, Subcommand, UsageError, parse_seeds

__all__ = ["COMMANDS", "LoadError", "Subcommand", "UsageError", "build_parser", "main", "parse_seeds"]

COMMANDS: tuple[Subcommand, ...] = (*evaluate.COMMANDS, *rl.COMMANDS, *rnn.COMMANDS, *compare.COMMANDS)
"""The subcommands of ``quad-formation``, in help order."""


def build_parser(commands: Sequence[Subcommand] | None = None) -> argparse.ArgumentParser:
    """The top-level parser with one subparser per row of ``commands`` (default: ``COMMANDS``)."""
    parser = argparse.ArgumentParser(
        prog="quad-formation",
        description="Multi-quadrotor formation flight: evaluate controllers, generate training data, render episodes.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for cmd in COMMANDS if commands is None else commands:
        p = sub.add_parser(cmd.name, help=cmd.help, description=cmd.help[:1].upper() + cmd.help[1:] + ".")
        cmd.add_arguments(p)
        p.set_defaults(_run=cmd.run, _parser=p)
    return parser


def main(argv: Sequence[str] | None = None, commands: Sequence[Subcommand] | None = None) -> int:
    """Parse ``argv`` (default: ``sys.argv[1:]``), run the subcommand, return its exit code."""
    parser = build_parser(commands)
    args = parser.parse_args(argv)
    try:
        return args._run(args)
    except UsageError as e:
        args._parser.error(str(e))  # prints the usage and the message, exits with code 2
    except (LoadError, RuntimeError) as e:
        print(f"quad-formation {args.command}: error: {e}", file=sys.stderr)
        return 1
    return 1
