# SAC+HER over the whole suite at command level (control: commands): one count-free per-object
# policy per body (agents/sets.py, agents/mixture.py), trained on a mixture of tasks.  Each
# episode draws a family, a demonstration seed, a number of objects and a variant, from random
# starts.  The suite view is the per-robot or per-block command view with set observations.
#   python -m agents.train --env ENV_ID --algo sac --her \
#       --hyperparams-dir agents/hyperparams/suite --out runs/NAME
#   (--scenarios / --n-objects / --variants change the entry's suite options)
# agents.train adds the set features extractor (agents.sets.SetExtractor) and the replay buffer
# that skips idle slots (agents.sets.MaskedHerReplayBuffer); the RL Zoo does not, so train
# these entries with agents.train.
# learning_starts counts learner transitions: slots per mixture step (12 here) times the steps.
default: &default
  policy: MultiInputPolicy
  learning_rate: 0.001
  buffer_size: 1000000
  batch_size: 256
  gamma: 0.95
  tau: 0.05
  policy_kwargs: {net_arch: [256, 256]}
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: {n_sampled_goal: 4, goal_selection_strategy: future}

# The robots' way-points: every family but debug, 2-6 robots, three variants besides Demo.
Jabberwocky-Robots-v0:
  <<: *default
  n_timesteps: 40000
  learning_starts: 3000
  train_freq: 1
  gradient_steps: 1
  target_entropy: -6
  env_kwargs: {control: commands, granularity: fine}
  vec_env_wrapper:
    - agents.zoo.SuiteView: {scenarios: all, n_objects: 2-6,
                             variants: "Demo,TestJitter,TestDynamics,TestFootprint", scale: 6.67}

# The manipulator's pick-and-places: the same mixture, one policy shared by the blocks.
Jabberwocky-Manipulator-v0:
  <<: *default
  n_timesteps: 4000
  learning_starts: 1500
  gamma: 0.5
  train_freq: 1
  gradient_steps: 8
  target_entropy: -9
  env_kwargs: {control: commands, granularity: fine}
  vec_env_wrapper:
    - agents.zoo.SuiteView: {scenarios: all, n_objects: 2-6,
                             variants: "Demo,TestJitter,TestDynamics,TestFootprint", scale: 6.67,
                             dead_zone: 0.5}
