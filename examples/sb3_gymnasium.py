"""stable-baselines3 on the Gymnasium ids, with no import of the package (the ``module:id`` form).

    python examples/sb3_gymnasium.py [--timesteps 2048]

``gymnasium.make("quad_formation_env:QuadTracking-v0")`` imports the package and makes the
env in one call (``gymnasium.make("QuadTracking-v0")`` works after ``import
quad_formation_env``). Actions are normalized to [-1, 1]; SB3's ``check_env`` passes.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
from stable_baselines3 import PPO
from stable_baselines3.common.env_checker import check_env
from stable_baselines3.common.evaluation import evaluate_policy


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--timesteps", type=int, default=1024, help="PPO steps (default 1024: a smoke run)")
    args = p.parse_args()
    check_env(gym.make("quad_formation_env:QuadFormation-v0").unwrapped)  # the team env, 20 actions
    env = gym.make("quad_formation_env:QuadTracking-v0", duration_s=10.0, max_episode_steps=40)
    model = PPO("MlpPolicy", env, n_steps=256, batch_size=64, seed=0, verbose=0)
    model.learn(args.timesteps)
    mean, std = evaluate_policy(model, env, n_eval_episodes=2, deterministic=True)
    print(f"SB3 PPO on QuadTracking-v0 after {args.timesteps} steps: return {mean:.1f} +- {std:.1f}")


if __name__ == "__main__":
    main()
