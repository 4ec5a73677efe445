"""Markdown tables of the studies, read from their JSON dict (``Study.to_dict()`` or a saved ``<kind>.json``)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from .formatting import fmt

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
    """The display name of a policy: its preset's label (``agents.presets``), else the spec itself."""
    from agents.presets import DEPRECATED, PRESETS

    preset = PRESETS.get(DEPRECATED.get(policy, policy))
    return preset.label if preset is not None else policy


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


def paired_ratio(result: dict[str, Any], reference: dict[str, Any], metric: str = "iae") -> tuple[float, float, float]:
    """``(mean, low, high)``: the mean over seeds of ``metric / reference's metric`` on the same seed, and
    its 95 % t interval (NaN bounds with one seed). Only seeds both results flew are paired."""
    from scipy import stats

    ref = {e["seed"]: number(e["metrics"][metric]) for e in reference["episodes"]}
    r = np.array([number(e["metrics"][metric]) / ref[e["seed"]] for e in result["episodes"] if e["seed"] in ref])
    if r.size == 0:
        return math.nan, math.nan, math.nan
    if r.size == 1 or not np.all(np.isfinite(r)):
        return float(r.mean()), math.nan, math.nan
    half = float(stats.t.ppf(0.975, r.size - 1) * r.std(ddof=1) / math.sqrt(r.size))
    return float(r.mean()), float(r.mean()) - half, float(r.mean()) + half


def hierarchy_table(data: dict[str, Any], case: str | None = None) -> str:
    """Markdown: one row per policy with its loops and rates, IAE, the paired IAE ratio to the first
    policy (the reference, 95 % interval), Table 2 violations (share of the rate samples) and the
    other figures; every count on the scenario's 4 Hz grid."""
    case = case or data["cases"][0]["label"]
    results = data["results"][case]
    loops = data["settings"].get("loops", {})
    ref_name = next((p for p in data["policies"] if p in results), None)
    rows = []
    for p in data["policies"]:
        if p not in results:
            continue
        res = results[p]
        mean, lo, hi = paired_ratio(res, results[ref_name])
        ratio = "1" if p == ref_name else (fmt(mean) if math.isnan(lo) else f"{fmt(mean)} [{lo:.2f}, {hi:.2f}]")
        viol = number(res["summary"]["violations"]["mean"])
        samples = res["summary"].get("rate_samples", {}).get("mean")
        share = f" ({100 * viol / number(samples):.1f} %)" if samples else ""
        rows.append([label(p), loops.get(p, ""), mean_std(res, "iae"), ratio, f"{fmt(viol)}{share}",
                     mean_std(res, "formation_rmse_m"), mean_std(res, "min_pair_distance_m"),
                     mean_std(res, "collisions"), mean_std(res, "crashes"), mean_std(res, "ms_per_period"),
                     _done(res)])
    head = ["controller", "loops (rates)", "IAE (eq. 48)", f"IAE / {label(ref_name)} (paired, 95 % CI)",
            "Table 2 violations (share of rate samples)", "formation RMSE [m]", "min. distance [m]", "collisions",
            "crashes", "control ms / 0.25 s (wall, at the run's load)", "completed"]
    return _md(head, rows) + _skip_notes(data, [case]) + tuning_note(data)


def tuning_note(data: dict[str, Any]) -> str:
    """The line under a table saying how each row's settings were tuned (``settings["tuning"]``)."""
    tuning = data["settings"].get("tuning") or {}
    parts = [f"{label(p)}: {tuning[p]}" for p in data["policies"] if p in tuning]
    return ("\n\nTuning (`quad-formation tune`, the same trial budget and tuning seeds for every row): "
            + "; ".join(parts) + ".") if parts else ""
