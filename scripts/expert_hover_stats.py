"""How imitable is a snapped rule? Its label changes and where they happen.

Runs ``--envs`` training environments (evaluation conditions: violations do not end episodes)
driven by a snapped rule (default: complex) for ``--decisions`` decisions each, and prints how often its
action changes between consecutive decisions (and flips to the opposite direction), split by
the distance from the shepherd to the waypoint the rule chose. Used in
``docs/results/dagger_filter.md``:

    python scripts/expert_hover_stats.py --steering arrive
    python scripts/expert_hover_stats.py --steering direct
"""

from __future__ import annotations

import argparse

import numpy as np

from herd_policy.demos import ExpertLabeller
from herd_policy.env import EnvConfig, HerdVecEnv
from herd_sim.params import SimConfig


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rule", default="complex", help="the rule controller (complex, simple)")
    ap.add_argument("--steering", default="arrive", help="the rule's steering law (arrive, direct)")
    ap.add_argument("--envs", type=int, default=8)
    ap.add_argument("--decisions", type=int, default=300, help="per environment")
    ap.add_argument("--seed", type=int, default=5)
    args = ap.parse_args(argv)
    sim = SimConfig().replace(episode={"violations": False, "max_steps": 5000})
    env = HerdVecEnv(args.envs, sim, EnvConfig(sheep_mode="pixels"), seed=args.seed)
    labeller = ExpertLabeller(env, args.rule, steering=args.steering)
    labels, dist, moved, fresh = [], [], [], []
    for _ in range(args.decisions):
        before = env.sim.state.shepherd_pos.copy()
        labels.append(labeller.labels())
        dist.append(labeller.waypoint_distance())
        _, _, _, _, infos = env.step(labels[-1])
        moved.append(np.hypot(*(env.sim.state.shepherd_pos - before).T))
        fresh.append(np.array([bool(i) for i in infos]))
        for i, info in enumerate(infos):
            if info:
                labeller.start(i)
    labels, dist, moved, fresh = map(np.array, (labels, dist, moved, fresh))
    same_episode = ~fresh[:-1]  # decision t and t+1 of one episode
    step = np.minimum((labels[1:] - labels[:-1]) % 8, (labels[:-1] - labels[1:]) % 8)[same_episode]
    d = dist[1:][same_episode]
    print(f"snapped {args.rule} rule, steering {args.steering}: {args.envs} environments x {args.decisions} decisions")
    print(f"  shepherd moves per decision: median {np.median(moved):.1f} px, 90th percentile {np.percentile(moved, 90):.1f}")
    print(f"  distance to its waypoint: quartiles {np.percentile(dist, [25, 50, 75]).round(1).tolist()} px; "
          f"within 10 px: {np.mean(dist < 10):.3f}")
    print(f"  label changes between consecutive decisions: {np.mean(step > 0):.3f}; by >= 2 sectors "
          f"{np.mean(step >= 2):.3f}; to the opposite direction {np.mean(step == 4):.3f}")
    for lo, hi in ((0, 10), (10, 20), (20, np.inf)):
        sel = (d >= lo) & (d < hi)
        if sel.any():
            print(f"  waypoint {lo}-{hi} px ({np.mean(sel):.2f} of decisions): opposite flips {np.mean(step[sel] == 4):.3f}, "
                  f"changes {np.mean(step[sel] > 0):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
