"""Seeded results stay what they were: a short episode of every registered policy against recorded values.

``recorded_episodes.json`` holds, for every name in ``agents.base.POLICIES``, the rewards,
observations and actions of ``episodes.STEPS`` control steps of the paper scenario with
seed ``episodes.SEED`` (recorded at the commit named in the file, before the issue-10
move). Refactors must reproduce them; on the recording machine they are bit-identical,
the tolerance below only absorbs other CPUs' floating-point differences.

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

from episodes import SCENARIO, SEED, STEPS, run  # noqa: E402

RECORDED = json.loads((HERE / "recorded_episodes.json").read_text())


def test_recording_covers_the_registry():
    from agents.base import POLICIES

    assert sorted(RECORDED["policies"]) == sorted(POLICIES)
    assert (RECORDED["scenario"], RECORDED["seed"], RECORDED["steps"]) == (SCENARIO, SEED, STEPS)


@pytest.mark.parametrize("name", sorted(RECORDED["policies"]))
def test_episode_matches_recording(name):
    expected, got = RECORDED["policies"][name], run(name)
    for key in ("observations", "actions", "rewards"):
        assert len(got[key]) == len(expected[key]), key
        for step, (g, e) in enumerate(zip(got[key], expected[key], strict=True)):
            assert sorted(g) == sorted(e), f"{name} {key} step {step}: agents differ"
            for agent in e:
                np.testing.assert_allclose(np.asarray(g[agent]), np.asarray(e[agent]), rtol=1e-9, atol=1e-12,
                                           err_msg=f"{name} {key} step {step} {agent}")
