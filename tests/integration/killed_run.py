"""Runs ``quad-formation <args>`` and SIGKILLs its whole process group (the run and its
workers, no clean-up) right after the N-th episode is saved: a kill mid-run at a known point.

Usage: ``python tests/integration/killed_run.py N <quad-formation arguments>``."""

from __future__ import annotations

import os
import signal
import sys

from agents import cli
from agents.lab.episodes import EpisodeStore

_save = EpisodeStore.save
_saved = 0


def _save_then_maybe_die(self, task, result) -> None:
    global _saved
    _save(self, task, result)
    _saved += 1
    if _saved == int(sys.argv[1]):
        os.killpg(0, signal.SIGKILL)


if __name__ == "__main__":
    EpisodeStore.save = _save_then_maybe_die
    sys.exit(cli.main(sys.argv[2:]))
