# Training regime "filter-dqfd-pixels-bf16": exactly "filter-dqfd-bf16" (filter-dqfd with bf16
# autocast; same seed, scenes, rewards, demonstrations' states, pre-training, DAgger labels,
# exploration) with the pixel representation of the sheep in the local view (each sheep 3 x 3 px,
# border marks for those outside it) instead of the flock circle. The reward stays the circle's
# (Algorithm 1 on the flock centre): only what the network sees changes. Why: most failures of
# the circle models are split flocks, and a circle of centre and radius does not show where the
# straying sheep is, which the expert's labels depend on. Pixels were tried before only under pure
# imitation (filter-imitate-pixels), which failed with circles too; DQfD's TD learning on
# violation-terminated episodes is what worked. Compare with filter-dqfd-bf16's held-out curve
# (docs/results/dqn_filter_dqfd_bf16_eval_during_training.csv) at equal decisions.
# Units: decisions (one action of one environment, 5 steps).
regime: filter-dqfd-pixels-bf16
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
  sheep_mode: pixels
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
  decisions: 50000
  pretrain_updates: 10000
  batch_fraction: 0.25
  label_agent: true
