"""End-to-end training throughput: decisions/s of the real training loop and where the time goes.

    python bench/bench_train.py                          # regime filter, 16 envs, ~1 min
    python bench/bench_train.py --regime filter-dqfd     # + expert labels and mixed demo batches
    python bench/bench_train.py --bf16                   # bf16 autocast in the update (not validated)
    python bench/bench_train.py --compile --bf16         # + torch.compile of the update (~30 s first call)
    python bench/bench_train.py --regime steering        # steering points: + the complex rule's tracker

The loop is train.py's (act -> [expert labels] -> env step -> replay add -> one update per
``decisions_per_update`` decisions: sample [+ demos], update, priorities), with the paper's
network, timed part by part: simulator, rendering, the rest of the env step (reward, planner
sub-goal and geodesic distance), acting, expert labels, replay add, replay sample + priority
update, and the gradient update. It also prints the learner-bound ceiling (decisions_per_update /
update time): the issue's goal is >= 250 decisions/s with the learner as the bottleneck.
Timings on a shared 2-core machine vary +-10-20 %: stop other work (training) before measuring.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections import defaultdict
from contextlib import contextmanager

import numpy as np
import torch

from herd_policy.demos import ExpertLabeller, collect_demos, mix
from herd_policy.dqn import Learner
from herd_policy.env import HerdVecEnv
from herd_policy.replay import PrioritizedReplay
from herd_policy.train import network_config
from herd_policy.train_config import load_train_config


class Clock:
    """Accumulates wall time per named part; ``wrap`` times an object's method in place."""

    def __init__(self):
        self.total = defaultdict(float)

    def wrap(self, obj, name: str, part: str) -> None:
        fn = getattr(obj, name)

        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.total[part] += time.perf_counter() - t0

        setattr(obj, name, timed)

    @contextmanager
    def part(self, name: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.total[name] += time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--regime", default="filter", help="training regime (default filter)")
    parser.add_argument("--decisions", type=int, default=4000, help="timed decisions (default 4000)")
    parser.add_argument("--n-envs", type=int, default=None, help="override the regime's n_envs")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--bf16", action="store_true", help="bf16 autocast in the update")
    parser.add_argument("--compile", action="store_true", help="torch.compile the update (untimed first calls)")
    args = parser.parse_args()
    cfg = load_train_config(args.regime, n_envs=args.n_envs)
    cfg = dataclasses.replace(cfg, learner=dataclasses.replace(cfg.learner, bf16=cfg.learner.bf16 or args.bf16,
                                                               compile=cfg.learner.compile or args.compile))
    torch.set_num_threads(args.threads)
    torch.manual_seed(cfg.seed)
    learner = Learner(network_config(cfg), cfg.learner)
    replay = PrioritizedReplay(cfg.replay, rng=0)
    env = HerdVecEnv(cfg.n_envs, cfg.sim, cfg.env, seed=cfg.seed)
    demos, labeller, n_demo = None, None, 0
    if cfg.demos.enabled:
        demos = PrioritizedReplay(dataclasses.replace(cfg.replay, capacity=2048), rng=1)
        collect_demos(HerdVecEnv(cfg.n_envs, cfg.sim, cfg.env, seed=cfg.seed + 1), cfg.demos.expert, 2048, demos,
                      log=lambda *_: None, expert_params=cfg.demos.expert_params)
        n_demo = int(round(cfg.batch_size * cfg.demos.batch_fraction))
        labeller = ExpertLabeller(env, cfg.demos.expert, cfg.demos.expert_params) if cfg.demos.label_agent else None
    rng = np.random.default_rng(0)
    print(f"regime {cfg.regime}: {cfg.n_envs} envs, {cfg.sim.n_sheep} sheep, 1 update / {cfg.decisions_per_update} "
          f"decisions, batch {cfg.batch_size}, channels_last={cfg.learner.channels_last}, bf16={cfg.learner.bf16}, "
          f"compile={cfg.learner.compile}, "
          f"{torch.get_num_threads()} threads, demos {'on' if demos is not None else 'off'}")

    clock = Clock()
    clock.wrap(env.sim, "step", "simulator")
    clock.wrap(env, "_render", "render")
    if env.executor is not None:  # steering-point actions: the tracker's share of the env step
        clock.wrap(env, "forces", "steering tracker")
    obs = env.observation()

    def decide(learn: bool) -> None:
        nonlocal obs
        with clock.part("act"):
            actions = learner.act(obs, 0.05, rng)
        if labeller is not None:
            with clock.part("expert labels"):
                labels = labeller.labels()
        else:
            labels = None
        with clock.part("env step"):
            next_obs, reward, terminated, truncated, infos = env.step(actions)
        stored = next_obs.copy()
        for i, info in enumerate(infos):
            if info:
                stored[i] = info["final_observation"]
                if labeller is not None:
                    labeller.start(i)
        with clock.part("replay add"):
            replay.add(obs, actions, reward, stored, terminated, truncated, env_ids=np.arange(cfg.n_envs), labels=labels)
        obs = next_obs
        if not learn:
            return
        for _ in range(cfg.n_envs // cfg.decisions_per_update):
            with clock.part("replay sample + priorities"):
                agent = replay.sample(cfg.batch_size - n_demo, step=1000)
                demo = demos.sample(n_demo, step=1000) if n_demo else None
                batch = mix(agent, demo) if demos is not None else agent
            with clock.part("update"):
                out = learner.update(batch)
            with clock.part("replay sample + priorities"):
                replay.update_priorities(agent.indices, out["td"][:len(agent.action)])
                if demo is not None:
                    demos.update_priorities(demo.indices, out["td"][len(agent.action):])

    while len(replay) < max(cfg.batch_size * 4, cfg.learning_starts // 2):  # warm the replay (untimed)
        decide(learn=False)
    for _ in range(3):
        decide(learn=True)
    clock.total.clear()
    steps = max(1, args.decisions // cfg.n_envs)
    t0 = time.perf_counter()
    for _ in range(steps):
        decide(learn=True)
    wall = time.perf_counter() - t0
    decisions = steps * cfg.n_envs
    updates = steps * (cfg.n_envs // cfg.decisions_per_update)
    parts = dict(clock.total)
    parts["env step"] -= parts["simulator"] + parts["render"] + parts.get("steering tracker", 0.0)
    parts["env step (reward, planner, stack)"] = parts.pop("env step")
    print(f"{decisions:,} decisions, {updates:,} updates in {wall:.1f} s: {decisions / wall:6.1f} decisions/s")
    for name, t in sorted(parts.items(), key=lambda kv: -kv[1]):
        print(f"  {name:36s} {t / wall:6.1%}  {t / decisions * 1e3:7.3f} ms/decision")
    other = wall - sum(parts.values())
    print(f"  {'loop overhead':36s} {other / wall:6.1%}")
    per_update = parts["update"] / updates
    print(f"update {per_update * 1e3:.1f} ms -> learner-bound ceiling {cfg.decisions_per_update / per_update:.0f} "
          f"decisions/s; everything but the update: {(wall - parts['update']) / decisions * 1e3:.2f} ms/decision")


if __name__ == "__main__":
    main()
