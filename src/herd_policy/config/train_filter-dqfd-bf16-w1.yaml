# Training regime "filter-dqfd-bf16-w1": does the imitation term cap the policy? The
# filter-dqfd-bf16 run flattened at a held-out mean of ~0.5 past 1.9 M decisions. Its learner
# weights the softmax cross-entropy toward the snapped complex rule 10x, on the demonstrations
# and (label_agent) on every own transition, although that expert's label changes at most
# decisions and the policy's skill came from its TD term (docs/results/dqn_filter_dqfd.md,
# session 4; imitation-only fine-tuning lost it). This regime fine-tunes that run's last snapshot
# (2,150,000 decisions; its sha256, not its path, is in the hash) with the supervised weight cut
# to 1 (the TD and supervised terms then have gradients of the same size) and no pre-training;
# everything else is filter-dqfd-bf16's: same seed, scenes, episodes that violations end,
# demonstrations, labels, replay, exploration, learning rate.
# Units: decisions (one action of one environment, 5 steps).
regime: filter-dqfd-bf16-w1
init_model: runs/filter-dqfd-bf16__seed0/snapshots/model_002150000.pt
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
  # large-margin hinge stayed at chance level here: docs/results/dqn_filter_dqfd.md), weighted 1x
  # here (10x in filter-dqfd-bf16, the change this regime tests).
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
  start: 0.1
  mid: 0.05
  end: 0.01
  mid_step: 50000
  end_step: 200000
demos:
  expert: complex
  decisions: 50000
  pretrain_updates: 0
  batch_fraction: 0.25
  label_agent: true
