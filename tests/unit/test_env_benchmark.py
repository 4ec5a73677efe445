"""The benchmark driver: clear errors for missing sections, and a quick smoke run (slow)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPTS = Path(__file__).resolve().parents[2] / "scripts"
sys.path.insert(0, str(SCRIPTS))

import benchmark  # noqa: E402


def test_missing_section_fails_with_a_clear_message(monkeypatch, capsys):
    monkeypatch.setitem(benchmark.SECTIONS, "nowhere", "bench_nowhere")
    with pytest.raises(SystemExit) as exc:
        benchmark.main(["nowhere"])
    assert exc.value.code == 2
    assert "bench_nowhere.py does not exist" in capsys.readouterr().err


def test_unknown_section_is_rejected(capsys):
    with pytest.raises(SystemExit):
        benchmark.main(["gpu"])
    assert "invalid choice" in capsys.readouterr().err


@pytest.mark.slow
def test_env_section_smoke(tmp_path):
    out = tmp_path / "bench.json"
    subprocess.run([sys.executable, str(SCRIPTS / "benchmark.py"), "env", "--quick", "--json", str(out)], check=True)
    data = json.loads(out.read_text())
    for key in ("env_steps_per_s", "agent_steps_per_s", "physics_share", "import_time_s", "first_step_latency_s"):
        assert data[key] > 0, key
    assert 0 < data["physics_share"] < 1.5 and data["section"] == "env"


def test_bare_reference_rk4_is_the_same_physics():
    """The benchmarks' speed reference integrates the package's model (to rounding)."""
    from bare_rk4 import bare_rk4, problem

    from quad_formation_env import dynamics, make_config

    cfg = make_config("paper")
    states, u, p, wind, noise, h, n_sub = problem(cfg, 7)
    out = np.empty_like(states)
    bare_rk4(states, u, p, wind, noise, h, n_sub, out)
    want = dynamics.step(states, u, p, h * n_sub, n_sub, wind_mps=wind, noise=noise)
    np.testing.assert_allclose(out, want, rtol=1e-10, atol=1e-10)


@pytest.mark.slow
def test_vector_section_smoke(tmp_path):
    out = tmp_path / "bench.json"
    subprocess.run([sys.executable, str(SCRIPTS / "benchmark.py"), "vector", "--quick", "--repeats", "1", "--json",
                    str(out)], check=True)
    data = json.loads(out.read_text())
    assert data["section"] == "vector" and data["vec_t1_M16_over_bare"] > 0 and 0 < data["ppo_env_share"] < 1
