"""Several training runs against decisions: greedy held-out success and training-episode success.

    python scripts/compare_curves.py \
        fp32=docs/results/dqn_filter_dqfd_eval_during_training.csv bf16=runs/filter-dqfd-bf16__seed0/eval.csv \
        fp32=docs/results/dqn_filter_dqfd_train.csv bf16=runs/filter-dqfd-bf16__seed0/train.csv \
        --out docs/results/bf16_vs_fp32.png

Each argument is LABEL=PATH to a trainer's CSV: an ``eval.csv`` (columns ``decisions`` and
``<scene>_success``) or a ``train.csv`` (one row per training episode: ``decisions``, ``status``,
``return``), told apart by their columns.

- Evaluations: at every decision count that all runs evaluated, each run's success per scene and
  the mean over scenes. One evaluation of 16 episodes per scene is noisy (+-0.12): the plot draws
  the points and their running mean over ``--window`` evaluations.
- Training episodes: the share of successes and the mean return of the episodes that ended in
  each bin of ``--bin`` decisions (hundreds of episodes per bin: a less noisy curve, though with
  exploration and with violations ending episodes).
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np


def read_csv(path: Path) -> list[dict]:
    if not path.is_file():
        raise SystemExit(f"no CSV at {path}")
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows or "decisions" not in rows[0]:
        raise SystemExit(f"{path} has no rows (expected a 'decisions' column)")
    return rows


def eval_curve(rows: list[dict]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Decisions and per-scene success rates of an ``eval.csv``."""
    decisions = np.array([int(float(r["decisions"])) for r in rows])
    return decisions, {k[: -len("_success")]: np.array([float(r[k]) for r in rows])
                       for k in rows[0] if k.endswith("_success")}


def train_curve(rows: list[dict], bin_size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per bin of ``bin_size`` decisions (episodes by the decision count at their end): bin end,
    episodes, success share, mean return. Empty bins are left out."""
    decisions = np.array([float(r["decisions"]) for r in rows])
    success = np.array([r["status"] == "success" for r in rows], dtype=float)
    ret = np.array([float(r["return"]) for r in rows])
    b = (decisions // bin_size).astype(int)
    ends, counts, rates, returns = [], [], [], []
    for k in np.unique(b):
        m = b == k
        ends.append((k + 1) * bin_size)
        counts.append(int(m.sum()))
        rates.append(success[m].mean())
        returns.append(ret[m].mean())
    return np.array(ends), np.array(counts), np.array(rates), np.array(returns)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="LABEL=PATH of an eval.csv or a train.csv")
    parser.add_argument("--out", type=Path, default=None, help="PNG to write (default: tables only)")
    parser.add_argument("--window", type=int, default=4, help="evaluations in the running mean (default 4)")
    parser.add_argument("--bin", type=int, default=50_000, help="decisions per training-episode bin (default 50,000)")
    args = parser.parse_args()
    if args.window < 1 or args.bin < 1:
        parser.error("--window and --bin must be positive")
    evals, trains = {}, {}
    for item in args.runs:
        label, sep, path = item.partition("=")
        if not sep or not label or not path:
            raise SystemExit(f"expected LABEL=PATH, got {item!r}")
        rows = read_csv(Path(path))
        if "status" in rows[0] and "return" in rows[0]:
            trains[label] = train_curve(rows, args.bin)
        elif any(k.endswith("_success") for k in rows[0]):
            evals[label] = eval_curve(rows)
        else:
            raise SystemExit(f"{path} is neither an eval.csv ('<scene>_success') nor a train.csv ('status', 'return')")

    scenes = sorted(set.intersection(*(set(s) for _, s in evals.values()))) if evals else []
    if evals:
        common = sorted(set.intersection(*(set(d.tolist()) for d, _ in evals.values())))
        print("greedy held-out success")
        print("decisions  " + "  ".join(f"{label}: " + " / ".join(scenes) + " (mean)" for label in evals))
        for dec in common:
            cells = []
            for decisions, succ in evals.values():
                i = int(np.flatnonzero(decisions == dec)[0])
                vals = [succ[s][i] for s in scenes]
                cells.append(" / ".join(f"{v:.2f}" for v in vals) + f" ({np.mean(vals):.2f})")
            print(f"{dec:9d}  " + "  ".join(cells))
        for label, (decisions, succ) in evals.items():
            mean = np.mean([succ[s] for s in scenes], axis=0)
            print(f"{label}: {len(decisions)} evaluations up to {decisions.max():,} decisions; mean over scenes "
                  f"{mean.mean():.3f}, best {mean.max():.3f} at {decisions[mean.argmax()]:,}")
    if trains:
        print(f"training episodes per {args.bin:,} decisions: episodes, success share, mean return")
        ends = sorted(set.union(*(set(c[0].tolist()) for c in trains.values())))
        print("decisions  " + "  ".join(f"{label:>24s}" for label in trains))
        for end in ends:
            cells = []
            for e, n, rate, ret in trains.values():
                i = np.flatnonzero(e == end)
                cells.append(f"{n[i[0]]:5d} {rate[i[0]]:5.2f} {ret[i[0]]:8.1f}" if i.size else " " * 20)
            print(f"{end:9d}  " + "  ".join(f"{c:>24s}" for c in cells))
    if args.out is None:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [p for p in ("eval", "train") if (evals if p == "eval" else trains)]
    fig, axes = plt.subplots(1, len(panels), figsize=(6.5 * len(panels), 4), squeeze=False)
    for ax, panel in zip(axes[0], panels):
        if panel == "eval":
            for label, (decisions, succ) in evals.items():
                mean = np.mean([succ[s] for s in scenes], axis=0)
                (line,) = ax.plot(decisions, mean, "o", alpha=0.35)
                w = min(args.window, len(mean))
                ax.plot(decisions[w - 1:], np.convolve(mean, np.ones(w) / w, mode="valid"), "-",
                        color=line.get_color(), label=f"{label} (running mean of {w})")
            ax.set_ylabel("greedy held-out success (mean of scenes)")
            ax.set_title(" and ".join(scenes), fontsize=9)
        else:
            for label, (ends, _, rate, _) in trains.items():
                ax.plot(ends, rate, "o-", label=label)
            ax.set_ylabel("training-episode success")
            ax.set_title(f"episodes ending in each {args.bin:,} decisions", fontsize=9)
        ax.set_xlabel("decisions")
        ax.set_ylim(-0.02, 1.02)
        ax.legend(fontsize=8)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=90)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
