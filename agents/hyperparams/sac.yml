# SAC (stable-baselines3), one policy shared by every quad; layout and project keys as in ppo.yml
# (no pretrain_steps: the warm start is for the on-policy Gaussian actors). Every key the project
# does not read itself is a keyword of stable_baselines3.SAC; learning_starts is in agent-steps,
# train_freq in vector steps (one vector step = num_swarms * n_quads agent-steps), gradient_steps
# per train_freq; ent_coef is "auto", "auto_<init>" or a number written as text.
defaults:
  n_timesteps: 1000000
  benchmark_steps: 1700000  # 1600 agent-steps per training CPU-second x 1080 CPU-s (rl_benchmark.py)
  eval_every: 100000
  num_swarms: 16
  action_mode: translational
  reward_transform: bounded
  cost_cap: 50.0
  normalize_reward: true
  net_arch: [64, 64]
  activation: relu
  learning_rate: 3.0e-4
  gamma: 0.97
  buffer_size: 300000
  learning_starts: 4000
  batch_size: 256
  tau: 0.005
  train_freq: 1
  gradient_steps: 4
  ent_coef: auto

paper: {}
