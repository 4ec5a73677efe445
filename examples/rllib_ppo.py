"""RLlib: one PPO policy shared by every quad, on RLlib's ``ParallelPettingZooEnv`` wrapper.

    pip install 'quad-formation[rllib]'     # ray[rllib] pins its own gymnasium: use a separate venv
    python examples/rllib_ppo.py [--iterations 1]

Each quad is an RLlib agent; ``policy_mapping_fn`` maps all of them to the module
"shared" (parameter sharing). Crashed quads leave the episode as PettingZoo says, which
RLlib's multi-agent episodes handle. Runs on a local Ray instance; for a cluster pass
``--address`` (``ray start --head`` on the head node).
"""

from __future__ import annotations

import argparse

import ray
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
from ray.rllib.core.rl_module.rl_module import RLModuleSpec
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
from ray.tune.registry import register_env

import quad_formation_env as qf


def make_env(env_config: dict) -> ParallelPettingZooEnv:
    return ParallelPettingZooEnv(qf.parallel_env("paper", normalized_actions=True, **env_config))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--iterations", type=int, default=1, help="PPO training iterations (default 1: a smoke run)")
    p.add_argument("--address", default=None, help="an existing Ray cluster (default: start a local one)")
    args = p.parse_args()
    ray.init(address=args.address or "local", num_cpus=None if args.address else 2, include_dashboard=False,
             log_to_driver=False)
    register_env("quad_formation", make_env)
    config = (
        PPOConfig()
        .environment("quad_formation", env_config={"duration_s": 5.0})
        .env_runners(num_env_runners=0, rollout_fragment_length=100)
        .multi_agent(policies={"shared"}, policy_mapping_fn=lambda agent_id, episode, **kw: "shared")
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={"shared": RLModuleSpec()}))
        .training(train_batch_size_per_learner=500, minibatch_size=100, num_epochs=2, lr=3e-4)
        .debugging(seed=0)
    )
    algo = config.build_algo()
    for it in range(args.iterations):
        result = algo.train()
        runners = result["env_runners"]
        steps = runners.get("num_agent_steps_sampled_lifetime", {})
        print(f"iteration {it}: {sum(steps.values()) if isinstance(steps, dict) else steps} agent-steps sampled "
              f"over {len(steps)} quads, mean episode return {runners.get('episode_return_mean', float('nan')):.1f}")
    algo.stop()
    ray.shutdown()


if __name__ == "__main__":
    main()
