# PPO hyperparameters in the RL Baselines3 Zoo's form (see sac.yml): complete entries (`<<:
# *default`).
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

# Not tuned: only the smoke tests exercise it.  One measured run at command level (per_robot,
# gamma 0.95, net [256, 256], n_steps 512; agents/NOTES.md): 95% in training at 150k, 79% at 300k.
Jabberwocky-Robots-v0:
  <<: *default

# Not tuned (no measured run).
Jabberwocky-Manipulator-v0:
  <<: *default
