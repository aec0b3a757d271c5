# Training regime "filter-dqfd": the "filter" regime (same scenes, randomization, violations,
# rewards, network, replay and learner) bootstrapped from demonstrations (DQfD, herd_policy.demos):
# 50,000 decisions of the complex rule snapped to the 8 actions (demos.decisions, base), 10,000
# pre-training updates on them (double-DQN TD loss + supervised loss), then double DQN with a
# quarter of every batch drawn from the demonstrations (demos.batch_fraction, base) and the
# learner's own transitions labelled by the expert (DAgger: imitation from the expert's states
# alone reached 0.03 success, its errors compounding).
# Units: decisions (one action of one environment, 5 steps).
extends: filter
regime: filter-dqfd
learning_starts: 2000  # the pre-trained policy already acts like the expert: updates start soon (filter 5,000)
eval_every: 25000      # twice as many greedy evaluations (filter 50,000): each one is a kept snapshot
eval_episodes: 16      # on twice the held-out seeds per scene (filter 8): one episode is 6 points, not 12
learner:
  # Supervised loss on demonstration rows: softmax cross-entropy of Q / temperature (DQfD's
  # large-margin hinge stayed at chance level here: docs/results/dqn_filter_dqfd.md), weighted 10x
  # so that it is not drowned by the TD loss's Huber gradients (rewards are ~5-50 per decision).
  margin_weight: 10.0
epsilon:
  # Exploration starts low because the pre-trained policy already acts like the expert
  # (filter: 1.0 -> 0.5 -> 0.02 over the same steps).
  start: 0.1
  mid: 0.05
  end: 0.01
demos:
  expert: complex         # the demonstrator: the complex rule, snapped to the 8 actions
  pretrain_updates: 10000 # pre-training updates on the demonstrations alone (base 20,000)
  label_agent: true       # DAgger: the expert's action labels the learner's own transitions too
