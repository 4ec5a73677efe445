"""SuperSuit -> stable-baselines3: one PPO policy shared by all quads, one vector slot per quad.

    pip install 'quad-formation[supersuit]'
    python examples/supersuit_sb3.py [--timesteps 2048]

Two pieces SuperSuit 3.11 needs with this env (or any env whose agents can drop out):

1. ``quad_formation_env.wrappers.black_death``: crashed quads stay in the agent set with
   zero observations until the episode ends. SuperSuit's own ``black_death_v3`` ends an
   episode only when every agent is terminated *and* truncated, so it steps a finished
   episode and the env raises "all agents are done".
2. ``SeededSB3VecEnv`` below: SuperSuit's ``ConcatVecEnv`` has no ``seed()``, which SB3 calls
   to seed the next reset; the subclass keeps the seed and passes it to ``reset``.
"""

from __future__ import annotations

import argparse

import numpy as np
import supersuit as ss
from stable_baselines3 import PPO
from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper

import quad_formation_env as qf
from quad_formation_env.wrappers import black_death


class SeededSB3VecEnv(SB3VecEnvWrapper):
    """SuperSuit's SB3 wrapper with the ``seed()`` SB3 calls (slot k of the next reset gets ``seed + k``)."""

    def __init__(self, venv) -> None:
        super().__init__(venv)
        self._next_seed: int | None = None

    def seed(self, seed: int | None = None) -> list[int | None]:
        self._next_seed = seed
        return [None if seed is None else seed + k for k in range(self.num_envs)]

    def reset(self, seed: int | None = None, options: dict | None = None) -> np.ndarray:
        seed, self._next_seed = (self._next_seed if seed is None else seed), None
        obs, self.reset_infos = self.venv.reset(seed=seed, options=options)
        return obs


def make_vec_env(num_swarms: int, duration_s: float) -> SeededSB3VecEnv:
    env = black_death(qf.parallel_env("paper", duration_s=duration_s, normalized_actions=True))
    vec = ss.pettingzoo_env_to_vec_env_v1(env)                    # one slot per quad
    vec = ss.concat_vec_envs_v1(vec, num_swarms, num_cpus=0, base_class="gymnasium")
    return SeededSB3VecEnv(vec)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--timesteps", type=int, default=1024, help="PPO agent-steps (default 1024: a smoke run)")
    p.add_argument("--swarms", type=int, default=2, help="swarms side by side (num_envs = 5 x swarms)")
    args = p.parse_args()
    venv = make_vec_env(args.swarms, duration_s=5.0)
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, seed=0, verbose=0)
    model.learn(args.timesteps)
    obs = venv.reset()
    total = np.zeros(venv.num_envs)
    for _ in range(20):  # one 5 s episode (20 control steps) with the trained policy
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, done, infos = venv.step(action)
        total += reward
    print(f"SuperSuit + SB3 PPO: {args.timesteps} agent-steps, {venv.num_envs} slots; "
          f"mean return of the last episode {total.mean():.1f}")


if __name__ == "__main__":
    main()
