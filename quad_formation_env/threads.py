"""Threads of the batched step, and calling compiled kernels without numba's type dispatch.

The knob: ``SwarmCore(..., num_threads=k)`` (and ``QuadFormationVectorEnv(..., num_threads=k)``),
else the environment variable ``QUAD_FORMATION_THREADS``, else all of numba's threads
(``NUMBA_NUM_THREADS``, the number of cores by default). ``QUAD_FORMATION_THREADS=1`` pins
every env to the calling thread. Results never depend on it.

Threading layer: numba's default choice (``tbb`` if installed, else ``omp``, else
``workqueue``), unless ``NUMBA_THREADING_LAYER`` is set. Measured on the 2-core machine, idle,
2 threads against 1 (wall), M = 256: ``SwarmCore.step`` with ``omp`` 1.86-2.0x, ``workqueue``
1.1-1.57x; the vector env (whose serial numpy work sits between the parallel kernels) with
GNU OpenMP's default spin before idle threads sleep (``GOMP_SPINCOUNT`` 300,000) 1.76-1.79x,
with 100,000 1.59-1.71x, with 30,000 1.07-1.42x (waking a sleeping thread costs more than
the kernel saves). Next to one other busy process the spinning threads lose their time
slices (``SwarmCore.step``: 0.75x with the default, 1.36x with ``GOMP_SPINCOUNT=20000``): on
a shared machine set ``GOMP_SPINCOUNT=20000`` (or ``OMP_WAIT_POLICY=passive``) before the first
batched step, or ``QUAD_FORMATION_THREADS=1``. ``SwarmCore`` takes ``PARALLEL_LOCK`` around
its parallel kernel (``workqueue`` must not be entered from two Python threads at once). GNU
OpenMP is not fork-safe: a process that forked from one that ran a parallel step must not run
one itself (the project's process pools use ``forkserver``; single envs never run parallel
kernels).
"""

from __future__ import annotations

import os
import threading

import numba

PARALLEL_LOCK = threading.Lock()
"""Held while a ``SwarmCore`` runs its parallel kernel (see the module docstring)."""

PARALLEL_MIN_QUADS = 256
"""Batches with fewer quads step on one thread. Measured on the 2-core machine (2 threads against
1, wall): ``SwarmCore.step`` with ``omp`` M = 4 (20 quads) 0.61x, M = 16 (80 quads) 1.52x, M = 64
1.79x, but the vector env at M = 16 only 1.00x (its per-step numpy work is serial) for twice the
CPU; ``workqueue`` M = 16 0.72x, M = 64 0.79x."""
THREADS_ENV = "QUAD_FORMATION_THREADS"


def resolve_threads(num_threads: int | None) -> int:
    """The thread count to use: ``num_threads``, else ``$QUAD_FORMATION_THREADS``, else numba's maximum."""
    if num_threads is None:
        raw = os.environ.get(THREADS_ENV, "").strip()
        if not raw:
            return int(numba.config.NUMBA_NUM_THREADS)
        try:
            num_threads = int(raw)
        except ValueError:
            raise ValueError(f"{THREADS_ENV} must be a positive integer, got {raw!r}") from None
    top = int(numba.config.NUMBA_NUM_THREADS)
    if int(num_threads) != num_threads or not 1 <= num_threads <= top:
        raise ValueError(f"num_threads must be an integer in [1, {top}] (NUMBA_NUM_THREADS), got {num_threads}")
    return int(num_threads)


def entry_point(dispatcher, *args):
    """The compiled entry of ``dispatcher`` for the types of ``args`` (compiled or loaded from the cache
    now). Calling it skips numba's per-call type dispatch, which costs ~15 us for bundles of arrays;
    callers must pass arguments of exactly these types."""
    sig = tuple(numba.typeof(a) for a in args)
    dispatcher.compile(sig)
    return dispatcher.overloads[sig].entry_point
