"""Compiling the kernels ahead of time, and saying so when a run is about to compile them.

numba compiles a kernel the first time a process calls it and keeps the machine code in its
on-disk cache (``__pycache__`` next to the sources, or under ``NUMBA_CACHE_DIR``), keyed on the
kernel's argument types, the CPU and the source: only the first run on a machine pays, and
every later process loads the kernels in a fraction of a second.

Kernels come in groups (``GROUPS``): ``env`` and ``translational`` (the simulator in each action
mode), ``vector`` (the batched step with the swarms in parallel, and the vector env's own kernels)
and, when the ``agents`` package is importable, its controllers' (``agents.kernels``). A group lists its kernels
with example arguments of the exact types the package passes them (``Group.kernels``), so
``cold`` tells from numba's cache index alone whether a group would compile, and ``warm_up``
compiles a group without running anything.

``announce_if_cold`` prints one line on stderr, once per process and group, before a group that
is not in the cache compiles. ``prepare`` (called by the studies' command line) announces the cold
groups of a run and compiles them in parallel processes before its workers start, instead of
every worker compiling the same kernels. ``python -m quad_formation_env warmup`` compiles every
group ahead of time (container images, CI caches).
"""

from __future__ import annotations

import atexit
import importlib
import importlib.util
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any, TextIO

import numba

Spec = tuple[Any, tuple]
"""``(dispatcher, example arguments)``: one specialization of a compiled kernel."""

HINT = "'python -m quad_formation_env warmup' compiles every kernel ahead of time"


@dataclass(frozen=True)
class Group:
    """Kernels compiled together. ``specs``: ``"module:function"`` returning the group's ``Spec`` list
    (cheap: it builds arguments and compiles nothing); ``seconds``: a rough first-compile time on one
    core of a small machine, for the announcement."""

    name: str
    title: str
    specs: str
    seconds: float
    after: str | None = None
    """A group whose kernels this one's call: compiled first, in the same process (not twice)."""

    def kernels(self) -> list[Spec]:
        """The group's ``Spec`` list."""
        module, func = self.specs.split(":")
        return getattr(importlib.import_module(module), func)()


GROUPS = (
    Group("env", "the simulator's kernels", "quad_formation_env.core:warmup_specs", 7.0),
    Group("translational", "the simulator's kernels for translational actions",
          "quad_formation_env.core:translational_specs", 4.5, after="env"),
    Group("vector", "the vector env's parallel kernels", "quad_formation_env.vector_env:warmup_specs", 15.0,
          after="env"),
    Group("mpc", "the MPC's kernels", "agents.kernels:mpc_specs", 8.5),
    Group("rnn", "the RNN-MPC's kernels", "agents.kernels:rnn_specs", 6.5),
    Group("pid", "the PID's kernels", "agents.kernels:pid_specs", 0.8),
    Group("rl", "the RL actor's kernels", "agents.kernels:rl_specs", 0.9),
)
"""Every group; those of ``agents`` (the controllers, a layer above this package, named by string)
count only where it is importable."""


def groups() -> dict[str, Group]:
    """``{name: Group}`` of this installation (``agents``' groups when it is importable)."""
    with_agents = importlib.util.find_spec("agents") is not None
    return {g.name: g for g in GROUPS if with_agents or g.specs.startswith(f"{__package__}.")}


def is_cached(dispatcher: Any, args: Sequence[Any]) -> bool:
    """Whether ``dispatcher``'s specialization for the types of ``args`` is compiled in this process or
    in numba's on-disk cache (for this CPU and source). Unknown (an unusual cache): True."""
    sig = tuple(numba.typeof(a) for a in args)
    if sig in dispatcher.overloads:
        return True
    try:
        cache = dispatcher._cache
        key = cache._index_key(sig, dispatcher.targetctx.codegen())
        return key in cache._cache_file._load_index()
    except Exception:  # noqa: BLE001 -- numba internals of another version: say nothing rather than guess
        return True


def cold(names: Iterable[str]) -> list[str]:
    """The groups among ``names`` with a kernel that would compile, in ``GROUPS`` order (names this
    installation lacks: skipped)."""
    wanted = set(names)
    return [n for n, g in groups().items() if n in wanted and not all(is_cached(d, a) for d, a in g.kernels())]


_announced: set[str] = set()


def announce_if_cold(name: str, specs: list[Spec] | None = None, seconds: float | None = None,
                     file: TextIO | None = None) -> bool:
    """Print one line on stderr before group ``name`` compiles, if ``specs`` (default: the whole group)
    are not all cached; once per process and group. ``seconds``: the estimate to print (default: the
    group's). True when it printed."""
    if name in _announced:
        return False
    group = groups().get(name)
    if specs is None:
        specs = group.kernels() if group is not None else []
    if all(is_cached(d, a) for d, a in specs):
        return False
    _announced.add(name)
    title = group.title if group is not None else f"the {name} kernels"
    if seconds is None:
        seconds = group.seconds if group is not None else 10.0
    print(f"quad-formation: compiling {title} (first run only, ~{seconds:.0f} s; {HINT})", file=file or sys.stderr,
          flush=True)
    return True


def compile_group(name: str) -> float:
    """Compile (or load from the cache) every kernel of group ``name``; returns the seconds it took."""
    from .threads import entry_point

    t0 = time.perf_counter()
    for dispatcher, args in groups()[name].kernels():
        entry_point(dispatcher, *args)
    return time.perf_counter() - t0


def balance(names: Sequence[str], workers: int) -> list[list[str]]:
    """``names`` in at most ``workers`` lists of about equal estimated compile time (largest first); a group
    goes into the list of the group it comes ``after``, behind it."""
    table = groups()
    units: dict[str, list[str]] = {}
    for n in names:
        head = table[n].after if table[n].after in names else n
        units.setdefault(head, []).append(n)
    for unit in units.values():
        unit.sort(key=lambda n: table[n].after is not None)
    bins: list[tuple[float, list[str]]] = [(0.0, []) for _ in range(max(1, min(workers, len(units))))]
    for unit in sorted(units.values(), key=lambda u: -sum(table[n].seconds for n in u)):
        i = min(range(len(bins)), key=lambda k: bins[k][0])
        bins[i] = (bins[i][0] + sum(table[n].seconds for n in unit), bins[i][1] + unit)
    return [b for _, b in bins if b]


def _child_env() -> dict[str, str]:
    """This process's environment with the folders holding this package (and ``agents``) first on
    ``PYTHONPATH``: a child compiles the same sources into the same cache."""
    from .numba_cache import package_roots

    roots = dict.fromkeys(str(p.parent) for p in package_roots().values())
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([*roots, *filter(None, [env.get("PYTHONPATH")])])
    return env


def _relay(stream: Any, log: Callable[[str], None]) -> None:
    for line in stream:
        log(line.rstrip("\n"))


def warm_up(names: Sequence[str] | None = None, workers: int = 1,
            log: Callable[[str], None] | None = print) -> float:
    """Compile groups ``names`` (default: all), one line per group to ``log``; returns the wall seconds.

    ``workers > 1``: in that many child processes (``balance``), which write the cache this process
    then reads; raises ``RuntimeError`` if one fails."""
    table = groups()
    names = list(table) if names is None else [n for n in names if n in table]
    t0 = time.perf_counter()
    if workers <= 1 or len(names) <= 1:
        for n in names:
            seconds = compile_group(n)
            if log:
                log(f"  {n}: {table[n].title}, {seconds:.1f} s")
        return time.perf_counter() - t0
    cmd = [sys.executable, "-m", __package__, "warmup", "--workers", "1", "--no-total", "--groups"]
    procs = [subprocess.Popen([*cmd, ",".join(b)], env=_child_env(), stdout=subprocess.PIPE, text=True)
             for b in balance(names, workers)]
    relays = [threading.Thread(target=_relay, args=(p.stdout, log or (lambda _: None)), daemon=True) for p in procs]
    for r in relays:
        r.start()
    codes = [p.wait() for p in procs]
    for r in relays:
        r.join()
    if any(codes):
        raise RuntimeError(f"warm-up child processes failed (exit codes {codes})")
    return time.perf_counter() - t0


_background: dict[str, subprocess.Popen] = {}
_checked: set[str] = set()  # groups compile_in_background looked at (once per process)

BACKGROUND_ENV = "QUAD_FORMATION_BACKGROUND_COMPILE"
"""Set to ``0`` to keep ``compile_in_background`` from starting a process."""


def compile_in_background(names: Sequence[str], file: TextIO | None = None) -> bool:
    """Start compiling the cold groups among ``names`` in a child process, said on stderr, when this
    process is itself about to compile the simulator (a simulator group cold too): a controller built before
    the env's first reset then finds its kernels compiled on the other core. Once per group and process;
    ``wait_for_background`` joins the child before those kernels are used. True when it started one."""
    names = [n for n in names if n not in _checked]
    if os.environ.get(BACKGROUND_ENV, "1") == "0" or not names:
        return False
    _checked.update(names)
    todo = [n for n in cold(names) if n not in _announced]
    if not todo or not cold(["env", "translational"]):
        return False
    cmd = [sys.executable, "-m", __package__, "warmup", "--workers", "1", "--no-total", "--groups", ",".join(todo)]
    try:
        proc = subprocess.Popen(cmd, env=_child_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except OSError:
        return False
    atexit.register(_stop, proc)
    table = groups()
    _background.update(dict.fromkeys(todo, proc))
    _announced.update(todo)
    print(f"quad-formation: compiling {', '.join(table[n].title for n in todo)} in a background process (first run "
          f"only, ~{sum(table[n].seconds for n in todo):.0f} s; {HINT})", file=file or sys.stderr, flush=True)
    return True


def wait_for_background(names: Iterable[str]) -> None:
    """Wait for the child process ``compile_in_background`` started for any of ``names`` (if any)."""
    for n in names:
        proc = _background.pop(n, None)
        if proc is not None:
            proc.wait()


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()


_helpers: dict[str, subprocess.Popen] = {}  # compile_callees_in_background's children, by spec list
HELPER_FIRST_FILE = 1000
"""The first cache data file number a helper child writes (``_helper_main``); numba's own writes count from 1."""


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not Linux
        return os.cpu_count() or 1


def compile_callees_in_background(specs: str, *args: str) -> bool:
    """Before this process compiles a kernel whose callees are cold: start a child that compiles them on
    another core, last needed first, while this process compiles the kernel from the other end.

    ``specs``: ``"module:function"`` returning the callees' ``Spec`` list, in the order the kernel's compile
    starts them, a function before those it calls (called with ``args``, strings). numba looks a callee up in
    its on-disk cache when a caller's compile reaches it, so this process loads what the child finished; the
    child stops at the first callee it finds cached (this process got there first) or when
    ``stop_callee_helpers`` says so. The machine code is the same either way (a cache entry holds the
    callee's optimized module, which the caller links in as it would link a fresh compile). Not started with
    one core, with ``QUAD_FORMATION_BACKGROUND_COMPILE=0``, without an idle core (1-minute load average above
    the cores less one; ``QUAD_FORMATION_BACKGROUND_COMPILE=1`` starts it anyway: on a loaded machine it saves
    CPU time but costs wall time, see the Design notes, docs/design.md), while another background compile
    runs, or when every callee is cached. Once per spec list and process. True when it started one."""
    key = ":".join((specs, *args))
    setting = os.environ.get(BACKGROUND_ENV, "")
    if key in _helpers or setting == "0" or _cores() < 2:
        return False
    if setting != "1" and os.getloadavg()[0] > _cores() - 1:  # no idle core: a helper would only compete
        return False
    _helpers[key] = None  # type: ignore[assignment]  # looked at
    if any(p.poll() is None for p in _background.values()):
        return False
    module, func = specs.split(":")
    if all(is_cached(d, a) for d, a in getattr(importlib.import_module(module), func)(*args)):
        return False
    code = f"from {__name__} import _helper_main; _helper_main({specs!r}, *{args!r})"
    try:
        proc = subprocess.Popen([sys.executable, "-c", code], env=_child_env(), stdin=subprocess.DEVNULL,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except OSError:
        return False
    _helpers[key] = proc
    atexit.register(_reap, proc)
    return True


def stop_callee_helpers() -> None:
    """Tell the children of ``compile_callees_in_background`` to stop (the kernel they helped is compiled): each
    exits at once, or after the cache write it is in (no wait here)."""
    for proc in _helpers.values():
        if proc is not None and proc.poll() is None:
            proc.terminate()


def _reap(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
    try:
        proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()


def _helper_main(specs: str, *args: str) -> None:
    """The child of ``compile_callees_in_background``: compile the spec list's callees, last first, until one is
    cached already.

    Its cache writes are safe to race with the parent's and to stop at any moment: it writes a callee's data
    file (under a number from ``HELPER_FIRST_FILE``, which numba's own writes, counting from 1, do not reach)
    before adding it to the index, both by atomic renames, and SIGTERM waits for a write in progress. It never
    loads from the cache (the parent's writes put the index entry first): what it links in, it compiled."""
    import itertools
    import signal

    from numba.core import caching

    state = {"saving": False, "stop": False}

    def on_term(signum: int, frame: Any) -> None:
        if not state["saving"]:
            os._exit(0)
        state["stop"] = True

    def no_load(self: Any, sig: Any, target_context: Any) -> None:
        target_context.refresh()  # as numba's load_overload does before looking
        return None

    def save(self: Any, key: Any, data: Any) -> None:
        state["saving"] = True
        try:
            overloads = self._load_index()
            if key in overloads:
                return
            taken = set(overloads.values())
            name = next(n for n in map(self._data_name, itertools.count(HELPER_FIRST_FILE)) if n not in taken)
            self._save_data(name, data)
            overloads = self._load_index()  # again: the parent may have written it meanwhile
            if key not in overloads:
                overloads[key] = name
                self._save_index(overloads)
        finally:
            state["saving"] = False
            if state["stop"]:
                os._exit(0)

    signal.signal(signal.SIGTERM, on_term)
    caching.Cache.load_overload = no_load
    caching.IndexDataCacheFile.save = save
    module, func = specs.split(":")
    for dispatcher, example in reversed(getattr(importlib.import_module(module), func)(*args)):
        sig = tuple(numba.typeof(a) for a in example)
        if sig in dispatcher.overloads:
            continue
        if is_cached(dispatcher, example):
            break
        dispatcher.compile(sig)


def prepare(names: Sequence[str], workers: int = 1, file: TextIO | None = None) -> bool:
    """Before a run whose processes use groups ``names``: if some are cold, say so on stderr and compile
    them (in ``workers`` processes), so the run's workers start with every kernel in the cache.
    True when it compiled."""
    todo = cold(names)
    if not todo:
        return False
    out = file or sys.stderr
    table = groups()
    estimate = max(sum(table[n].seconds for n in b) for b in balance(todo, workers))
    where = f" in {min(workers, len(todo))} processes" if workers > 1 and len(todo) > 1 else ""
    print(f"quad-formation: compiling {', '.join(table[n].title for n in todo)}{where} (first run only, "
          f"~{estimate:.0f} s; {HINT})", file=out, flush=True)
    seconds = warm_up(todo, workers, log=lambda line: print(line, file=out, flush=True))
    print(f"quad-formation: compiled in {seconds:.1f} s", file=out, flush=True)
    _announced.update(todo)
    return True
