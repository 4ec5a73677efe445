"""Keep numba's on-disk caches of the project's kernels consistent with the sources they call.

numba (0.60-0.68) keys a cached kernel (``cache=True``) on its *own* file only: a kernel in
``core`` that calls a compiled function of ``dynamics`` keeps running the old ``dynamics``
code from its cache after ``dynamics.py`` changes. ``invalidate_stale_caches`` fixes that
for the whole project: every module keeps a stamp ``__pycache__/<module>.nbdeps``, the
SHA-256 of the sources of the project modules it imports (directly, and transitively
through modules with compiled code); when the stamp differs, the module's ``.nbi`` /
``.nbc`` files are deleted, so numba recompiles them on first use.

It runs when ``quad_formation_env`` is imported (before any kernel module is loaded, so
before numba compiles or loads a kernel) and covers ``quad_formation_env`` and ``agents``
(found next to it). It handles numba's default cache location (``__pycache__`` next to the
source); where that is not writable numba uses a user-wide cache that this does not see.
"""

from __future__ import annotations

import hashlib
import importlib.util
import re
from pathlib import Path

PACKAGES = ("quad_formation_env", "agents")
_IMPORT = re.compile(r"^\s*from\s+(\.+[\w.]*|(?:quad_formation_env|agents)(?:\.[\w.]+)?)\s+import\s+\(?([\w ,\n]+)\)?",
                     re.M)


def package_roots(packages: tuple[str, ...] = PACKAGES) -> dict[str, Path]:
    """``{package: folder}`` of the installed packages among ``packages`` (nothing is imported)."""
    roots = {}
    for pkg in packages:
        if pkg == __package__:
            roots[pkg] = Path(__file__).resolve().parent
            continue
        spec = importlib.util.find_spec(pkg)
        if spec is not None and spec.origin:
            roots[pkg] = Path(spec.origin).resolve().parent
    return roots


def _modules(roots: dict[str, Path]) -> dict[str, Path]:
    out = {}
    for pkg, folder in roots.items():
        for path in folder.rglob("*.py"):
            parts = path.relative_to(folder).with_suffix("").parts
            out[".".join((pkg, *parts[:-1])) if parts[-1] == "__init__" else ".".join((pkg, *parts))] = path
    return out


def invalidate_stale_caches(roots: dict[str, Path] | None = None) -> list[str]:
    """Delete the numba cache files of modules whose project imports changed; returns those modules.

    ``roots``: ``{package name: folder}`` (default: ``package_roots()``)."""
    files = _modules(package_roots() if roots is None else roots)
    texts = {name: path.read_text() for name, path in files.items()}
    deps: dict[str, set[str]] = {}
    for name, path in files.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        found: set[str] = set()
        for mod, names in _IMPORT.findall(texts[name]):
            if mod.startswith("."):
                level = len(mod) - len(mod.lstrip("."))
                anchor = package.split(".")[: len(package.split(".")) - level + 1]
                mod = ".".join(anchor + ([mod.lstrip(".")] if mod.lstrip(".") else []))
            targets = [mod] if mod in files else [f"{mod}.{n.strip()}" for n in names.split(",")]
            found |= {t for t in targets if t in files and t != name}
        deps[name] = found
    compiled = {name for name, text in texts.items() if "njit" in text or "@inner" in text}  # jit.inner
    dropped = []
    for name in sorted(compiled):
        path = files[name]
        cache = path.parent / "__pycache__"
        seen, todo = set(), list(deps[name])
        while todo:  # direct imports, and transitively through modules with compiled code
            cur = todo.pop()
            if cur not in seen and cur != name:
                seen.add(cur)
                if cur in compiled:
                    todo.extend(deps[cur])
        digest = hashlib.sha256(b"".join(m.encode() + texts[m].encode() for m in sorted(seen))).hexdigest()
        stamp = cache / f"{path.stem}.nbdeps"
        try:
            if stamp.read_text() == digest:
                continue
        except OSError:
            pass
        cached = list(cache.glob(f"{path.stem}.*.nbi")) + list(cache.glob(f"{path.stem}.*.nbc"))
        try:
            for f in cached:
                f.unlink(missing_ok=True)
            cache.mkdir(exist_ok=True)
            stamp.write_text(digest)
        except OSError:  # a read-only install: numba then caches elsewhere
            continue
        if cached:
            dropped.append(name)
    return dropped
