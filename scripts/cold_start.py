"""Cold start: wall seconds of a first run with an empty numba cache.

``python scripts/cold_start.py [env|mpc|compare|all] [--repeats K] [--profile]``

Each case runs in a fresh Python subprocess with a fresh temporary ``NUMBA_CACHE_DIR`` (nothing
compiled yet), and the whole subprocess is timed (interpreter start and imports included):

- ``env``: ``import quad_formation_env``, ``parallel_env()``, ``reset(seed=0)``, one ``step`` (mid-box actions);
- ``mpc``: ``agents.lab.evaluation.evaluate("mpc", seeds=[0], record=False)``, the first MPC episode;
- ``compare``: ``quad-formation compare --seeds 0 --no-plots --out TMP`` (every default policy).

Each line prints the case, the wall seconds, the CPU seconds of its processes (user + system: less
sensitive to other load than the wall time, but a background compile on another core adds to it; for
``env`` and ``mpc`` split into the main process's and its child processes') and
``/proc/loadavg`` before the run (the machines are shared: a timing means little without the load).
``--profile`` also lists, for the ``env`` and ``mpc`` cases, the compiled functions and their seconds
(numba's ``numba:compile`` events, inclusive of callees compiled meanwhile), longest first.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time

CASES = {
    "env": """
import quad_formation_env
env = quad_formation_env.parallel_env()
env.reset(seed=0)
actions = {a: (env.action_space(a).low + env.action_space(a).high) / 2 for a in env.agents}
env.step(actions)
""",
    "mpc": """
from agents.lab.evaluation import evaluate
evaluate("mpc", seeds=[0], record=False)
""",
}

SPLIT = """
import atexit as _atexit, resource as _resource, sys as _sys
def _split():
    s, c = _resource.getrusage(_resource.RUSAGE_SELF), _resource.getrusage(_resource.RUSAGE_CHILDREN)
    print(f"SPLIT {s.ru_utime + s.ru_stime} {c.ru_utime + c.ru_stime}", file=_sys.stderr)
_atexit.register(_split)  # registered first: runs last, after the helper processes are reaped
"""

PROFILE = """
import json, time, sys
from numba.core import event
_rows, _stack = [], []
class _L(event.Listener):
    def on_start(self, ev):
        _stack.append(time.perf_counter())
    def on_end(self, ev):
        t0 = _stack.pop()
        d = ev.data['dispatcher']
        _rows.append((time.perf_counter() - t0, f"{d.py_func.__module__}.{d.py_func.__qualname__}", len(_stack)))
event.register("numba:compile", _L())
import atexit
atexit.register(lambda: print("PROFILE " + json.dumps(_rows), file=sys.stderr))
"""


def loadavg() -> str:
    try:
        with open("/proc/loadavg") as f:
            return " ".join(f.read().split()[:3])
    except OSError:
        return "?"


def run_case(name: str, profile: bool = False) -> tuple[float, float, list]:
    """Wall and CPU seconds (its processes' user + system time) of case ``name`` in a fresh process with an
    empty numba cache, and its profile rows."""
    with tempfile.TemporaryDirectory(prefix="numba-cold-") as cache, tempfile.TemporaryDirectory() as out:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        if name == "compare":
            cmd = [sys.executable, "-c", "import sys; from agents.cli.__main__ import main; sys.exit(main())",
                   "compare", "--seeds", "0", "--no-plots", "--out", out, "--quiet"]
        else:
            cmd = [sys.executable, "-c", SPLIT + (PROFILE if profile else "") + CASES[name]]
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
        if proc.returncode:
            sys.stderr.write(proc.stdout + proc.stderr)
            raise SystemExit(f"case {name} failed (exit code {proc.returncode})")
        rows, split = [], None
        for line in proc.stderr.splitlines():
            if line.startswith("PROFILE "):
                rows = json.loads(line[len("PROFILE "):])
            if line.startswith("SPLIT "):
                split = tuple(float(x) for x in line.split()[1:])
        return wall, cpu, rows, split


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("case", nargs="?", default="env", choices=[*CASES, "compare", "all"])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--profile", action="store_true", help="list the compiled functions and their seconds")
    args = parser.parse_args(argv)
    names = [*CASES, "compare"] if args.case == "all" else [args.case]
    for name in names:
        walls, cpus = [], []
        for r in range(args.repeats):
            load = loadavg()
            wall, cpu, rows, split = run_case(name, args.profile and name != "compare")
            walls.append(wall)
            cpus.append(cpu)
            per = f" = {split[0]:.2f} main + {split[1]:.2f} helpers" if split else ""
            print(f"{name}: {wall:.2f} s wall, {cpu:.2f} s CPU{per}  (repeat {r + 1}, load before {load})",
                  flush=True)
            if rows:
                for secs, fn, depth in sorted(rows, reverse=True)[:40]:
                    print(f"    {secs:6.2f} s  {'  ' * depth}{fn}")
        print(f"{name}: median {statistics.median(walls):.2f} s wall, {statistics.median(cpus):.2f} s CPU of "
              f"{len(walls)} (load after {loadavg()})", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
