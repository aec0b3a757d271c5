# The recipe of the shipped default model, filter-dqfd-patience-ensemble.pt (its card:
# models/filter-dqfd-patience-ensemble.md): three runs, each started from a snapshot of the one
# before (`init`: <runs>/<that stage's run>/snapshots/model_<snapshot>.pt, pinned by sha256 in the
# config hash), then the five best snapshots of the last one averaged. One command, resumable:
#   scripts/ros2run herd_policy train --recipe default --runs runs   (--plan: print the plan only)
# A stage whose run reached its total is skipped, an interrupted one resumes from its checkpoint,
# an existing ensemble file is kept. ~7-8 h on 2 CPU cores (~150 decisions/s).
# Snapshots are kept at each evaluation: every 25,000 decisions counted in steps of 16
# environments, i.e. at 25,008, 50,000, 75,008, ... (the multiples of 50,000 exactly).
# Units: decisions (one action of one environment, 5 steps).
stages:
  - name: dqfd
    regime: filter-dqfd-bf16
    # The original run stopped at 2,150,016; its 2,150,000 snapshot started stage 2, and the
    # run reaches 2,150,000 exactly (16 x 134,375), evaluating there.
    total_decisions: 2150000
  - name: w1
    regime: filter-dqfd-bf16-w1
    init: {stage: dqfd, snapshot: 2150000}
    total_decisions: 900000  # the original ran on past it; its 900,000 snapshot started stage 3
  - name: patience
    regime: filter-dqfd-bf16-w1-patience
    init: {stage: w1, snapshot: 900000}
    # The original stopped at 374,416 (by hand); the ensemble's members were among its snapshots
    # up to 350,000, the last one before it stopped, and 350,000 (16 x 21,875) keeps exactly those.
    total_decisions: 350000
ensemble:
  stage: patience
  top: 5
  ranking: training  # the five best of the trainer's own held-out evaluations (its eval.csv)
  out: filter-dqfd-patience-ensemble.pt  # under --runs; compare with, or copy to, src/herd_policy/models/
