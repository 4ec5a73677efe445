"""Seeded results are the same bits with 1 and with 2 threads for torch, numba, OpenMP and BLAS.

``thread_digest.py`` digests a short evaluation of each controller family and a batched vector
env run; it runs here in two fresh interpreters, one per thread setting (thread counts are fixed
when torch and numba load, so one process cannot test both).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS")


def _digest(threads: int) -> dict:
    env = {**os.environ, **{v: str(threads) for v in THREAD_VARS}}
    env.pop("QUAD_FORMATION_THREADS", None)
    out = subprocess.run([sys.executable, str(HERE / "thread_digest.py")], env=env, capture_output=True, text=True,
                         timeout=600, check=True)
    return json.loads(out.stdout)


def test_results_do_not_depend_on_thread_counts():
    one, two = _digest(1), _digest(2)
    assert one["threads"] == {"torch": 1, "numba": 1} and two["threads"] == {"torch": 2, "numba": 2}
    assert one["digests"] == two["digests"]
