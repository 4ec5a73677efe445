"""Seeded results stay what they were: a short episode of every registered policy against recorded values.

``recorded_episodes.json`` holds, for every shipped preset (``agents.presets``), the rewards,
observations, actions and metrics of ``episodes.STEPS`` control steps of the paper scenario
with seed ``episodes.SEED``, and the ``floating_point_signature`` of the machine that recorded
them. Refactors must reproduce them:

- on a machine with the recording's signature (same CPU features, libm and numerical package
  versions) bit for bit;
- elsewhere within ``RTOL`` / ``ATOL``: another CPU may round a few operations differently
  (numpy's SIMD loops dispatch on the CPU's vector units; the RNN kernel fuses multiply-adds
  where the CPU has FMA), each such difference is a float64 rounding that the float32
  observations and actions either absorb or turn into one float32 rounding (2^-24 relative);
  over ``STEPS`` steps of feedback a few of them add up, hence 64 of them. The episode's IAE
  and other metrics must agree to ``METRIC_RTOL``.

An *intentional* behaviour change re-records the values in the same commit
(``PYTHONPATH=. python tests/regression/record.py``) and says why in the message.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from episodes import SCENARIO, SEED, STEPS, floating_point_signature, run  # noqa: E402

RECORDED = json.loads((HERE / "recorded_episodes.json").read_text())
SAME_MACHINE = RECORDED["floating_point_signature"] == floating_point_signature()
FLOAT32_ROUNDING = 2.0**-24
RTOL = 64 * FLOAT32_ROUNDING
ATOL = 64 * FLOAT32_ROUNDING
"""Absolute floor for values near zero (observations and actions are O(1) to O(10))."""
METRIC_RTOL = 1e-5


def test_recording_covers_the_registry():
    from agents.presets import public_presets

    assert sorted(RECORDED["policies"]) == sorted(p.name for p in public_presets())
    assert (RECORDED["scenario"], RECORDED["seed"], RECORDED["steps"]) == (SCENARIO, SEED, STEPS)


@pytest.mark.parametrize("name", sorted(RECORDED["policies"]))
def test_episode_matches_recording(name):
    expected, got = RECORDED["policies"][name], run(name)
    for key in ("observations", "actions", "rewards"):
        assert len(got[key]) == len(expected[key]), key
        for step, (g, e) in enumerate(zip(got[key], expected[key], strict=True)):
            assert sorted(g) == sorted(e), f"{name} {key} step {step}: agents differ"
            for agent in e:
                msg = f"{name} {key} step {step} {agent}"
                if SAME_MACHINE:
                    np.testing.assert_array_equal(np.asarray(g[agent]), np.asarray(e[agent]), err_msg=msg)
                else:
                    np.testing.assert_allclose(np.asarray(g[agent]), np.asarray(e[agent]), rtol=RTOL, atol=ATOL,
                                               err_msg=msg)
    assert sorted(got["metrics"]) == sorted(expected["metrics"])
    for metric, value in expected["metrics"].items():
        if SAME_MACHINE:
            assert got["metrics"][metric] == value or (np.isnan(value) and np.isnan(got["metrics"][metric])), metric
        else:
            np.testing.assert_allclose(got["metrics"][metric], value, rtol=METRIC_RTOL, atol=ATOL, err_msg=metric)
