"""The one number and seed-list formatter of tables and figure titles."""

from __future__ import annotations

import math
from collections.abc import Sequence


def fmt(x: float | str | None, sci_from: float = 1e5) -> str:
    """4 significant digits, scientific from ``|x| >= sci_from`` and below 1e-3; ``inf`` / ``nan`` as words;
    strings and ``None`` as they are."""
    if x is None or (isinstance(x, str)):
        return str(x)
    if not math.isfinite(x):
        return "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")
    if x != 0 and (abs(x) >= sci_from or abs(x) < 1e-3):
        return f"{x:.3e}"
    return f"{x:.4g}"


def seed_text(seeds: Sequence[int]) -> str:
    """``0-9`` for a run of three or more consecutive seeds, else ``0,3,5``."""
    s = list(seeds)
    return f"{s[0]}-{s[-1]}" if len(s) > 2 and s == list(range(s[0], s[-1] + 1)) else ",".join(map(str, s))
