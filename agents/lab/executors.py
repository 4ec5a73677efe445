"""Executors: run independent tasks (episodes) serially, on local worker processes, or as Ray tasks.

One seam for every study: ``executor.imap(fn, tasks)`` calls ``fn(task)`` for each task and
yields an ``Outcome(index, value, error, attempts)`` per task **in completion order**; the
caller puts the values back in task order, so what it computes from them does not depend on
the executor, the number of workers or the order in which episodes finish. ``fn`` must be a
module-level function and the tasks picklable (registry names, dataclasses, arrays).

- ``SerialExecutor``: in this process, one task after the other.
- ``ProcessExecutor(workers)``: ``workers`` local processes (``forkserver`` start on Linux,
  ``spawn`` elsewhere), one task each at a time, each limited to one torch / BLAS thread so
  that N workers use N cores. Each worker runs in a session of its own: Linux's scheduler
  (autogroups) shares the CPU between sessions first, so workers left in the command's session
  would share one session's slice of a busy machine (measured here at load ~6: 2 workers
  in the command's session flew each episode 2x slower than the serial run, no gain at all),
  while Ray's workers, in sessions of their own, got their own slices. A worker that dies
  (SIGKILL, segfault, out of memory) is replaced; the task it held is retried once on a fresh
  worker, and if that worker dies too the task is reported (``Outcome.error``) while the other tasks go on.
  A worker whose command died (SIGKILL included) exits within a second (``_exit_with_command``).
- ``RayExecutor(address)``: Ray tasks on a local Ray instance (``address=None``: started
  here with ``num_cpus`` CPUs) or an existing cluster (``"auto"``, ``"ray://host:10001"``,
  ``"host:6379"``). Ray retries a task whose worker died once (``max_retries=1``), then the
  task is reported as above. Ray is the optional extra ``quad-formation[ray]``.

A Python exception raised by ``fn`` is deterministic (the same task raises again), so it is
reported at once, never retried. ``make_executor(workers, ray, ray_address)`` picks one;
``MissingExtraError`` says which extra to install when Ray is asked for but missing.

Interrupts (``agents.lab.interrupts``): workers ignore SIGINT (they are in sessions of their own, so a
Ctrl-C to the terminal does not reach them anyway) and the forkserver starts with SIGINT and
SIGTERM blocked; the parent stops them all (``interrupts.stop_children``). ``SerialExecutor`` and
``ProcessExecutor`` have safe points (``safe_points``): a deferred signal is raised there, after
the results the workers already sent have been handed over, so ``interrupts.run_tasks`` loses none.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from multiprocessing.connection import wait
from typing import Any

from agents.base import MissingExtraError

from . import interrupts

RAY_EXTRA = "pip install 'quad-formation[ray]'"
THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS")
"""Environment variables set to 1 in worker processes (one core per worker)."""


def preload_modules() -> list[str]:
    """What a worker imports before its first task: torch, the harness and every policy's module."""
    from agents.presets import public_presets

    return ["torch", "agents.lab.episodes", *sorted({p.entry_point.split(":")[0] for p in public_presets()})]


def _import_modules(names: list[str]) -> None:
    """Import ``names`` (a Ray worker's preload task)."""
    import importlib

    for name in names:
        importlib.import_module(name)


@contextlib.contextmanager
def _one_thread_env():
    """``THREAD_VARS`` set to 1 inside the block (for the processes started in it), restored after."""
    saved = {v: os.environ.get(v) for v in THREAD_VARS}
    try:
        for var in THREAD_VARS:
            os.environ[var] = "1"
        yield
    finally:
        for var, old in saved.items():
            if old is None:
                os.environ.pop(var, None)
            else:
                os.environ[var] = old


@dataclass
class Outcome:
    """The result of one task: ``value`` (``error is None``) or a one-line ``error``."""

    index: int
    value: Any = None
    error: str | None = None
    attempts: int = 1


def describe(e: BaseException) -> str:
    """``Type: message`` on one line (at most 300 characters of message)."""
    return f"{type(e).__name__}: {' '.join(str(e).split())[:300]}"


def default_workers() -> int:
    """The number of cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


class SerialExecutor:
    """Runs every task in this process, in order."""

    name = "serial"
    workers = 1
    safe_points = True

    def imap(self, fn: Callable[[Any], Any], tasks: Iterable[Any]) -> Iterator[Outcome]:
        for i, task in enumerate(tasks):
            try:
                with interrupts.allowed():  # a signal stops the task in flight at once
                    value = fn(task)
            except Exception as e:  # noqa: BLE001 -- reported per task; the run goes on
                yield Outcome(i, error=describe(e))
            else:
                yield Outcome(i, value)

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _one_thread() -> None:
    for var in THREAD_VARS:
        os.environ[var] = "1"
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def _exit_with_command(conn, poll_s: float = 0.5) -> None:
    """End this worker when the command is gone: a daemon thread watches the worker's pipe to it for
    the hang-up that the command's exit (SIGKILL included) causes, without reading from it. A worker
    is in a session of its own and the forkserver outlives the command while workers hold its pipe,
    so nothing else would stop a worker from training on into the run folders a rerun resumes."""
    import select

    if not hasattr(select, "poll"):
        return
    watch_for = select.POLLHUP | getattr(select, "POLLRDHUP", 0) | select.POLLERR  # not POLLNVAL: our own close
    poller = select.poll()
    poller.register(conn.fileno(), getattr(select, "POLLRDHUP", 0))

    def watch() -> None:
        while not any(event & watch_for for _, event in poller.poll(poll_s * 1000)):
            time.sleep(poll_s)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-command", daemon=True).start()


def _worker_main(conn) -> None:
    """Worker loop: receive ``(index, fn, task)``, send ``(index, ok, value or error)``; ``None`` stops."""
    _exit_with_command(conn)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's: it stops the workers
    if hasattr(signal, "pthread_sigmask"):  # blocked in the forkserver (``_launch_server``)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, interrupts.SIGNALS)
    if hasattr(os, "setsid"):
        os.setsid()  # a session (hence a scheduler autogroup) of its own, as Ray's workers have
    _one_thread()
    import torch  # noqa: F401 -- imported once here, limited to one thread

    _one_thread()
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            return
        if msg is None:
            return
        index, fn, task = msg
        try:
            reply = (index, True, fn(task))
        except Exception as e:  # noqa: BLE001 -- sent back as the task's error
            detail = describe(e)
            if os.environ.get("QUAD_FORMATION_DEBUG"):
                detail += "\n" + traceback.format_exc()
            reply = (index, False, detail)
        try:
            conn.send(reply)
        except OSError:  # the parent is gone
            return
        except Exception as e:  # noqa: BLE001 -- a value that does not pickle: the task's error
            conn.send((index, False, describe(e)))


_WARM = -1
"""Task index of a ``ProcessExecutor.warm`` message."""


class _Worker:
    def __init__(self, ctx) -> None:
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(target=_worker_main, args=(child,), daemon=True)
        self.process.start()
        child.close()
        self.task: int | None = None


class ProcessExecutor:
    """``workers`` local worker processes (see the module docstring); started on first use."""

    name = "processes"
    safe_points = True

    def __init__(self, workers: int | None = None, start_method: str | None = None) -> None:
        self.workers = int(workers or default_workers())
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        method = start_method or ("forkserver" if sys.platform.startswith("linux") else "spawn")
        self._ctx = mp.get_context(method)
        if method == "forkserver":  # the server imports these once; every worker forks from it
            self._ctx.set_forkserver_preload(preload_modules())
        self._method = method
        self._server_launched = False
        self._pool: list[_Worker] = []
        self._starting: threading.Thread | None = None
        self._start_error: BaseException | None = None
        self._stopping = False
        self._lock = threading.Lock()
        self._warm_msg: tuple | None = None
        interrupts.register(self)

    def start(self) -> ProcessExecutor:
        """Start every worker now, in the background: the forkserver imports torch and the controllers
        (~2 s) while the caller sets up; ``imap`` waits for them (measured: ``compare`` with 2 workers
        14.7 -> 13.4 s here, as the parent's own set-up no longer waits behind the preload)."""
        if self._starting is None and len(self._pool) < self.workers:
            self._launch_server()  # here, not in the thread: it sets environment variables

            def fill() -> None:
                try:
                    while len(self._pool) < self.workers and not self._stopping:
                        w = self._spawn()
                        with self._lock:
                            self._pool.append(w)
                            self._send_warm(w)
                except BaseException as e:  # noqa: BLE001 -- raised again by the first imap
                    self._start_error = e

            self._starting = threading.Thread(target=fill, name="quad-formation-workers", daemon=True)
            self._starting.start()
        return self

    def _started(self) -> None:
        """Wait for a background ``start`` (a safe point: a deferred signal is raised here); raise what it
        raised."""
        if self._starting is not None:
            while self._starting.is_alive():
                self._starting.join(0.1)
                interrupts.check()
            self._starting = None
            if self._start_error is not None:
                error, self._start_error = self._start_error, None
                raise error

    def _launch_server(self) -> None:
        """Launch the forkserver (once) with ``THREAD_VARS`` at 1: it and every worker forked from it
        see them. Its preload runs in the background; the first fork waits for it. It starts with SIGINT
        and SIGTERM blocked (a Ctrl-C to the process group would kill it in its preload with a traceback);
        the resource tracker is started first, as it unblocks them in the thread that starts it."""
        if self._method == "forkserver" and not self._server_launched:
            from multiprocessing import forkserver, resource_tracker

            resource_tracker.ensure_running()
            with _one_thread_env(), interrupts.signals_blocked():
                forkserver.ensure_running()
            self._server_launched = True

    def _spawn(self) -> _Worker:
        if self._method == "forkserver":
            self._launch_server()
            return _Worker(self._ctx)
        with _one_thread_env(), interrupts.signals_blocked():  # the worker unblocks them once it ignores SIGINT
            return _Worker(self._ctx)

    def warm(self, fn: Callable[[Any], Any], arg: Any) -> None:
        """Have every worker run ``fn(arg)`` before its first task, without waiting for the workers
        or for it (e.g. ``episodes.warm_up``: they load their kernels while the caller sets up;
        workers still starting get it when they are up). Its result and errors are dropped; a
        worker that dies in it is replaced."""
        with self._lock:
            self._warm_msg = (_WARM, fn, arg)
            for w in self._pool:
                self._send_warm(w)

    def _send_warm(self, w: _Worker) -> None:
        if self._warm_msg is not None and w.task is None:
            w.conn.send(self._warm_msg)
            w.task = _WARM

    def imap(self, fn: Callable[[Any], Any], tasks: Iterable[Any]) -> Iterator[Outcome]:
        tasks = list(tasks)
        self._started()
        pending = list(range(len(tasks)))[::-1]  # popped from the end: task order
        attempts = [0] * len(tasks)
        while len(self._pool) < min(self.workers, len(tasks)):
            self._pool.append(self._spawn())
        busy = sum(w.task is not None for w in self._pool)  # warming up
        wake = interrupts.wakeup_fd()
        try:
            while pending or busy:
                if interrupts.pending():  # a safe point: hand over what the workers already sent, then stop
                    yield from self._sent(attempts)
                    interrupts.check()
                for w in self._pool:
                    if w.task is None and pending:
                        i = pending.pop()
                        attempts[i] += 1
                        w.task = i
                        w.conn.send((i, fn, tasks[i]))
                        busy += 1
                by_handle: dict[Any, _Worker] = {}
                for w in self._pool:
                    if w.task is not None:
                        by_handle[w.conn] = w
                        by_handle[w.process.sentinel] = w
                for handle in wait([*by_handle, *([] if wake is None else [wake])]):
                    w = by_handle.get(handle)
                    if w is None or w.task is None:  # the wake-up pipe, or both its pipe and its sentinel fired
                        continue
                    i = w.task
                    got = None
                    if handle is w.conn or w.conn.poll():
                        try:
                            got = w.conn.recv()
                        except (EOFError, OSError):
                            got = None
                    w.task = None
                    busy -= 1
                    if i == _WARM:  # done warming up (or died doing it: replaced, nothing to retry)
                        if got is None:
                            w.process.join(1.0)
                            self._pool[self._pool.index(w)] = self._spawn()
                        continue
                    if got is not None:
                        _, ok, value = got
                        yield Outcome(i, value if ok else None, None if ok else value, attempts[i])
                        continue
                    w.process.join(1.0)
                    code = w.process.exitcode
                    self._pool[self._pool.index(w)] = self._spawn()
                    if attempts[i] < 2:
                        pending.append(i)
                    else:
                        yield Outcome(i, error=f"worker died twice (exit code {code})", attempts=attempts[i])
        except BaseException:
            self.close(kill=True)
            raise

    def _sent(self, attempts: list[int]) -> Iterator[Outcome]:
        """The results the busy workers have sent and this process has not read yet."""
        for w in self._pool:
            if w.task is None or w.task == _WARM:
                continue
            try:
                if not w.conn.poll():
                    continue
                _, ok, value = w.conn.recv()
            except (EOFError, OSError):
                continue
            i, w.task = w.task, None
            yield Outcome(i, value if ok else None, None if ok else value, attempts[i])

    def close(self, kill: bool = False) -> None:
        """Stop the workers: ask idle ones to exit (``kill``: kill them all) and wait for them."""
        self._stopping = True  # a background start forks no more workers
        if kill and interrupts.interrupted() and self._starting is not None:
            self._starting.join(0.2)
            if self._starting.is_alive():  # waiting for the forkserver's preload: cut it short
                interrupts.stop_forkserver(hard=False)
        if self._starting is not None:  # a failed start leaves nothing to close
            self._starting.join()
            self._starting, self._start_error = None, None
        for w in self._pool:
            try:
                if kill or w.task is not None:
                    w.process.kill()
                else:
                    w.conn.send(None)
            except (OSError, BrokenPipeError):
                pass
        for w in self._pool:
            w.process.join(5.0)
            if w.process.is_alive():
                w.process.kill()
                w.process.join(1.0)
            w.conn.close()
        self._pool = []
        self._stopping = False

    def kill_now(self) -> None:
        """SIGKILL every worker, without locks or waiting (from a signal handler)."""
        for w in list(self._pool):
            with contextlib.suppress(Exception):
                w.process.kill()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close(kill=exc[0] is not None)


def _import_ray():
    try:
        import ray
    except ImportError:
        raise MissingExtraError(f"--ray needs Ray, which is not installed: {RAY_EXTRA}") from None
    return ray


class RayExecutor:
    """Ray tasks (see the module docstring). ``address=None`` starts a local instance with
    ``num_cpus`` CPUs (default: all); an address connects to that cluster. One CPU per task."""

    name = "ray"

    def __init__(self, address: str | None = None, num_cpus: int | None = None) -> None:
        self.ray = _import_ray()
        self._started = False
        if not self.ray.is_initialized():
            kwargs: dict[str, Any] = {"include_dashboard": False, "logging_level": "WARNING",
                                      "log_to_driver": True}
            if address:
                kwargs["address"] = address
            else:  # "local": a new instance even when `ray start` left one (or its address file) behind
                kwargs.update(address="local", num_cpus=int(num_cpus or default_workers()))
            self.ray.init(**kwargs)
            self._started = True
        self.workers = int(self.ray.cluster_resources().get("CPU", 1))
        # Ray starts fresh workers for every driver: have them import torch and the controllers now,
        # while the caller sets up, not on their first episode (compare --seeds 0-9 here: against an
        # existing instance 15.8-17.3 s, mean 16.3 over 4 runs -> 15.4-15.8 s, mean 15.6 over 5; on a
        # local instance started here 18.3-18.9 -> 17.8-19.0 s, where Ray's own start-up competes for
        # the same two cores)
        preload = self.ray.remote(num_cpus=1, max_retries=0)(_import_modules)
        self._preloads = [preload.remote(preload_modules()) for _ in range(self.workers)]

    def imap(self, fn: Callable[[Any], Any], tasks: Iterable[Any]) -> Iterator[Outcome]:
        ray = self.ray
        from ray.exceptions import RayTaskError

        remote = ray.remote(num_cpus=1, max_retries=1, retry_exceptions=False)(fn)
        refs = {remote.remote(task): i for i, task in enumerate(tasks)}
        try:
            while refs:
                done, _ = ray.wait(list(refs), num_returns=1)
                for ref in done:
                    i = refs.pop(ref)
                    try:
                        yield Outcome(i, ray.get(ref))
                    except RayTaskError as e:
                        cause = e.cause if isinstance(getattr(e, "cause", None), BaseException) else e
                        yield Outcome(i, error=describe(cause))
                    except ray.exceptions.RayError as e:  # worker or node died, after Ray's one retry
                        yield Outcome(i, error=f"worker died twice ({type(e).__name__})", attempts=2)
        except BaseException:
            for ref in refs:
                ray.cancel(ref, force=True)
            raise

    def close(self) -> None:
        if self._started and self.ray.is_initialized():
            self.ray.shutdown()
            self._started = False

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


Executor = SerialExecutor | ProcessExecutor | RayExecutor


def make_executor(workers: int | None = None, ray: bool = False, ray_address: str | None = None) -> Executor:
    """``RayExecutor`` if ``ray`` or ``ray_address`` (``workers`` CPUs for a local instance),
    else ``ProcessExecutor(workers)`` with its workers started, or ``SerialExecutor`` for one
    worker (``None``: all cores)."""
    if ray or ray_address:
        return RayExecutor(ray_address, num_cpus=workers)
    n = default_workers() if workers is None else int(workers)
    if n < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    return SerialExecutor() if n == 1 else ProcessExecutor(n).start()


__all__ = ["Outcome", "SerialExecutor", "ProcessExecutor", "RayExecutor", "make_executor", "MissingExtraError",
           "default_workers", "RAY_EXTRA"]
