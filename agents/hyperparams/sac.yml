# SAC hyperparameters, RL Baselines3 Zoo layout: `default`, then one entry per env id.
# Command-line overrides: python -m agents.train ... --hyperparams KEY=VALUE
# Besides SAC's own arguments: policy, n_timesteps, env_kwargs, her_kwargs (with --her),
# n_envs, feasible_starts, per_robot, per_robot_scale (see agents/README.md).
default:
  policy: MultiInputPolicy
  n_timesteps: 100000
  learning_rate: 0.001
  buffer_size: 1000000
  batch_size: 256
  learning_starts: 1000
  gamma: 0.95
  tau: 0.05
  policy_kwargs: {net_arch: [256, 256]}
  her_kwargs: {n_sampled_goal: 4, goal_selection_strategy: future}

# Tuned for report-run1, relative_displacement, random imitator starts, granularity "end"
# (first and last frame).  Train with --her:
#   python -m agents.train --env Jabberwocky-Robots-v0 --algo sac --her --seed 0 \
#       --timesteps 300000 --out runs/robots-sac-her-end-perrobot-scaled --eval-freq 10000 \
#       --eval-episodes 30
# Measured (seed 0, one torch thread, shared 2-core machine).  The run trained on uniformly
# random starts (the environment before require_feasible_start), of which ~47% are feasible;
# its in-training evaluation (30 fixed starts, eval seed 10000, 12 of them feasible):
#   30k steps 13% (33% of feasible), 90k 30% (75%), 110k 33% (83%), 150k 30% (75%),
#   200k 33% (83%), 230k 37% (92%), 2213 s wall time to 230k.
# Its best_model.zip at 230k steps, evaluated afterwards over 100 episodes on the current
# environment's random starts (all feasible), granularity end: 96% (eval seed 10000) and
# 99% (eval seed 20000), mean final metric 0.013 / 0.010 m.  The same policy on granularity
# "fine" (11 sub-goals): 48% over 50 episodes.  The 110k checkpoint: 88% / 89% (end).
# Ablations on the same task (stopped early):
#   per_robot, unscaled positions:     50k steps 0%, mean final metric 0.098 m
#   joint policy (6 actions, no per_robot), train_freq 4: 110k steps 0%, 0.49 m
# 90% of *all* uniformly random starts was out of reach for any policy: only ~47% were feasible.
Jabberwocky-Robots-v0:
  n_timesteps: 300000
  env_kwargs: {granularity: end, imitator_start: random}
  per_robot: true
  per_robot_scale: 6.67
  train_freq: 2
  gradient_steps: 1

# Best result (2026-12-16, run V), this entry: the base configuration (G, below) trained fresh
# with the hybrid's rules in the loop from the start (scripted prefill untouched by them):
#   python -m agents.train --env Jabberwocky-Manipulator-v0 --algo sac --her --seed 0 \
#       --timesteps 600000 --out runs/manip-grip-V --eval-freq 50000 --eval-episodes 10 \
#       --hyperparams per_block_prefix_starts=0.5 per_block_success_truncates=true \
#       per_block_auto_place=0.005 per_block_no_regrip=true per_block_select=free_target \
#       per_block_scripted_order=search per_block_fault_penalty=5 per_block_auto_grip=true
# The learner reaches over the selected block, carries it and turns it into tolerance; gripping,
# lowering and releasing are scripted primitives, the gate and the block order are rules.
# In-training evaluation (10 starts, eval seed 10000), success / blocks within tolerance:
#   0 / 0.1 at 100k, 0 / 0.4 at 150k, 10% / 0.5 at 200k, 0 / 0.4 at 250k, 20% / 1.1 at 300k,
#   20% / 1.0 at 350k, 40% / 1.8 at 400k, 50% / 2.1 at 450k and 500k, 60% / 2.1 at 550k, 60% / 2.3 at 600k;
#   final evaluation (100 starts, seed 10000) of the 600k model: 49%, 2.05 blocks, 0.136 m.
#   5708 s wall time (about 116 steps/s with the second core mostly free)
# Its snapshots over 100 fresh starts (python -m agents.evaluate MODEL --episodes 100 --seed 50000
# [--stochastic]), deterministic / sampled actions:
#   200k 19% / -, 300k 17% / 25%, 400k 29% / 41%, 450k 31% / 38%, 500k 39% / 40%,
#   550k (runs/manip-grip-V/best_model.zip) 56% / 71% (2.06 / 2.49 blocks, 0.135 / 0.100 m);
#   the 550k model from seed 60000: 45% / 63% (1.82 / 2.26 blocks, 0.163 / 0.144 m);
#   600k (runs/manip-grip-V/model.zip, the final one): 50% / 61% (2.05 / 2.28 blocks,
#   0.113 / 0.108 m); from seed 60000: 50% (1.95 blocks, 0.132 m).
# Steps count everything the environment did: 52k scripted prefill, the scripted prefixes.
# These options are the entry's keys below (so the command above is the entry's default run with
# --timesteps 600000); with per_block=false they lapse with the view.
# The same options without the grip primitive and the fault penalty (run T, fresh): 0.0-0.4 blocks
# to 400k (10% once, at 300k); its 300k model over 100 starts: 1% (4% with auto_grip added at
# evaluation).  Stopped at 400k to give V the second core.
# 2026-12-16, later: the same model M with a scripted grip primitive as well (per_block_auto_grip:
# straight down onto the selected block while the cup is over it, suction on):
#   python -m agents.evaluate runs/manip-auto-M/model.zip --episodes 100 --seed 50000 \
#       --per-block-kwargs '{"auto_place": 0.005, "no_regrip": true, "select": "free_target",
#                            "auto_grip": true}'
# 39/100 (seed 50000; 1.86 blocks, 0.196 m), 40/100 (seed 60000; 1.80, 0.201 m); sampling the
# policy's actions (--stochastic): 42/100 and 49/100.  Without the grip primitive, --stochastic:
# 26/100 (seed 50000).  A variant of the primitive that waited until the policy asked for at most
# 0.3 of a step's horizontal and wrist motion: 25/100 (seed 50000).  What remains (a per-step
# trace of the first 24 episodes, seed 50000): blocks held at the top of the lift outside
# tolerance for the rest of the episode (5; M never trained on the off-centre grips the primitive
# makes), the cup wandering far from the next block (4), a block near the left edge pushed off the
# table early on (3).
# Earlier result: 20% success (20/100 starts, seed 50000; 15/100 from seed 60000), as a
# hybrid: run M's model (below: configuration G trained 600k steps, then continued 350k with prefix starts,
# success_truncates and a 0.5 cm release rule, 950k steps in all) evaluated with a scripted place
# primitive, the grip gate and the free-target selection (agents/README.md):
#   python -m agents.evaluate runs/manip-auto-M/model.zip --episodes 100 --seed 50000 \
#       --per-block-kwargs '{"auto_place": 0.005, "no_regrip": true, "select": "free_target"}'
# 1.45 blocks within tolerance per episode, mean final metric 0.264 m.  Of the 100 episodes: 20
# successes; 67 timeouts (56 with nothing held, 11 holding a block outside tolerance; 18 of them with
# 0 blocks placed, 29 with 1, 20 with 2); 13 with a block pushed off the table, a fault that ends the
# episode (9 of them after one placement).  Without the gate 9%, without free_target 19%.  The same
# probe on G's 600k model: 5% (0.97 blocks); on Q (below, 1M steps): 5% (0.64).  Training with the
# primitive in the loop, as continuations, collapsed (R, S below).
# The learned policy alone (without the primitive): 0% success.  The base configuration G (this entry without
# run V's options): SAC+HER on the per-block view
# (agents/per_block.py) with the fine-error inputs (per_block_fine), reach, grip and disturbance
# shaping, a success bonus of 0.2 for a released block within tolerance, and 100 scripted-controller
# episodes in the replay buffer first (46,723 of the steps).  Task: report-run1,
# relative_displacement+rotation, granularity "end", random starts.  Seed 0, one torch thread, the
# 2 cores shared with a second run.  Stopped at 600k of the 1M steps (6506 s).
#   python -m agents.train --env Jabberwocky-Manipulator-v0 --algo sac --her --seed 0 \
#       --timesteps 1000000 --out runs/manip-fine-G --eval-freq 50000 --eval-episodes 10
# In-training evaluation, 10 fixed starts (eval seed 10000), success 0% throughout.  Mean blocks
# within tolerance at the end: 0.0 up to 150k, 0.6 at 200k, 0.8 at 250k, 0.4-1.0 at 300k-600k
# (0.9 at 350k-500k, 1.0 at 550k); mean final metric 0.470 m (the start's) -> 0.28-0.42 m
# from 200k on.
# The 600k model over 50 fresh starts (python -m agents.evaluate ... --seed 50000): 0/50 successes,
# 0.88 blocks within tolerance per episode, mean final metric 0.291 m.
# What limits it: the policy grips one block and carries it to within 0.05-0.6 cm and 0.1-3.4
# degrees of its target (inside the 1 cm / 5 degree tolerance), then holds it for the rest of the
# episode: it never switches the suction off.  Its suction output while holding a block inside
# the tolerance has a pre-squash mean of 2.3 and a standard deviation of 0.4 (250k and 350k
# models), so SAC's own sampling essentially never tries a release (tanh saturation of a binary
# switch); at 600k the mean is down to 1.16 (lowest 0.57, standard deviation 0.13), still no release.
# Forcing the release by rule at evaluation (a probe, not a configuration) gives 0/10 too: the
# policy then disturbs the placed block and mishandles the other two, which it rarely trained on.
# Compared with the previous best (same without per_block_fine and the bonus; 0.25-0.55 blocks at
# 425k-700k, 0.29 over 100 fresh starts at 700k), the fine inputs solve the placement precision.
# 2026-12-16, G's 600k model continued (--init-model, which now restores the entropy
# coefficient; a new replay buffer and 100 new scripted episodes, counted), per_block_prefix_starts
# 0.5 in all; steps below are the continuation's, the total is 600k more; in-training evaluation
# as above (blocks within tolerance at the end, held ones included / final metric):
#   J  prefix starts only:                       0.9 / 0.29 at 50k, 0.2-0.7 / 0.41-0.51 to 250k (stopped)
#   K  + per_block_suction bernoulli:            0.6 at 50k, 0.2 at 100k (stopped)
#   L1 + per_block_success_truncates:            0.9, 0.2, 0.5 at 50k-150k (stopped)
#   L2 + success_truncates + bernoulli:          0.9, 0.2, 0.3, 0.1 at 50k-200k (stopped)
#   M  + success_truncates + auto_release 0.005: 350k (950k in all), 0.6-0.86; final 100 episodes
#      0/100, 0.86, 0.305 m; 50 fresh starts (seed 50000): 0/50, 0.96, 0.303 m
#   N  + M's options + per_block_lift 0.2:       300k (900k in all), 0.3-0.9; final 0/100, 0.70, 0.325 m
# A fresh run with prefix starts (I): 0.0 blocks to 150k, 0.2 at 200k (stopped; G had 0.6 there).
# Later the same day (all with per_block_prefix_starts 0.5 and success_truncates):
#   P  fresh, + auto_release 0.03, no_regrip, lift 0.2, select free_target, scripted_order search:
#      0.0 blocks to 100k, 0.2-0.6 at 150k-350k (stopped at 350k; diagnose: it lowers a held block
#      to 3.2-4.7 cm at 250k, then carries at 9-17 cm again at 350k, never reaching the 3 cm rule)
#   Q  G continued 400k (1M in all), options as P without free_target/scripted_order: final 0/100,
#      0.49 blocks, 0.373 m
#   R  G continued with auto_place 0.005, no_regrip, free_target, scripted_order search: 0.5 blocks
#      at the restart, 0.1 at 100k, 0.0 at 150k, 0.1 at 200k (stopped at 200k)
#   S  M continued 50k (1M in all) with R's options and no new scripted episodes: 0.0-0.2 blocks,
#      final 0/100, 0.20 blocks, 0.443 m
# What python -m agents.diagnose measured: none of them ever releases a block it holds within
# tolerance (0 releases in 5 episodes each, 1100-1150 steps per episode spent holding the block
# over its target).  The critic prefers holding: on G's 600k model Q(hold) 4.8-5.2 against
# Q(release) 0.7-0.9, even with the block lowered to 0.7 cm above the table; that is HER relabelling
# the success bonus onto goals a resting block meets without the termination flag
# (per_block_success_truncates removes that, but the continued critics still mostly had Q(hold) >
# Q(release): L1 4.2 / 3.1 at 150k; M at 350k in 4 of 5 episodes, 2.3-3.3 / 1.4-2.6, and 3.9 / 4.1
# in the fifth).  The policies carry the block at
# the lift's top (cup 16.9 cm above a resting block's top) and lower it to 1.5-2.7 cm at best, above
# the release rule's 0.5 cm; with the rule at 3 cm (evaluation only) M's model does release and
# places the block (0.2 cm, 1-2 degrees) but, its suction still on, picks it up again at once:
# 0/50, 0.94.  The next attempt should start fresh (these continuations inherit G's saturated
# suction and lift outputs) with a bonus that HER cannot move onto relabelled goals, or none.
# Runs that did worse or no better (all 0%):
#   the same without the success bonus (fine inputs only): 250k steps, 0.3 blocks.
#   the 250k model above continued with per_block_release_noise 0.02 (the suction pushed off on
#   2% of the steps) and seed 1 (--init-model, a new replay buffer): 375k more steps; 0.0 blocks
#   just after the restart, 0.2-0.9 later; in deterministic evaluation it still never releases
#   (pre-squash suction mean 2.4-3.0).  Its final model over the same 50 fresh starts: 0/50,
#   0.94 blocks within tolerance, mean final metric 0.296 m.  (Confounded: --init-model then
#   reset SAC's entropy coefficient to 1.0, about 380 times the trained 0.0026, which explains
#   the drop to 0.0 after the restart; fixed since.)
#   without the fine inputs and the bonus (the previous best): 700k steps, 0.29 blocks (above).
#   plain SAC+HER on the environment, scenario start: 100k steps; no block ever moved.
#   per-block view, reach shaping only (gamma 0.98 and 0.95): 100k steps; no grip.
#   + disturbance shaping and grip offset, no scripted episodes: 150k steps; no grip.
#   + behaviour cloning of the scripted episodes (bc_steps 20000): 375k steps; 0.15-0.45 blocks.
#   a 500k model continued with a success bonus (1.0) and no grip offset (--init-model): it
#   forgot the skill (0 blocks, final metric 0.47-0.50 m at 40k-200k).  (Confounded by the same
#   entropy-coefficient reset.)
Jabberwocky-Manipulator-v0:
  n_timesteps: 600000  # run V's figures are at 600k
  env_kwargs: {granularity: end, imitator_start: random}
  per_block: true
  per_block_reach: 0.5
  per_block_disturb: 1.0
  per_block_grip_offset: 0.05
  per_block_fine: true
  per_block_success_bonus: 0.2
  # run V's hybrid (figures above): prefix starts, success truncation, rules and primitives
  per_block_prefix_starts: 0.5
  per_block_success_truncates: true
  per_block_auto_place: 0.005
  per_block_auto_grip: true
  per_block_no_regrip: true
  per_block_select: free_target
  per_block_scripted_order: search
  per_block_fault_penalty: 5
  scripted_episodes: 100
  gamma: 0.98
  train_freq: 2
  gradient_steps: 1
  learning_starts: 1000
