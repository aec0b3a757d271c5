# Training regime "filter-imitate": DAgger with the Q-network as the policy, from the shipped
# DQfD model (filter-dqfd.pt). The learner acts (epsilon 0.01) in filter episodes that
# violations do not end, so it visits the states evaluation visits, and every transition is
# labelled with the snapped complex rule's action there; the loss is only the softmax
# cross-entropy toward those labels (td_weight 0: no Q-learning), sampled uniformly (alpha 0)
# from a buffer large enough to aggregate (100,000 transitions, DAgger's data set) plus the
# demonstrations. Why: the DQfD model agrees with the expert on only 39 % of the decisions
# along its own trajectories, even with a compact flock (docs/results/dqn_filter_dqfd.md),
# while its TD loss and TD-prioritized sampling compete with the imitation term.
# Units: decisions (one action of one environment, 5 steps).
regime: filter-imitate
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
  sheep_mode: circle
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
  pretrain_updates: 0
  batch_fraction: 0.25
  label_agent: true
