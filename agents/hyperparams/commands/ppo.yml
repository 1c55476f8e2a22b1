# PPO at command level (control: commands), in the RL Baselines3 Zoo's own form like sac.yml
# beside it; the measured configurations, next to SAC+HER (which is what ships).  Both of
# these read it (repository root):
#   python -m rl_zoo3.train --algo ppo --env ENV_ID --gym-packages alice_gym \
#       --conf-file agents/hyperparams/commands/ppo.yml
#   python -m agents.train --env ENV_ID --algo ppo --hyperparams-dir agents/hyperparams/commands \
#       --out runs/NAME
# The views wrap one environment (n_envs: 1).  agents/NOTES.md ("PPO at command level") has
# the runs and their figures.
default: &default
  policy: MultiInputPolicy
  n_envs: 1
  batch_size: 256
  learning_rate: 0.0003
  gae_lambda: 0.95
  ent_coef: 0.0
  n_epochs: 10
  policy_kwargs: {net_arch: [256, 256]}

# report-run1, relative_displacement, random starts, granularity fine; one policy shared by
# the three robots.  Three training seeds (100 fresh starts each, seed 50000): the best
# checkpoint of every seed 95-97 %, but at no one budget all three: 200k steps (13-14 minutes
# of CPU) 77 / 97 / 95 % (89.7 +- 9.0), 300k 79 / 91 / 74 %.  SAC+HER: 100 / 100 / 100 %.
Jabberwocky-Robots-v0:
  <<: *default
  n_timesteps: 200000
  env_kwargs: {control: commands, granularity: fine, imitator_start: random}
  vec_env_wrapper:
    - agents.zoo.PerRobotView: {scale: 1.0}
  n_steps: 512
  gamma: 0.95

# report-run1, relative_displacement+rotation, random starts, granularity fine; one policy
# shared by the three blocks (agents/per_block_commands.py), as in sac.yml.
# PPO learned nothing here: 0 % at every in-training evaluation (2.5k-15k view steps, 20 starts)
# on three training seeds, 1.6-1.9 of the 3 blocks within tolerance throughout, as at the start
# (25-29 minutes of CPU each).  SAC+HER: 99 % after 11k.
Jabberwocky-Manipulator-v0:
  <<: *default
  n_timesteps: 15000
  env_kwargs: {control: commands, granularity: fine, imitator_start: random}
  vec_env_wrapper:
    - agents.zoo.PerBlockCommandView: {scale: 6.67, dead_zone: 0.5}
  n_steps: 256
  gamma: 0.5
