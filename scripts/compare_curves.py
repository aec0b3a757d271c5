"""Greedy held-out success of several training runs against decisions, on one plot and as a table.

    python scripts/compare_curves.py fp32=docs/results/dqn_filter_dqfd_eval_during_training.csv \
        bf16=runs/filter-dqfd-bf16__seed0/eval.csv --out docs/results/bf16_vs_fp32.png

Each argument is LABEL=PATH to a trainer's ``eval.csv`` (columns ``decisions`` and
``<scene>_success``). The table prints, at every decision count that all runs evaluated, each
run's success per scene and the mean over scenes; the plot draws the mean over scenes (points) and
its running mean over ``--window`` evaluations (line), because one evaluation of 16 episodes per
scene is noisy (+-0.12).
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np


def read_eval(path: Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Decisions and per-scene success rates of one ``eval.csv``."""
    if not path.is_file():
        raise SystemExit(f"no evaluation CSV at {path}")
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows or "decisions" not in rows[0]:
        raise SystemExit(f"{path} has no evaluations (expected a 'decisions' column)")
    decisions = np.array([int(float(r["decisions"])) for r in rows])
    scenes = {k[: -len("_success")]: np.array([float(r[k]) for r in rows]) for k in rows[0] if k.endswith("_success")}
    if not scenes:
        raise SystemExit(f"{path} has no '<scene>_success' columns")
    return decisions, scenes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="LABEL=PATH of an eval.csv")
    parser.add_argument("--out", type=Path, default=None, help="PNG to write (default: table only)")
    parser.add_argument("--window", type=int, default=4, help="evaluations in the running mean (default 4)")
    args = parser.parse_args()
    runs = {}
    for item in args.runs:
        label, sep, path = item.partition("=")
        if not sep or not label or not path:
            raise SystemExit(f"expected LABEL=PATH, got {item!r}")
        runs[label] = read_eval(Path(path))
    common = sorted(set.intersection(*(set(d.tolist()) for d, _ in runs.values())))
    scenes = sorted(set.intersection(*(set(s) for _, s in runs.values())))
    print("decisions  " + "  ".join(f"{label}: " + " / ".join(scenes) + " (mean)" for label in runs))
    for dec in common:
        cells = []
        for decisions, succ in runs.values():
            i = int(np.flatnonzero(decisions == dec)[0])
            vals = [succ[s][i] for s in scenes]
            cells.append(" / ".join(f"{v:.2f}" for v in vals) + f" ({np.mean(vals):.2f})")
        print(f"{dec:9d}  " + "  ".join(cells))
    for label, (decisions, succ) in runs.items():
        mean = np.mean([succ[s] for s in scenes], axis=0)
        print(f"{label}: {len(decisions)} evaluations up to {decisions.max():,} decisions; mean over scenes "
              f"{mean.mean():.3f}, best {mean.max():.3f} at {decisions[mean.argmax()]:,}")
    if args.out is None:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for label, (decisions, succ) in runs.items():
        mean = np.mean([succ[s] for s in scenes], axis=0)
        (line,) = ax.plot(decisions, mean, "o", alpha=0.35)
        w = min(args.window, len(mean))
        smooth = np.convolve(mean, np.ones(w) / w, mode="valid")
        ax.plot(decisions[w - 1:], smooth, "-", color=line.get_color(), label=f"{label} (running mean of {w})")
    ax.set_xlabel("decisions")
    ax.set_ylabel("greedy success, mean of " + " and ".join(scenes))
    ax.set_ylim(-0.02, 1.02)
    ax.legend(fontsize=8)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=90)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
