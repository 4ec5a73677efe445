"""``scripts/benchmark.py scale --quick``: every executor runs the same compare (slow: it starts
worker processes and a Ray instance)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_scale_section_quick(tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "scale.json"
    subprocess.run([sys.executable, str(ROOT / "scripts" / "benchmark.py"), "scale", "--quick", "--scale-only",
                    "compare", "--json", str(out)], check=True, cwd=ROOT, timeout=900)
    data = json.loads(out.read_text())
    assert data["identical_results"] is True and data["episodes"] == 4
    for name in ("serial", "workers2", "ray2", "ray_existing"):
        assert data[f"{name}_wall_s"] > 0
    assert data["workers2_speedup"] == pytest.approx(data["serial_wall_s"] / data["workers2_wall_s"])
