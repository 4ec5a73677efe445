"""The shipped RNN is a model of the plant (issue 12): checked on fresh data it never saw.

A new dithered PID data set (seed 101, all episodes held out) goes through the Fig. 9
report. No learned model may beat the analytic noise floor or the oracle (true plant
parameters) by more than the sampling error one step ahead or on the open-loop segments; the
RNN may not beat the oracle on the 3-step closed-loop windows either (the first release's
artefact: 0.17 rad against the oracle's 0.22); and every RNN step gain lies within 15 % of
the noise-free true plant's at 1-3 periods.
"""

from __future__ import annotations

import pytest

from agents.lab import datagen, identification
from agents.lab.prediction_report import fig9_report


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    root = tmp_path_factory.mktemp("honest")
    cfg = datagen.DataConfig.dithered(n_episodes=4, split_fractions=(0.0, 0.0, 1.0))
    path = datagen.save(*datagen.generate(cfg, seed=101), root / "fresh.npz")[0]
    return fig9_report(root / "out", data=path, plot=False)


def test_no_learned_model_beats_the_oracle_or_the_floor(report):
    for sub, models in report["checks"].items():
        for model, checks in models.items():
            strict = [k for k in checks["beats_oracle"] + checks["beats_floor"] if k != "h3" or model != "FNN"]
            assert not strict, (sub, model, checks, report["rmse"][sub], report["floor"][sub])


def test_shipped_rnn_step_gains_within_15_percent(report):
    for sub in identification.SUBSYSTEMS:
        gains = report["gains"][sub]["RNN"]
        assert identification.gains_within(gains), (sub, gains)
