# TQC (sb3-contrib, pip install 'quad-formation[tqc]'), one policy shared by every quad; layout
# and project keys as in ppo.yml, plus n_quantiles and n_critics of the distributional critics.
# Every key the project does not read itself is a keyword of sb3_contrib.TQC (units as in sac.yml).
defaults:
  n_timesteps: 1000000
  benchmark_steps: 700000  # 650 agent-steps per training CPU-second x 1080 CPU-s (rl_benchmark.py)
  eval_every: 100000
  num_swarms: 16
  action_mode: translational
  reward_transform: bounded
  cost_cap: 50.0
  normalize_reward: true
  net_arch: [64, 64]
  activation: relu
  n_quantiles: 25
  n_critics: 2
  learning_rate: 3.0e-4
  gamma: 0.97
  buffer_size: 300000
  learning_starts: 4000
  batch_size: 256
  tau: 0.005
  train_freq: 1
  gradient_steps: 4
  ent_coef: auto
  top_quantiles_to_drop_per_net: 2

paper: {}
