# Training regime "filter-recover": fine-tunes the shipped DQfD model (filter-dqfd.pt) where
# evaluation runs, in episodes that violations do not end, so that the states it must recover
# from (a flock spread over 30 px, a shepherd far from it) reach its replay and get the expert's
# labels (DAgger). The "filter-dagger" regime tried that and collapsed within 25,000 decisions:
# without termination its -50 termination penalty repeated every decision and swamped the TD
# loss. Here (a) the penalty is bounded (termination_penalty = violation_penalty = -10, about
# one decision's worth of progress reward) and (b) the TD loss is weighted 0.1 (DQfD's lambda),
# so the expert's labels lead and Q-learning regularises.
# Units: decisions (one action of one environment, 5 steps).
regime: filter-recover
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
  reward: {termination_penalty: -10.0}
learner:
  lr: 0.0001
  gamma: 0.99
  target_sync: 2000
  fused_adam: true
  channels_last: true
  supervised: softmax
  temperature: 1.0
  margin_weight: 10.0
  td_weight: 0.1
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
