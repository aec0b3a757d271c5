"""``bag_report``: the paper's per-episode metrics and trajectory pictures from a bag.

``bag_report BAG [--png DIR] [--json FILE] [--namespace /herd] [--px-per-m 5] [--check]``
    Split the bag into episodes and print one row per episode: episode, scenario, seed,
    status, success, steps (completion time in simulation steps), shepherd path (m), flock-centre
    path (m) and whether the simulator's own episode summary (when recorded) agrees with these
    numbers computed from the recorded states; the differing values are listed under the table.
    ``--png DIR`` writes ``<bag stem>_episode<NNN>.png`` per episode (map cells black, goal
    green, shepherd path red, flock-centre path grey); ``--json FILE`` writes the metrics with
    the summary values next to them (see :mod:`herd_sim.bag.report`).

Exit status: 0; 2 when the bag is missing, truncated, corrupt or not a ROS 2 bag (one line
naming the file; a truncated bag -- recorder killed -- is still reported from its complete
chunks, with a warning, and the pictures and JSON are written); 1 when it holds no herd states
or an output cannot be written; 3 with ``--check`` when some summary disagrees.

Run it as ``ros2 run herd_sim bag_report ...`` or from the install's ``lib/herd_sim``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from herd_sim.progress import progress

from .errors import BagError
from .report import NoStatesError, format_table, plot_episode, report_bag

_PROG = "bag_report"


def _write_outputs(report, png_dir: Path | None, json_path: Path | None) -> list[str]:
    pictures = []
    if png_dir is not None:
        try:
            png_dir.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise ValueError(f"cannot create picture directory {str(png_dir)!r}: "
                             f"{err.strerror}") from None
        with progress(len(report.episodes), unit="ep", desc="pictures") as bar:  # a terminal only
            for ep in report.episodes:
                out = png_dir / f"{report.path.stem}_episode{ep.episode:03d}.png"
                pictures.append(str(plot_episode(ep, out)))
                bar.update(1)
    if json_path is not None:
        data = report.to_dict()
        if pictures:
            for ep, pic in zip(data["episodes"], pictures):
                ep["png"] = pic
        try:
            json_path.write_text(json.dumps(data, indent=2) + "\n")
        except OSError as err:
            raise ValueError(f"cannot write {str(json_path)!r}: {err.strerror}") from None
    return pictures


def main(argv: list[str] | None = None) -> int:
    """``bag_report``: print (and optionally draw and save) the per-episode metrics of a bag."""
    parser = argparse.ArgumentParser(
        prog=_PROG, description="Per-episode herding metrics and trajectory pictures of a bag.")
    parser.add_argument("bag", help=".mcap file (or a bag directory holding one)")
    parser.add_argument("--png", metavar="DIR", type=Path,
                        help="write one trajectory PNG per episode into DIR")
    parser.add_argument("--json", metavar="FILE", type=Path, help="write the metrics as JSON")
    parser.add_argument("--namespace", default="/herd", help="topic namespace (default /herd)")
    parser.add_argument("--px-per-m", type=float, default=None,
                        help="world units (px) per metre (default 5, the paper's)")
    parser.add_argument("--check", action="store_true",
                        help="exit 3 when a recorded episode summary disagrees")
    args = parser.parse_args(argv)
    try:
        report = report_bag(args.bag, namespace=args.namespace, px_per_m=args.px_per_m)
    except (NoStatesError, ValueError) as err:
        print(f"{_PROG}: error: {err}", file=sys.stderr)
        return 1
    except BagError as err:  # missing, truncated beyond salvage, corrupt, not a ROS 2 bag
        print(f"{_PROG}: error: {err}", file=sys.stderr)
        return 2
    for w in report.warnings:
        print(f"{_PROG}: warning: {w}", file=sys.stderr)
    print(f"bag: {report.path}" + (" (salvaged)" if report.salvaged else ""))
    print(format_table(report))
    try:
        pictures = _write_outputs(report, args.png, args.json)
    except ValueError as err:
        print(f"{_PROG}: error: {err}", file=sys.stderr)
        return 1
    for pic in pictures:
        print(f"wrote {pic}")
    if args.json is not None:
        print(f"wrote {args.json}")
    if report.salvaged:
        return 2
    if args.check and any(e.agrees is False for e in report.episodes):
        return 3
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
