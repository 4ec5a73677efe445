"""numba options shared by the compiled kernels.

``JIT``: every kernel (on-disk cache, no GIL, numpy's float error model, no C-callback wrapper:
nothing takes a kernel's address, and the wrapper is compiled code of its own).

``LEAF``: ``JIT`` without numba's reference counting (``_nrt=False``), for functions that
allocate nothing and are called in hot loops. With reference counting on, every array
argument of a call and every view (``a[i]``) made in a loop costs an atomic increment and
decrement: a helper taking half a dozen arrays pays ~50 ns a call, more than its
arithmetic (measured: the MPC's input decoding 14 us -> 0.8 us per generation). A leaf
called from a counted function is fine, as long as it returns no array. Cost of the
choice: a leaf cannot create arrays (``np.empty`` fails to compile), so callers pass
scratch space in.

``inner``: a ``LEAF`` for functions called from compiled code only, without numba's Python wrapper
(unboxing every argument from Python objects is a sizeable piece of code to compile, for each
specialization). Calling one from Python raises ``TypeError``.

Compile time (the first run with an empty cache) is mostly spent per compiled function and per
level of calls: numba types and lowers each function, and optimizes and emits machine code for
each function's module *with everything it calls linked in*. So the kernels keep call chains
shallow (one entry point per use, ``inline="always"`` for thin wrappers called once) and call
small helpers as plain functions (LLVM inlines them anyway), not ``inline="always"`` (numba then
copies and retypes the helper at every call site).
"""

from __future__ import annotations

from collections.abc import Callable

from numba import njit

JIT = {"cache": True, "nogil": True, "error_model": "numpy", "no_cfunc_wrapper": True}
LEAF = {**JIT, "_nrt": False}


def inner(fn: Callable) -> Callable:
    """``njit(**LEAF, no_cpython_wrapper=True)(fn)``, kept out of numba's Python call table: a call from
    Python (which would jump to the missing wrapper) raises ``TypeError`` instead."""
    dispatcher = njit(**LEAF, no_cpython_wrapper=True)(fn)

    def from_python(*args, **kwargs):
        raise TypeError(f"{fn.__module__}.{fn.__qualname__} runs in compiled code only (no Python wrapper)")

    dispatcher._insert = lambda *args, **kwargs: None  # what add_overload registers for calls from Python
    dispatcher._compile_for_args = from_python  # what a call from Python without a registered overload runs
    return dispatcher
