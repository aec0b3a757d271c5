"""Learner-side costs on this CPU: double-DQN updates, rendering, prioritized replay, acting.

    python bench/bench_learner.py             # ~20 s: eager variants, render, replay
    python bench/bench_learner.py --compile   # + torch.compile variants (first compile ~30 s+)

Timings on a shared 2-core machine vary +-10-20 %: compare ratios within one run. Each line
reports the median over the timed repetitions (robust to other processes) and the mean.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile
import time

import numpy as np
import torch

from herd_policy.dqn import Learner, LearnerConfig
from herd_policy.network import QEnsemble, QNetwork
from herd_policy.render import StaticLayer, render_batch
from herd_policy.replay import PrioritizedReplay, ReplayBatch, ReplayConfig
from herd_sim.scenarios import make_scene


def timed(fn, warmup: int, budget_s: float, max_reps: int) -> tuple[float, float, int]:
    """Run ``fn`` ``warmup`` times, then until ``budget_s`` or ``max_reps``; (median s, mean s, reps)."""
    for _ in range(warmup):
        fn()
    times = []
    start = time.perf_counter()
    while len(times) < max_reps and time.perf_counter() - start < budget_s:
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), float(np.mean(times)), len(times)


def batch32(rng: np.random.Generator, labelled: bool = False) -> ReplayBatch:
    """A random batch of 32; ``labelled``: every row carries an expert label (the DQfD update)."""
    n = 32
    label = rng.integers(0, 8, n) if labelled else None
    return ReplayBatch(rng.integers(0, 256, (n, 4, 84, 84), dtype=np.uint8), rng.integers(0, 8, n),
                       rng.normal(size=n).astype(np.float32), rng.integers(0, 256, (n, 4, 84, 84), dtype=np.uint8),
                       (rng.random(n) < 0.01).astype(np.float32), rng.random(n).astype(np.float32),
                       np.arange(n), 0.4, label)


def bench_updates(compile_too: bool) -> None:
    print(f"== double-DQN update, batch 32, 84x84x4 uint8, 8 actions, {torch.get_num_threads()} threads")
    rng = np.random.default_rng(0)
    batch = batch32(rng)
    setups = [
        ("eager fp32, default Adam", LearnerConfig(fused_adam=False)),
        ("eager fp32, fused Adam", LearnerConfig()),
        ("eager channels_last, fused", LearnerConfig(channels_last=True)),
        ("eager channels_last + bf16, fused", LearnerConfig(channels_last=True, bf16=True)),
    ]
    if compile_too:
        setups += [("compile fp32, fused", LearnerConfig(compile=True)),
                   ("compile channels_last fp32, fused", LearnerConfig(compile=True, channels_last=True)),
                   ("compile channels_last + bf16, fused", LearnerConfig(compile=True, channels_last=True, bf16=True))]
    setups += [(name + ", labelled (DQfD)", dataclasses.replace(cfg, supervised="softmax", margin_weight=10.0))
               for name, cfg in setups if cfg.channels_last and not cfg.bf16]
    for name, cfg in setups:
        learner = Learner(config=cfg)
        batch = batch32(rng, labelled=name.endswith("(DQfD)"))
        t0 = time.perf_counter()
        learner.update(batch)  # first call: allocations / compilation
        first = time.perf_counter() - t0
        med, mean, reps = timed(lambda: learner.update(batch), 3, 2.5, 60)
        extra = f"  (first call {first:.1f} s)" if cfg.compile else ""
        print(f"  {name:40s} {med * 1e3:6.1f} ms/update (mean {mean * 1e3:5.1f}, n={reps:3d})  "
              f"{1.0 / med:6.1f} updates/s  fused={learner.fused}{extra}")
    learner = Learner()
    for b in (1, 16):
        obs = rng.integers(0, 256, (b, 4, 84, 84), dtype=np.uint8)
        med, mean, reps = timed(lambda: learner.q_values(obs), 3, 1.0, 300)
        print(f"  acting (q_values) B={b:2d}                    {med * 1e3:6.2f} ms (mean {mean * 1e3:5.2f}, n={reps})")


def bench_render() -> None:
    print("== render 84x84 (filter-0: 16 obstacle pieces)")
    world = make_scene("filter-0", 0).world
    t0 = time.perf_counter()
    layer = StaticLayer.from_world(world)
    print(f"  static layer build                       {(time.perf_counter() - t0) * 1e3:6.2f} ms")
    rng = np.random.default_rng(1)
    for b in (1, 16):
        shepherd = rng.uniform(20, 230, (b, 2))
        sheep = shepherd[:, None] + rng.normal(0, 15, (b, 3, 2)) + 20
        goal = np.tile(world.goal, (b, 1))
        sub = shepherd + rng.uniform(-60, 60, (b, 2))
        out = np.empty((b, 84, 84), np.uint8)
        for mode in ("circle", "pixels"):
            med, mean, reps = timed(lambda: render_batch(layer, shepherd, sheep, goal, sub, mode, out=out), 10, 1.0, 20000)
            print(f"  B={b:2d} {mode:6s}  {med * 1e6:8.1f} us/call  {b / med:9.0f} frames/s  ({med / b * 1e6:5.1f} us/frame)")


def bench_replay() -> None:
    cfg = ReplayConfig()
    print(f"== prioritized replay, capacity {cfg.capacity}, {cfg.frame_slots} frame slots "
          f"({cfg.memory_bytes() / 1e6:.0f} MB)")
    buf = PrioritizedReplay(cfg, rng=0)
    rng = np.random.default_rng(2)
    b = 16
    stack = rng.integers(0, 256, (b, 4, 84, 84), dtype=np.uint8)
    t0 = time.perf_counter()
    adds = []
    for k in range(cfg.capacity // b + 2):  # fill (and wrap once) with 16 streams
        nxt = np.concatenate([stack[:, 1:], rng.integers(0, 256, (b, 1, 84, 84), dtype=np.uint8)], axis=1)
        ta = time.perf_counter()
        buf.add(stack, rng.integers(0, 8, b), rng.normal(size=b), nxt, np.zeros(b, bool))
        adds.append(time.perf_counter() - ta)
        stack = nxt
    print(f"  fill {buf.added} transitions in {time.perf_counter() - t0:.2f} s; add(B=16) median "
          f"{np.median(adds) * 1e6:.0f} us; frames written {buf.frames_written}, live {len(buf)}, evicted {buf.evicted}")

    def sample_update():
        s = buf.sample(32, step=1000)
        buf.update_priorities(s.indices, rng.normal(size=32))

    med, mean, reps = timed(sample_update, 5, 1.5, 3000)
    med_s, _, _ = timed(lambda: buf.sample(32, step=1000), 5, 0.5, 2000)
    print(f"  sample(32) + update_priorities(32)  {med * 1e6:7.0f} us (mean {mean * 1e6:5.0f}, n={reps}); sample alone {med_s * 1e6:5.0f} us")
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "replay.npz")
        t0 = time.perf_counter()
        buf.save(path)
        ts = time.perf_counter() - t0
        size = os.path.getsize(path)
        t0 = time.perf_counter()
        PrioritizedReplay.load(path)
        tl = time.perf_counter() - t0
    print(f"  save {size / 1e6:.0f} MB in {ts:.2f} s, load in {tl:.2f} s")


def bench_acting() -> None:
    """One decision's forward pass (batch 1, as the policy node and the evaluator run it):
    a single Q-network against snapshot ensembles of K members."""
    print("== acting: Q-values of one 4x84x84 stack (batch 1, inference mode)")
    obs = torch.randint(0, 256, (1, 4, 84, 84), dtype=torch.uint8)
    base = None
    for k in (1, 5, 10):
        net = (QNetwork() if k == 1 else QEnsemble([QNetwork() for _ in range(k)])).eval()

        def forward():
            with torch.inference_mode():
                net(obs)

        med, mean, reps = timed(forward, 5, 1.0, 2000)
        base = base or med
        label = "single network" if k == 1 else f"ensemble of {k:2d}"
        print(f"  {label:16s}  {med * 1e3:6.2f} ms/decision (mean {mean * 1e3:5.2f}, n={reps})  x{med / base:4.1f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--compile", action="store_true", help="also time torch.compile variants (slow first call)")
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    print(f"torch {torch.__version__}, numpy {np.__version__}")
    bench_updates(args.compile)
    bench_render()
    bench_replay()
    bench_acting()


if __name__ == "__main__":
    main()
