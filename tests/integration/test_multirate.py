"""Common random numbers across control rates, seen through the harness and the 4 Hz metric grid."""

from __future__ import annotations

import numpy as np
import pytest

from agents.base import PolicyBase
from agents.lab.evaluation import evaluate


class _Hold(PolicyBase):
    """Open loop: every agent holds ``[U1, u_x, u_y]`` (translational mode) or ``[U1, 0, 0, 0]``."""

    name = "hold"

    def act(self, observations):
        hover = self.config.params.hover_thrust_n
        u = [hover, 0.05, -0.03] if self.config.action_mode == "translational" else [hover, 0.0, 0.0, 0.0]
        return {a: np.array(u, np.float32) for a in observations}


def _factory(hz, mode):
    def make(config):
        return _Hold(config)

    make.env_overrides = lambda **_: {"control_hz": hz, "action_mode": mode}
    make.name = f"hold_{hz:g}"
    return make


@pytest.mark.parametrize("mode", ["thrust_torque", "translational"])
def test_a_seed_scores_the_same_at_any_control_rate(mode):
    """The same open-loop inputs at 4 Hz and at 20 Hz meet the same disturbance realization (issue 15)
    and are scored on the same 4 Hz grid: every metric agrees."""
    seconds = 10.0 if mode == "translational" else 2.0  # open-loop torques: before the noise tumbles a quad
    slow = evaluate(_factory(4.0, mode), "paper", [7], overrides={"duration_s": seconds})
    fast = evaluate(_factory(20.0, mode), "paper", [7], overrides={"duration_s": seconds})
    a, b = slow.episodes[0].metrics, fast.episodes[0].metrics
    assert fast.episodes[0].record.states.shape[0] == 5 * (slow.episodes[0].record.states.shape[0] - 1) + 1
    np.testing.assert_allclose(fast.episodes[0].record.states[::5], slow.episodes[0].record.states, rtol=1e-9,
                               atol=1e-9)
    for key in ("iae", "iae_position", "iae_attitude", "path_rmse_m", "formation_rmse_m", "min_pair_distance_m"):
        assert a[key] == pytest.approx(b[key], rel=1e-9), key
    for key in ("violations", "rate_samples", "collisions", "comm_losses", "crashes"):
        assert a[key] == b[key], key
    assert a["crashes"] == 0 and a["iae"] > 0.01  # the open loop drifts with the noise: a real, non-trivial realization
