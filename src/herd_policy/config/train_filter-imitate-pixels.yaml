# Training regime "filter-imitate-pixels": "filter-imitate" from scratch with the pixel
# representation of the sheep (each sheep 3 x 3 px, border marks for those outside the view)
# instead of the flock circle: the complex rule's decisions depend on where each sheep is (which
# group to collect, the furthest sheep), which a circle of centre and radius does not show; a
# split flock is the commonest failure of the circle models. 5,000 pre-training updates on the
# demonstrations first, then DAgger as in "filter-imitate".
# Units: decisions (one action of one environment, 5 steps).
regime: filter-imitate-pixels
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
threads: 1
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
  sheep_mode: pixels
learner:
  lr: 0.00025
  gamma: 0.99
  target_sync: 2000
  fused_adam: true
  channels_last: true
  supervised: softmax
  temperature: 1.0
  margin_weight: 1.0
  td_weight: 0.0
replay:
  capacity: 100000
  alpha: 0.0
  beta_start: 1.0
  beta_end: 1.0
  beta_steps: 1
epsilon:
  start: 0.01
  mid: 0.01
  end: 0.01
  mid_step: 1
  end_step: 2
demos:
  expert: complex
  decisions: 50000
  pretrain_updates: 5000
  batch_fraction: 0.25
  label_agent: true
