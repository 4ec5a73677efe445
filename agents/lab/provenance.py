"""Provenance of a run: package versions, Python, machine, load and the git state (``environment_info``), and
the fingerprint of the code that flies an episode (``code_fingerprint``)."""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import os
import platform
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

PACKAGES = ("numpy", "numba", "torch", "gymnasium", "pettingzoo", "stable-baselines3", "quad-formation")
"""Distributions whose versions ``environment_info`` records."""

FINGERPRINT_PACKAGES = ("numpy", "numba", "torch", "stable-baselines3", "gymnasium", "pettingzoo")
"""Distributions whose versions are part of ``code_fingerprint``."""

SOURCE_FILES = ("quad_formation_env/**/*.py", "agents/**/*.py", "agents/weights/*")
"""What ``code_fingerprint`` hashes, relative to the folder holding both packages: the env, the controllers,
the harness and the shipped weights."""

SOURCE_EXCLUDED = ("agents/cli/",)
"""Left out of the hash: the console script only turns options into ``EpisodeTask`` s, whose settings are
compared on their own; its edits (help texts, new commands) change no episode."""


def _git(*args: str) -> str:
    try:
        return subprocess.run(["git", *args], capture_output=True, text=True, timeout=10,
                              cwd=Path(__file__).resolve().parent).stdout
    except (OSError, subprocess.SubprocessError):
        return ""


def environment_info() -> dict[str, Any]:
    """Package versions (``importlib.metadata``), Python, platform, CPU model, cores, load, git commit
    and the tracked files modified since (a run on uncommitted code says so)."""
    versions = {pkg: _version(pkg) for pkg in PACKAGES}
    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    commit = _git("rev-parse", "--short", "HEAD").strip() or "unknown"
    dirty = [line[3:] for line in _git("status", "--porcelain", "--untracked-files=no").splitlines()]
    return {"python": platform.python_version(), "platform": platform.platform(), "cpu_model": cpu,
            "cpu_count": os.cpu_count(), "load_average_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
            "packages": versions, "git_commit": commit, "git_modified": dirty,
            "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]])}


def _version(pkg: str) -> str:
    try:
        return importlib.metadata.version(pkg)
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


def source_sha256(root: str | Path, patterns: Sequence[str] = SOURCE_FILES,
                  excluded: Sequence[str] = SOURCE_EXCLUDED) -> str:
    """SHA-256 over the relative path and content of every file under ``root`` matching ``patterns``
    (``Path.glob``), in path order, but those whose relative path starts with one of ``excluded``."""
    root = Path(root)
    files = {p.relative_to(root).as_posix(): p for pattern in patterns for p in root.glob(pattern) if p.is_file()}
    h = hashlib.sha256()
    for rel in sorted(files):
        if rel.startswith(tuple(excluded)) or "__pycache__" in rel.split("/"):
            continue
        h.update(f"{rel}\0{hashlib.sha256(files[rel].read_bytes()).hexdigest()}\n".encode())
    return h.hexdigest()


@functools.cache
def code_fingerprint() -> dict[str, Any]:
    """What made a stored episode besides its settings: the package version, ``source_sha256`` of the installed
    packages and the versions of ``FINGERPRINT_PACKAGES``; computed once per process."""
    import agents
    import quad_formation_env

    return {"package_version": quad_formation_env.__version__,
            "source_sha256": source_sha256(Path(agents.__file__).resolve().parents[1]),
            "packages": {pkg: _version(pkg) for pkg in FINGERPRINT_PACKAGES}}
