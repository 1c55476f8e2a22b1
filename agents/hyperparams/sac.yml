# SAC hyperparameters in the RL Baselines3 Zoo's own form: each entry merges `default`
# (`<<: *default`); our views are the Zoo's `vec_env_wrapper` and `callback` classes
# (agents/zoo.py).  Run it with
#   python -m agents.train --env ENV_ID --algo sac --her --out runs/NAME
#   python -m rl_zoo3.train --algo sac --env ENV_ID --gym-packages alice_gym \
#       --conf-file agents/hyperparams/sac.yml
default: &default
  policy: MultiInputPolicy
  n_timesteps: 100000
  learning_rate: 0.001
  buffer_size: 1000000
  batch_size: 256
  learning_starts: 1000
  gamma: 0.95
  tau: 0.05
  policy_kwargs: {net_arch: [256, 256]}
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: {n_sampled_goal: 4, goal_selection_strategy: future}

# The robots' wheel speeds (report-run1, random starts, granularity end): one policy shared by the
# three robots; the configuration of agents/trained/robots-low.
Jabberwocky-Robots-v0:
  <<: *default
  n_timesteps: 300000
  env_kwargs: {granularity: end, imitator_start: random}
  vec_env_wrapper:
    - agents.zoo.PerRobotView: {scale: 6.67}
  train_freq: 2
  gradient_steps: 1

# The manipulator's low level: the per-block view's hybrid, where the learner reaches, carries and
# turns a block while scripted steps grip, lower and release it; the configuration of
# agents/trained/manipulator-low.
Jabberwocky-Manipulator-v0:
  <<: *default
  n_timesteps: 600000  # run V's figures are at 600k
  env_kwargs: {granularity: end, imitator_start: random}
  vec_env_wrapper:
    - agents.zoo.PerBlockView:
        reach: 0.5
        disturb: 1.0
        grip_offset: 0.05
        fine: true
        success_bonus: 0.2
        prefix_starts: 0.5
        success_truncates: true
        auto_place: 0.005
        auto_grip: true
        no_regrip: true
        select: free_target
        scripted_order: search
        fault_penalty: 5
  callback:
    - agents.zoo.ScriptedPrefill: {episodes: 100}
  gamma: 0.98
  train_freq: 2
  gradient_steps: 1
  learning_starts: 1000
