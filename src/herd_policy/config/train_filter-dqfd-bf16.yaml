# Training regime "filter-dqfd-bf16": exactly the "filter-dqfd" regime (same seed, scenes,
# demonstrations, pre-training, DAgger labels, replay and exploration) with bf16 autocast in the
# update's forward passes. It is the learning-curve check that bf16 may be used: the update is
# ~1.6x faster here (bench/bench_train.py --regime filter-dqfd --bf16: 22 vs 36 ms, 134 vs 89
# decisions/s), but Q-values differ from fp32 by ~0.5 %. Compare its greedy held-out evaluations
# with filter-dqfd's (docs/results/dqn_filter_dqfd_eval_during_training.csv) at equal decisions.
# Stage 1 of the shipped model's recipe (recipe_default.yaml).
# Units: decisions (one action of one environment, 5 steps).
extends: filter-dqfd
regime: filter-dqfd-bf16
learner:
  bf16: true  # the one change: bf16 autocast in the update's forward passes (~1.6x faster)
