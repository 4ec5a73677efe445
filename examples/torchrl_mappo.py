"""A short MAPPO in torchrl: shared actor per quad, centralized critic on the env's global ``state()``.

    pip install 'quad-formation[torchrl]'
    python examples/torchrl_mappo.py [--iterations 2]

The env goes through ``black_death`` (crashed quads padded until the episode ends, so
every batch has all five agents) and torchrl's ``PettingZooWrapper(return_state=True)``,
which puts ``env.state()`` (every quad's 12 states, references, time left) under
``"state"``. The actor (``MultiAgentMLP``, parameters shared) sees each quad's own
observation; the critic sees ``state`` and outputs one value per quad.
"""

from __future__ import annotations

import argparse

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.envs.libs.pettingzoo import PettingZooWrapper
from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal
from torchrl.objectives import ClipPPOLoss, ValueEstimators

import quad_formation_env as qf
from quad_formation_env.wrappers import black_death

GROUP = "quad"  # torchrl groups agents quad_0 ... quad_4 by their name prefix


class CentralCritic(nn.Module):
    """global state (S,) -> one value per agent (N, 1)."""

    def __init__(self, state_dim: int, n_agents: int, width: int = 64) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Linear(state_dim, width), nn.Tanh(), nn.Linear(width, width), nn.Tanh(),
                                 nn.Linear(width, n_agents))

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        return self.net(state).unsqueeze(-1)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--iterations", type=int, default=2, help="collect + update rounds (default 2: a smoke run)")
    p.add_argument("--frames", type=int, default=80, help="env steps per round (5 s episodes are 20 steps)")
    args = p.parse_args()
    torch.manual_seed(0)
    env = PettingZooWrapper(black_death(qf.parallel_env("paper", duration_s=5.0, normalized_actions=True)),
                            return_state=True, use_mask=False, seed=0)
    n_agents = len(env.group_map[GROUP])
    obs_dim = env.observation_spec[GROUP, "observation"].shape[-1]
    act_dim = env.full_action_spec[GROUP, "action"].shape[-1]
    state_dim = env.observation_spec["state"].shape[-1]

    actor_net = nn.Sequential(
        MultiAgentMLP(n_agent_inputs=obs_dim, n_agent_outputs=2 * act_dim, n_agents=n_agents, centralized=False,
                      share_params=True, depth=2, num_cells=64, activation_class=nn.Tanh),
        NormalParamExtractor())
    actor = ProbabilisticActor(
        TensorDictModule(actor_net, in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "loc"), (GROUP, "scale")]),
        in_keys=[(GROUP, "loc"), (GROUP, "scale")], out_keys=[(GROUP, "action")], distribution_class=TanhNormal,
        distribution_kwargs={"low": -1.0, "high": 1.0}, return_log_prob=True, log_prob_key=(GROUP, "log_prob"))
    critic = TensorDictModule(CentralCritic(state_dim, n_agents), in_keys=["state"], out_keys=[(GROUP, "value")])

    loss = ClipPPOLoss(actor_network=actor, critic_network=critic, clip_epsilon=0.2, entropy_coeff=1e-3)
    loss.set_keys(reward=(GROUP, "reward"), action=(GROUP, "action"), sample_log_prob=(GROUP, "log_prob"),
                  value=(GROUP, "value"), done=(GROUP, "done"), terminated=(GROUP, "terminated"))
    loss.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.95)
    optim = torch.optim.Adam(loss.parameters(), lr=3e-4)

    for it in range(args.iterations):
        with torch.no_grad():
            batch = env.rollout(args.frames, actor, break_when_any_done=False)
            loss.value_estimator(batch, params=loss.critic_network_params,
                                 target_params=loss.target_critic_network_params)
        for _ in range(4):  # PPO epochs on the whole batch
            terms = loss(batch)
            total = terms["loss_objective"] + terms["loss_critic"] + terms["loss_entropy"]
            optim.zero_grad()
            total.backward()
            nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
            optim.step()
        reward = batch["next", GROUP, "reward"].mean().item()
        print(f"iteration {it}: {batch.numel()} steps x {n_agents} quads, mean reward {reward:.2f}, "
              f"critic loss {terms['loss_critic'].item():.3g}")


if __name__ == "__main__":
    main()
