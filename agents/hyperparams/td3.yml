# TD3 in the RL Baselines3 Zoo's form (see sac.yml): complete entries (`<<: *default`), HER
# through replay_buffer_class, Gaussian exploration noise as noise_type / noise_std.
#   python -m agents.train --env ENV_ID --algo td3 --her --out runs/NAME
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

# The robots' wheel speeds (granularity end, random starts; not tuned, the smoke tests use it).
Jabberwocky-Robots-v0:
  <<: *default
  n_timesteps: 300000
  env_kwargs: {granularity: end, imitator_start: random}

# The manipulator's low level (granularity end, random starts; not tuned).
Jabberwocky-Manipulator-v0:
  <<: *default
  n_timesteps: 1000000
  env_kwargs: {granularity: end, imitator_start: random}
  learning_starts: 1500
