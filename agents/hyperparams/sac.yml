# SAC hyperparameters in the RL Baselines3 Zoo's own form: every entry is complete (it merges
# `default` with YAML's `<<: *default`), and our views are the Zoo's `vec_env_wrapper` and
# `callback` classes (agents/zoo.py).  Both of these read it (run from the repository root):
#   python -m rl_zoo3.train --algo sac --env ENV_ID --gym-packages alice_gym \
#       --conf-file agents/hyperparams/sac.yml
#   python -m agents.train --env ENV_ID --algo sac --her --out runs/NAME
# agents.train turns HER on with --her (the Zoo: replay_buffer_class below) and takes
# KEY=VALUE overrides, with shorthands for the views (per_robot_scale=..., per_block_<option>=...).
# learning_starts exceeds every entry's episode length in learner transitions (HER samples only
# finished episodes); tests/agents/test_zoo.py checks it.  The history of what was tried, with
# every measured figure: agents/NOTES.md.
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

# Tuned for report-run1, relative_displacement, random imitator starts, granularity "end"; one
# policy shared by the three robots (agents/per_robot.py), positions scaled by 6.67.
# Measured (seed 0, one torch thread, shared 2-core machine; agents.train --timesteps 300000
# --eval-freq 10000 --eval-episodes 30): its best model at 230k steps (2213 s) over 100 fresh
# random starts: 96% (eval seed 10000) and 99% (20000), mean final metric 0.013 / 0.010 m;
# on granularity "fine": 48% over 50 episodes.  Without the scale: 0% at 50k; a joint policy
# (no per-robot view): 0% at 110k.  Episode: 200 steps x 3 robots = 600 transitions.
Jabberwocky-Robots-v0:
  <<: *default
  n_timesteps: 300000
  env_kwargs: {granularity: end, imitator_start: random}
  vec_env_wrapper:
    - agents.zoo.PerRobotView: {scale: 6.67}
  train_freq: 2
  gradient_steps: 1

# Best low-level result (run V, 2026-12-16): a hybrid.  SAC+HER on the per-block view
# (agents/per_block.py); the learner reaches over the selected block, carries it and turns it
# into tolerance; gripping, lowering and releasing are the command layer's grip and place steps
# (auto_grip, auto_place), the grip gate and the block order are rules.  Scripted prefill of
# 100 episodes (52k steps) and scripted prefix starts count in the budget.
#   python -m agents.train --env Jabberwocky-Manipulator-v0 --algo sac --her --seed 0 \
#       --timesteps 600000 --out runs/manip-grip-V --eval-freq 50000 --eval-episodes 10
# Over 100 fresh starts (agents.evaluate --episodes 100 --seed 50000), deterministic / sampled
# actions: the 600k model 50% / 61% (2.05 / 2.28 blocks within tolerance), 50% from seed 60000;
# the 550k snapshot 56% / 71%, 45% / 63% from seed 60000.  5708 s to 600k.  Training seeds 1
# and 2 (2026-12-17, the same command with --seed 1 / --seed 2): 24% and 1% at 600k (seed 50000;
# 5418 s and 5358 s of CPU), so over the three seeds 25.0 +- 20.0%.  Seed 0, run again, gave 50%
# again; it is shipped as agents/trained/manipulator-low.
# The learned policy alone (no scripted primitive): 0%.  agents/NOTES.md has the curve, the
# ablations and the runs that led here.  The learner's episodes are its sub-episodes, at most
# max_steps (150) steps, so learning_starts 1000 exceeds them.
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
