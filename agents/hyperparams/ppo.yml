# PPO (stable-baselines3), one policy shared by every quad (agents.lab.sb3_adapter.SwarmVecEnv).
# Layout of rl-baselines3-zoo: `defaults` lists every key with its type (the schema: a scenario
# block or `--hyperparams KEY=VALUE` may set only these keys, with a value of the same type; an
# int is accepted for a float), then one block per scenario overrides some of them.
# Keys the project reads itself (agent-steps are one quad, one control step):
#   n_timesteps      RL agent-steps of train-rl without --steps
#   benchmark_steps  RL agent-steps of one rl-benchmark run (the budget rule is in rl_benchmark.py)
#   eval_every       agent-steps between learning-curve evaluations of train-rl (0: none)
#   num_swarms       swarms simulated together (SB3 sees num_swarms * n_quads slots)
#   action_mode, reward_transform, cost_cap, normalize_reward: the training env (SwarmVecEnv)
#   net_arch, activation, log_std_init: the policy network
#   pretrain_steps   agent-steps of PD-teacher behaviour cloning before RL (0: none)
# Every other key is a keyword of stable_baselines3.PPO.
defaults:
  n_timesteps: 2000000
  benchmark_steps: 10000000  # 10000 agent-steps per training CPU-second x 1080 CPU-s (rl_benchmark.py)
  eval_every: 200000
  num_swarms: 16
  action_mode: translational
  reward_transform: bounded
  cost_cap: 50.0
  normalize_reward: true
  net_arch: [64, 64]
  activation: tanh
  log_std_init: -1.0
  pretrain_steps: 0
  learning_rate: 3.0e-4
  gamma: 0.97
  n_steps: 64
  batch_size: 1024
  n_epochs: 5
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5

# The recipe of the shipped agents/weights/ppo_paper (IAE 1.258 on seeds 0-9 against the PID's
# 1.511): quad-formation train-rl --steps 6000000 --pretrain-steps 100000 --seed 1000.
paper:
  n_timesteps: 6000000
  pretrain_steps: 100000
