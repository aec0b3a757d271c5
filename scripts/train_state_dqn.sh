#!/usr/bin/env bash
# The shipped learned shepherd's whole chain from a fresh clone (src/herd_policy/models/state-dqn-filter.md):
# the clone prior (state_realizability, ~19 min on one core), then state_dqn for 400,000 decisions and the
# same run resumed to 800,000 (~1 h on a quiet core). Re-running skips the finished steps and resumes the RL run.
#   scripts/train_state_dqn.sh [RUNS_DIR]      (default runs/)
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/env.sh
runs="${1:-runs}"
clone="$runs/state_milestone12/clone_round12.pt"
rl="$runs/state_dqn"
if [[ ! -f "$clone" ]]; then
  scripts/ros2run herd_policy state_realizability --out "$runs/state_milestone12" --frame milestone \
    --dagger-rounds 12 --no-teacher-eval
fi
rl_args=(--out "$rl" --prior "$(realpath "$clone")" --tau 0.3 --n-step 10 --target-every 250)
# --resume starts afresh when there is no checkpoint yet, and otherwise continues (or finds it done).
scripts/ros2run herd_policy state_dqn "${rl_args[@]}" --decisions 400000 --resume
scripts/ros2run herd_policy state_dqn "${rl_args[@]}" --decisions 800000 --resume
echo "policy: $rl/policy.pt (evaluate --controller state-dqn --model $rl/policy.pt)"
