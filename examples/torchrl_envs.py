"""torchrl takes the env unmodified: ``PettingZooWrapper`` (with and without masks) and ``GymEnv``.

    pip install 'quad-formation[torchrl]'
    python examples/torchrl_envs.py

Crashed quads leave the PettingZoo env; with ``use_mask=True`` torchrl marks them in
``(group, "mask")``. Every info entry is a number or an array (``reward_<term>``,
``crash_reason`` as an int code), so torchrl builds specs for all of them.
``GymEnv("QuadFormation-v0", ...)`` forwards extra keywords to the env; unknown ones are a
``TypeError``, which is what torchrl's ``frameskip`` probe expects.
"""

from __future__ import annotations

from torchrl.envs import GymEnv
from torchrl.envs.libs.pettingzoo import PettingZooWrapper
from torchrl.envs.utils import check_env_specs

import quad_formation_env as qf


def main() -> None:
    for use_mask in (True, False):
        env = PettingZooWrapper(qf.parallel_env("paper", duration_s=5.0, normalized_actions=True),
                                use_mask=use_mask, return_state=True, seed=0)
        check_env_specs(env)
        td = env.rollout(60, break_when_any_done=False)  # random actions: quads crash, episodes restart
        codes = td["next", "quad", "info", "crash_reason"].long().unique().tolist()
        print(f"PettingZooWrapper(use_mask={use_mask}): {td.batch_size[0]} steps, groups {list(env.group_map)}, "
              f"crash codes seen {[qf.CRASH_REASONS[c] or 'none' for c in codes]}")
    for env_id in ("QuadFormation-v0", "QuadTracking-v0"):
        env = GymEnv(env_id, duration_s=5.0)
        check_env_specs(env)
        td = env.rollout(30, break_when_any_done=False)
        print(f"GymEnv({env_id!r}): observation {tuple(env.observation_spec['observation'].shape)}, "
              f"action {tuple(env.action_spec.shape)}, {td.batch_size[0]} steps")


if __name__ == "__main__":
    main()
