# Training regime "filter-dagger": fine-tunes the shipped DQfD model (filter-dqfd.pt, 350,000
# decisions of the "filter-dqfd" regime) with the same learner, demonstrations and expert
# labels, but in episodes that violations do not end. The violation penalties stay in the
# reward; only the termination goes. Why: evaluation runs without violations, yet under the
# "filter-dqfd" regime a training episode ended at its first violation (the expert itself ended
# 26 % of its demonstration episodes that way), so the states the learner must recover from in
# evaluation (a spread flock, a shepherd far from it) never reached its replay or its expert
# labels.
# Measured (docs/results/dqn_filter_dqfd.md): worse, 0.44 / 0.25 -> 0.00 / 0.00 on the held-out
# seeds in 75,000 decisions. That run (hash dd6b5434f69a404b) started from the 350,000-decision
# filter-dqfd.pt (sha256 dfa1d985..., git commit 4b99549); init_model is pinned by content, so
# with today's filter-dqfd.pt (800,000 decisions) this regime hashes differently.
# Units: decisions (one action of one environment, 5 steps).
regime: filter-dagger
seed: 0
init_model: filter-dqfd.pt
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
  episode: {max_steps: 6000, frame_skip: 5, violations: false}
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
  supervised: softmax
  temperature: 1.0
  margin_weight: 10.0
replay:
  capacity: 20000
  alpha: 0.6
  beta_start: 0.4
  beta_end: 1.0
  beta_steps: 1000000
# The initial model already acts like the expert: exploration stays at the level where the
# "filter-dqfd" run ended.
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
