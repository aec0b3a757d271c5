"""Training throughput of ``state_dqn`` (issue 22's arm 4): decisions/s and where the time goes.

    python bench/bench_state_dqn.py                      # 20,000 decisions after a 5,000-decision start
    python bench/bench_state_dqn.py --update-every 4     # fewer updates per decision

Runs the real trainer (``herd_policy.state_dqn.train``, the shipped clone as prior) for
``--decisions`` decisions with no evaluation in between and prints decisions/s end to end and
its split from the trainer's own counters (``summary.json``: ``counters.split_s``): the compact
state (frame: one roadmap query; 66 clearances), acting (both nets' forward, exploration, replay
rows), the tracker, the simulator, the reward (geodesic potential, episode ends) and the updates,
with the learner-bound ceiling (decisions per update / update time). The issue's goal is >= 400
decisions/s. One torch thread; stop other work first (timings on a shared core vary 10-20 %).
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import torch

from herd_policy.state_dqn import SPLIT, StateDQNConfig, train


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--decisions", type=int, default=20_000)
    p.add_argument("--update-every", type=int, default=StateDQNConfig().update_every)
    p.add_argument("--envs", type=int, default=StateDQNConfig().envs)
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    sc = StateDQNConfig(decisions=a.decisions, eval_every=10 ** 9, eval_episodes=1, learn_start=1_000, warmup=0,
                        update_every=a.update_every, envs=a.envs)
    with tempfile.TemporaryDirectory() as d:
        s = train(sc, Path(d), log=lambda m: None)
        split = json.loads((Path(d) / "summary.json").read_text())["counters"]["split_s"]
    loop = sum(split[k] for k in SPLIT if k != "eval")
    decisions = s["counters"]["decisions"]
    updates = s["curve"][-1]["updates"]
    print(f"state_dqn: {decisions} decisions, {updates} updates, {envs_note(a)}")
    print(f"  end to end (loop, no evaluation): {decisions / loop:,.0f} decisions/s")
    for k in SPLIT:
        if k != "eval":
            print(f"  {k:<7} {1e3 * split[k] / decisions:6.3f} ms/decision  ({100 * split[k] / loop:4.1f} %)")
    if updates:
        per_update = split["update"] / updates
        print(f"  update  {1e3 * per_update:.2f} ms each; learner-bound ceiling "
              f"{decisions / updates / per_update:,.0f} decisions/s; "
              f"without updates {decisions / (loop - split['update']):,.0f} decisions/s")


def envs_note(a) -> str:
    return f"{a.envs} envs, one update per {a.update_every} decisions, {a.threads} torch thread(s)"


if __name__ == "__main__":
    main()
