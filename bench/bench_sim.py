"""Simulator throughput: steps/s for 1 env and for 64 / 256 batched envs, 3 to 30 sheep.

Usage: python bench/bench_sim.py [--seconds S] [--scenes filter-0,open] [--sheep 3,8,15,30]
[--numpy-pairs] (also time large flocks with the compiled pair pass off).
Prints env-steps/s and the batched/single ratio per scene, and two targets: >= 50x the single
env at 3 sheep with 64 envs; a step of 30 sheep x 64 envs costs <= 3x the 3-sheep step
(issue 27, bigger flocks), per scene:
filter-0 with the flock in its obstacle-dense start corner (every sheep casts its obstacle ray:
the worst case) and open (walls only).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from herd_sim.dynamics import Behavior, DistanceFields, FlockState, step
from herd_sim.episode import make_episode
from herd_sim.params import SimConfig


def make_batch(b: int, n: int, cfg: SimConfig, scene: str = "filter-0"):
    specs = [make_episode(scene, s, cfg) for s in range(min(b, 4))]
    fields = DistanceFields.for_worlds([specs[0].scene.world] * b)
    rng = np.random.default_rng(0)
    start = specs[0].scene.flock_start
    sheep = start + rng.normal(0, 6.0, size=(b, n, 2))
    state = FlockState(sheep, np.zeros((b, n, 2)), np.repeat(specs[0].scene.shepherd_start[None], b, 0), np.zeros((b, 2)))
    beh = Behavior(*(np.full(b, v) for v in (1.0, 3.0, 5.0, 15.0)))
    return state, beh, fields


def measure(b: int, n: int, seconds: float, scene: str = "filter-0") -> float:
    cfg = SimConfig(n_sheep=n)
    state, beh, fields = make_batch(b, n, cfg, scene)
    rng = np.random.default_rng(1)
    forces = rng.uniform(-15, 15, size=(64, b, 2))
    steps = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for k in range(16):
            state = step(state, forces[(steps + k) % 64], beh, fields, cfg)
        steps += 16
    return steps * b / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=2.0, help="measuring time per configuration")
    ap.add_argument("--scenes", default="filter-0,open")
    ap.add_argument("--sheep", default="3,8,15,30", help="flock sizes, comma separated (3 and 30 for the targets)")
    ap.add_argument("--numpy-pairs", action="store_true",
                    help="also time flocks of herd_sim.pair_kernel.MIN_SHEEP+ on the numpy pair arrays (the kernel off)")
    args = ap.parse_args()
    from herd_sim import pair_kernel

    print(f"compiled pair pass (herd_sim.pair_kernel) from {pair_kernel.MIN_SHEEP} sheep: "
          f"{'on' if pair_kernel.AVAILABLE else 'off (numba missing or HERD_NO_NUMBA)'}")
    sizes = [int(v) for v in args.sheep.split(",") if v.strip()]
    if pair_kernel.AVAILABLE and max(sizes) >= pair_kernel.MIN_SHEEP:
        measure(1, max(sizes), 0.01)  # compiles (or loads) the kernel outside the timings
    batch64: dict = {}
    print(f"{'scene':>9} {'sheep':>5} {'envs':>5} {'env-steps/s':>12} {'vs 1 env':>9}")
    target = {}
    for scene in args.scenes.split(","):
        for n in sizes:
            single = measure(1, n, args.seconds, scene)
            print(f"{scene:>9} {n:>5} {1:>5} {single:>12,.0f} {1.0:>8.1f}x")
            for b in (64, 256):
                rate = measure(b, n, args.seconds, scene)
                print(f"{scene:>9} {n:>5} {b:>5} {rate:>12,.0f} {rate / single:>8.1f}x")
                if n == 3 and b == 64:
                    target[scene] = rate / single
                if b == 64:
                    batch64[(scene, n)] = rate
                if args.numpy_pairs and pair_kernel.AVAILABLE and n >= pair_kernel.MIN_SHEEP:
                    pair_kernel.AVAILABLE = False
                    slow = measure(b, n, args.seconds, scene)
                    pair_kernel.AVAILABLE = True
                    print(f"{'':>9} {'':>5} {'':>5} {slow:>12,.0f}  numpy pairs: the kernel is {rate / slow:.2f}x")
    for scene, ratio in target.items():
        print(f"target {scene}: 3 sheep, 64 envs >= 50x the single env: {'PASS' if ratio >= 50 else 'FAIL'} ({ratio:.1f}x)")
    for scene in args.scenes.split(","):
        if (scene, 3) in batch64 and (scene, 30) in batch64:
            cost = batch64[(scene, 3)] / batch64[(scene, 30)]  # time per step, 30 sheep over 3
            print(f"target {scene}: a 30-sheep step of 64 envs <= 3x the 3-sheep one: "
                  f"{'PASS' if cost <= 3 else 'FAIL'} ({cost:.2f}x)")


if __name__ == "__main__":
    main()
