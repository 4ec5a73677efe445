"""stable-baselines3 on the swarm through the project's adapter: one policy shared by every quad.

    python examples/sb3_swarm.py [--timesteps 4096]

``SwarmVecEnv`` runs M swarms of N quads on one batched core and shows SB3 ``M * N``
slots (slot ``m * N + i`` = quad i of swarm m). Observations are the documented
normalized features, actions [-1, 1]; a crash or the scenario end ends the swarm's
episode for all its slots (``infos[j]["TimeLimit.truncated"]`` for the quads that did not
crash, so SB3 bootstraps them). ``quad-formation train-rl`` is the full recipe.
"""

from __future__ import annotations

import argparse

import numpy as np
from stable_baselines3 import PPO

from agents.lab.sb3_adapter import SwarmVecEnv


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--timesteps", type=int, default=1280, help="PPO agent-steps (default 1280: a smoke run)")
    p.add_argument("--swarms", type=int, default=4, help="swarms side by side (num_envs = 5 x swarms)")
    args = p.parse_args()
    venv = SwarmVecEnv(args.swarms, "paper", action_mode="translational", duration_s=5.0)
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=128, seed=0, verbose=0)
    model.learn(args.timesteps)
    venv.seed(100)
    obs = venv.reset()
    returns, done = np.zeros(venv.num_envs), np.zeros(venv.num_envs, bool)
    while not done.all():  # one 5 s episode of every swarm with the trained policy
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, dones, _ = venv.step(action)
        returns += reward * ~done
        done |= dones
    print(f"SB3 PPO through SwarmVecEnv: {venv.num_envs} slots, {args.timesteps} agent-steps; "
          f"per-quad return {returns.mean():.1f}")


if __name__ == "__main__":
    main()
