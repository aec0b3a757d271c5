"""Evaluate controllers on seeded episodes: success rate, times, path lengths, pictures.

``evaluate --controller all --scenario filter-0,filter-1 --episodes 200 --seed 0
--max-steps 5000 --fear 15 --workers 2 --png out/dir``

Episode ``i`` of a scenario uses seed ``seed + i`` for every controller (same scenes, flocks and
behaviour draws). The episodes are split over ``--workers`` processes (round-robin by index);
each worker builds its episodes once per scenario and runs every controller on them in one
simulator batch (``herd_sim.control.run_batch``). Reported per scenario and controller:

- success rate (every sheep in the goal circle before the step limit);
- completion time of the successes, mean and std, in simulation steps;
- time of all runs (failures count at the limit), mean and std;
- shepherd path length of the successes, mean and std, in metres;

with the paper's success rate where FACTS.md has one. Outputs (in ``--out``, default the
``--png`` folder): ``episodes.csv`` and ``episodes.json`` (one row per episode, with every seed),
``summary.json``, ``summary.md``; and with ``--png`` one trajectory picture per scenario and
controller (episode ``seed``, re-run with recording; its result is checked against the batch).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import json
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from collections import Counter
from dataclasses import asdict
from pathlib import Path

import numpy as np

from herd_sim.paper_results import headline_success, load_paper
from herd_sim.progress import progress



def build_config(max_steps: int | None = None, fear: float | None = None, n_sheep: int | None = None,
                 sim_config: str | None = None, sheep: dict | None = None, randomization: dict | None = None):
    """The SimConfig of an evaluation: the sim YAML (default: ``SimConfig()``, whose values are
    share/herd_sim/config/sim.yaml's) with the options that are given (None = the config's
    value). ``sheep`` fixes behaviour coefficients (e.g. ``{"separation": 0.5, "cohesion": 7.5}``)
    and ``fear`` is ``sheep={"fear": ...}``; a fixed coefficient's randomization is switched off.
    ``randomization`` draws coefficients per episode instead: ``{"fear": {"low": 13, "high": 17}}``."""
    from herd_sim.params import BehaviorRandomization, Range, load_config

    cfg = load_config(sim_config)
    changes: dict = {}
    if max_steps is not None:
        changes["episode"] = {"max_steps": int(max_steps)}
    if n_sheep is not None:
        changes["n_sheep"] = int(n_sheep)
    fixed = dict(sheep or {})
    if fear is not None:
        fixed["fear"] = float(fear)
    if fixed:
        changes["sheep"] = {k: float(v) for k, v in fixed.items()}
    ranges = {f: getattr(cfg.randomization, f) for f in ("separation", "alignment", "cohesion", "fear")}
    for name in fixed:
        if name in ranges:
            ranges[name] = None
    for name, r in (randomization or {}).items():
        if name not in ranges:
            raise ValueError(f"randomization of {name!r} is not possible; choose from {sorted(ranges)}")
        ranges[name] = None if r is None else Range(**r)
    changes["randomization"] = BehaviorRandomization(**ranges)
    return cfg.replace(**changes)


def run_chunk(job: dict) -> list[dict]:
    """Run every controller of ``job`` on one chunk of seeds of one scenario; rows of results.

    ``job``: ``scenario``, ``options`` (scenario options, e.g. ``{"gaps": 2}``), ``sim``
    (:func:`build_config` keywords), ``seeds``, ``controllers``, ``params`` (per controller) and
    ``registered`` (run-time registrations to repeat in a worker process); optional ``batch_act``
    (default True: controllers that can act on a batch of environments do, e.g. the DQN's one
    forward pass per decision; False: one ``act`` per episode, the same rows)."""
    from herd_sim.control import run_batch
    from herd_sim.controllers import controller_maker, register
    from herd_sim.episode import make_episode

    for name, target in job.get("registered", {}).items():
        register(name, target)
    cfg = build_config(**job.get("sim", {}))
    options = dict(job.get("options") or {})
    episodes = [make_episode(job["scenario"], s, cfg, **options) for s in job["seeds"]]
    names = list(job["controllers"])
    # Every controller's episodes in one simulator batch (controller-major): the simulator's
    # fixed cost per step is paid once, and the controllers of one scene share its world model.
    makers = [controller_maker(name, **dict(job["params"].get(name, {}))) for name in names]
    made = [make() for make in makers for _ in episodes]
    t0 = time.perf_counter()
    results, _ = run_batch(episodes * len(names), made, cfg, batch_act=bool(job.get("batch_act", True)))
    wall = time.perf_counter() - t0
    rows = []
    for k, (r, c) in enumerate(zip(results, made)):
        name = names[k // len(episodes)]
        row = asdict(r)
        row.pop("behavior", None)
        row.update(controller=name, fear=None if cfg.randomization.fear is not None else cfg.sheep.fear,
                   separation=None if cfg.randomization.separation is not None else cfg.sheep.separation,
                   cohesion=None if cfg.randomization.cohesion is not None else cfg.sheep.cohesion,
                   max_steps=cfg.episode.max_steps, options=dict(options),
                   stop_turns=int(getattr(c, "stop_turns", 0)),
                   modes=dict(getattr(c, "mode_counts", {})), wall_s=wall / max(len(results), 1))
        rows.append(row)
    if not job.get("quiet"):
        print(f"[worker {os.getpid()}] {job['scenario']} {', '.join(names)}: {len(results)} episodes in {wall:.1f} s",
              file=sys.stderr, flush=True)
    return rows


def _mean_std(values: list[float]) -> tuple[float | None, float | None]:
    if not values:
        return None, None
    a = np.asarray(values, dtype=np.float64)
    return float(a.mean()), float(a.std(ddof=0))


def summarize(rows: list[dict]) -> list[dict]:
    """One summary dict per (scenario, controller), in first-seen order."""
    keys = []
    for r in rows:
        k = (r["scenario"], r["controller"])
        if k not in keys:
            keys.append(k)
    out = []
    paper = load_paper()
    for scenario, name in keys:
        sel = [r for r in rows if r["scenario"] == scenario and r["controller"] == name]
        succ = [r for r in sel if r["status"] == "success"]
        t_s = _mean_std([r["steps"] for r in succ])
        t_a = _mean_std([r["steps"] for r in sel])
        p_s = _mean_std([r["shepherd_path_m"] for r in succ])
        modes = Counter()
        for r in sel:
            modes.update(r.get("modes", {}))
        out.append(dict(scenario=scenario, controller=name, runs=len(sel), successes=len(succ),
                        success_rate=len(succ) / max(len(sel), 1),
                        time_success_mean=t_s[0], time_success_std=t_s[1],
                        time_all_mean=t_a[0], time_all_std=t_a[1],
                        path_success_mean_m=p_s[0], path_success_std_m=p_s[1],
                        stop_turns=int(sum(r.get("stop_turns", 0) for r in sel)),
                        statuses=dict(Counter(r["status"] for r in sel)), modes=dict(modes),
                        paper_success=headline_success(paper, scenario, name)))
    return out


def _fmt(mean, std, digits=0) -> str:
    if mean is None:
        return "-"
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


def format_table(summary: list[dict]) -> str:
    """Markdown table of a summary."""
    lines = ["| scenario | controller | runs | success | paper | time of successes (steps) | "
             "time of all runs (steps) | shepherd path of successes (m) | stop-turns |",
             "|---|---|---|---|---|---|---|---|---|"]
    for s in summary:
        paper = "-" if s["paper_success"] is None else f"{s['paper_success']:.2f}"
        lines.append(f"| {s['scenario']} | {s['controller']} | {s['runs']} | {s['success_rate']:.3f} | {paper} | "
                     f"{_fmt(s['time_success_mean'], s['time_success_std'])} | "
                     f"{_fmt(s['time_all_mean'], s['time_all_std'])} | "
                     f"{_fmt(s['path_success_mean_m'], s['path_success_std_m'], 1)} | {s['stop_turns']} |")
    return "\n".join(lines)


def _picture(scenario: str, name: str, seed: int, cfg, overrides: dict, png_dir: Path, expected: dict | None,
             options: dict | None = None) -> str:
    from herd_sim.control import run_episodes
    from herd_sim.episode import make_episode
    from herd_sim.plot import plot_run
    from herd_sim.controllers import make_controller

    episode = make_episode(scenario, seed, cfg, **(options or {}))
    results, traces = run_episodes([episode], lambda: make_controller(name, **overrides), cfg, record=True)
    r = results[0]
    note = ""
    if expected is not None and (expected["status"], expected["steps"]) != (r.status, r.steps):
        note = f"(batch gave {expected['status']}/{expected['steps']})"
        print(f"warning: {scenario} {name} seed {seed}: re-run gave {r.status}/{r.steps} {note}", file=sys.stderr)
    t = traces[0]
    path = png_dir / f"{scenario}_{name}_seed{seed}.png"
    plot_run(episode.scene.world, path, t["shepherd"], t["centre"], t["sheep"],
             f"{scenario} {name} seed {seed}: {r.status} in {r.steps} steps, {r.shepherd_path_m:.0f} m {note}")
    return str(path)


def _parse_params(items: list[str]) -> dict[str, dict]:
    from herd_sim.controllers import controller_factory, load_params

    out: dict[str, dict] = {}
    for item in items or []:
        name, sep, path = item.partition("=")
        if not sep:
            raise ValueError(f"--params takes NAME=YAML, got {item!r}")
        Params = getattr(controller_factory(name), "Params", None)
        if Params is None:
            raise ValueError(f"--params {item!r}: controller {name!r} takes no parameter file")
        params = load_params(Params, path)
        out[name] = asdict(params)
    return out


@contextlib.contextmanager
def _sigterm_as_exit():
    """SIGTERM raises SystemExit while inside: its default action would orphan a Pool's workers,
    each mid-way through its block of seeds (minutes of CPU); as an exception it unwinds through
    the Pool's `with`, which terminates them. A no-op off the main thread (signals cannot be set)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def _exit(signum, frame):
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, _exit)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def evaluate(controllers: list[str], scenarios: list[str], episodes: int, seed: int, max_steps: int | None,
             fear: float | None, workers: int, n_sheep: int | None = None, sim_config: str | None = None,
             params: dict[str, dict] | None = None, options: dict | None = None,
             sheep: dict | None = None, progress_bar: bool | None = None) -> list[dict]:
    """Run the evaluation; returns the per-episode rows (ordered by scenario, controller, seed).

    ``options``: scenario options (``gaps``, ``density``, ...); ``sheep``: fixed behaviour
    coefficients (:func:`build_config`); ``progress_bar``: None = on a terminal only."""
    from herd_sim.controllers import _RUNTIME

    params = params or {}
    seeds = [seed + i for i in range(episodes)]
    workers = max(1, min(workers, episodes))
    sim = dict(max_steps=max_steps, fear=fear, n_sheep=n_sheep, sim_config=sim_config, sheep=sheep)
    jobs = [dict(scenario=sc, options=options or {}, seeds=seeds[w::workers], controllers=controllers, sim=sim,
                 params=params, registered=dict(_RUNTIME))
            for sc in scenarios for w in range(workers)]
    # Episodes (every controller's) over finished jobs, with rate and ETA; silent off a terminal.
    parts = []
    with progress(len(seeds) * len(controllers) * len(scenarios), progress_bar) as bar:
        if workers == 1:
            for j in jobs:
                parts.append(run_chunk(j))
                bar.update(len(parts[-1]))
        else:
            os.environ.setdefault("OMP_NUM_THREADS", "1")
            os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
            with mp.get_context("spawn").Pool(workers) as pool, _sigterm_as_exit():
                for part in pool.imap_unordered(run_chunk, jobs, chunksize=1):
                    parts.append(part)
                    bar.update(len(part))
    rows = [r for part in parts for r in part]
    order = {(sc, c): k for k, (sc, c) in enumerate((sc, c) for sc in scenarios for c in controllers)}
    rows.sort(key=lambda r: (order[(r["scenario"], r["controller"])], r["seed"]))
    return rows


def check_options(scenarios: list[str], options: dict, seed: int = 0) -> None:
    """ValueError unless every scenario takes every option (one scene is generated to check the
    values too), naming the scenario and the options it allows."""
    from herd_sim.scenarios import make_scene

    for sc in scenarios:
        try:
            make_scene(sc, seed, **options)
        except ValueError as err:
            raise ValueError(f"scenario {sc!r} with {options}: {err}") from err


def controller_params(names: list[str], params: dict[str, dict]) -> dict[str, dict]:
    """The full parameter set of every evaluated controller (defaults + overrides), for the record."""
    from herd_sim.controllers import make_controller

    out = {}
    for n in names:
        p = getattr(make_controller(n, **params.get(n, {})), "params", None)
        out[n] = {**params.get(n, {}), **asdict(p)} if dataclasses.is_dataclass(p) else dict(params.get(n, {}))
    return out


def write_outputs(rows: list[dict], summary: list[dict], out: Path, command: str,
                  used: dict[str, dict] | None = None) -> None:
    out.mkdir(parents=True, exist_ok=True)
    fields = ["scenario", "controller", "seed", "status", "steps", "shepherd_path_m", "flock_path_m",
              "rejected_forces", "stop_turns", "fear", "max_steps"]
    with open(out / "episodes.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    (out / "episodes.json").write_text(json.dumps(rows, indent=1))
    (out / "summary.json").write_text(json.dumps({"command": command, "summary": summary,
                                                  "controller_params": used or {}}, indent=1))
    (out / "summary.md").write_text(f"```\n{command}\n```\n\n{format_table(summary)}\n")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="evaluate", description=__doc__.split("\n\n")[0])
    p.add_argument("--controller", default="all",
                   help="installed controller name(s), comma separated, or all: every installed controller "
                        "that takes no model file (default)")
    p.add_argument("--scenario", default="filter-0", help="scenario kind(s), comma separated")
    p.add_argument("--episodes", type=int, default=200, help="episodes per scenario and controller")
    p.add_argument("--seed", type=int, default=0, help="seed of episode 0 (episode i: seed + i)")
    p.add_argument("--max-steps", type=int, default=None,
                   help="step limit per episode (default: the sim config's episode.max_steps, 5000)")
    p.add_argument("--fear", type=float, default=None,
                   help="sheep fear coefficient, fixed (default: the sim config's sheep.fear, 15)")
    p.add_argument("--n-sheep", type=int, default=None, help="sheep per episode (default: the sim config's, 3)")
    p.add_argument("--separation", type=float, default=None, help="separation coefficient, fixed (default: the config's)")
    p.add_argument("--cohesion", type=float, default=None, help="cohesion coefficient, fixed (default: the config's)")
    p.add_argument("--gaps", type=int, default=None,
                   help="fences-3 / fences-4: layers with a gap (default: random per scene)")
    p.add_argument("--density", type=float, default=None,
                   help="random: obstacle density in [0, 1] (default: random per scene)")
    p.add_argument("--workers", type=int, default=2, help="worker processes")
    p.add_argument("--png", default=None, help="folder for one trajectory picture per controller")
    p.add_argument("--out", default=None, help="folder for episodes.csv/json and summary (default: --png)")
    p.add_argument("--sim-config", default=None, help="herd_sim YAML (default: built-in defaults)")
    p.add_argument("--params", action="append", default=[], metavar="NAME=YAML",
                   help="controller parameter file, e.g. complex=my.yaml (repeatable)")
    p.add_argument("--model", default=None, help="model file, for the controllers that take one (the learned ones)")
    p.add_argument("--epsilon", type=float, default=None,
                   help="for the controllers that take it: probability of a random action per decision "
                        "(default: the controller's own, greedy for the DQN)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from herd_sim.math_threads import one_thread_per_worker

    one_thread_per_worker()  # before a learned controller loads torch (workers inherit it)
    from herd_sim.controllers import available, make_controller, takes
    from herd_sim.scenarios import SCENARIOS

    try:
        installed = available()
        if args.controller == "all":
            names = [n for n in installed if not takes(n, "model")]
        else:
            names = [c.strip() for c in args.controller.split(",") if c.strip()]
        for n in names:
            if n not in installed:
                raise ValueError(f"unknown controller {n!r}; installed: {', '.join(installed)} (or all)")
        scenarios = [s.strip() for s in args.scenario.split(",") if s.strip()]
        for s in scenarios:
            if s not in SCENARIOS:
                raise ValueError(f"unknown scenario {s!r}; choose from {', '.join(SCENARIOS)}")
        if args.episodes < 1:
            raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
        if args.seed < 0:
            raise ValueError(f"--seed must be >= 0, got {args.seed}")
        if args.workers < 1:
            raise ValueError(f"--workers must be >= 1, got {args.workers}")
        params = _parse_params(args.params)
        learned = [n for n in names if takes(n, "model")]
        if args.model is not None and not learned:
            raise ValueError(f"--model given, but none of {', '.join(names)} takes a model file")
        if args.epsilon is not None and not 0.0 <= args.epsilon <= 1.0:  # also refuses NaN
            raise ValueError(f"--epsilon must be in [0, 1], got {args.epsilon}")
        for n in learned:
            extra = {"model": str(Path(args.model).resolve())} if args.model else {}
            if args.epsilon is not None and takes(n, "epsilon"):
                extra["epsilon"] = float(args.epsilon)
            params[n] = {**params.get(n, {}), **extra}
        for n in names:  # a missing model, a corrupt file or a bad parameter fails here, naming it
            try:
                make_controller(n, **params.get(n, {}))
            except (TypeError, ValueError, OSError) as err:
                raise ValueError(f"controller {n!r}: {err}") from err
        sheep = {k: v for k, v in (("separation", args.separation), ("cohesion", args.cohesion)) if v is not None}
        options = {k: v for k, v in (("gaps", args.gaps), ("density", args.density)) if v is not None}
        cfg = build_config(args.max_steps, args.fear, args.n_sheep, args.sim_config, sheep=sheep)
        check_options(scenarios, options, args.seed)
    except ValueError as err:
        print(f"evaluate: error: {err}", file=sys.stderr)
        return 2
    os.environ.setdefault("OMP_NUM_THREADS", "1")  # one torch thread per worker (dqn)
    command = "evaluate " + " ".join(sys.argv[1:] if argv is None else argv)
    t0 = time.perf_counter()
    rows = evaluate(names, scenarios, args.episodes, args.seed, args.max_steps, args.fear, args.workers,
                    args.n_sheep, args.sim_config, params, options=options, sheep=sheep)
    summary = summarize(rows)
    wall = time.perf_counter() - t0
    print(format_table(summary))
    print(f"\n{len(rows)} episodes in {wall:.0f} s ({args.workers} workers); seeds {args.seed}..{args.seed + args.episodes - 1}")
    out = args.out or args.png
    if out:
        write_outputs(rows, summary, Path(out), command, controller_params(names, params))
    if args.png:
        for sc in scenarios:
            for n in names:
                first = next((r for r in rows if r["scenario"] == sc and r["controller"] == n and r["seed"] == args.seed), None)
                print("picture:", _picture(sc, n, args.seed, cfg, params.get(n, {}), Path(args.png), first, options))
    return 0


if __name__ == "__main__":
    sys.exit(main())
