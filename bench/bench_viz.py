"""Lockstep decisions/s with and without the ``viz`` node and one connected Foxglove client.

Usage::

    python bench/bench_viz.py [--controller complex] [--scenario filter-0] [--episodes 3]
                              [--repeats 3] [--domain-id 16] [--port 18766] [--no-planner] [--json FILE]

Each repeat runs the bring-up (simulator, planner, controller as separate processes, like
``bringup --controller complex --scenario filter-0``) twice, in alternating order: once alone,
once with ``herd_sim viz`` running and one WebSocket client connected that subscribes to every
channel the node offers (what Foxglove does with the shipped layout open, and more: the client
takes every topic, the derived ones included). The rate is the simulator's own per-episode
log line (decisions between an episode's first state and its last answer, wall clock; process
start-up excluded), summed over the episodes of every repeat. Target (issue 26): with / without
>= 0.90. The 1-minute load average before and after is printed: a busy machine blurs the ratio.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# The simulator's end-of-episode line: "..., N decisions, N-1 in S s wall after the first (R/s)".
_RATE = re.compile(r"ended: \S+ after \d+ steps.*?, \d+ decisions, (\d+) in ([0-9.]+) s wall")


def _exe(pkg: str, name: str) -> str:
    from ament_index_python.packages import get_package_prefix

    return str(Path(get_package_prefix(pkg)) / "lib" / pkg / name)


def rates(simulator_log: Path) -> list[tuple[int, float]]:
    """(decisions, wall s) of every episode the simulator logged."""
    return [(int(n), float(s)) for n, s in _RATE.findall(simulator_log.read_text())]


def layout_topics() -> list[str]:
    """The topics the shipped Foxglove layout shows (what Foxglove subscribes to with it open)."""
    from ament_index_python.packages import get_package_share_directory

    from herd_sim import viz

    layout = Path(get_package_share_directory("herd_sim")) / "foxglove" / "herd.json"
    return sorted(viz.layout_topics(json.loads(layout.read_text())))


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a live process (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run_once(args, with_viz: bool, out: Path) -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain_id))
    viz = client = None
    counts: dict = {}
    cpu = {}
    try:
        if with_viz:
            from herd_sim.foxglove_client import FoxgloveClient

            params = [a for item in args.viz_param for a in ("-p", item)]
            viz = subprocess.Popen([_exe("herd_sim", "viz"), "--port", str(args.port)]
                                   + (["--ros-args", *params] if params else []), env=env,
                                   stdout=open(out / "viz.log", "w"), stderr=subprocess.STDOUT,
                                   start_new_session=True)
            deadline = time.monotonic() + 30
            while client is None:
                try:
                    client = FoxgloveClient(f"ws://127.0.0.1:{args.port}", subscribe_all=args.subscribe == "all",
                                            keep=False, connect_timeout_s=2.0)
                except (OSError, TimeoutError, ConnectionError):
                    if time.monotonic() > deadline or viz.poll() is not None:
                        raise RuntimeError(f"viz did not come up: {(out / 'viz.log').read_text()[-2000:]}")
                    time.sleep(0.3)
            if args.subscribe == "layout":
                client.subscribe(*layout_topics())
            if args.also:
                client.subscribe(*args.also)
        cmd = [sys.executable, "-m", "herd_sim.bringup", "--controller", args.controller, "--scenario", args.scenario,
               "--episodes", str(args.episodes), "--seed", str(args.seed), "--out", str(out / "run"),
               "--domain-id", str(args.domain_id)] + ([] if args.planner else ["--no-planner"])
        t_cpu, t_wall = time.process_time(), time.monotonic()
        viz_cpu = cpu_seconds(viz.pid) if viz is not None else 0.0
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
        if viz is not None:
            cpu = {"viz_s": cpu_seconds(viz.pid) - viz_cpu, "client_s": time.process_time() - t_cpu,
                   "run_wall_s": time.monotonic() - t_wall}
        if proc.returncode != 0:
            raise RuntimeError(f"bring-up failed ({proc.returncode}): {proc.stdout[-2000:]}{proc.stderr[-2000:]}")
        if client is not None:
            time.sleep(0.5)
            counts = dict(client.counts)
    finally:
        if client is not None:
            client.close()
        if viz is not None:
            viz.terminate()
            try:
                viz.wait(timeout=10)
            except subprocess.TimeoutExpired:
                viz.kill()
    eps = rates(out / "run" / "simulator.log")
    return {"with_viz": with_viz, "episodes": eps, "decisions": sum(n for n, _ in eps),
            "wall_s": sum(s for _, s in eps), "client_messages": counts, "cpu": cpu}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--controller", default="complex")
    ap.add_argument("--scenario", default="filter-0")
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--domain-id", type=int, default=16, help="ROS domain (Fast DDS: at most 232)")
    ap.add_argument("--port", type=int, default=18766)
    ap.add_argument("--planner", action=argparse.BooleanOptionalAction, default=True,
                    help="with the planner node (the bring-up's default); --no-planner: the controller plans in-process")
    ap.add_argument("--viz-param", action="append", default=[], metavar="NAME:=VALUE",
                    help="a parameter of the viz node (repeatable), e.g. derived:=false")
    ap.add_argument("--subscribe", choices=("all", "layout", "none"), default="all",
                    help="what the client subscribes to: every channel (default), the shipped layout's "
                         "topics (what Foxglove takes with it open), or nothing (connected, idle)")
    ap.add_argument("--also", action="append", default=[], metavar="TOPIC",
                    help="a topic the client subscribes to as well (repeatable)")
    ap.add_argument("--only-viz", action="store_true", help="only the runs with viz (CPU use; no ratio)")
    ap.add_argument("--json", type=Path, help="write the runs and the ratio here")
    args = ap.parse_args(argv)
    load0 = os.getloadavg()[0]
    runs = []
    with tempfile.TemporaryDirectory(prefix="bench_viz_") as tmp:
        for r in range(args.repeats):
            order = (True,) if args.only_viz else (False, True) if r % 2 == 0 else (True, False)
            for with_viz in order:
                out = Path(tmp) / f"r{r}_{'viz' if with_viz else 'alone'}"
                out.mkdir()
                res = run_once(args, with_viz, out)
                runs.append(res)
                rate = res["decisions"] / res["wall_s"] if res["wall_s"] else float("nan")
                extra = (f"; client got {sum(res['client_messages'].values())} messages on "
                         f"{len(res['client_messages'])} channels; CPU over the bring-up's "
                         f"{res['cpu']['run_wall_s']:.1f} s: viz {res['cpu']['viz_s']:.2f} s, "
                         f"client {res['cpu']['client_s']:.2f} s" if with_viz else "")
                print(f"repeat {r + 1} {'with viz + client' if with_viz else 'alone':>17}: {res['decisions']} decisions "
                      f"in {res['wall_s']:.2f} s = {rate:.1f}/s (load {os.getloadavg()[0]:.2f}){extra}", flush=True)
    load1 = os.getloadavg()[0]

    def total(flag):
        sel = [x for x in runs if x["with_viz"] == flag]
        return sum(x["decisions"] for x in sel) / sum(x["wall_s"] for x in sel)

    if args.only_viz:
        return 0
    alone, viz = total(False), total(True)
    ratio = viz / alone
    print(f"\n{args.controller} on {args.scenario} ({'planner node' if args.planner else 'no planner'}), "
          f"{args.episodes} episode(s) x {args.repeats} repeat(s): "
          f"alone {alone:.1f} decisions/s, with viz + 1 client {viz:.1f}/s: ratio {ratio:.3f} "
          f"({'meets' if ratio >= 0.9 else 'BELOW'} the 0.90 target); load average {load0:.2f} before, {load1:.2f} after")
    if args.json:
        args.json.write_text(json.dumps({"runs": runs, "alone": alone, "viz": viz, "ratio": ratio,
                                         "load_before": load0, "load_after": load1}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
