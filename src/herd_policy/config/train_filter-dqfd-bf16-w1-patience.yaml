# Training regime "filter-dqfd-bf16-w1-patience": a middle way between episodes that the first
# step past a violation limit ends (the paper's rule; the policy never learns to recover) and
# episodes that violations do not end (filter-dqfd-bf16-w1-free and four regimes before it
# collapsed within 25,000-50,000 decisions: docs/results/dqn_filter_dqfd.md). Here a crossed
# limit (flock radius 30 px, shepherd distance 60 px) may last 100 steps (20 decisions,
# `episode.violation_patience`) before the episode ends as a violation; meanwhile each decision
# costs the per-threshold penalties (-10 each) and only the ending one the termination penalty
# (-50), so a lost flock's values stay bounded and short runs of recovery reach the replay.
# Same start as the free regime: the filter-dqfd-bf16-w1 run's 900,000-decision snapshot (its
# sha256, not its path, is in the hash), exploration held at 0.01; all else is w1's.
# Units: decisions (one action of one environment, 5 steps).
regime: filter-dqfd-bf16-w1-patience
init_model: runs/filter-dqfd-bf16-w1__seed0/snapshots/model_000900000.pt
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
  episode: {max_steps: 6000, frame_skip: 5, violations: true, violation_patience: 100}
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
  supervised: softmax
  temperature: 1.0
  margin_weight: 1.0
replay:
  capacity: 20000
  alpha: 0.6
  beta_start: 0.4
  beta_end: 1.0
  beta_steps: 1000000
epsilon:
  start: 0.01
  mid: 0.01
  end: 0.01
  mid_step: 1
  end_step: 2
demos:
  expert: complex
  decisions: 50000
  pretrain_updates: 0
  batch_fraction: 0.25
  label_agent: true
