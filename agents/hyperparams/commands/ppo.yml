# PPO at command level (control: commands) in the RL Baselines3 Zoo's form, beside sac.yml.
#   python -m agents.train --env ENV_ID --algo ppo \
#       --hyperparams-dir agents/hyperparams/commands --out runs/NAME
#   python -m rl_zoo3.train --algo ppo --env ENV_ID --gym-packages alice_gym \
#       --conf-file agents/hyperparams/commands/ppo.yml
default: &default
  policy: MultiInputPolicy
  n_envs: 1
  batch_size: 256
  learning_rate: 0.0003
  gae_lambda: 0.95
  ent_coef: 0.0
  n_epochs: 10
  policy_kwargs: {net_arch: [256, 256]}

# The robots' way-points (granularity fine): one policy shared by the three robots.
Jabberwocky-Robots-v0:
  <<: *default
  n_timesteps: 200000
  env_kwargs: {control: commands, granularity: fine, imitator_start: random}
  vec_env_wrapper:
    - agents.zoo.PerRobotView: {scale: 1.0}
  n_steps: 512
  gamma: 0.95

# The manipulator's pick-and-places (granularity fine): one policy shared by the three blocks.
Jabberwocky-Manipulator-v0:
  <<: *default
  n_timesteps: 15000
  env_kwargs: {control: commands, granularity: fine, imitator_start: random}
  vec_env_wrapper:
    - agents.zoo.PerBlockCommandView: {scale: 6.67, dead_zone: 0.5}
  n_steps: 256
  gamma: 0.5
