# Training regime "filter-dqfd-bf16-w1-intervene-penalty-dots-beta": filter-dqfd-bf16-w1-intervene-penalty-dots
# with the expert taking only half of the hand-over decisions (demos.intervene_beta 0.5, DAgger's
# mixture). In the intervention regimes so far the expert made every decision of a recovery, so
# the learner never acted in those states (its recoveries were behaviour cloning, which failed
# here from the expert's states alone: docs/results/dqn_filter_dqfd.md); now it acts in half of
# them, labelled by the expert, and the expert's half keeps the recovery going. The penalty still
# marks the learner's decision that leads into a hand-over. Only the regime name and
# intervene_beta differ from the dots regime (a test checks that).
# Units: decisions (one action of one environment, 5 steps).
regime: filter-dqfd-bf16-w1-intervene-penalty-dots-beta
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
  sheep_mode: circle+pixels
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
  intervention_penalty: -50.0
  intervene_beta: 0.5
