"""RNN-DE-MPC identified on the plant it flies: cache, atomic writes, harness-only row."""

from __future__ import annotations

import numpy as np
import pytest

import quad_formation_env
from agents.lab import identified
from agents.lab.datagen import DataConfig
from agents.lab.evaluation import evaluate
from agents.lab.identified import IdentifiedRNNMPC, identify, plant_key
from agents.presets import PRESETS, public_presets
from agents.rnn_mpc import load_rnn_weights
from quad_formation_env.config import make_config
from quad_formation_env.params import PlantEffects

SMALL = DataConfig.dithered(n_episodes=3, episode_s=20.0)
"""A tiny identification set (the real one: 24 x 100 s)."""


def _plant(scale: float = 1.0):
    return make_config("paper", effects=PlantEffects.paper().scaled(scale), **IdentifiedRNNMPC.env_overrides())


def test_identify_caches_per_plant_and_writes_atomically(tmp_path, monkeypatch):
    plant = _plant(0.0)
    folder = identify(plant, root=tmp_path, data_config=SMALL)
    assert folder.name == plant_key(plant, data_config=SMALL)
    weights, metas = load_rnn_weights(folder)
    assert set(weights) == {"translational", "rotational"}
    assert metas["translational"]["metadata"]["seed"] == identified.SEED
    assert not (folder / "data.npz").exists() and (folder / "data.json").exists()  # the data's metadata stays
    # the same plant is read back, not identified again
    monkeypatch.setattr("agents.lab.datagen.generate", lambda *a, **k: pytest.fail("identified twice"))
    assert identify(plant, root=tmp_path, data_config=SMALL) == folder
    # another plant gets another key; a fit that fails leaves neither its folder nor a temporary one
    monkeypatch.undo()

    def broken(*args, **kwargs):
        raise RuntimeError("killed mid-fit")

    monkeypatch.setattr("agents.lab.rnn_training.fit_and_save", broken)
    other = _plant(2.0)
    assert plant_key(other, data_config=SMALL) != folder.name
    with pytest.raises(RuntimeError, match="mid-fit"):
        identify(other, root=tmp_path, data_config=SMALL)
    assert sorted(p.name for p in tmp_path.iterdir() if p.is_dir()) == [folder.name]


def test_identified_row_is_harness_only_and_checks_its_arguments(tmp_path):
    assert PRESETS["rnn_mpc/identified"].harness_only and "rnn_mpc/identified" not in {p.name for p in public_presets()}
    env = quad_formation_env.parallel_env("paper", **IdentifiedRNNMPC.env_overrides())
    with pytest.raises(ValueError, match="harness"):
        IdentifiedRNNMPC(env.public_config)
    with pytest.raises(ValueError, match="weights_dir"):
        IdentifiedRNNMPC(env.public_config, plant=_plant(), weights_dir=tmp_path)


@pytest.mark.slow
def test_identified_on_the_nominal_plant_ties_the_nominal_mpc(tmp_path, monkeypatch):
    """Effects off: nothing to learn beyond the nominal model, so the identified RNN-DE-MPC ties the
    conventional MPC (tuning seeds 100-101; measured 1.002x on seeds 100-104)."""
    monkeypatch.setenv(identified.IDENTIFIED_DIR_ENV, str(tmp_path))
    ov = {"effects": PlantEffects()}
    rnn = evaluate("rnn_mpc_identified", "paper", [100, 101], ov, record=False).metric("iae")
    mpc = evaluate("mpc", "paper", [100, 101], ov, record=False).metric("iae")
    assert abs(np.mean(rnn) / np.mean(mpc) - 1.0) < 0.05
