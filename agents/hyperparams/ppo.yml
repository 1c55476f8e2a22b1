# PPO in the RL Baselines3 Zoo's form (see sac.yml): complete entries (`<<: *default`).
#   python -m agents.train --env ENV_ID --algo ppo --out runs/NAME
default: &default
  policy: MultiInputPolicy
  n_timesteps: 1000000
  n_envs: 2
  n_steps: 1024
  batch_size: 256
  learning_rate: 0.0003
  gamma: 0.98
  gae_lambda: 0.95
  ent_coef: 0.0
  n_epochs: 10
  policy_kwargs: {net_arch: [128, 128]}

# The robots' wheel speeds with the defaults (not tuned; the smoke tests use it).
Jabberwocky-Robots-v0:
  <<: *default

# The manipulator's low level with the defaults (not tuned).
Jabberwocky-Manipulator-v0:
  <<: *default
