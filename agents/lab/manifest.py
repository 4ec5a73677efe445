"""What a run wrote: ``<out>/<stem>_manifest.json``, and the same run's earlier leftovers set aside.

Every ``quad-formation`` command with an output folder records, when it finishes, the
files it wrote (relative path, bytes, SHA-256) with the command line and the time, in a
manifest named after what it produced (``compare_manifest.json``, ``sweep_manifest.json``,
``pid_paper_manifest.json`` for ``evaluate --policy pid --scenario paper``...). The files
the *previous* manifest of that name listed that this run did not write again are stale
(e.g. a policy left out of the new ``compare``): they move to ``<out>/previous-<time of
that run>/`` instead of sitting beside the new summary, so nothing is lost and nothing is
mixed. Files no manifest of that name lists are never touched (so ``evaluate`` of two
policies into one folder keeps both); ``episodes/`` (the harness's resume store) is not
part of a manifest.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
from pathlib import Path
from typing import Any

MANIFEST = "manifest.json"
"""Suffix of every manifest's file name: ``<stem>_manifest.json``."""
EXCLUDED = ("episodes/", "previous-")
"""Relative path prefixes a manifest neither lists nor moves."""


def snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    """``{relative path: (size, mtime_ns)}`` of the files under ``folder`` (empty if it does not exist)."""
    if not folder.is_dir():
        return {}
    out = {}
    for path in folder.rglob("*"):
        rel = path.relative_to(folder).as_posix()
        if path.is_file() and not rel.endswith((MANIFEST, ".tmp")) and not rel.startswith(EXCLUDED):
            st = path.stat()
            out[rel] = (st.st_size, st.st_mtime_ns)
    return out


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def record_run(folder: Path, before: dict[str, tuple[int, int]], command: str, stem: str = "run") -> Path | None:
    """Write ``folder/<stem>_manifest.json`` for the files new or changed since ``before`` (a
    ``snapshot`` taken when the run started) and move the stale files of the previous run with
    the same manifest aside. Returns the manifest path (None if the folder does not exist)."""
    if not folder.is_dir():
        return None
    now = snapshot(folder)
    written = sorted(rel for rel, sig in now.items() if before.get(rel) != sig)
    path = folder / f"{stem}_{MANIFEST}"
    previous: dict[str, Any] = {}
    if path.is_file():
        try:
            previous = json.loads(path.read_text())
        except (OSError, ValueError):
            previous = {}
    stale = [f["path"] for f in previous.get("files", []) if isinstance(f, dict) and "path" in f
             and f["path"] not in written and (folder / f["path"]).is_file()]
    moved_to = None
    if stale:
        stamp = str(previous.get("finished_utc", "unknown")).replace(":", "").replace("-", "")[:15]
        moved_to = folder / f"previous-{stamp}"
        for rel in stale:
            dst = moved_to / rel
            dst.parent.mkdir(parents=True, exist_ok=True)
            (folder / rel).replace(dst)
    manifest = {
        "command": command,
        "finished_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "files": [{"path": rel, "bytes": now[rel][0], "sha256": _sha256(folder / rel)} for rel in written],
        "moved_from_previous_run": {"to": moved_to.name, "files": stale} if moved_to else None,
    }
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(manifest, indent=2) + "\n")
    tmp.replace(path)
    return path
