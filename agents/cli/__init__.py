"""The ``quad-formation`` console script (also ``python -m agents.cli``).

``COMMANDS`` is the explicit command table, in help order: one ``Subcommand(name, help,
add_arguments, run)`` row per command, taken from the command-group modules
(``evaluate``: evaluate, generate-data, render; ``rl``: train-rl, rl-benchmark; ``rnn``: train-rnn,
predict-report; ``compare``: compare, sweep, generalize; ``tune``: tune; ``policies``: policies). Nothing
registers itself at import. To add a command, write ``add_arguments(parser)`` (every option with a help text)
and ``run(args) -> exit code`` in a group module, add its row to that module's ``COMMANDS``
and the group to the table below. Shared option groups live in ``agents.cli.options``.

Exit codes: 0 success; 2 bad arguments (argparse errors, unknown policy / scenario /
configuration names, all listing the valid values; an ``--out`` that cannot be written);
1 a run that could not finish (e.g. a registered policy whose module is not available, a
missing optional extra: the message names the ``pip install`` to run). Every error is one
line on stderr, and every check runs before any episode: ``--out`` (a row's ``output``
kind) and the extras a command ``needs`` are checked by ``main`` itself. A command with an
output folder records what it wrote in ``<out>/<stem>_manifest.json`` (``agents.lab.manifest``).
130 / 143: interrupted by SIGINT / SIGTERM (``agents.lab.interrupts``): one line on stderr names the
finished episodes kept and the command that resumes.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path

from agents.lab import interrupts, manifest

from . import compare, evaluate, policies, rl, rnn, tune
from .options import LoadError, OneLineParser, Subcommand, UsageError, check_output, parse_seeds, require_extra

__all__ = ["COMMANDS", "LoadError", "Subcommand", "UsageError", "build_parser", "main", "parse_seeds"]

COMMANDS: tuple[Subcommand, ...] = (*evaluate.COMMANDS, *rl.COMMANDS, *rnn.COMMANDS, *compare.COMMANDS,
                                    *tune.COMMANDS, *policies.COMMANDS)
"""The subcommands of ``quad-formation``, in help order."""


def build_parser(commands: Sequence[Subcommand] | None = None) -> argparse.ArgumentParser:
    """The top-level parser with one subparser per row of ``commands`` (default: ``COMMANDS``)."""
    parser = OneLineParser(
        prog="quad-formation",
        description="Multi-quadrotor formation flight: evaluate controllers, generate training data, render episodes.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True, parser_class=OneLineParser)
    for cmd in COMMANDS if commands is None else commands:
        description = (cmd.help[:1].upper() + cmd.help[1:] + ".").replace("%%", "%")  # help is %-formatted
        p = sub.add_parser(cmd.name, help=cmd.help, description=description)
        cmd.add_arguments(p)
        p.set_defaults(_cmd=cmd, _parser=p)
    return parser


def main(argv: Sequence[str] | None = None, commands: Sequence[Subcommand] | None = None) -> int:
    """Parse ``argv`` (default: ``sys.argv[1:]``), run the subcommand, return its exit code.

    SIGINT and SIGTERM at any moment stop it through ``agents.lab.interrupts.guard``: workers stopped,
    finished episodes kept, one line naming them and the command that resumes, exit code 130 / 143.
    Called without ``argv`` (the console script, which exits next) a signal after the command exits quietly."""
    words = list(sys.argv[1:] if argv is None else argv)
    name = "quad-formation" + (f" {words[0]}" if words and not words[0].startswith("-") else "")
    return interrupts.guard(name, shlex.join(["quad-formation", *words]), lambda: _main(words, commands),
                            exiting=argv is None)


def _main(argv: list[str], commands: Sequence[Subcommand] | None) -> int:
    with warnings.catch_warnings():  # restores showwarning after the command
        warnings.showwarning = _warning_line
        return _run_command(argv, commands)


def _warning_line(message, category, filename, lineno, file=None, line=None) -> None:
    """A warning (e.g. a deprecated policy name) as one line on stderr."""
    print(f"quad-formation: warning: {_one_line(message) if isinstance(message, Warning) else message}",
          file=sys.stderr)


def _run_command(argv: list[str], commands: Sequence[Subcommand] | None) -> int:
    parser = build_parser(commands)
    args = parser.parse_args(argv)
    args._command_line = shlex.join(["quad-formation", *argv])
    cmd: Subcommand = args._cmd
    out = getattr(args, "out", None) if cmd.output else None
    try:
        for module, extra in cmd.needs:
            require_extra(module, extra, f"quad-formation {cmd.name}")
        if out is not None:
            check_output(Path(out), cmd.output, cmd.suffixes)
        before = manifest.snapshot(Path(out)) if cmd.output == "dir" else None
        code = cmd.run(args)
    except UsageError as e:
        args._parser.exit(2, f"{args._parser.prog}: error: {_one_line(e)}\n")
    except (LoadError, RuntimeError) as e:
        print(f"quad-formation {args.command}: error: {_one_line(e)}", file=sys.stderr)
        return 1
    if before is not None:
        manifest.record_run(Path(out), before, args._command_line, cmd.stem(args) if cmd.stem else cmd.name)
    return code


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split())
