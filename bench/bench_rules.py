"""Rule-controller evaluation throughput: episodes/s and decisions/s per rule and scene.

Usage: python bench/bench_rules.py [--controllers simple,complex,strombom] [--seeds 10]
[--points mid] [--profile] [--dump rows.json]

Runs a fixed sample of the ``paper`` suite (``share/herd_sim/config/suites.yaml``) in this
process, through the code path ``herd_sim.experiments`` uses for every job
(``experiments._job_rows``: one batched ``run_chunk`` per setting, controller and chunk of seeds):
per experiment and scenario the sweep point(s) ``--points`` (``mid``: the middle one, ``ends``:
first and last, ``all``), seeds ``seed .. seed + --seeds - 1``. Prints per controller and
scene episodes/s, decisions/s (controller ``act`` calls), the mean episode length, and each
controller's share of the sample's time; ``--profile`` adds cProfile's top 30 functions by
cumulative and by own time (per controller); ``--dump`` writes every row (the suite's
episodes.csv fields) as JSON, sorted by key, to compare two code versions bit for bit;
``--together`` also runs every controller's episodes in shared jobs, as the suite plans them,
and checks their rows equal the separate runs'. The machine is shared: compare runs made side
by side.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import pstats
import time
from collections import defaultdict

from herd_sim.experiments import CHUNK, _job_rows, load_suite, plan_jobs


def sample_settings(suite: str, points: str, only: list[str] | None = None):
    """The suite's settings, ``points`` of each (experiment, scenario) sweep (of the experiments
    ``only``, default all)."""
    by_group = defaultdict(list)
    for s in load_suite(suite):
        if only and s.experiment not in only:
            continue
        by_group[(s.experiment, s.scenario)].append(s)
    out = []
    for group in by_group.values():
        if points == "all":
            out += group
        elif points == "ends":
            out += [group[0]] + ([group[-1]] if len(group) > 1 else [])
        else:
            out.append(group[len(group) // 2])
    return out


def sample_jobs(settings, controllers: list[str], seeds: int) -> list[dict]:
    """Jobs of the first ``seeds`` seeds of every setting for ``controllers`` (planned and
    chunked like the suite's: controllers planned together share a job)."""
    done = set()
    jobs = []
    for s in settings:
        for j in plan_jobs([s], controllers, {}, {}, {}, done):
            j["chunk"]["seeds"] = [x for x in j["chunk"]["seeds"] if x < s.seed + seeds]
            if j["chunk"]["seeds"]:
                jobs.append(j)
    return jobs


def run(jobs: list[dict], profiler: cProfile.Profile | None):
    """Rows and per-scene (episodes, decisions, seconds) of running ``jobs`` in this process."""
    rows = []
    per_scene = defaultdict(lambda: [0, 0, 0.0])
    for j in jobs:
        t0 = time.perf_counter()
        if profiler is not None:
            profiler.enable()
        out = _job_rows(j)
        if profiler is not None:
            profiler.disable()
        wall = time.perf_counter() - t0
        scene = j["setting"].scenario
        frame_skip = 5  # SimConfig().episode.frame_skip: a decision every 5 steps
        per_scene[scene][0] += len(out)
        per_scene[scene][1] += sum(-(-int(r["steps"]) // frame_skip) for r in out)
        per_scene[scene][2] += wall
        rows += out
    return rows, per_scene


def sorted_rows(rows: list[dict]) -> list[dict]:
    return sorted(rows, key=lambda r: r["key"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--suite", default="paper")
    ap.add_argument("--controllers", default="simple,complex,strombom")
    ap.add_argument("--seeds", type=int, default=10, help=f"episodes per setting (the suite chunks by {CHUNK})")
    ap.add_argument("--points", choices=("mid", "ends", "all"), default="mid", help="sweep points per experiment")
    ap.add_argument("--only", default=None, help="comma-separated experiment names (default all)")
    ap.add_argument("--together", action="store_true",
                    help="also run every controller's episodes in shared jobs, as the suite plans them")
    ap.add_argument("--profile", action="store_true", help="cProfile top 30 (cumulative, own time) per controller")
    ap.add_argument("--dump", default=None, help="write every row as JSON to this file")
    args = ap.parse_args()

    settings = sample_settings(args.suite, args.points, args.only.split(",") if args.only else None)
    controllers = [c.strip() for c in args.controllers.split(",") if c.strip()]
    print(f"sample: {len(settings)} settings x {args.seeds} seeds, controllers {', '.join(controllers)}")
    print(f"{'controller':>10} {'scene':>15} {'episodes':>8} {'steps/ep':>8} {'episodes/s':>10} {'decisions/s':>11}")
    all_rows, totals, profiles = [], {}, {}
    runs = [(name, [name]) for name in controllers]
    if args.together and len(controllers) > 1:
        runs.append(("together", controllers))
    for name, planned in runs:
        profiler = cProfile.Profile() if args.profile else None
        rows, per_scene = run(sample_jobs(settings, planned, args.seeds), profiler)
        if name != "together":
            all_rows += rows
        eps = sum(v[0] for v in per_scene.values())
        dec = sum(v[1] for v in per_scene.values())
        wall = sum(v[2] for v in per_scene.values())
        for scene, (n, d, t) in per_scene.items():
            steps = sum(int(r["steps"]) for r in rows if r["scenario"] == scene) / max(n, 1)
            print(f"{name:>10} {scene:>15} {n:>8} {steps:>8.0f} {n / t:>10.2f} {d / t:>11.0f}")
        print(f"{name:>10} {'all':>15} {eps:>8} {'':>8} {eps / wall:>10.2f} {dec / wall:>11.0f}")
        if profiler is not None:
            profiles[name] = profiler
        if name == "together":
            separate = sum(totals.values())
            print(f"together: {wall:.1f} s against {separate:.1f} s one controller at a time "
                  f"({separate / wall:.2f}x); rows {'identical' if sorted_rows(rows) == sorted_rows(all_rows) else 'DIFFER'}")
        else:
            totals[name] = wall
    total = sum(totals.values())
    print("time share: " + ", ".join(f"{n} {t:.1f} s ({t / total:.0%})" for n, t in totals.items()))
    for name, profiler in profiles.items():
        for order in ("cumulative", "tottime"):
            text = io.StringIO()
            pstats.Stats(profiler, stream=text).sort_stats(order).print_stats(30)
            print(f"== {name}: top 30 by {order}\n{text.getvalue()}")
    if args.dump:
        with open(args.dump, "w") as f:
            json.dump(sorted_rows(all_rows), f, indent=0)
        print(f"{len(all_rows)} rows -> {args.dump}")


if __name__ == "__main__":
    main()
