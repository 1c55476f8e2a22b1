# SAC at command level (control: commands), in the RL Baselines3 Zoo's own form like
# ../sac.yml (the low-level entries): one command per environment step, a pick-and-place on the
# manipulator, one way-point per robot on the robots.  Both of these read it (repository root):
#   python -m rl_zoo3.train --algo sac --env ENV_ID --gym-packages alice_gym \
#       --conf-file agents/hyperparams/commands/sac.yml
#   python -m agents.train --env ENV_ID --algo sac --her --hyperparams-dir agents/hyperparams/commands \
#       --out runs/NAME
# The shipped models agents/trained/<platform>-commands were trained with these entries;
# agents/NOTES.md ("Command level") has every run and its figures.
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

# report-run1, relative_displacement, random starts, granularity fine (11 sub-goals); one policy
# shared by the three robots (agents/per_robot.py).  An episode is at most 44 commands x 3
# robots = 132 transitions.
Jabberwocky-Robots-v0:
  <<: *default
  env_kwargs: {control: commands, granularity: fine, imitator_start: random}
  vec_env_wrapper:
    - agents.zoo.PerRobotView: {scale: 6.67}
  # SAC's default target entropy (-2, minus the action's dimension) left the sampled way-point
  # 2.1 cm wide (the policy's standard deviation per axis, trained model) against a 1 cm
  # tolerance; -6 narrows it to 0.25 cm (agents/NOTES.md)
  target_entropy: -6

# report-run1, relative_displacement+rotation, random starts, granularity fine; one policy
# shared by the three blocks says per block where to put it (a block "put where it is" stays)
# (agents/per_block_commands.py).  An episode is at most 66 commands, so at most 66 view steps
# x 3 blocks = 198 transitions.
Jabberwocky-Manipulator-v0:
  <<: *default
  # 11k view steps: 99 % of 100 fresh starts on each of three training seeds after about 20
  # minutes of CPU here (run K, agents/NOTES.md); the shipped model ran 20k at the slower
  # pick-and-place of before 2026-12-17
  n_timesteps: 11000
  env_kwargs: {control: commands, granularity: fine, imitator_start: random}
  vec_env_wrapper:
    - agents.zoo.PerBlockCommandView: {scale: 6.67, dead_zone: 0.5}
  gamma: 0.5
  # a command is a pick-and-place, about 130 control steps and 20 ms of CPU (30 ms before
  # the pace change of 2026-12-17), three per view step while the policy still moves every
  # block: four updates per view step instead of one per two learned faster (agents/NOTES.md)
  train_freq: 1
  gradient_steps: 4
  # SAC's default target entropy (-3) left the sampled place pose 2.8 cm and 10 degrees wide
  # (standard deviation per axis, the trained model) against 1 cm and 5 degrees of tolerance;
  # -9 narrows it to 0.3 cm and 2.4 degrees, and learned 2-3 times faster (agents/NOTES.md)
  target_entropy: -9
