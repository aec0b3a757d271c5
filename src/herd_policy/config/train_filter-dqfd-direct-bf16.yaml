# Training regime "filter-dqfd-direct-bf16": "filter-dqfd-bf16" (below) with the expert heading
# straight for its waypoint (complex rule, steering: direct) for both the demonstrations and the
# labels of the learner's own states; nothing else changes. Why: snapped to the 8 full-force
# actions, the arrive law brakes by pushing the opposite way, so the expert's label flips to the
# opposite direction at 43 % of consecutive decisions (51 % within 10 px of its waypoint, where it
# spends 76 % of them); heading straight flips at 14 % (scripts/expert_hover_stats.py), a less
# noisy target for the supervised term. The snapped direct expert succeeds 1.00 / 0.94 on 100
# held-out seeds per scene.
#
# Training regime "filter-dqfd-bf16": exactly the "filter-dqfd" regime (same seed, scenes,
# demonstrations, pre-training, DAgger labels, replay and exploration) with bf16 autocast in the
# update's forward passes. It is the learning-curve check that bf16 may be used: the update is
# ~1.6x faster here (bench/bench_train.py --regime filter-dqfd --bf16: 22 vs 36 ms, 134 vs 89
# decisions/s), but Q-values differ from fp32 by ~0.5 %. Compare its greedy held-out evaluations
# with filter-dqfd's (docs/results/dqn_filter_dqfd_eval_during_training.csv) at equal decisions.
# Units: decisions (one action of one environment, 5 steps).
regime: filter-dqfd-direct-bf16
seed: 0
total_decisions: 2000000
n_envs: 16
decisions_per_update: 4
batch_size: 32
learning_starts: 2000
eval_every: 25000
eval_episodes: 16
eval_max_steps: 5000
eval_seed: 1000000
checkpoint_every_s: 600
threads: 2
sim:
  n_sheep: 3
  episode: {max_steps: 6000, frame_skip: 5, violations: true}
  randomization:
    separation: {low: 0.5, high: 1.5}
    alignment: {low: 2.0, high: 4.0}
    cohesion: {low: 3.0, high: 7.0}
    fear: null
env:
  scenarios: [filter-0, filter-1]
  sheep_mode: circle
learner:
  lr: 0.0001
  gamma: 0.99
  target_sync: 2000
  fused_adam: true
  channels_last: true
  bf16: true
  # Supervised loss on demonstration rows: softmax cross-entropy of Q / temperature (DQfD's
  # large-margin hinge stayed at chance level here: docs/results/dqn_filter_dqfd.md), weighted 10x
  # so that it is not drowned by the TD loss's Huber gradients (rewards are ~5-50 per decision).
  supervised: softmax
  temperature: 1.0
  margin_weight: 10.0
replay:
  capacity: 20000
  alpha: 0.6
  beta_start: 0.4
  beta_end: 1.0
  beta_steps: 1000000
epsilon:
  start: 0.1
  mid: 0.05
  end: 0.01
  mid_step: 50000
  end_step: 200000
demos:
  expert: complex
  expert_params: {steering: direct}
  decisions: 50000
  pretrain_updates: 10000
  batch_fraction: 0.25
  label_agent: true
