# A2C (stable-baselines3), one policy shared by every quad; layout and project keys as in ppo.yml.
# Every key the project does not read itself is a keyword of stable_baselines3.A2C.
defaults:
  n_timesteps: 2000000
  benchmark_steps: 13000000  # 12000 agent-steps per training CPU-second x 1080 CPU-s (rl_benchmark.py)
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
  n_steps: 8
  gae_lambda: 0.95
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  use_rms_prop: false
  normalize_advantage: true

# the PPO recipe's env, network and warm start; A2C's own update (one gradient step per rollout
# of n_steps * 80 samples, Adam)
paper:
  pretrain_steps: 100000
