# Training regime "steering-tune-free" (issue 22, arm 4): steering-tune with training episodes
# that a violation does not end, as the evaluation's (fear 15, violations off). Why: a clone that
# herds 0.875 / 0.875 on the trainer's held-out seeds ended 38 % of its training episodes by a
# violation (patience 100), so the TD targets punished states from which the evaluated task is
# still solved; here a crossed limit costs the per-threshold penalties every decision instead.
# Units: decisions (one action of one environment, 5 steps).
extends: steering-tune
regime: steering-tune-free
sim:
  episode:
    violations: false  # (steering-tune: true, with patience 100, which keeps the per-threshold penalties)
