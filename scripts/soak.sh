#!/usr/bin/env bash
# The soak of issue 25 (docs/reliability.md, "Soak"): not part of `make test` (CI runs the
# 50-episode tests/test_soak.py). Runs, one after the other, each into out/soak/<name>/ (report
# soak.md + soak.json, the bag, every process's log):
#   lockstep1000        1,000 lockstep episodes (open, simple rule, 200 steps = 40 decisions each)
#   realtime1x_burners2 realtime at 1x with two CPU burners beside the stack (6 episodes)
#   realtime4x_burners2 realtime at 4x with two CPU burners (20 episodes)
# Exit status: the first failing soak's (1 a guarantee failed, 3 the run failed), else 0.
# EPISODES=N overrides the lockstep count (e.g. EPISODES=200 for the reduced run).
set -uo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
cd "$here/.."
[ -n "${VIRTUAL_ENV:-}" ] || source scripts/env.sh
episodes="${EPISODES:-1000}"
domain="${ROS_DOMAIN_ID:-232}"
status=0
run() {
  echo "== soak $*"
  python -m herd_sim.soak --domain-id "$domain" "$@"
  rc=$?
  if [ $rc -ne 0 ] && [ $status -eq 0 ]; then status=$rc; fi
}
run --episodes "$episodes" --scenario open --max-steps 200 --out "out/soak/lockstep${episodes}"
run --episodes 6 --mode realtime --realtime-factor 1 --burners 2 --scenario open --max-steps 200 \
    --out out/soak/realtime1x_burners2
run --episodes 20 --mode realtime --realtime-factor 4 --burners 2 --scenario open --max-steps 200 \
    --out out/soak/realtime4x_burners2
exit $status
