# Training regime "steering" (issue 22): the learner chooses where to stand, not which way to
# push. Actions: 16 world angles x 4 rings at the flock radius + 2.5 / 6 / 12 / 20 px about the
# flock circle the view draws (herd_policy.steering_actions), each chosen point executed by the
# complex rule's own tracker (herd_policy.steering_executor); the view is centred on the flock,
# so each action is a fixed place in the frame. Why: a network copies the complex rule's
# steering target from this view (docs/results/realizability_steering.md: a clone of the
# memoryless teacher herds 0.76 / 0.58 on the validation seeds), while the 8 force directions
# hide the rule's choice (its snapped label changes at 96 % of decisions).
# Bootstrapped as filter-dqfd-bf16 is (DQfD, DAgger labels on the learner's own states, bf16),
# with the teacher that copies: the complex rule without stop-turn (its one decision made on
# memory and flock velocity), its steering target snapped to the nearest point.
# Units: decisions (one action of one environment, 5 steps).
extends: filter-dqfd-bf16
regime: steering
total_decisions: 1000000  # the budget: ~2 h of acting and learning at ~150 decisions/s on 2 cores (base 2 M)
eval_every: 50000     # a greedy evaluation of 2 x 16 episodes costs ~1-2 min here (filter-dqfd: 25,000)
sim:
  episode:
    violation_patience: 100  # as the shipped model's last stage: a crossed limit may last 100 steps
env:
  action_space: steering
  view_centre: flock
replay:
  capacity: 100000    # the learner's labelled states are DAgger's data: keep more of them (base 20,000)
epsilon:
  # A random steering point is a jump across the flock: explore little (filter-dqfd 0.1 -> 0.01).
  start: 0.02
  mid: 0.01
demos:
  expert: complex-steering
  expert_params: {stop_turn: false}  # the memoryless teacher (0.90 / 0.84 on the validation seeds)
  decisions: 90000        # the clone's data size (30,000 -> 90,000 raised held-out agreement 0.64 -> 0.73)
  pretrain_updates: 12000 # ~4 passes over the demonstrations at batch 32, as the clone's 4 epochs
