# TQC (sb3-contrib; the RL Baselines3 Zoo's choice for the Fetch tasks) in the Zoo's own form,
# the same entries as sac.yml with TQC's critics: python -m agents.train --algo tqc --her ...,
# or python -m rl_zoo3.train --algo tqc --conf-file agents/hyperparams/tqc.yml.  Not tuned at
# the low level.  The learned manipulator policy alone (the entry below without auto_place,
# auto_grip, no_regrip) with the Zoo's Fetch settings (batch 2048, net [512, 512, 512],
# gamma 0.95, train_freq 1) ran 1.3-1.5 steps/s on one core here, about 200 h for the Zoo's 1M
# steps; with batch 256 and net [256, 256] 25-34 steps/s (8-11 h per 1M): 0 blocks within
# tolerance at 50k-150k, and it holds a block in tolerance without releasing it, as SAC does
# (agents/NOTES.md, 2026-12-23).  The command-level comparison with SAC is in agents/NOTES.md.
# The comments below are SAC's.
default: &default
  policy: MultiInputPolicy
  n_timesteps: 100000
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
# the 550k snapshot 56% / 71%, 45% / 63% from seed 60000.  5708 s to 600k (one training seed).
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
