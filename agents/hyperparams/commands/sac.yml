# SAC at command level (control: commands) in the RL Baselines3 Zoo's form: one command per step.
#   python -m agents.train --env ENV_ID --algo sac --her \
#       --hyperparams-dir agents/hyperparams/commands --out runs/NAME
#   python -m rl_zoo3.train --algo sac --env ENV_ID --gym-packages alice_gym \
#       --conf-file agents/hyperparams/commands/sac.yml
default: &default
  policy: MultiInputPolicy
  n_timesteps: 80000
  learning_rate: 0.001
  buffer_size: 1000000
  batch_size: 256
  learning_starts: 1000
  gamma: 0.95
  tau: 0.05
  policy_kwargs: {net_arch: [256, 256]}
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: {n_sampled_goal: 4, goal_selection_strategy: future}
  train_freq: 2
  gradient_steps: 1

# The robots' way-points (report-run1, random starts, granularity fine): one policy shared by the
# three robots, narrowed below SAC's default entropy; the configuration of
# agents/trained/robots-commands.
Jabberwocky-Robots-v0:
  <<: *default
  env_kwargs: {control: commands, granularity: fine, imitator_start: random}
  vec_env_wrapper:
    - agents.zoo.PerRobotView: {scale: 6.67}
  target_entropy: -6

# The manipulator's pick-and-places (granularity fine): one policy shared by the three blocks,
# each with its own goal, narrowed below SAC's default entropy; the configuration of
# agents/trained/manipulator-commands.
Jabberwocky-Manipulator-v0:
  <<: *default
  n_timesteps: 11000
  env_kwargs: {control: commands, granularity: fine, imitator_start: random}
  vec_env_wrapper:
    - agents.zoo.PerBlockCommandView: {scale: 6.67, dead_zone: 0.5}
  gamma: 0.5
  train_freq: 1
  gradient_steps: 4
  target_entropy: -9
