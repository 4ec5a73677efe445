"""The wall-time record of a resumable command over its invocations (``<out>/invocations.json``;
``quad-formation rl-benchmark`` keeps one): a run killed and rerun is timed as the sum of its
invocations, each known to within the heartbeat."""

from __future__ import annotations

import datetime
import json
import threading
import time
from pathlib import Path
from typing import Any

from .files import atomic_write, jsonable
from .provenance import environment_info


class Invocation:
    """This invocation's line of ``<out>/invocations.json``: the wall-time record of a resumable command
    over every invocation in its folder (start, wall seconds, what it trained, resumed and reused,
    the commit). Rewritten at every ``count`` and every ``heartbeat_s``, so a killed invocation keeps
    the time of its last write."""

    def __init__(self, out: Path, command: str | None = None, heartbeat_s: float = 30.0) -> None:
        self.path = Path(out) / "invocations.json"
        self.t0 = time.monotonic()
        self._lock = threading.Lock()
        env = environment_info()
        self.entry: dict[str, Any] = {
            "started": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "command": command or env["command"], "git_commit": env["git_commit"],
            "load_average_1min": env["load_average_1min"], "wall_s": 0.0, "finished": False,
            "trained": 0, "resumed": 0, "reused": 0, "failed": 0}
        self._write()

        def heartbeat() -> None:
            while True:
                time.sleep(heartbeat_s)
                if self.entry["finished"]:
                    return
                self._write()

        threading.Thread(target=heartbeat, name="benchmark-heartbeat", daemon=True).start()

    def count(self, what: str) -> None:
        """Count a run ``what`` (trained / resumed / reused / failed), or mark the invocation ``finished``."""
        with self._lock:
            if what == "finished":
                self.entry["finished"] = True
            else:
                self.entry[what] += 1
        self._write()

    def entries(self) -> list[dict[str, Any]]:
        """Every invocation recorded in the folder, this one last."""
        try:
            old = json.loads(self.path.read_text())
        except (OSError, ValueError):
            old = []
        return [e for e in old if isinstance(e, dict) and e.get("started") != self.entry["started"]] + [self.entry]

    def _write(self) -> None:
        with self._lock:
            self.entry["wall_s"] = round(time.monotonic() - self.t0, 1)
            text = json.dumps(jsonable(self.entries()), indent=2) + "\n"
            atomic_write(self.path, lambda p: p.write_text(text))


__all__ = ["Invocation"]
