# Training regime "filter-dqfd-bf16-w1-patience": a middle way between episodes that the first
# step past a violation limit ends (the paper's rule; the policy never learns to recover) and
# episodes that violations do not end (filter-dqfd-bf16-w1-free and four regimes before it
# collapsed within 25,000-50,000 decisions: docs/results/dqn_filter_dqfd.md). Here a crossed
# limit (flock radius 30 px, shepherd distance 60 px) may last 100 steps (20 decisions,
# `episode.violation_patience`) before the episode ends as a violation; meanwhile each decision
# costs the per-threshold penalties (-10 each) and only the ending one the termination penalty
# (-50), so a lost flock's values stay bounded and short runs of recovery reach the replay.
# Same start as the free regime: the filter-dqfd-bf16-w1 run's 900,000-decision snapshot (`init`
# of stage 3 in recipe_default.yaml; by hand, `--init-model FILE`; its sha256, not its path, is in
# the hash), exploration held at 0.01; all else is w1's.
# Units: decisions (one action of one environment, 5 steps).
extends: filter-dqfd-bf16-w1
regime: filter-dqfd-bf16-w1-patience
sim:
  episode:
    violation_patience: 100  # a crossed limit may last 100 steps before the episode ends (w1: 0, at once)
epsilon:
  # Held at 0.01 throughout (w1: 0.1 -> 0.05 -> 0.01 over 200,000 decisions; its end, 0.01, is
  # kept): the initial policy is trained already, so the run starts at the exploration its
  # predecessor ended with.
  start: 0.01
  mid: 0.01
  mid_step: 1
  end_step: 2
