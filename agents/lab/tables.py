"""Markdown tables of the studies, read from their JSON dict (``Study.to_dict()`` or a saved ``<kind>.json``)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from .formatting import fmt

LABELS = {"pid": "PID", "pid_translational": "PID (translational)", "mpc": "MPC (nominal model)",
          "rnn_mpc": "RNN-DE-MPC", "ppo": "PPO"}
"""Display names of the registry's policies."""
PAPER_TABLE4 = {"rnn_mpc": 1.3983, "mpc": 2.3453}
"""The paper's Table 4 (IAE of eq. 48, one run, no seeds stated)."""
TABLE_METRICS = (
    ("iae", "IAE (eq. 48)"), ("formation_rmse_m", "formation RMSE [m]"), ("path_rmse_m", "path RMSE [m]"),
    ("min_pair_distance_m", "min. distance [m]"), ("collisions", "collisions"), ("comm_losses", "comm. losses"),
    ("violations", "violations"), ("crashes", "crashes"), ("ms_per_step", "ms / step"),
)
"""(metric key of ``compute_metrics``, column header) of the comparison table."""


def number(v: Any) -> float:
    """A JSON summary value as a float (``"Infinity"`` / ``"inf"`` strings included)."""
    return float(v) if not isinstance(v, str) else float(v.replace("Infinity", "inf"))


def mean_std(result: dict[str, Any], metric: str) -> str:
    """``mean ± std`` of a metric in a result's JSON summary (single seed: the value)."""
    s = result["summary"].get(metric)
    if s is None:
        return "-"
    mean, std = number(s["mean"]), number(s["std"])
    if len(result["seeds"]) == 1 or not math.isfinite(mean):
        return fmt(mean)
    return f"{fmt(mean)} ± {fmt(float(f'{std:.2g}'))}"


def _done(result: dict[str, Any]) -> str:
    eps = result["episodes"]
    return f"{sum(e['completed'] for e in eps)}/{len(eps)}"


def _md(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows])


def label(policy: str) -> str:
    """The display name of a registry policy."""
    return LABELS.get(policy, policy)


def metrics_table(data: dict[str, Any], case: str | None = None) -> str:
    """Markdown: one row per policy of one condition (default the first), every ``TABLE_METRICS``
    column as mean ± std over seeds, completed episodes; skipped policies listed below."""
    case = case or data["cases"][0]["label"]
    results = data["results"][case]
    rows = [[label(p), *(mean_std(results[p], m) for m, _ in TABLE_METRICS), _done(results[p])]
            for p in data["policies"] if p in results]
    text = _md(["controller", *(h for _, h in TABLE_METRICS), "completed"], rows)
    return text + _skip_notes(data, [case])


def iae_table(data: dict[str, Any], head: str = "condition") -> str:
    """Markdown: one row per condition, one IAE column (mean ± std) per policy; an episode that
    did not fly to the end is marked ``(done/total)``; skipped cells read ``n/a``."""
    pols = data["policies"]
    rows = []
    for c in data["cases"]:
        res, cells = data["results"][c["label"]], [c["label"]]
        for p in pols:
            if p not in res:
                cells.append("n/a")
                continue
            done = _done(res[p])
            ok = done.split("/")[0] == done.split("/")[1]
            cells.append(mean_std(res[p], "iae") + ("" if ok else f" ({done} done)"))
        rows.append(cells)
    return _md([head, *(label(p) for p in pols)], rows) + _skip_notes(data, [c["label"] for c in data["cases"]])


def _skip_notes(data: dict[str, Any], cases: Sequence[str]) -> str:
    notes = [f"- {label(p)} on {c}: skipped ({why})" for c in cases for p, why in data["skipped"].get(c, {}).items()]
    return ("\n\n" + "\n".join(notes)) if notes else ""
