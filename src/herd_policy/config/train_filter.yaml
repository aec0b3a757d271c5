# Training regime "filter" (the paper's fixed-obstacle training): the filter environment with
# start and goal alternating (filter-0, filter-1), fear fixed at 15, violations end episodes,
# 6,000-step episodes (all as in base), separation / alignment / cohesion drawn per episode.
# Units: decisions (one action of one environment, 5 steps).
extends: base
regime: filter
sim:
  # Behaviour coefficients drawn per episode from clipped Gaussians on the paper's ranges (base:
  # the fixed sheep parameters), so that the policy does not learn one flock; fear stays at 15.
  randomization:
    separation: {low: 0.5, high: 1.5}
    alignment: {low: 2.0, high: 4.0}
    cohesion: {low: 3.0, high: 7.0}
learner:
  channels_last: true  # convolutions in channels_last memory format: ~25 % faster on this CPU
replay:
  beta_steps: 1000000  # importance-sampling correction annealed to 1 over 1 M decisions (base 200,000), half the run
