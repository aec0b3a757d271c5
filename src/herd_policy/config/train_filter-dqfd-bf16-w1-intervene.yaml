# Training regime "filter-dqfd-bf16-w1-intervene": learning from interventions. The hybrid
# dqn-fallback (the DQN drives, a rule takes over past a termination limit and after 50 decisions
# without progress) matches the simple rule, but the DQN alone does not recover a split flock or
# leave a stall: its training episodes end there, so its replay never holds a recovery. Here the
# same hand-over (herd_policy.handover, fallback.yaml's thresholds) runs during training: where it
# says so the expert (snapped complex rule, the DQfD demonstrator) acts instead of the learner and
# its transitions are stored labelled, so the replay holds the learner's own failures recovered
# well, and the supervised loss pulls the learner to the expert's actions there. A crossed limit
# may last 500 steps (100 decisions, `episode.violation_patience`) so the expert has time to
# recover; meanwhile the per-threshold penalties are charged, so getting there stays costly.
# Start: the filter-dqfd-bf16-w1-patience run's 325,008-decision snapshot (the best-ranked member
# of filter-dqfd-patience-ensemble.pt; its sha256 enters the hash). All else is that regime's.
# Units: decisions (one action of one environment, 5 steps).
regime: filter-dqfd-bf16-w1-intervene
init_model: runs/filter-dqfd-bf16-w1-patience__seed0/snapshots/model_000325008.pt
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
  episode: {max_steps: 6000, frame_skip: 5, violations: true, violation_patience: 500}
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
  intervene: true
