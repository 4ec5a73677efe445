"""A user's own controller, 20 lines: a PD law on the position error over the env's built-in attitude loop.

`quad-formation compare --policies my_policy:PDPolicy,pid,mpc` flies it beside the baselines
(`examples/own_policy.py` does exactly that).
"""

import numpy as np

from agents import PolicyBase
from quad_formation_env.actions import action_bounds
from quad_formation_env.dynamics import translational_inputs
from quad_formation_env.observations import ObservationLayout


class PDPolicy(PolicyBase):
    """Desired acceleration kp e + kd e_v + a_ref, as a thrust vector [U1, u_x, u_y] (eq. 1)."""

    name = "pd"

    def __init__(self, config, kp=1.2, kd=2.0):
        super().__init__(config)
        self.kp, self.kd = kp, kd
        self.layout = ObservationLayout(config.n_quads, config.preview_steps)
        self.low, self.high, _ = action_bounds(config)

    @classmethod
    def env_overrides(cls, **kwargs):
        return {"action_mode": "translational"}  # [U1, u_x, u_y] over the built-in attitude loop

    def act(self, observations):
        obs, live = self.stack_observations(observations, self.config.agents)
        get = lambda part: self.layout.get(obs, part)  # noqa: E731
        vel = get("state")[:, [1, 3, 5]]
        acc = self.kp * get("position_error") + self.kd * (get("ref_velocity") - vel) + get("ref_acceleration")
        p = self.config.params
        u = translational_inputs(p.mass_kg * (acc + [0.0, 0.0, p.gravity_mps2]))
        u = np.clip(u, self.low, self.high).astype(np.float32)
        return dict(zip(live, u, strict=True))
