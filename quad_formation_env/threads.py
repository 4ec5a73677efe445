"""Threads of the batched step, and calling compiled kernels without numba's type dispatch.

The knob: ``SwarmCore(..., num_threads=k)`` (and ``QuadFormationVectorEnv(..., num_threads=k)``),
else the environment variable ``QUAD_FORMATION_THREADS``, else all of numba's threads
(``NUMBA_NUM_THREADS``, the number of cores by default). ``QUAD_FORMATION_THREADS=1`` pins
every env to the calling thread. Results never depend on it.

Threading layer: unless ``NUMBA_THREADING_LAYER`` is set, importing the package selects numba's
``workqueue`` layer. Measured on the shared 2-core machine (load ~10, M = 256): 2 threads gave
1.55x the 1-thread wall rate with ``workqueue`` and 0.77x with ``omp`` (its worker threads spin
while waiting and lose their time slices to the other jobs). ``workqueue`` must not be entered
from two Python threads at once, so ``SwarmCore`` takes ``PARALLEL_LOCK`` around its parallel
kernel; set ``NUMBA_THREADING_LAYER=omp`` (or ``tbb``) when your own numba code runs parallel
kernels from several threads.
"""

from __future__ import annotations

import os
import threading

import numba

if not os.environ.get("NUMBA_THREADING_LAYER") and numba.config.THREADING_LAYER == "default":
    numba.config.THREADING_LAYER = "workqueue"
PARALLEL_LOCK = threading.Lock()
"""Held while a ``SwarmCore`` runs its parallel kernel (see the module docstring)."""

PARALLEL_MIN_QUADS = 256
"""Batches with fewer quads step on one thread: measured on the shared 2-core machine, 2 threads
lose below ~300 quads (M = 16: 0.7x, M = 64: 1.0x, M = 256: 1.5x the 1-thread wall rate)."""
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
