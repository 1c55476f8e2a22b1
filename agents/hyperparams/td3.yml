# TD3 hyperparameters in the RL Baselines3 Zoo's form (see sac.yml): complete entries (`<<:
# *default`), HER through replay_buffer_class, Gaussian exploration noise as the Zoo's
# noise_type / noise_std (std as a fraction of the action range).
default: &default
  policy: MultiInputPolicy
  n_timesteps: 100000
  learning_rate: 0.001
  buffer_size: 1000000
  batch_size: 256
  learning_starts: 1000
  gamma: 0.95
  tau: 0.05
  noise_type: normal
  noise_std: 0.1
  policy_kwargs: {net_arch: [256, 256]}
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: {n_sampled_goal: 4, goal_selection_strategy: future}

# Not tuned (no measured run): only the smoke tests exercise it.  Episode (granularity end): 200.
Jabberwocky-Robots-v0:
  <<: *default
  n_timesteps: 300000
  env_kwargs: {granularity: end, imitator_start: random}

# Not tuned (no measured run).  Episode (granularity end): 1200 steps.
Jabberwocky-Manipulator-v0:
  <<: *default
  n_timesteps: 1000000
  env_kwargs: {granularity: end, imitator_start: random}
  learning_starts: 1500
