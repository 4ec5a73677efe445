"""quad_formation_env.numba_cache: a kernel's cache is dropped when a module it calls changes."""

from __future__ import annotations

import subprocess
import sys
import textwrap

from quad_formation_env import numba_cache

RUN = textwrap.dedent("""
    import sys
    sys.path.insert(0, {root!r})
    from pathlib import Path
    from quad_formation_env.numba_cache import invalidate_stale_caches
    dropped = invalidate_stale_caches({{"pkg": Path({root!r}) / "pkg"}}) if {invalidate} else []
    import pkg.a
    print(pkg.a.g(1.0), ",".join(dropped))
""")


def _run(root, invalidate: bool) -> tuple[float, str]:
    code = RUN.format(root=str(root), invalidate=invalidate)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True)
    value, _, dropped = out.stdout.strip().partition(" ")
    return float(value), dropped


def test_editing_a_callee_recompiles_its_callers(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "b.py").write_text("from numba import njit\n\n\n@njit(cache=True)\ndef f(x):\n    return x + 1.0\n")
    (pkg / "a.py").write_text("from numba import njit\n\nfrom .b import f\n\n\n@njit(cache=True)\n"
                              "def g(x):\n    return 2.0 * f(x)\n")
    assert _run(tmp_path, invalidate=True)[0] == 4.0  # compiled and cached
    assert any((pkg / "__pycache__").glob("a.*.nbi"))
    (pkg / "b.py").write_text("from numba import njit\n\n\n@njit(cache=True)\ndef f(x):\n    return x + 2.0\n")
    value, dropped = _run(tmp_path, invalidate=True)
    assert (value, dropped) == (6.0, "pkg.a")
    assert _run(tmp_path, invalidate=True) == (6.0, "")  # stamps current: nothing dropped


def test_the_project_stamps_are_current_after_import():
    import quad_formation_env  # noqa: F401  (runs the check at import)

    assert numba_cache.invalidate_stale_caches() == []
    assert set(numba_cache.package_roots()) == {"quad_formation_env", "agents"}
