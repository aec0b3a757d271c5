# Training regime "filter-dqfd-bf16-w1-free": the shipped ensemble fails where a flock splits or
# the shepherd leaves it (of its test episodes still running at 1,000 steps only 32 % / 40 %
# succeed by 5,000, against 91 % / 83 % for the simple rule: docs/results/dqn_filter_ensemble.md),
# states that training never shows because violations end its episodes. This regime fine-tunes
# the filter-dqfd-bf16-w1 run's 900,000-decision snapshot (its sha256, not its path, is in the
# hash) in episodes that violations do not end, as evaluation runs. Earlier exits from the
# violation-ended distribution (filter-dagger, filter-recover: docs/results/dqn_filter_dqfd.md)
# collapsed within 25,000 decisions with the 10x imitation weight, the -50 termination penalty
# repeated every decision, or a TD weight of 0.1; here the learner is w1's (imitation 1x, TD 1x)
# and the penalty past a termination limit is bounded at -10 (filter-recover's choice).
# Exploration stays at the 0.01 the w1 run reached. Everything else is filter-dqfd-bf16-w1's.
# Units: decisions (one action of one environment, 5 steps).
regime: filter-dqfd-bf16-w1-free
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
  episode: {max_steps: 6000, frame_skip: 5, violations: false}
  randomization:
    separation: {low: 0.5, high: 1.5}
    alignment: {low: 2.0, high: 4.0}
    cohesion: {low: 3.0, high: 7.0}
    fear: null
env:
  scenarios: [filter-0, filter-1]
  sheep_mode: circle
  reward: {termination_penalty: -10.0}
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
