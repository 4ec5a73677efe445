"""Interrupts: SIGINT (Ctrl-C) and SIGTERM stop every command the same way, losing no finished episode.

``guard(name, command_line, run)`` (``agents.cli.main`` runs every subcommand in it) turns both
signals into ``Interrupted``, a ``KeyboardInterrupt`` carrying the signal number. When one
arrives it stops every worker process and the helpers ``multiprocessing`` started
(``stop_children``), prints one line on stderr naming the finished episodes kept and the
command that resumes, and returns 130 (SIGINT) or 143 (SIGTERM). A second signal kills the
workers and exits at once.

Where a signal must not cut in (a result received from a worker but not yet written, an episode
being written), the code runs in ``deferred()``: a signal arriving there is raised at the next
``check()`` (a safe point) or when the block ends, and ``wakeup_fd()`` becomes readable so
that a blocking ``wait`` returns to its safe point at once. ``allowed()`` inside such a block
raises at once again (an episode flown in this process); ``run_tasks`` hands an executor's
outcomes over that way. ``KEPT`` holds the finished episodes on disk per store folder, which
``run_episodes`` and ``datagen.generate`` keep up to date. Outside ``guard`` (library use)
nothing is installed: these blocks cost nothing and Ctrl-C is Python's ``KeyboardInterrupt``.
"""

from __future__ import annotations

import contextlib
import os
import shlex
import signal
import sys
import threading
import time
import weakref
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

SIGNALS = (signal.SIGINT, signal.SIGTERM)
"""The signals that stop a command; exit code 128 + the signal number."""


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived (``signum``)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)


@dataclass
class _State:
    installed: bool = False
    signum: int | None = None
    raised: bool = False
    defer: int = 0
    wake: tuple[int, int] | None = None
    name: str = "quad-formation"
    command_line: str = "quad-formation"
    reported: bool = False


_S = _State()


class Kept:
    """The finished episodes on disk, per store folder: what an interrupted run leaves for its resume."""

    def __init__(self) -> None:
        self._names: dict[str, set[str]] = {}

    def watch(self, folder: str | Path) -> None:
        """Count ``folder`` in (a store of this run), even with no episode in it yet."""
        self._names.setdefault(str(folder), set())

    def add(self, folder: str | Path, name: str) -> None:
        self._names.setdefault(str(folder), set()).add(name)

    def discard(self, folder: str | Path, name: str) -> None:
        self._names.get(str(folder), set()).discard(name)

    def count(self) -> int:
        return sum(len(v) for v in self._names.values())

    def folders(self) -> list[str]:
        return list(self._names)

    def clear(self) -> None:
        self._names.clear()


KEPT = Kept()


def interrupted() -> bool:
    """Whether a signal arrived in the running ``guard``."""
    return _S.signum is not None


def pending() -> bool:
    """Whether a signal arrived that ``check`` has not raised yet (deferred)."""
    return _S.signum is not None and not _S.raised


def check() -> None:
    """A safe point: raise ``Interrupted`` if a deferred signal is pending."""
    if pending():
        _S.raised = True
        if _S.wake is not None:  # read, so that a later ``wait`` on it blocks again
            with contextlib.suppress(OSError):
                os.read(_S.wake[0], 64)
        raise Interrupted(_S.signum)


def wakeup_fd() -> int | None:
    """A file descriptor that becomes readable when a signal arrives (``None`` outside ``guard``)."""
    return _S.wake[0] if _S.wake is not None else None


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """A block that a signal does not cut: it is raised at a ``check`` inside, or when the block ends."""
    _S.defer += 1
    try:
        yield
    finally:
        _S.defer -= 1
    if _S.defer == 0:
        check()


@contextlib.contextmanager
def allowed() -> Iterator[None]:
    """Inside ``deferred``: a block that a signal interrupts at once (raised on entry if one is pending)."""
    saved, _S.defer = _S.defer, 0
    try:
        check()
        yield
    finally:
        _S.defer = saved


@contextlib.contextmanager
def signals_blocked() -> Iterator[None]:
    """SIGINT and SIGTERM blocked in this thread inside the block: a process started here inherits the mask,
    so a Ctrl-C to the terminal's process group does not reach it; signals that arrive meanwhile are
    delivered to this process when the block ends."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


_LIVE: weakref.WeakSet[Any] = weakref.WeakSet()
"""What ``stop_children`` stops: objects with ``close(kill=True)`` and ``kill_now()`` (``ProcessExecutor``)."""


def register(owner: Any) -> None:
    """Have ``stop_children`` stop ``owner``'s processes (held weakly)."""
    _LIVE.add(owner)


def stop_forkserver(hard: bool) -> None:
    """Kill the forkserver this process started, if any, and forget it (a later worker starts a new one)."""
    fs = sys.modules.get("multiprocessing.forkserver")
    server = getattr(fs, "_forkserver", None)
    pid = getattr(server, "_forkserver_pid", None)
    if pid is None:
        return
    with contextlib.suppress(OSError):
        os.kill(pid, signal.SIGKILL)
    if hard:
        return
    with contextlib.suppress(ChildProcessError):
        os.waitpid(pid, 0)
    with contextlib.suppress(OSError, TypeError):
        os.close(server._forkserver_alive_fd)
    address = server._forkserver_address
    if isinstance(address, str) and not address.startswith("\0"):
        with contextlib.suppress(OSError):
            os.unlink(address)
    server._forkserver_pid = server._forkserver_alive_fd = server._forkserver_address = None


def _stop_resource_tracker(hard: bool) -> None:
    """Stop multiprocessing's resource tracker of this process, if any: it ends when its pipe closes."""
    rt = sys.modules.get("multiprocessing.resource_tracker")
    tracker = getattr(rt, "_resource_tracker", None)
    pid = getattr(tracker, "_pid", None)
    if pid is None:
        return
    if hard:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
        return
    with contextlib.suppress(OSError, TypeError):
        os.close(tracker._fd)
    tracker._fd = tracker._pid = None
    for _ in range(40):  # it reads EOF once the workers and the forkserver holding its pipe are gone
        try:
            if os.waitpid(pid, os.WNOHANG)[0]:
                return
        except ChildProcessError:
            return
        time.sleep(0.05)
    with contextlib.suppress(OSError, ChildProcessError):
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)


def stop_children(hard: bool = False) -> None:
    """Stop every registered owner's worker processes, the forkserver and the resource tracker: killed and
    waited for, or (``hard``, from a signal handler) only sent SIGKILL. A Ray instance started here is
    shut down."""
    for owner in list(_LIVE):
        with contextlib.suppress(Exception):
            owner.kill_now() if hard else owner.close(kill=True)
    stop_forkserver(hard)
    _stop_resource_tracker(hard)
    ray = sys.modules.get("ray")
    if not hard and ray is not None and getattr(ray, "is_initialized", lambda: False)():
        with contextlib.suppress(Exception):
            ray.shutdown()


def run_tasks(executor: Any, fn: Callable[[Any], Any], tasks: Sequence[Any], handle: Callable[[Any], None]) -> None:
    """``handle(outcome)`` for every outcome of ``executor.imap(fn, tasks)``; a signal never cuts ``handle``:
    each outcome received is handled whole before the interrupt is raised. With an executor that has
    safe points (``safe_points``) the whole loop is deferred, so no outcome is lost between the executor
    and ``handle`` either; with another (Ray) only ``handle`` is."""
    with deferred() if getattr(executor, "safe_points", False) else contextlib.nullcontext():
        for outcome in executor.imap(fn, tasks):
            with deferred():
                handle(outcome)


def resume_command(command_line: str) -> str:
    """``command_line`` without ``--no-resume``: resuming is the default of every command with a store."""
    return shlex.join(t for t in shlex.split(command_line) if t != "--no-resume")


def summary_line() -> str:
    """The one line an interrupted command prints: what was kept, where, and the command that resumes."""
    folders = KEPT.folders()
    if not folders:
        return f"{_S.name}: interrupted; no finished episodes kept; run again with: {_S.command_line}"
    n = KEPT.count()
    return (f"{_S.name}: interrupted; {n} finished episode{'' if n == 1 else 's'} kept in {', '.join(folders)}; "
            f"resume with: {resume_command(_S.command_line)}")


def _report(hard: bool) -> None:
    if _S.reported:
        return
    _S.reported = True
    line = summary_line() + "\n"
    if hard:  # inside a signal handler: sys.stderr may be in the middle of a write
        with contextlib.suppress(OSError):
            os.write(2, line.encode())
    else:
        sys.stderr.flush()
        sys.stderr.write(line)
        sys.stderr.flush()


def _on_signal(signum: int, frame: object) -> None:
    if _S.signum is not None:  # the second one: no more waiting
        with contextlib.suppress(Exception):
            stop_children(hard=True)
        with contextlib.suppress(Exception):
            _report(hard=True)
        os._exit(128 + _S.signum)
    _S.signum = signum
    if _S.defer == 0:
        _S.raised = True
        raise Interrupted(signum)
    if _S.wake is not None:  # deferred: a ``wait`` on ``wakeup_fd`` returns to its safe point
        with contextlib.suppress(OSError):
            os.write(_S.wake[1], b"!")


def _exit_quietly(signum: int, frame: object) -> None:
    with contextlib.suppress(Exception):
        sys.stdout.flush()
    os._exit(128 + signum)


def guard(name: str, command_line: str, run: Callable[[], int], exiting: bool = False) -> int:
    """``run()`` with SIGINT and SIGTERM handled as in the module docstring; its exit code, or 128 + the
    signal number when interrupted. ``exiting``: the process ends after this (the console script), so a
    signal after ``run`` exits quietly with that code instead of meeting Python's handlers again.
    Outside the main thread, or inside another ``guard``, just ``run()``."""
    if _S.installed or threading.current_thread() is not threading.main_thread():
        return run()
    old = {s: signal.getsignal(s) for s in SIGNALS}
    wake = os.pipe()
    for fd in wake:
        os.set_blocking(fd, False)
    _S.__dict__.update(_State(installed=True, wake=wake, name=name, command_line=command_line).__dict__)
    KEPT.clear()
    try:
        try:
            for s in SIGNALS:
                signal.signal(s, _on_signal)
            return run()
        except KeyboardInterrupt as e:
            if _S.signum is None:  # a KeyboardInterrupt raised by other code
                _S.signum = getattr(e, "signum", signal.SIGINT)
            _S.raised = True
            stop_children(hard=False)
            _report(hard=False)
            return 128 + _S.signum
    finally:
        _S.defer += 1  # from here a first signal is only noted: the command's outcome stands
        for s, handler in old.items():  # None: a handler not set from Python
            signal.signal(s, _exit_quietly if exiting else signal.SIG_DFL if handler is None else handler)
        for fd in wake:
            os.close(fd)
        _S.__dict__.update(_State().__dict__)


__all__ = ["Interrupted", "KEPT", "Kept", "SIGNALS", "allowed", "check", "deferred", "guard", "interrupted",
           "pending", "register", "resume_command", "run_tasks", "signals_blocked", "stop_children", "stop_forkserver",
           "summary_line", "wakeup_fd"]
