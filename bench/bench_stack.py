"""Lockstep decisions/s through DDS: simulator + controller node as separate processes.

Usage::

    python bench/bench_stack.py [--controllers dqn,simple] [--models untrained,shipped]
                                [--record both|on|off] [--steps 3000] [--repeat 1]
                                [--demo 1] [--model PATH] [--param NAME:=VALUE]
    python bench/bench_stack.py --bag out/demo/run.mcap    # only the rate read from a bag

Runs the bring-up on `open` (seed 1, fear 0: the time limit makes every run the same length) and
measures decisions/s with process start-up excluded:

- recorded runs (``--record on``): from the bag, first to last ``/herd/shepherd/force`` log
  time, (n - 1) / span (the issue's measure);
- unrecorded runs (``--record off``): from the simulator's end-of-episode log line (its first
  to its last decision, the same measure on the simulator's clock).

The DQN runs each of ``--models``: ``untrained`` (one seeded QNetwork, the old benchmark's cost),
``shipped`` (the default model, ``filter-dqfd-patience-ensemble.pt``: five members averaged) or
a model file. ``--demo N`` also runs ``make demo``'s episode N times (shipped model, filter-1
seed 0, recorded) and reads its rate from the bag, checking the episode (success in 612 steps).
Target (issues 5 and 21): >= 100 decisions/s with the shipped DQN and recording on 2 cores.

Every bring-up here runs with the planner node in the loop (bringup's default). Section "issue
21" (``--planner-report 1``, default): the DQN node with recording, planner node vs in-process
(``--no-planner``) in one run, the field's size in the bag and its latency to a client, and the
GetPlan round trip per call (median, p99) for comparison.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
from pathlib import Path

from herd_sim.bag.reader import iter_raw

FORCE_TOPIC = "/herd/shepherd/force"
DEMO_ARGS = ["--controller", "dqn", "--scenario", "filter-1", "--seed", "0", "--episodes", "1"]
_RATE = re.compile(r"ended: \S+ after \d+ steps.*?, \d+ decisions, (\d+) in ([0-9.]+) s wall")


def untrained_model(path: Path) -> Path:
    import torch

    from herd_policy.env import EnvConfig
    from herd_policy.model import save_model
    from herd_policy.network import QNetwork

    torch.manual_seed(0)
    return save_model(path, QNetwork(), EnvConfig(), train={"note": "untrained (benchmark)"}, config_hash="bench",
                      decisions=0)


def bag_rate(bag: Path, topic: str = FORCE_TOPIC) -> tuple[int, float]:
    """(messages, seconds between the first and last) of ``topic`` in ``bag`` (log times)."""
    times = [r.log_time_ns for r in iter_raw(bag, topics=[topic])]
    if len(times) < 2:
        raise SystemExit(f"{bag}: {len(times)} {topic} message(s), need at least 2")
    return len(times), (max(times) - min(times)) * 1e-9


def sim_log_rate(log: Path) -> tuple[int, float]:
    """(decisions, seconds) summed over the episodes of a simulator log."""
    found = _RATE.findall(log.read_text())
    if not found:
        raise SystemExit(f"{log}: no decision rate in the simulator's log")
    return sum(int(n) for n, _ in found), sum(float(s) for _, s in found)


def run_bringup(args: list[str], out: Path, domain: int, bag: Path | None) -> dict:
    cmd = [sys.executable, "-m", "herd_sim.bringup", *args, "--out", str(out), "--domain-id", str(domain)]
    if bag is not None:
        cmd += ["--record", str(bag)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1200)
    if proc.returncode != 0:
        raise SystemExit(f"bring-up failed ({proc.returncode}): {' '.join(cmd)}\n{proc.stdout}\n{proc.stderr}")
    return json.loads((out / "summary.json").read_text())


def measure(controller: str, model: str | None, record: bool, steps: int, workdir: Path, domain: int,
            params: list[str] = ()) -> tuple[int, float]:
    """One benchmark run: (decisions, seconds) by the bag's forces (record) or the simulator's log."""
    tag = f"{controller}-{Path(model).stem if model else 'rule'}-{'rec' if record else 'norec'}-{domain}"
    out = workdir / tag
    args = ["--controller", controller, "--scenario", "open", "--seed", "1", "--fear", "0", "--max-steps", str(steps)]
    if controller.startswith("dqn"):
        args += ["--model", model] + [a for p in params for a in ("--param", p)]
    bag = workdir / f"{tag}.mcap" if record else None
    run_bringup(args, out, domain, bag)
    if bag is not None:
        n, secs = bag_rate(bag)
        return n - 1, secs  # n forces: n - 1 decision periods between the first and the last
    return sim_log_rate(out / "simulator.log")  # also n - 1 periods


def demo(workdir: Path, domain: int, params: list[str] = ()) -> tuple[int, float, str]:
    """``make demo``'s episode (shipped model): (decisions, seconds, outcome) from its bag."""
    out, bag = workdir / f"demo-{domain}", workdir / f"demo-{domain}.mcap"
    summary = run_bringup(DEMO_ARGS + [a for p in params for a in ("--param", p)], out, domain, bag)
    ep = summary["episodes"][0]
    n, secs = bag_rate(bag)
    return n - 1, secs, f"{ep['status']} in {ep['steps']} steps"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--controllers", default="dqn,simple")
    ap.add_argument("--models", default="untrained,shipped",
                    help="DQN models, comma-separated: untrained | shipped | a model file")
    ap.add_argument("--model", default=None, help="one DQN model file (same as --models PATH)")
    ap.add_argument("--record", choices=("both", "on", "off"), default="both")
    ap.add_argument("--steps", type=int, default=3000, help="episode length in steps (fear 0: nobody finishes early)")
    ap.add_argument("--repeat", type=int, default=1, help="runs of each configuration (shared cores: take the best)")
    ap.add_argument("--demo", type=int, default=1, help="runs of make demo's episode (0: none)")
    ap.add_argument("--bag", default=None, help="only print the decision rate of this bag and exit")
    ap.add_argument("--param", action="append", default=[], metavar="NAME:=VALUE",
                    help="a parameter of the DQN node for every DQN run and the demo, e.g. ensemble_workers:=1")
    ap.add_argument("--planner-report", type=int, default=1,
                    help="1: also the planner node vs in-process comparison, field latency, GetPlan round trip (0: not)")
    args = ap.parse_args()
    if args.bag:
        n, secs = bag_rate(Path(args.bag))
        print(f"{args.bag}: {n} {FORCE_TOPIC} messages over {secs:.3f} s: {(n - 1) / secs:.1f} decisions/s")
        return
    from herd_policy.model import DEFAULT_MODEL, shipped_model_path

    records = {"both": (False, True), "on": (True,), "off": (False,)}[args.record]
    domain = 90
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        models = {}
        for name in (args.model,) if args.model else args.models.split(","):
            models[name] = {"untrained": lambda: str(untrained_model(tmp / "untrained.pt")),
                            "shipped": lambda: str(shipped_model_path(DEFAULT_MODEL))}.get(name, lambda: name)()
        configs = [(c, name, path) for c in args.controllers.split(",")
                   for name, path in (models.items() if c.startswith("dqn") else [("-", None)])]
        print(f"{'controller':>10} {'model':>10} {'record':>6} {'decisions':>9} {'seconds':>8} {'decisions/s':>11}")
        for c, name, path in configs:
            for record in records:
                for _ in range(args.repeat):
                    n, secs = measure(c, path, record, args.steps, tmp, domain, args.param)
                    domain += 1
                    print(f"{c:>10} {name:>10} {'on' if record else 'off':>6} {n:>9} {secs:>8.2f} {n / secs:>11.1f}",
                          flush=True)
        for _ in range(args.demo):
            n, secs, outcome = demo(tmp, domain, args.param)
            domain += 1
            print(f"make demo (shipped ensemble, recorded; bag, first to last {FORCE_TOPIC}): "
                  f"{n} decisions in {secs:.2f} s = {n / secs:.1f} decisions/s; {outcome}", flush=True)
        if args.planner_report:
            planner_report(next(iter(models.values())), args.steps, tmp, domain)


# -- issue 21: the planner node in the loop ------------------------------------------------------
PLANNER_FIELD_TOPICS = ("/herd/planner/field", "/herd/planner/field/chain", "/herd/planner/field/explicit",
                        "/herd/planner/field/info")


def planner_in_the_loop(model: str, steps: int, workdir: Path, domain: int) -> list[tuple[str, int, float]]:
    """Lockstep decisions/s of the DQN node with recording, with the planner node in the loop
    (its field, the default) and without (``--no-planner``: in-process planning), in one run:
    [(label, decisions, seconds)], by the bag's forces. Also prints the field's size in the bag."""
    rows = []
    for label, extra in (("planner node", []), ("in-process", ["--no-planner"])):
        tag = "planner-node" if not extra else "planner-inprocess"
        bag = workdir / f"{tag}.mcap"
        args = ["--controller", "dqn", "--model", model, "--scenario", "open", "--seed", "1", "--fear", "0",
                "--max-steps", str(steps), *extra]
        summary = run_bringup(args, workdir / tag, domain, bag)
        domain += 1
        n, secs = bag_rate(bag)
        rows.append((label, n - 1, secs))
        ep = summary["episodes"][0]
        if not extra:
            sizes = {r.topic.removeprefix("/herd/"): len(r.data) for r in iter_raw(bag, topics=list(PLANNER_FIELD_TOPICS))}
            parts = ", ".join(f"{t} {b / 1e3:.1f} kB" for t, b in sizes.items())
            print(f"  field in the bag: {sum(sizes.values()) / 1e3:.0f} kB per (map, goal) ({parts}); "
                  f"controller: planner {ep.get('planner_source')}, waited {ep.get('planner_wait_s')} s", flush=True)
    return rows


def planner_latency(domain: int, calls: int = 300) -> dict:
    """Against a planner process (filter-1's map and goal): the field's delivery to a client node
    (map + goal published -> all three field messages received and assembled), the planner's own
    build/publish times from its info, and the GetPlan round trip from the same client (flock
    centre -> goal, ``calls`` calls, median and p99 in ms)."""
    import os
    import time

    import numpy as np
    import rclpy
    from builtin_interfaces.msg import Time
    from diagnostic_msgs.msg import DiagnosticStatus
    from geometry_msgs.msg import PointStamped
    from nav_msgs.srv import GetPlan
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import PointCloud2

    from herd_sim import messages as m
    from herd_sim import topics
    from herd_sim.bringup import executable
    from herd_sim.planning import FIELD_CLOUDS, FieldAssembler
    from herd_sim.scenarios import make_scene

    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    proc = subprocess.Popen([executable("herd_planner", "planner")], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.STDOUT, start_new_session=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("planner_bench", namespace=topics.NAMESPACE, context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    asm, got = FieldAssembler(), {}

    def take(add):
        def cb(msg):
            field = add(msg)
            if field is not None:
                got.setdefault("field", (field, time.perf_counter()))
        return cb

    for part, topic in zip(FIELD_CLOUDS, (topics.PLANNER_FIELD, topics.PLANNER_FIELD_CHAIN, topics.PLANNER_FIELD_EXPLICIT)):
        node.create_subscription(PointCloud2, topic, take(lambda msg, part=part: asm.add_cloud(part, msg)),
                                 topics.latched())
    node.create_subscription(DiagnosticStatus, topics.PLANNER_FIELD_INFO, take(lambda msg: asm.add_info(m.status_values(msg))),
                             topics.latched())
    pub_map = node.create_publisher(type(m.occupancy_grid(make_scene("open", 0).world, Time())), topics.MAP,
                                    topics.latched())
    pub_goal = node.create_publisher(PointStamped, topics.GOAL, topics.latched())
    client = node.create_client(GetPlan, topics.PLAN_SERVICE)

    def spin_until(cond, timeout):
        end = time.monotonic() + timeout
        while not cond() and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
        return cond()

    try:
        if not spin_until(lambda: pub_map.get_subscription_count() > 0 and pub_goal.get_subscription_count() > 0
                          and client.service_is_ready(), 60):
            raise SystemExit("planner_latency: the planner process did not come up")
        world = make_scene("filter-1", 0).world
        stamp = m.sim_time(0, 0.05)
        t0 = time.perf_counter()
        pub_map.publish(m.occupancy_grid(world, stamp))
        pub_goal.publish(m.point_stamped(world.goal, stamp))
        if not spin_until(lambda: "field" in got, 60):
            raise SystemExit("planner_latency: no field from the planner")
        field, t1 = got["field"]
        info = field.info
        out = {"delivery_s": t1 - t0, "build_s": float(info["build_s"]), "field_s": float(info["field_s"]),
               "bytes": sum(a.nbytes for cols in field.clouds.values() for a in cols.values())}
        rng = np.random.default_rng(0)
        starts = [p for p in rng.uniform(5.0, 245.0, (4 * calls, 2)) if world.is_free(p[None])[0]][:calls]
        times = []
        for x, y in starts:
            req = GetPlan.Request()
            req.start.pose.position.x, req.start.pose.position.y = float(x), float(y)
            req.goal.pose.position.x, req.goal.pose.position.y = float(world.goal[0]), float(world.goal[1])
            t = time.perf_counter()
            future = client.call_async(req)
            ex.spin_until_future_complete(future, timeout_sec=10.0)
            times.append(time.perf_counter() - t)
        ms = np.array(times) * 1e3
        out.update(calls=len(ms), getplan_median_ms=float(np.median(ms)), getplan_p99_ms=float(np.percentile(ms, 99)))
        return out
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        os.killpg(proc.pid, 2)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, 9)


def planner_report(model: str, steps: int, workdir: Path, domain: int) -> None:
    """Issue 21's numbers: decisions/s with and without the planner node, the field's latency and
    size, and (for comparison) the GetPlan round trip per call."""
    print("== planner node in the loop vs in-process planning (DQN node, recording on; open seed 1, fear 0)")
    for label, n, secs in planner_in_the_loop(model, steps, workdir, domain):
        print(f"  {label:>12}: {n} decisions in {secs:.2f} s = {n / secs:.1f} decisions/s", flush=True)
    lat = planner_latency(domain + 2)
    print(f"  field of filter-1 ({lat['bytes'] / 1e3:.0f} kB of tables): map+goal -> field at a client "
          f"{lat['delivery_s'] * 1e3:.0f} ms (planner: field build {lat['field_s'] * 1e3:.0f} ms); once per (map, goal)")
    print(f"  GetPlan round trip from a client node: median {lat['getplan_median_ms']:.2f} ms, "
          f"p99 {lat['getplan_p99_ms']:.2f} ms over {lat['calls']} calls (would be paid per decision)", flush=True)


if __name__ == "__main__":
    main()
