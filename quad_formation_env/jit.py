"""numba options shared by the compiled kernels.

``JIT``: every kernel (on-disk cache, no GIL, numpy's float error model).

``LEAF``: ``JIT`` without numba's reference counting (``_nrt=False``), for functions that
allocate nothing and are called in hot loops. With reference counting on, every array
argument of a call and every view (``a[i]``) made in a loop costs an atomic increment and
decrement: a helper taking half a dozen arrays pays ~50 ns a call, more than its
arithmetic (measured: the MPC's input decoding 14 us -> 0.8 us per generation). A leaf
called from a counted function is fine, as long as it returns no array. Cost of the
choice: a leaf cannot create arrays (``np.empty`` fails to compile), so callers pass
scratch space in.
"""

from __future__ import annotations

JIT = {"cache": True, "nogil": True, "error_model": "numpy"}
LEAF = {**JIT, "_nrt": False}
