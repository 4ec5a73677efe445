"""The oracle reference MPC: harness only, the conventional MPC with the true plant model."""

from __future__ import annotations

import numpy as np
import pytest

import quad_formation_env
from agents.lab.evaluation import evaluate
from agents.lab.oracle import OracleMPC
from agents.mpc import HierarchicalMPC
from agents.presets import PRESETS, public_presets
from quad_formation_env.config import make_config
from quad_formation_env.params import PlantEffects, pack


def test_oracle_is_harness_only_and_needs_the_plant():
    assert PRESETS["mpc/oracle"].harness_only and "mpc/oracle" not in {p.name for p in public_presets()}
    env = quad_formation_env.parallel_env("paper", **OracleMPC.env_overrides())
    with pytest.raises(ValueError, match="harness"):
        OracleMPC(env.public_config)
    plant = make_config("paper", **OracleMPC.env_overrides())
    mpc = OracleMPC(env.public_config, plant=plant)
    assert isinstance(mpc, HierarchicalMPC) and mpc.predictor.name == "oracle"
    # the oracle's model is the true plant: a 10 % heavier quad sinks at the nominal hover thrust
    x0 = np.zeros((1, 6))
    u = np.array([[[plant.params.mass_kg * plant.params.gravity_mps2, 0.0, 0.0]]])
    z = mpc.predictor.predict("translational", x0, u)[0, 0, 5]
    assert z < -0.1 and np.isclose(pack(plant.params, plant.effects)[0], 1.1 * plant.params.mass_kg)


def test_oracle_flies_and_equals_the_nominal_mpc_without_plant_effects():
    ov = {"duration_s": 4.0, "effects": PlantEffects()}
    oracle = evaluate("oracle_mpc", "paper", [0], ov, record=False)
    nominal = evaluate("mpc", "paper", [0], ov, record=False, policy_kwargs=dict(PRESETS["mpc/oracle"].kwargs))
    assert oracle.episodes[0].completed
    np.testing.assert_allclose(oracle.metric("iae"), nominal.metric("iae"), rtol=1e-9)


def test_reference_rows_fly_the_settings_of_what_they_are_a_reference_for():
    without_model = {k: v for k, v in PRESETS["rnn_mpc"].kwargs.items() if k != "predictor"}
    assert dict(PRESETS["mpc/oracle"].kwargs) == without_model == dict(PRESETS["rnn_mpc/identified"].kwargs)
    assert dict(PRESETS["mpc/exact"].kwargs) == dict(PRESETS["mpc"].kwargs)
    assert dict(PRESETS["mpc/fast-exact"].kwargs) == dict(PRESETS["mpc/fast"].kwargs)
