"""Shared test setup: headless matplotlib, small configurations."""

from __future__ import annotations

import os

os.environ.setdefault("MPLBACKEND", "Agg")

# numba cache hygiene happens in the package: ``import quad_formation_env`` runs
# ``quad_formation_env.numba_cache.invalidate_stale_caches`` before any kernel loads.

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from quad_formation_env import make_config  # noqa: E402
from quad_formation_env.params import Disturbance, PlantEffects  # noqa: E402


@pytest.fixture
def paper_config():
    """The paper preset."""
    return make_config("paper")


@pytest.fixture
def quiet_config():
    """Paper formation with a nominal plant, no noise and no initial spread (deterministic physics)."""
    return make_config("paper", effects=PlantEffects(), disturbance=Disturbance(enabled=False),
                       initial_position_std_m=0.0)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
