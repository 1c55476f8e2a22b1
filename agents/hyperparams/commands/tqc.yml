# TQC at command level (sb3-contrib), the same entries as sac.yml beside it with TQC's critics:
#   python -m agents.train --env ENV_ID --algo tqc --her --hyperparams-dir agents/hyperparams/commands \
#       --out runs/NAME
# agents/NOTES.md ("Command level") compares it with SAC.  The comments below are SAC's.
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

# report-run1, relative_displacement, random starts, granularity fine (11 sub-goals); one policy
# shared by the three robots (agents/per_robot.py).  An episode is at most 44 commands x 3
# robots = 132 transitions.
Jabberwocky-Robots-v0:
  <<: *default
  env_kwargs: {control: commands, granularity: fine, imitator_start: random}
  vec_env_wrapper:
    - agents.zoo.PerRobotView: {scale: 6.67}

# report-run1, relative_displacement+rotation, random starts, granularity fine; one policy
# shared by the three blocks says per block where to put it (a block "put where it is" stays)
# (agents/per_block_commands.py).  An episode is at most 66 commands, so at most 66 view steps
# x 3 blocks = 198 transitions.
Jabberwocky-Manipulator-v0:
  <<: *default
  n_timesteps: 20000
  env_kwargs: {control: commands, granularity: fine, imitator_start: random}
  vec_env_wrapper:
    - agents.zoo.PerBlockCommandView: {scale: 6.67, dead_zone: 0.5}
  gamma: 0.5
  # a command is a pick-and-place, about 130 control steps and 20 ms of CPU (30 ms before
  # the pace change of 2026-12-17), three per view step while the policy still moves every
  # block: four updates per view step instead of one per two learned faster (agents/NOTES.md)
  train_freq: 1
  gradient_steps: 4
