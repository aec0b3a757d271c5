"""DQN evaluation throughput: episodes/s of ``evaluate``'s worker (``run_chunk``) for a model,
per-episode path against batched, on the same seeds, in one run, with a bit-identity check.

Usage: python bench/bench_eval_dqn.py [--model NAME_OR_FILE] [--scenarios filter-0,filter-1]
[--seeds 20] [--max-steps N] [--repeat 1] [--check-q]

Modes, interleaved per scene (the machine is shared: compare numbers of one run):

- ``per-episode``: today's path before batching: every episode loads its own model and every
  controller's ``act`` renders and runs the network for a batch of one (``batch_act`` False,
  ``herd_policy.controller.MODEL_CACHE`` 0);
- ``shared``: one loaded network per process, still one ``act`` per episode;
- ``batched``: the default: one observation call and one forward pass per decision for all
  running episodes (``DQNController.act_batch``).

Every mode's rows must equal the per-episode rows (all fields but ``wall_s``); the script
says so or names the first difference. ``--check-q`` also runs the batched mode once with
every batched forward pass compared with batch-of-one passes of its rows: the largest Q-value
difference, the smallest top-two gap and how many rows the guard
(``herd_policy.controller.EXACT_MARGIN``) recomputed, and whether any argmax would have flipped
without it.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

import herd_policy.controller as ctl
from herd_sim.evaluate import run_chunk

MODES = ("per-episode", "shared", "batched")


def job(scenario: str, seeds: list[int], model: str | None, max_steps: int | None, batch_act: bool) -> dict:
    params = {"dqn": {"model": model}} if model else {}
    return dict(scenario=scenario, options={}, sim=dict(max_steps=max_steps), seeds=seeds, controllers=["dqn"],
                params=params, quiet=True, batch_act=batch_act)


def run_mode(mode: str, scenario: str, seeds, model, max_steps):
    ctl.MODEL_CACHE = 0 if mode == "per-episode" else 4
    ctl.clear_model_cache()
    t0 = time.perf_counter()
    rows = run_chunk(job(scenario, seeds, model, max_steps, batch_act=(mode == "batched")))
    return rows, time.perf_counter() - t0


def strip(rows):
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


def check_q(scenario, seeds, model, max_steps) -> dict:
    """Run batched with every batched pass compared against its rows alone."""
    stats = dict(rows=0, max_diff=0.0, min_gap=np.inf, guarded=0, flips_unguarded=0)
    original = ctl.DQNController.q_batch

    def q_batch(net, stacked, margin=None):
        q = original(net, stacked, margin)
        if stacked.shape[0] > 1:
            with torch.inference_mode():
                raw = net(torch.from_numpy(stacked)).numpy()
                alone = np.concatenate([net(torch.from_numpy(stacked[k:k + 1].copy())).numpy()
                                        for k in range(stacked.shape[0])])
            top = np.sort(raw, axis=1)
            gap = top[:, -1] - top[:, -2]
            stats["rows"] += len(raw)
            stats["max_diff"] = max(stats["max_diff"], float(np.abs(raw - alone).max()))
            stats["min_gap"] = min(stats["min_gap"], float(gap.min()))
            stats["guarded"] += int((~(gap > (ctl.EXACT_MARGIN if margin is None else margin))).sum())
            stats["flips_unguarded"] += int((raw.argmax(1) != alone.argmax(1)).sum())
            assert np.array_equal(q.argmax(1), alone.argmax(1)), "guarded argmax differs from batch of one"
        return q

    ctl.DQNController.q_batch = staticmethod(q_batch)
    try:
        rows, _ = run_mode("batched", scenario, seeds, model, max_steps)
    finally:
        ctl.DQNController.q_batch = staticmethod(original)
    return stats, rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default=None, help="model file or shipped name (default: the shipped default)")
    ap.add_argument("--scenarios", default="filter-0,filter-1")
    ap.add_argument("--seeds", type=int, default=20, help="episodes per scene (seeds 0..N-1)")
    ap.add_argument("--max-steps", type=int, default=None, help="step limit (default: the sim config's)")
    ap.add_argument("--repeat", type=int, default=1, help="timed rounds (modes interleaved per round)")
    ap.add_argument("--check-q", action="store_true", help="also compare every batched pass with batch-of-one passes")
    args = ap.parse_args()
    torch.set_num_threads(1)  # as evaluate's workers (OMP_NUM_THREADS=1)
    seeds = list(range(args.seeds))
    scenarios = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    run_mode("batched", scenarios[0], seeds[:1], args.model, 10)  # warm the planner and raster caches
    totals = {m: [0, 0.0] for m in MODES}
    identical = True
    print(f"{'scene':>10} {'mode':>12} {'episodes':>8} {'seconds':>8} {'episodes/s':>10}")
    for _ in range(args.repeat):
        for sc in scenarios:
            reference = None
            for mode in MODES:
                rows, wall = run_mode(mode, sc, seeds, args.model, args.max_steps)
                totals[mode][0] += len(rows)
                totals[mode][1] += wall
                print(f"{sc:>10} {mode:>12} {len(rows):>8} {wall:>8.1f} {len(rows) / wall:>10.2f}", flush=True)
                if reference is None:
                    reference = strip(rows)
                elif strip(rows) != reference:
                    identical = False
                    bad = next(k for k, (a, b) in enumerate(zip(strip(rows), reference)) if a != b)
                    print(f"  {mode}: rows DIFFER from per-episode, first at seed {seeds[bad]}: "
                          f"{strip(rows)[bad]} vs {reference[bad]}")
    base = totals["per-episode"][0] / totals["per-episode"][1]
    for mode, (n, t) in totals.items():
        print(f"{'all':>10} {mode:>12} {n:>8} {t:>8.1f} {n / t:>10.2f}  ({n / t / base:.2f}x per-episode)")
    print("rows: " + ("identical in every mode (all fields but wall_s)" if identical else "DIFFER"))
    if args.check_q:
        for sc in scenarios:
            stats, rows = check_q(sc, seeds, args.model, args.max_steps)
            print(f"check-q {sc}: {stats['rows']} batched rows, max |q batched - q alone| {stats['max_diff']:.3g}, "
                  f"min top-two gap {stats['min_gap']:.3g}, recomputed by the guard {stats['guarded']}, "
                  f"argmax flips without the guard {stats['flips_unguarded']}")


if __name__ == "__main__":
    main()
