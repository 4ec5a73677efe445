"""Robustness of the MPC cost weights: IAE over ``q_velocity x rho`` (and the terminal-cost scale).

``weight_sweep`` flies
one MPC (default the registry's ``mpc``) on the tuning seeds 100-104 for every combination of
``q_velocity`` (all three axes) in ``Q_VELOCITIES``, ``rho`` in ``RHOS`` and terminal scale in
``terminal_scales``, with common random numbers, and marks a setting *diverged* when its mean IAE
exceeds ``DIVERGED_FACTOR`` x the best mean of its terminal scale. ``weight_table`` renders the result
(a JSON-ready dict) as markdown. ``scripts/sweep_mpc_weights.py`` regenerates it.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .evaluation import evaluate
from .files import jsonable
from .formatting import fmt, seed_text
from .progress import progress_bar
from .provenance import environment_info

Q_VELOCITIES = (0.0, 0.1, 0.3, 1.0)
RHOS = (0.1, 0.5, 1.0)
SEEDS = (100, 101, 102, 103, 104)
DIVERGED_FACTOR = 2.0


def weight_sweep(policy: str = "mpc", q_velocities: Sequence[float] = Q_VELOCITIES, rhos: Sequence[float] = RHOS,
                 seeds: Sequence[int] = SEEDS, terminal_scales: Sequence[float | None] = (None,),
                 scenario: str = "paper", overrides: dict[str, Any] | None = None, progress: bool = True,
                 log: Callable[[str], None] = print) -> dict[str, Any]:
    """Evaluate ``policy`` for every ``(terminal scale, q_velocity, rho)``; ``None`` = the policy's default scale.

    Returns ``{"settings", "cells": [{"terminal_scale", "q_velocity", "rho", "iae": [per seed],
    "iae_mean", "iae_std", "violations_mean", "crashes", "diverged"}], "best", "environment",
    "wall_s"}``."""
    t0 = time.perf_counter()
    env_info = environment_info()
    grid = list(itertools.product(terminal_scales, q_velocities, rhos))
    bar = progress_bar(len(grid), progress, f"{policy} weight sweep", unit="setting")
    cells = []
    for term, qv, rho in grid:
        kw: dict[str, Any] = {"q_velocity": (float(qv),) * 3, "rho": float(rho)}
        if term is not None:
            kw["terminal_scale"] = float(term)
        res = evaluate(policy, scenario, seeds, overrides, record=False, policy_kwargs=kw)
        iae = res.metric("iae")
        cells.append({"terminal_scale": term, "q_velocity": float(qv), "rho": float(rho), "iae": iae.tolist(),
                      "iae_mean": float(np.mean(iae)), "iae_std": float(np.std(iae, ddof=1)) if len(iae) > 1 else 0.0,
                      "violations_mean": float(np.mean(res.metric("violations"))),
                      "crashes": int(np.sum(res.metric("crashes")))})
        bar.update(1)
    bar.close()
    best = {}
    for term in terminal_scales:
        mine = [c for c in cells if c["terminal_scale"] == term]
        b = min(c["iae_mean"] for c in mine)
        best[str(term)] = b
        for c in mine:
            c["diverged"] = bool(not np.isfinite(c["iae_mean"]) or c["iae_mean"] > DIVERGED_FACTOR * b)
    n_div = sum(c["diverged"] for c in cells)
    log(f"{len(cells)} settings, {n_div} diverged (IAE > {DIVERGED_FACTOR:g} x the best of its terminal scale)")
    return jsonable({
        "policy": policy, "scenario": scenario, "seeds": [int(s) for s in seeds],
        "settings": {"q_velocities": list(q_velocities), "rhos": list(rhos), "terminal_scales": list(terminal_scales),
                     "overrides": dict(overrides or {}), "diverged_factor": DIVERGED_FACTOR},
        "cells": cells, "best": best, "environment": env_info, "wall_s": time.perf_counter() - t0,
    })


def weight_table(data: dict[str, Any]) -> str:
    """Markdown: per terminal scale, rows q_velocity, columns rho; cells ``IAE ± std (violations)``,
    a diverged setting in bold with "diverged"."""
    out = []
    rhos, qvs = data["settings"]["rhos"], data["settings"]["q_velocities"]
    for term in data["settings"]["terminal_scales"]:
        name = "the policy's default" if term is None else f"{term:g}"
        out += [f"{data['policy']}, terminal cost scale {name}, seeds {seed_text(data['seeds'])} "
                f"(IAE mean ± std, mean Table 2 violations in brackets):", "",
                "| q_velocity \\ rho | " + " | ".join(f"{r:g}" for r in rhos) + " |",
                "|---|" + "---|" * len(rhos)]
        for qv in qvs:
            cells = []
            for rho in rhos:
                c = next(c for c in data["cells"] if c["terminal_scale"] == term and c["q_velocity"] == qv
                         and c["rho"] == rho)
                text = f"{fmt(c['iae_mean'])} ± {c['iae_std']:.2g} ({c['violations_mean']:.0f})"
                cells.append(f"**{text} diverged**" if c["diverged"] else text)
            out.append(f"| {qv:g} | " + " | ".join(cells) + " |")
        out.append("")
    return "\n".join(out).rstrip() + "\n"
