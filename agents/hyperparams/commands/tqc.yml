# TQC at command level (sb3-contrib): the entries of sac.yml beside it with TQC's critics.
#   python -m agents.train --env ENV_ID --algo tqc --her \
#       --hyperparams-dir agents/hyperparams/commands --out runs/NAME
default: &default
  policy: MultiInputPolicy
  n_timesteps: 80000
  learning_rate: 0.001
  buffer_size: 1000000
  batch_size: 256
  learning_starts: 1000
  gamma: 0.95
  tau: 0.05
  policy_kwargs: {net_arch: [256, 256], n_critics: 2}
  top_quantiles_to_drop_per_net: 2
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: {n_sampled_goal: 4, goal_selection_strategy: future}
  train_freq: 2
  gradient_steps: 1

# The robots' way-points: one policy shared by the three robots.
Jabberwocky-Robots-v0:
  <<: *default
  env_kwargs: {control: commands, granularity: fine, imitator_start: random}
  vec_env_wrapper:
    - agents.zoo.PerRobotView: {scale: 6.67}

# The manipulator's pick-and-places: one policy shared by the three blocks, each with its own
# goal.
Jabberwocky-Manipulator-v0:
  <<: *default
  n_timesteps: 20000
  env_kwargs: {control: commands, granularity: fine, imitator_start: random}
  vec_env_wrapper:
    - agents.zoo.PerBlockCommandView: {scale: 6.67, dead_zone: 0.5}
  gamma: 0.5
  train_freq: 1
  gradient_steps: 4
