"""``ros2 run herd_policy snapshots``: re-score a run's policy snapshots and average the best.

The trainer keeps every evaluated greedy policy in ``<run>/snapshots/model_<decisions>.pt``.
Its own evaluations use 16 held-out seeds per scene, too few to tell nearby snapshots apart
(one episode is 6 points of success rate), so picking "the best" from them mostly picks noise.

``snapshots score <run> --from-decisions N`` evaluates each snapshot with the same evaluator and
conditions as the test evaluation (``herd_sim evaluate``: fear 15, 5,000 steps) on its own
block of held-out seeds (default 2,000,000..; disjoint from the trainer's 1,000,000.. and the test
seeds 0-199) and appends to ``<run>/snapshots/scores.csv``; already scored snapshots are skipped,
so an interrupted scoring resumes.

``snapshots ensemble <run> --top K --out FILE`` writes the K best-scored snapshots (``--ranking
training``: best in the trainer's own ``eval.csv``) as one ensemble model file (mean of their Q-values, :class:`herd_policy.network.QEnsemble`);
``--members A.pt B.pt ...`` names the members instead. An ensemble should then be judged on seeds
that did not choose its members (``herd_sim evaluate --seed`` with yet another block).
"""

from __future__ import annotations

import argparse
import csv
import re
import sys
from pathlib import Path

from herd_policy.model import load_model, save_ensemble
from herd_policy.train import SNAPSHOT_DIR, _read_csv

SNAPSHOT = re.compile(r"model_(\d+)\.pt$")
SCORE_FIELDS = ["file", "decisions", "seed", "episodes", "max_steps", "fear", "scenarios", "mean_success"]


def list_snapshots(run: Path, from_decisions: int = 0) -> list[tuple[int, Path]]:
    """(decisions, path) of the run's snapshots at or after ``from_decisions``, in order."""
    folder = Path(run) / SNAPSHOT_DIR
    if not folder.is_dir():
        raise ValueError(f"{folder} does not exist: is {run} a training run (with snapshots)?")
    found = []
    for p in folder.glob("model_*.pt"):
        m = SNAPSHOT.search(p.name)
        if m and int(m.group(1)) >= from_decisions:
            found.append((int(m.group(1)), p))
    return sorted(found)


def read_scores(run: Path) -> list[dict]:
    path = Path(run) / SNAPSHOT_DIR / "scores.csv"
    rows = _read_csv(path)
    for r in rows:
        if set(SCORE_FIELDS) - set(r):
            raise ValueError(f"{path} is not a snapshot score file (columns {SCORE_FIELDS})")
    return rows


def _condition(seed: int, episodes: int, max_steps: int, fear: float, scenarios: list[str]) -> dict:
    return {"seed": str(seed), "episodes": str(episodes), "max_steps": str(max_steps), "fear": str(float(fear)),
            "scenarios": ",".join(scenarios)}


def _same_condition(row: dict, cond: dict) -> bool:
    return all(row[k] == v for k, v in cond.items())


def score(run: Path, from_decisions: int, episodes: int, seed: int, max_steps: int, fear: float,
          scenarios: list[str], workers: int, log=print) -> list[dict]:
    """Evaluate the unscored snapshots; returns every score row of this condition."""
    from herd_sim.evaluate import evaluate, summarize

    cond = _condition(seed, episodes, max_steps, fear, scenarios)
    done = {r["file"] for r in read_scores(run) if _same_condition(r, cond)}
    path = Path(run) / SNAPSHOT_DIR / "scores.csv"
    for decisions, snap in list_snapshots(run, from_decisions):
        if snap.name in done:
            continue
        load_model(snap)  # a corrupt snapshot fails here, naming it
        rows = evaluate(["dqn"], scenarios, episodes, seed, max_steps, fear, workers,
                        params={"dqn": {"model": str(snap.resolve())}})
        per_scene = {s["scenario"]: s["success_rate"] for s in summarize(rows)}
        row = {"file": snap.name, "decisions": str(decisions), **cond,
               "mean_success": f"{sum(per_scene.values()) / len(per_scene):.4f}"}
        row.update({f"{sc}_success": f"{per_scene[sc]:.4f}" for sc in scenarios})
        new = not path.exists()
        with open(path, "a", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=SCORE_FIELDS + [f"{sc}_success" for sc in scenarios],
                               extrasaction="ignore")
            if new:
                w.writeheader()
            w.writerow(row)
        log(f"{snap.name}: " + ", ".join(f"{sc} {per_scene[sc]:.3f}" for sc in scenarios)
            + f"  mean {row['mean_success']}")
    return [r for r in read_scores(run) if _same_condition(r, cond)]


def top_snapshots(run: Path, k: int, cond: dict, from_decisions: int = 0) -> list[Path]:
    """The ``k`` snapshots with the best mean success under ``cond`` (ties: the later one)."""
    if k < 1:
        raise ValueError(f"--top must be >= 1, got {k}")
    rows = [r for r in read_scores(run) if _same_condition(r, cond) and int(r["decisions"]) >= from_decisions]
    if len(rows) < k:
        raise ValueError(f"only {len(rows)} snapshots of {run} are scored under {cond}; run `snapshots score` first")
    rows.sort(key=lambda r: (float(r["mean_success"]), int(r["decisions"])), reverse=True)
    return [Path(run) / SNAPSHOT_DIR / r["file"] for r in rows[:k]]


def top_by_training_eval(run: Path, k: int, from_decisions: int = 0) -> list[Path]:
    """The ``k`` snapshots with the best mean success in the trainer's own ``eval.csv`` (its
    held-out seeds; ties: the later one). Costs nothing, but rests on fewer episodes."""
    if k < 1:
        raise ValueError(f"--top must be >= 1, got {k}")
    path = Path(run) / "eval.csv"
    if not path.exists():
        raise ValueError(f"{path} does not exist: is {run} a training run?")
    snaps = dict(list_snapshots(run, from_decisions))
    ranked = []
    for r in _read_csv(path):
        d = int(r["decisions"])
        if d in snaps:
            rates = [float(v) for key, v in r.items() if key.endswith("_success")]
            ranked.append((sum(rates) / len(rates), d))
    if len(ranked) < k:
        raise ValueError(f"only {len(ranked)} snapshots of {run} have a training evaluation; cannot pick {k}")
    ranked.sort(reverse=True)  # equal scores: the later (longer-trained) snapshot first
    return [snaps[d] for _, d in ranked[:k]]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="snapshots", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="command", required=True)
    for name in ("score", "ensemble"):
        p = sub.add_parser(name)
        p.add_argument("run", nargs="?", help="training run folder (<runs>/<regime>__seed<seed>)")
        p.add_argument("--from-decisions", type=int, default=0, help="only snapshots at or after this many decisions")
        p.add_argument("--episodes", type=int, default=32, help="held-out episodes per scenario")
        p.add_argument("--seed", type=int, default=2_000_000, help="first held-out seed")
        p.add_argument("--max-steps", type=int, default=None, help="step limit (default: the sim config's, 5000)")
        p.add_argument("--fear", type=float, default=None, help="fixed fear (default: the sim config's, 15)")
        p.add_argument("--scenario", default="filter-0,filter-1")
        if name == "score":
            p.add_argument("--workers", type=int, default=2)
        else:
            p.add_argument("--top", type=int, default=None, help="average the K best-scored snapshots")
            p.add_argument("--ranking", choices=("scores", "training"), default="scores",
                           help="rank by `snapshots score` results (default) or the trainer's eval.csv")
            p.add_argument("--members", nargs="+", default=None, help="model files to average (instead of --top)")
            p.add_argument("--out", required=True, help="ensemble model file to write")
    args = ap.parse_args(argv)
    from herd_sim.evaluate import build_config

    defaults = build_config()  # unset options: the sim config's values, recorded as such in scores.csv
    args.max_steps = defaults.episode.max_steps if args.max_steps is None else args.max_steps
    args.fear = defaults.sheep.fear if args.fear is None else args.fear
    scenarios = [s.strip() for s in args.scenario.split(",") if s.strip()]
    try:
        if args.episodes < 1:
            raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
        if args.command == "score":
            if not args.run:
                raise ValueError("score needs a run folder")
            if args.workers < 1:
                raise ValueError(f"--workers must be >= 1, got {args.workers}")
            score(Path(args.run), args.from_decisions, args.episodes, args.seed, args.max_steps, args.fear,
                  scenarios, args.workers)
        else:
            if (args.top is None) == (args.members is None):
                raise ValueError("ensemble needs exactly one of --top K (with a run) or --members FILE ...")
            if args.members is not None:
                members = [Path(m) for m in args.members]
            else:
                if not args.run:
                    raise ValueError("--top needs a run folder")
                if args.ranking == "training":
                    members = top_by_training_eval(Path(args.run), args.top, args.from_decisions)
                else:
                    cond = _condition(args.seed, args.episodes, args.max_steps, args.fear, scenarios)
                    members = top_snapshots(Path(args.run), args.top, cond, args.from_decisions)
            out = save_ensemble(args.out, members)
            print(f"wrote {out}: mean Q of {len(members)} members: " + ", ".join(m.name for m in members))
    except (ValueError, OSError) as err:  # ModelError is a ValueError
        print(f"snapshots: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
