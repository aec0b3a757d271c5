"""The paper's experiments in one command: suites of seeded evaluations, resumable, with figures.

``ros2 run herd_sim experiments --suite paper --out out/paper`` runs every experiment of the
suite (``share/herd_sim/config/suites.yaml``: the paper's fear and separation/cohesion sweeps on
the filter, perturbed 3- and 4-layer fences by gap count, the fixed 4-layer scene, random
obstacles by density) for every chosen controller (default: every installed controller that
takes no model file; ``--model PATH`` adds the learned ``dqn`` on that model), writes

- ``episodes.csv``: one row per episode, keyed by experiment, scenario, setting (options, fixed
  and randomized coefficients, step limit), controller, model hash and seed;
- ``summary.csv`` / ``summary.json``: per experiment, scenario, sweep point and controller:
  success rate, time of successes and of all runs (steps), shepherd path of successes (m);
- figures laid out like the paper's, our values as filled markers and lines, the paper's
  (``share/herd_sim/config/paper_results.yaml``) as hollow markers, dashed;
- ``paper.md``: the tables with the paper's values beside ours, the command and the wall time.

Resumable and incremental: rows already in ``episodes.csv`` (same key) are not run again, so an
interrupted run continues where it stopped, a second controller or model adds only its own rows,
and the summary is the same whatever the order. Rows are appended a job at a time; a row cut
off by a kill is dropped on reading. Episode ``i`` of a setting uses seed ``seed + i`` for every
controller. A controller whose instances have ``trained_scenarios`` (a learned model: the
scenes it was trained on) runs only the experiments on those scenes.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import multiprocessing as mp
import os
import sys
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from herd_sim.paper_results import config_file as _config_file, load_paper, paper_value
from herd_sim.params import SimConfig
from herd_sim.progress import progress as _progress  # episodes, rate, ETA on a terminal only

SCENARIO_OPTIONS = ("gaps", "density")
COEFFICIENTS = ("fear", "separation", "cohesion", "alignment")
FLOCK = ("n_sheep",)
"""Swept names of the flock itself (sheep per episode; issue 27's flock sizes)."""
ROW_FIELDS = ("key", "experiment", "scenario", "x", "setting", "controller", "model", "seed", "status", "steps",
              "shepherd_path_m", "flock_path_m", "rejected_forces")
CHUNK = 50
"""Seeds per job: one batched simulator per (setting, chunk), every controller's episodes in it
(the simulator's step costs ~0.4 ms for one environment, ~0.8 ms for 150: batches of 50 seeds x
3 rules amortize it; the rows do not depend on the chunking)."""


@dataclass(frozen=True)
class Setting:
    """One point of one experiment on one scenario."""

    experiment: str
    scenario: str
    x_name: str
    x: float | int | None
    options: dict = field(default_factory=dict)
    sheep: dict = field(default_factory=dict)
    randomization: dict = field(default_factory=dict)
    max_steps: int = field(default_factory=lambda: SimConfig().episode.max_steps)
    """Step limit (a suite's experiment states its own; default: the sim config's)."""
    runs: int = 100
    seed: int = 0
    n_sheep: int | None = None
    """Sheep per episode (None: the sim config's, 3)."""

    @property
    def setting_id(self) -> str:
        """The setting as stable text (part of every row's key; a flock size only where one is set,
        so the keys of settings without one stay as they were)."""
        fields = {"options": self.options, "sheep": self.sheep, "randomization": self.randomization,
                  "max_steps": self.max_steps}
        if self.n_sheep is not None:
            fields["n_sheep"] = self.n_sheep
        return json.dumps(fields, sort_keys=True)

    def sim(self) -> dict:
        """``herd_sim.evaluate.build_config`` keywords."""
        return dict(max_steps=self.max_steps, sheep=dict(self.sheep), randomization=dict(self.randomization),
                    n_sheep=self.n_sheep)


# -- suites ---------------------------------------------------------------------------------

def suites_file() -> Path:
    """``share/herd_sim/config/suites.yaml`` (installed, else the source tree's)."""
    return _config_file("suites.yaml")


def _suite_data(name: str, source: Path) -> dict:
    from herd_sim.config_io import read_yaml

    data = read_yaml(source, "suite file")
    if not isinstance(data, dict) or name not in data:
        raise ValueError(f"unknown suite {name!r} in {source}; choose from {', '.join(sorted(data or {}))}")
    suite = dict(data[name])
    seen = [name]
    while "extends" in suite:
        parent = suite.pop("extends")
        if parent in seen or parent not in data:
            raise ValueError(f"suite {name!r} in {source}: cannot extend {parent!r} (known: {sorted(data)}, chain {seen})")
        seen.append(parent)
        merged = dict(data[parent])
        merged.update(suite)
        suite = merged
    return suite


def load_suite(name_or_path: str) -> list[Setting]:
    """The settings of a named suite of suites.yaml, or of ``path.yaml`` (holding one suite
    named like the file's stem, or ``FILE.yaml:NAME``). ValueError names what is wrong."""
    from herd_sim.scenarios import SCENARIOS

    if ".yaml" in name_or_path:
        path_text, _, name = name_or_path.partition(":")
        source = Path(path_text)
        name = name or source.stem
    else:
        source, name = suites_file(), name_or_path
    suite = _suite_data(name, source)
    unknown = set(suite) - {"seed", "experiments", "runs_scale"}
    if unknown:
        raise ValueError(f"suite {name!r}: unknown key(s) {sorted(unknown)}; allowed: experiments, seed, runs_scale")
    scale = float(suite.get("runs_scale", 1.0))
    if not 0 < scale <= 1:
        raise ValueError(f"suite {name!r}: runs_scale must be in (0, 1], got {scale}")
    seed = int(suite.get("seed", 0))
    settings: list[Setting] = []
    names = set()
    for exp in suite.get("experiments") or []:
        allowed = {"name", "scenarios", "runs", "max_steps", "sheep", "randomization", "sweep", "x"}
        bad = set(exp) - allowed
        where = f"suite {name!r}, experiment {exp.get('name')!r}"
        if bad:
            raise ValueError(f"{where}: unknown key(s) {sorted(bad)}; allowed: {sorted(allowed)}")
        if exp.get("name") in names:
            raise ValueError(f"{where}: the name is used twice")
        names.add(exp.get("name"))
        for sc in exp.get("scenarios") or []:
            if sc not in SCENARIOS:
                raise ValueError(f"{where}: unknown scenario {sc!r}; choose from {', '.join(SCENARIOS)}")
        sweep = dict(exp.get("sweep") or {})
        for key in sweep:
            if key not in SCENARIO_OPTIONS + COEFFICIENTS + FLOCK:
                raise ValueError(f"{where}: cannot sweep {key!r}; choose from "
                                 f"{', '.join(SCENARIO_OPTIONS + COEFFICIENTS + FLOCK)}")
        lengths = {len(v) for v in sweep.values()}
        if len(lengths) > 1:
            raise ValueError(f"{where}: the swept lists differ in length ({sweep})")
        points = [{k: v[i] for k, v in sweep.items()} for i in range(lengths.pop())] if sweep else [{}]
        x_name = exp.get("x") or (next(iter(sweep)) if sweep else "")
        if sweep and x_name not in sweep:
            raise ValueError(f"{where}: x {x_name!r} is not a swept name ({sorted(sweep)})")
        runs = max(1, int(round(int(exp.get("runs", 100)) * scale)))
        for sc in exp["scenarios"]:
            for point in points:
                options = {k: v for k, v in point.items() if k in SCENARIO_OPTIONS}
                sheep = {**(exp.get("sheep") or {}), **{k: float(v) for k, v in point.items() if k in COEFFICIENTS}}
                n_sheep = point.get("n_sheep")
                if n_sheep is not None and (isinstance(n_sheep, bool) or not isinstance(n_sheep, int) or n_sheep < 1):
                    raise ValueError(f"{where}: n_sheep must be whole numbers >= 1, got {n_sheep!r}")
                settings.append(Setting(exp["name"], sc, x_name, point.get(x_name), options, sheep,
                                        dict(exp.get("randomization") or {}), int(exp.get("max_steps", SimConfig().episode.max_steps)),
                                        runs, seed, n_sheep))
    if not settings:
        raise ValueError(f"suite {name!r} has no experiments")
    return settings


# -- running --------------------------------------------------------------------------------

def model_hash(path: str | None) -> str:
    """sha256 prefix of a model file ("" for none): part of a row's key."""
    if not path:
        return ""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


def row_key(setting: Setting, controller: str, model: str, seed: int) -> str:
    return json.dumps([setting.experiment, setting.scenario, setting.setting_id, controller, model, int(seed)])


def read_rows(path: Path) -> list[dict]:
    """The rows of an episodes.csv; a row cut off (a killed run's last line) is dropped."""
    if not path.is_file():
        return []
    rows = []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            if None in row or any(row.get(k) in (None, "") for k in ("key", "status", "steps")):
                continue
            rows.append(row)
    return rows


def _job_rows(job: dict) -> list[dict]:
    """Run one job (worker process); rows in ROW_FIELDS."""
    from herd_sim.evaluate import run_chunk

    rows = run_chunk({**job["chunk"], "quiet": True})
    s: Setting = job["setting"]
    out = []
    for r in rows:
        model = job["models"][r["controller"]]
        out.append({"key": row_key(s, r["controller"], model, r["seed"]), "experiment": s.experiment,
                    "scenario": s.scenario, "x": "" if s.x is None else s.x, "setting": s.setting_id,
                    "controller": r["controller"], "model": model, "seed": r["seed"], "status": r["status"],
                    "steps": r["steps"], "shepherd_path_m": r["shepherd_path_m"], "flock_path_m": r["flock_path_m"],
                    "rejected_forces": r["rejected_forces"]})
    return out


def plan_jobs(settings: list[Setting], controllers: list[str], params: dict[str, dict], models: dict[str, str],
              scenes: dict[str, tuple | None], done: set[str], registered: dict | None = None) -> list[dict]:
    """The jobs still to run: per setting, chunks of the seeds without a row. Controllers missing
    the same seeds share a job: one simulator batch runs all their episodes (its cost per step
    is mostly fixed) and they share the per-scene world models; the rows are the same."""
    jobs = []
    for s in settings:
        by_todo: dict[tuple, list[str]] = {}
        for name in controllers:
            allowed = scenes.get(name)
            if allowed is not None and s.scenario not in allowed:
                continue
            model = models.get(name, "")
            todo = tuple(s.seed + i for i in range(s.runs) if row_key(s, name, model, s.seed + i) not in done)
            by_todo.setdefault(todo, []).append(name)
        for todo, names in by_todo.items():
            for k in range(0, len(todo), CHUNK):
                chunk = dict(scenario=s.scenario, options=dict(s.options), sim=s.sim(), seeds=list(todo[k:k + CHUNK]),
                             controllers=list(names), params={n: params.get(n, {}) for n in names},
                             registered=dict(registered or {}))
                jobs.append({"setting": s, "models": {n: models.get(n, "") for n in names}, "chunk": chunk})
    return jobs


def job_episodes(job: dict) -> int:
    """The episodes (rows) a job runs: its seeds times its controllers."""
    return len(job["chunk"]["seeds"]) * len(job["chunk"]["controllers"])


BACKENDS = ("local", "ray")


def run_jobs(jobs: list[dict], out_csv: Path, workers: int, progress: bool | None = None,
             backend: str = "local", address: str | None = None) -> int:
    """Run ``jobs``, appending each job's rows to ``out_csv`` as it ends; returns the number of
    rows written. ``backend`` "local": ``workers`` processes of this machine (1 = in this
    process); "ray": Ray tasks on a local Ray started with ``workers`` CPUs, or on the cluster
    at ``address`` (``ray://host:10001`` or ``auto``). The rows are the same either way."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; choose from {', '.join(BACKENDS)}")
    out_csv.parent.mkdir(parents=True, exist_ok=True)
    _drop_cut_off_line(out_csv)
    new_file = not out_csv.is_file() or out_csv.stat().st_size == 0
    total = sum(job_episodes(j) for j in jobs)
    bar = _progress(total, progress)
    written = 0
    with open(out_csv, "a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=ROW_FIELDS)
        if new_file:
            writer.writeheader()
        from herd_sim.evaluate import _sigterm_as_exit

        stop = lambda: None  # noqa: E731
        if backend == "ray":
            results, stop = _ray_results(jobs, workers, address)
        elif workers <= 1:
            results = map(_job_rows, jobs)
        else:
            os.environ.setdefault("OMP_NUM_THREADS", "1")
            os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
            pool = mp.get_context("spawn").Pool(workers)
            results = pool.imap_unordered(_job_rows, jobs)

            def stop():
                pool.terminate()
                pool.join()
        try:
            with _sigterm_as_exit():
                for rows in results:
                    writer.writerows(rows)
                    f.flush()
                    written += len(rows)
                    bar.update(len(rows))
        finally:
            bar.close()
            stop()
    return written


def _ray_results(jobs: list[dict], workers: int, address: str | None):
    """Each job as a Ray task; yields their rows as they finish, and a stop function."""
    try:
        import ray
    except ImportError as err:
        raise ValueError("--backend ray needs the ray package (pip install ray)") from err
    started = not ray.is_initialized()
    if started:
        # Workers import what this process imports: the same sys.path (a cluster's nodes need the
        # workspace installed at the same paths, or a runtime_env of their own).
        env = {"env_vars": {"PYTHONPATH": os.pathsep.join(p for p in sys.path if p),
                            "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}}
        if address:
            ray.init(address=address, runtime_env=env, log_to_driver=False)
        else:
            ray.init(num_cpus=workers, runtime_env=env, include_dashboard=False, log_to_driver=False)
    task = ray.remote(num_cpus=1)(_job_rows)
    pending = [task.remote(j) for j in jobs]

    def results():
        nonlocal pending
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])

    def stop():
        for ref in pending:
            ray.cancel(ref, force=True)
        if started:
            ray.shutdown()

    return results(), stop


def _drop_cut_off_line(path: Path) -> None:
    """Truncate a last line without its newline (a run killed while writing it), so that the
    next rows start on a line of their own."""
    if not path.is_file() or path.stat().st_size == 0:
        return
    with open(path, "rb+") as f:
        data = f.read()
        if not data.endswith(b"\n"):
            f.truncate(data.rfind(b"\n") + 1)


# -- summary, figures, report ----------------------------------------------------------------

def _num(text) -> float | int | None:
    if text in (None, ""):
        return None
    x = float(text)
    return int(x) if x.is_integer() and "." not in str(text) else x


def summarize(rows: list[dict]) -> list[dict]:
    """Per (experiment, scenario, x, controller, model): runs, success rate and the paper's
    times and path (mean, std), in a stable order."""
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for r in rows:
        groups[(r["experiment"], r["scenario"], r["x"], r["controller"], r["model"])].append(r)

    def sort_key(k):
        x = _num(k[2])
        return (k[0], k[1], -1e18 if x is None else float(x), k[3], k[4])

    out = []
    for key in sorted(groups, key=sort_key):
        sel = groups[key]
        succ = [r for r in sel if r["status"] == "success"]

        def stat(values):
            if not values:
                return None, None
            a = np.asarray(values, dtype=np.float64)
            return float(a.mean()), float(a.std())

        ts, ta, ps = (stat([float(r["steps"]) for r in succ]), stat([float(r["steps"]) for r in sel]),
                      stat([float(r["shepherd_path_m"]) for r in succ]))
        out.append(dict(experiment=key[0], scenario=key[1], x=_num(key[2]), controller=key[3], model=key[4],
                        runs=len(sel), successes=len(succ), success_rate=len(succ) / len(sel),
                        time_success_mean=ts[0], time_success_std=ts[1], time_all_mean=ta[0], time_all_std=ta[1],
                        path_success_mean_m=ps[0], path_success_std_m=ps[1]))
    return out


def figures(summary: list[dict], paper: dict, out: Path) -> list[Path]:
    """One PNG per experiment: success rate against its x per controller, one panel per
    scenario, the paper's values hollow and dashed; plus filter-0's time and path bars at fear 15."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    written = []
    by_exp: dict[str, list[dict]] = defaultdict(list)
    for s in summary:
        by_exp[s["experiment"]].append(s)
    for exp, rows in by_exp.items():
        scenarios = sorted({r["scenario"] for r in rows})
        fig, axes = plt.subplots(1, len(scenarios), figsize=(4.2 * len(scenarios), 3.4), squeeze=False)
        for ax, sc in zip(axes[0], scenarios):
            lines = defaultdict(list)
            for r in rows:
                if r["scenario"] == sc:
                    lines[(r["controller"], r["model"])].append(r)
            for k, ((name, model), pts) in enumerate(sorted(lines.items())):
                pts = [p for p in pts if p["x"] is not None] or pts
                xs = [p["x"] if p["x"] is not None else 0 for p in pts]
                color = f"C{k}"
                label = name if not model else f"{name} ({model[:8]})"
                ax.plot(xs, [p["success_rate"] for p in pts], "o-", color=color, label=label)
                px = [(x, paper_value(paper, "success", exp, sc, name, x)) for x in xs]
                px = [(x, v) for x, v in px if v is not None]
                if px:
                    ax.plot(*zip(*px), "o--", mfc="none", color=color, label=f"{label}, paper")
            ax.set_title(f"{exp}: {sc}")
            ax.set_xlabel(rows[0].get("x_name", "") or _x_label(exp))
            ax.set_ylabel("success rate")
            ax.set_ylim(-0.02, 1.02)
            ax.grid(alpha=0.3)
        axes[0][-1].legend(fontsize=7, loc="best")
        fig.tight_layout()
        path = out / f"{exp}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    bars = [r for r in summary if r["experiment"] == "filter-fear" and r["scenario"] == "filter-0" and r["x"] == 15.0]
    if bars:
        fig, axes = plt.subplots(1, 3, figsize=(11, 3.2))
        names = [r["controller"] for r in bars]
        for ax, (metric, key, label) in zip(axes, (("time_success", "time_success_mean", "time of successes (steps)"),
                                                   (None, "time_all_mean", "time of all runs (steps)"),
                                                   ("path_success_m", "path_success_mean_m", "shepherd path of successes (m)"))):
            ours = [r[key] or 0.0 for r in bars]
            theirs = [paper_value(paper, metric, "filter-fear", "filter-0", n, 15.0) if metric else None for n in names]
            idx = np.arange(len(names))
            ax.bar(idx - 0.2, ours, 0.4, label="ours")
            ax.bar(idx + 0.2, [t or 0.0 for t in theirs], 0.4, label="paper", fill=False, hatch="//")
            ax.set_xticks(idx, names, fontsize=8)
            ax.set_title(label, fontsize=9)
        axes[0].legend(fontsize=8)
        fig.suptitle("filter-0, fear 15")
        fig.tight_layout()
        path = out / "filter-0_fear15_time_path.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


def _x_label(experiment: str) -> str:
    for key in ("fear", "sepcoh", "gaps", "density"):
        if key in experiment:
            return {"sepcoh": "separation (cohesion 7.5 -> 2.5)"}.get(key, key)
    return ""


def report(summary: list[dict], paper: dict, command: str, wall_s: float, figure_files: list[Path]) -> str:
    """``paper.md``: per experiment a table of success rates, ours (the paper's)."""
    lines = ["# The paper's experiments, ours beside the paper's", "",
             f"Generated by `{command}` ({wall_s / 60:.1f} min of wall time for the episodes run by this call; "
             "resumed runs count only their own part). Success rates; the paper's value in brackets where "
             "its charts give one (`share/herd_sim/config/paper_results.yaml`, +-0.02).", ""]
    by_exp: dict[str, list[dict]] = defaultdict(list)
    for s in summary:
        by_exp[s["experiment"]].append(s)
    for exp, rows in by_exp.items():
        lines += [f"## {exp}", ""]
        methods = sorted({(r["controller"], r["model"]) for r in rows})
        head = "| scenario | x | " + " | ".join(n if not m else f"{n} ({m[:8]})" for n, m in methods) + " |"
        lines += [head, "|" + "---|" * (2 + len(methods))]
        points = sorted({(r["scenario"], r["x"]) for r in rows}, key=lambda p: (p[0], -1e18 if p[1] is None else p[1]))
        for sc, x in points:
            cells = []
            for n, m in methods:
                r = next((r for r in rows if (r["scenario"], r["x"], r["controller"], r["model"]) == (sc, x, n, m)), None)
                if r is None:
                    cells.append("-")
                    continue
                p = paper_value(paper, "success", exp, sc, n, x)
                cells.append(f"{r['success_rate']:.2f} ({p:.2f})" if p is not None else f"{r['success_rate']:.2f}")
            lines.append(f"| {sc} | {'-' if x is None else x} | " + " | ".join(cells) + " |")
        runs = sorted({r["runs"] for r in rows})
        lines += ["", f"Runs per point: {', '.join(map(str, runs))}.", ""]
        for f in figure_files:
            if f.stem == exp:
                lines += [f"![{exp}]({f.name})", ""]
    lines += ["## Times and paths (filter-0, fear 15)", "",
              "| controller | time of successes (steps) | time of all runs (steps) | shepherd path of successes (m) |",
              "|---|---|---|---|"]
    for r in summary:
        if r["experiment"] == "filter-fear" and r["scenario"] == "filter-0" and r["x"] == 15.0:
            t = paper_value(paper, "time_success", "filter-fear", "filter-0", r["controller"], 15.0)
            p = paper_value(paper, "path_success_m", "filter-fear", "filter-0", r["controller"], 15.0)
            fmt = lambda v, d=0: "-" if v is None else f"{v:.{d}f}"  # noqa: E731
            lines.append(f"| {r['controller']} | {fmt(r['time_success_mean'])} ({fmt(t)}) | {fmt(r['time_all_mean'])} | "
                         f"{fmt(r['path_success_mean_m'], 1)} ({fmt(p)}) |")
    return "\n".join(lines) + "\n"


def write_summary(summary: list[dict], out: Path) -> None:
    with open(out / "summary.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(summary[0]) if summary else ["experiment"])
        w.writeheader()
        w.writerows(summary)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))


# -- command line -----------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="experiments", description=__doc__.split("\n\n")[0])
    p.add_argument("--suite", default="paper", help="suite name in share/herd_sim/config/suites.yaml "
                   "(paper, quick) or FILE.yaml[:NAME]")
    p.add_argument("--controller", default="all",
                   help="installed controller name(s), comma separated, or all: every one that takes no model file")
    p.add_argument("--model", default=None, help="also evaluate the learned controller(s) on this model file")
    p.add_argument("--learned", default="dqn", help="the controller(s) --model drives (default dqn)")
    p.add_argument("--only", default=None, help="comma-separated experiment names of the suite to run")
    p.add_argument("--out", default="out/paper", help="output folder (episodes.csv is resumed from there)")
    p.add_argument("--workers", type=int, default=2, help="processes (local) or CPUs of a local Ray")
    p.add_argument("--backend", choices=BACKENDS, default="local",
                   help="local: a process pool on this machine (default); ray: Ray tasks")
    p.add_argument("--address", default=None,
                   help="with --backend ray: a running Ray cluster (ray://HEAD:10001, or auto); default a local Ray")
    p.add_argument("--plan", action="store_true", help="print what would run and stop")
    p.add_argument("--report-only", action="store_true", help="rebuild summary, figures and paper.md from episodes.csv")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from herd_sim.math_threads import one_thread_per_worker

    one_thread_per_worker()  # before a learned controller loads torch (workers inherit it)
    from herd_sim.controllers import _RUNTIME, available, make_controller, takes

    out = Path(args.out)
    try:
        settings = load_suite(args.suite)
        if args.only:
            wanted = [e.strip() for e in args.only.split(",") if e.strip()]
            known = sorted({s.experiment for s in settings})
            for e in wanted:
                if e not in known:
                    raise ValueError(f"unknown experiment {e!r} in suite {args.suite!r}; choose from {', '.join(known)}")
            settings = [s for s in settings if s.experiment in wanted]
        installed = available()
        names = ([n for n in installed if not takes(n, "model")] if args.controller == "all"
                 else [c.strip() for c in args.controller.split(",") if c.strip()])
        params: dict[str, dict] = {}
        models: dict[str, str] = {}
        if args.model:
            learned = [c.strip() for c in args.learned.split(",") if c.strip()]
            for n in learned:
                if n not in installed or not takes(n, "model"):
                    raise ValueError(f"--learned {n!r} is not an installed controller that takes a model file")
                if not Path(args.model).is_file():
                    raise ValueError(f"--model {args.model}: no such model file (give the path of the model file; "
                                     "a bare file name is looked for in the current folder)")
                params[n] = {"model": str(Path(args.model).resolve())}
                models[n] = model_hash(args.model)
            names += [n for n in learned if n not in names]
        for n in names:
            if n not in installed:
                raise ValueError(f"unknown controller {n!r}; installed: {', '.join(installed)} (or all)")
        scenes = {}
        for n in names:  # a missing model or bad parameter fails here, naming it
            try:
                scenes[n] = getattr(make_controller(n, **params.get(n, {})), "trained_scenarios", None)
            except (TypeError, ValueError, OSError) as err:
                raise ValueError(f"controller {n!r}: {err}") from err
        if args.workers < 1:
            raise ValueError(f"--workers must be >= 1, got {args.workers}")
        if args.address and args.backend != "ray":
            raise ValueError("--address needs --backend ray")
    except ValueError as err:
        print(f"experiments: error: {err}", file=sys.stderr)
        return 2
    out_csv = out / "episodes.csv"
    done = {r["key"] for r in read_rows(out_csv)}
    jobs = [] if args.report_only else plan_jobs(settings, names, params, models, scenes, done, dict(_RUNTIME))
    episodes = sum(job_episodes(j) for j in jobs)
    print(f"suite {args.suite}: {len(settings)} settings x {len(names)} controller(s); "
          f"{len(done)} episodes done, {episodes} to run ({args.workers} workers)", flush=True)
    for n, sc in scenes.items():
        if sc is not None:
            print(f"  {n}: only the experiments on its training scenes {', '.join(sc)}", flush=True)
    if args.plan:
        return 0
    command = "experiments " + " ".join(sys.argv[1:] if argv is None else argv)
    t0 = time.perf_counter()
    if jobs:
        # The longest episodes first, so that the last jobs, when workers run out of work, are short.
        jobs.sort(key=lambda j: -j["setting"].max_steps)
        run_jobs(jobs, out_csv, args.workers, backend=args.backend, address=args.address)
    wall = time.perf_counter() - t0
    keys = {row_key(s, n, models.get(n, ""), s.seed + i) for s in settings for n in names for i in range(s.runs)}
    rows = [r for r in read_rows(out_csv) if r["key"] in keys]
    summary = summarize(rows)
    if not summary:
        print("experiments: nothing to summarize", file=sys.stderr)
        return 1
    write_summary(summary, out)
    paper = load_paper()
    figs = figures(summary, paper, out)
    (out / "paper.md").write_text(report(summary, paper, command, wall, figs))
    print(f"{len(rows)} episodes summarized ({episodes} run now in {wall:.0f} s); {out / 'paper.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
