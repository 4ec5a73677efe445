# MAPPO on torchrl (agents.lab.marl_training): one actor shared by every quad on its own
# observation, a centralized critic on the env's global state (parallel_env().state()).
# Layout of rl-baselines3-zoo: `defaults` lists every key with its type (the schema: a scenario
# block or `--hyperparams KEY=VALUE` may set only these keys, with a value of the same type; an
# int is accepted for a float), then one block per scenario overrides some of them.
# Agent-steps are one quad, one control step.
#   n_timesteps      RL agent-steps of train-rl without --steps
#   benchmark_steps  RL agent-steps of one rl-benchmark run
#   eval_every       agent-steps between learning-curve evaluations (0: none)
#   num_swarms, rollout_steps: a batch is num_swarms * rollout_steps * 5 agent-steps
#   n_epochs, minibatch_size (agent-steps), learning_rate, gamma, gae_lambda, clip_epsilon,
#   entropy_coeff, critic_coeff, max_grad_norm: PPO (torchrl ClipPPOLoss, GAE, Adam)
#   net_arch (actor), critic_arch, activation, log_std_init: the networks
#   action_mode, reward_transform, cost_cap: the training env, as SB3 PPO's (SwarmVecEnv)
#   reward_scale     multiplies the training reward (value targets near 1)
# Training throughput (2-core machine, load 7-9, one thread): 12.6k agent-steps per CPU-second,
# 2.0 x stable-baselines3 PPO's (ppo.yml) measured beside it: an equal CPU budget (rl_benchmark.py).
# The paper run of 1M agent-steps (68 CPU-s) reached IAE 1.78 (seeds 0-9).
defaults:
  n_timesteps: 2000000
  benchmark_steps: 21600000  # 2.0 x PPO's 10000 agent-steps per training CPU-second x 1080 CPU-s (rl_benchmark.py)
  eval_every: 200000
  num_swarms: 32
  rollout_steps: 32
  n_epochs: 5
  minibatch_size: 1280
  learning_rate: 3.0e-4
  gamma: 0.97
  gae_lambda: 0.95
  clip_epsilon: 0.2
  entropy_coeff: 0.0
  critic_coeff: 0.5
  max_grad_norm: 0.5
  net_arch: [64, 64]
  critic_arch: [128, 128]
  activation: tanh
  log_std_init: -1.0
  action_mode: translational
  reward_transform: bounded
  cost_cap: 50.0
  reward_scale: 0.1

paper: {}
