# TD3 (stable-baselines3), one policy shared by every quad; layout and project keys as in ppo.yml,
# plus action_noise_std (std of the Gaussian exploration noise on the [-1, 1] actions). Every key
# the project does not read itself is a keyword of stable_baselines3.TD3 (units as in sac.yml).
defaults:
  n_timesteps: 1000000
  benchmark_steps: 2800000  # 2600 agent-steps per training CPU-second x 1080 CPU-s (rl_benchmark.py)
  eval_every: 100000
  num_swarms: 16
  action_mode: translational
  reward_transform: bounded
  cost_cap: 50.0
  normalize_reward: true
  net_arch: [64, 64]
  activation: relu
  action_noise_std: 0.1
  learning_rate: 3.0e-4
  gamma: 0.97
  buffer_size: 300000
  learning_starts: 4000
  batch_size: 256
  tau: 0.005
  train_freq: 1
  gradient_steps: 4
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5

paper: {}
