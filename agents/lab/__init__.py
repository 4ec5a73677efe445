"""What we do with the controllers: data generation, RNN and RL training, the SB3 VecEnv adapter,
evaluation, studies, tables, figures, reports and provenance. Imports ``agents`` and the env,
never ``agents.cli``."""
