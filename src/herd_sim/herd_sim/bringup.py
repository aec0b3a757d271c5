"""``ros2 run herd_sim bringup``: start the stack as separate processes, run, report, shut down.

With no ``ros2 launch`` here, this is the one command that starts the simulator, a controller
(any installed name: ``herd_sim.controllers``, hosted by ``ros2 run herd_sim controller NAME``),
the planner (default; the controller takes its geodesic field, ``planner:=node``; with
``--no-planner`` there is no planner node and the controller plans in-process,
``planner:=inprocess``) and optionally the MCAP
recorder, each as its own process resolved through the ament index exactly like ``ros2 run``
(``<prefix>/lib/<pkg>/<exe>``). It prints one row per finished episode (from the simulator's
``episode`` topic, with the controller's ``controller/status``: where its planning came from),
waits for the simulator to finish its episodes, then stops every process
(SIGINT, then SIGKILL after a grace period; also on Ctrl-C, a timeout, or when any other process
exits first, whatever its code) so that none is left behind, and writes ``summary.json`` plus
one trajectory PNG per episode into ``--out``.

Exit status: 0 all episodes done; 2 a bad option; 3 ``--timeout``; 4 a process died (any exit of
the recorder, planner, controller or viewer before the simulator is done, a clean one included:
"a process died: NAME (exit N)") or the simulator failed; 5 the simulator exited before its
last episode (it says after how many); 130 interrupted (SIGINT/SIGTERM).
A stock Jazzy install can use ``launch/herd.launch.py`` instead (same processes).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from herd_sim import topics
from herd_sim.bag.topics import select_topics


RECORDER_NODE = "record"
"""The recorder's node name (``herd_sim.bag.recorder_node``)."""


def unrecorded_topics(endpoints: dict[str, tuple[int, set[str]]], namespace: str = "/herd") -> list[str]:
    """Topics the recorder would take but has not subscribed to yet.

    ``endpoints`` maps each graph topic to (publisher count, names of its subscribing nodes).
    A topic counts once it has a publisher (the recorder learns a topic's QoS from its
    publishers, so it cannot subscribe before) and lies in ``namespace``."""
    wanted = select_topics([(name, []) for name in endpoints], (), namespace, include_clock=False)
    return sorted(name for name, _ in wanted
                  if endpoints[name][0] > 0 and RECORDER_NODE not in endpoints[name][1])


class BringupError(RuntimeError):
    """A process could not be started or the run failed (the message says which)."""


def executable(package: str, name: str) -> str:
    """``<prefix>/lib/<package>/<name>``, as ``ros2 run`` resolves it."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        prefix = get_package_prefix(package)
    except PackageNotFoundError as err:
        raise BringupError(f"package {package!r} is not installed (colcon build, then source install/setup.bash)") from err
    path = Path(prefix) / "lib" / package / name
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise BringupError(f"no executable {name!r} in package {package!r} (looked for {path})")
    return str(path)


def ros_args(params: dict) -> list[str]:
    out = ["--ros-args"]
    for k, v in params.items():
        if isinstance(v, bool):
            v = "true" if v else "false"
        out += ["-p", f"{k}:={v}"]
    return out


class Stack:
    """Child processes in their own sessions, stopped together (no orphans)."""

    def __init__(self, log_dir: Path, env: dict):
        self.procs: list[tuple[str, subprocess.Popen]] = []
        self.log_dir = log_dir
        self.env = env

    def start(self, name: str, argv: list[str]) -> subprocess.Popen:
        log = open(self.log_dir / f"{name}.log", "w")
        proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=self.env, start_new_session=True)
        self.procs.append((name, proc))
        (self.log_dir / "pids.json").write_text(json.dumps({n: p.pid for n, p in self.procs}))
        return proc

    def failed(self) -> list[str]:
        """The processes that have exited, with their codes. Every process but the simulator
        (whose exit ends the run) serves until the run is over, so any exit of theirs, a clean one
        (exit 0: e.g. SIGINT from outside) included, is a failure of the run."""
        return [f"{n} (exit {p.returncode})" for n, p in self.procs if n != "simulator" and p.poll() is not None]

    def stop(self, grace: float = 8.0) -> None:
        # Reverse order: the recorder (started first) finalizes last, after everyone else stopped.
        for name, proc in reversed(self.procs):
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + grace
        for name, proc in self.procs:
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
        for name, proc in self.procs:
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                proc.wait()


def _episode_rows(values_list: list[dict]) -> str:
    head = (f"{'episode':>7} {'seed':>6} {'status':>15} {'steps':>6} {'shepherd m':>10} {'flock m':>8} {'missed':>6} "
            f"{'rejected':>8} {'refused':>7} {'planner':>9} {'wait s':>6} {'fallbacks':>9}")
    lines = [head, "-" * len(head)]
    for v in values_list:
        lines.append(f"{int(v['episode']) + 1:>7} {v['seed']:>6} {v['status']:>15} {v['steps']:>6} "
                     f"{float(v['shepherd_path_m']):>10.1f} {float(v['flock_path_m']):>8.1f} "
                     f"{v.get('missed_decisions', '0'):>6} {v.get('rejected_forces', '0'):>8} "
                     f"{v.get('refused_answers', '0'):>7} "
                     f"{v.get('planner_source', '-'):>9} {v.get('planner_wait_s', '-'):>6} "
                     f"{v.get('planner_fallbacks', '-'):>9}")
    return "\n".join(lines)


CONTROLLER_KEYS = ("planner", "planner_source", "planner_reason", "planner_wait_s", "planner_field",
                   "planner_fallbacks", "planner_timeouts", "planner_waits")
"""What an episode row takes from the controller's ``controller/status`` of that episode."""


def merge_controller_status(episode: dict, statuses: dict) -> dict:
    """The simulator's end-of-episode values plus the controller's planner values of that episode
    (``statuses``: episode index string -> controller/status values)."""
    got = statuses.get(str(episode.get("episode")))
    if got:
        episode.update({k: got[k] for k in CONTROLLER_KEYS if k in got})
    return episode


def _wait_until_recorded(node, stack: Stack, timeout_s: float) -> list[str]:
    """Spin until the controller has advertised ``shepherd/force`` and ``subgoal`` (a
    ControllerNode creates them after any of its own, e.g. the policy node's ``policy/mode``)
    and the recorder has subscribed to every herd topic with a publisher; the topics still
    missing after ``timeout_s`` (or when a process died) are returned."""
    import rclpy

    end = time.monotonic() + timeout_s
    while True:
        endpoints = {name: (node.count_publishers(name),
                            {i.node_name for i in node.get_subscriptions_info_by_topic(name)})
                     for name, _ in node.get_topic_names_and_types()}
        missing = unrecorded_topics(endpoints)
        missing += [f"(the controller's {t})" for t in (topics.FORCE, topics.SUBGOAL) if node.count_publishers(t) == 0]
        if not missing or time.monotonic() > end or stack.failed():
            return missing
        rclpy.spin_once(node, timeout_sec=0.05)


def run(args) -> int:
    import rclpy

    from diagnostic_msgs.msg import DiagnosticStatus
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import PointCloud2

    from herd_sim import messages as m

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    if args.domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(args.domain_id)
    domain = int(env.get("ROS_DOMAIN_ID", "0"))
    sim_params = {"scenario": args.scenario, "seed": args.seed, "episodes": args.episodes, "mode": args.mode,
                  # State subscribers to wait for: the controller, the recorder, and this bring-up
                  # node when it draws pictures (it takes the states only for them); episode
                  # subscribers: the controller, the recorder and this node, which must see every
                  # episode's end, and the viz (it takes every latched topic: without it in the
                  # count, the viz could stand in for this node).
                  "min_subscribers": 1 + bool(args.record) + bool(args.png),
                  "min_event_subscribers": 2 + bool(args.record) + (args.viz is not None),
                  "shutdown_when_done": True}
    # Only what was given: unset options leave the simulator's own (its config's) values.
    sim_params.update({k: v for k, v in (("max_steps", args.max_steps), ("n_sheep", args.n_sheep),
                                         ("fear", args.fear), ("config", args.sim_config),
                                         ("realtime_factor", args.realtime_factor)) if v is not None})
    sim_params.update(simulator_parameters(args))
    argv_sim = [executable("herd_sim", "simulator")] + ros_args(sim_params)
    argv_ctl = [executable("herd_sim", "controller"), args.controller] + ros_args(controller_parameters(args))
    stack = Stack(out, env)
    rclpy.init(domain_id=domain)
    node = rclpy.create_node("bringup", namespace=topics.NAMESPACE)
    finished: list[dict] = []
    traces: dict[int, dict] = {}
    current = {"episode": None}
    statuses: dict[str, dict] = {}  # the controller's planner values per episode

    def on_episode(msg):
        v = m.status_values(msg)
        if v.get("status") == "running":
            current["episode"] = int(v["episode"])
            traces[current["episode"]] = {"shepherd": [], "centre": [], "sheep": None}
        elif v.get("status") not in (None, "finished") and "episode" in v:
            if all(int(f["episode"]) != int(v["episode"]) for f in finished):
                finished.append(merge_controller_status(v, statuses))
                print(_episode_rows([v]).splitlines()[-1], flush=True)

    def on_controller_status(msg):
        v = m.status_values(msg)
        if "episode" in v:
            statuses[str(v["episode"])] = v

    def on_state(msg):
        ep = current["episode"]
        if ep is None:
            return
        pos, _ = m.sheep_from_cloud(msg)
        traces[ep]["centre"].append(pos.mean(axis=0))
        traces[ep]["sheep"] = pos

    def on_odom(msg):
        ep = current["episode"]
        if ep is not None:
            traces[ep]["shepherd"].append([msg.pose.pose.position.x, msg.pose.pose.position.y])

    node.create_subscription(DiagnosticStatus, topics.EPISODE, on_episode, topics.events())
    node.create_subscription(DiagnosticStatus, topics.CONTROLLER_STATUS, on_controller_status, topics.events())
    if args.png:  # the states reach this process only for the pictures: a fourth reader of every state costs the loop
        node.create_subscription(PointCloud2, topics.SHEEP_STATE, on_state, 100)
        node.create_subscription(Odometry, topics.SHEPHERD_ODOM, on_odom, 100)
    status = 0
    interrupted = {"flag": False}

    def on_signal(signum, frame):
        interrupted["flag"] = True

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    t0 = time.monotonic()
    sim = None
    try:
        if args.record:
            Path(args.record).parent.mkdir(parents=True, exist_ok=True)
            stack.start("record", [executable("herd_sim", "record"), "-o", str(args.record), "--overwrite"])
            time.sleep(0.5)
        if args.planner:
            stack.start("planner", [executable("herd_planner", "planner")] + ros_args(planner_parameters(args)))
        if args.viz is not None:  # the live Foxglove view: it only reads, the lockstep never waits for it
            stack.start("viz", [executable("herd_sim", "viz")] + ros_args({"port": args.viz, "address": args.viz_address}))
        ctl = stack.start("controller", argv_ctl)
        print(f"herd bring-up: {args.controller} on {args.scenario}, {args.episodes} episode(s) from seed {args.seed}, "
              f"{args.mode}{f' x{args.realtime_factor:g}' if args.realtime_factor else ''}, ROS_DOMAIN_ID {domain}, planner {'node' if args.planner else 'in-process'}"
              + (f", recording {args.record}" if args.record else ""), flush=True)
        print(_episode_rows([]), flush=True)
        if args.planner:
            # The planner takes the simulator's first map like the controller does: it is up first.
            if not _wait_for_publisher(node, stack, topics.PLANNER_FIELD_INFO, min(args.timeout, 30.0)) \
                    and not stack.failed():
                print("warning: starting although the planner has not come up (its field may be late)",
                      file=sys.stderr, flush=True)
        if args.record:
            # The simulator starts once the recorder holds sheep/state; the controller's own
            # topics (policy/mode, local_view, subgoal) the recorder finds by polling the graph,
            # so a short lockstep episode could end before they are matched. Start it only when
            # every topic the controller (and planner) publish is being recorded.
            missing = _wait_until_recorded(node, stack, min(args.timeout, 30.0))
            if missing and not stack.failed():
                print(f"warning: starting although the recorder has not subscribed to {', '.join(missing)}",
                      file=sys.stderr, flush=True)
        sim = stack.start("simulator", argv_sim)
        while sim.poll() is None:
            rclpy.spin_once(node, timeout_sec=0.05)
            if interrupted["flag"]:
                print("interrupted: stopping the stack", flush=True)
                status = 130
                break
            if time.monotonic() - t0 > args.timeout:
                print(f"timeout after {args.timeout:.0f} s: stopping the stack", file=sys.stderr, flush=True)
                status = 3
                break
            bad = stack.failed()
            if bad:
                print(f"a process died: {', '.join(bad)} (logs in {out})", file=sys.stderr, flush=True)
                status = 4
                break
        end = time.monotonic() + 2.0
        while time.monotonic() < end and len(finished) < args.episodes:
            rclpy.spin_once(node, timeout_sec=0.05)
        # The controller's status of an episode is latched, but it reaches this node only once
        # the two have matched, which takes ~2.5 s when a discovery message is lost (Fast DDS,
        # measured here): a short episode can end before. Wait for it while the controller lives.
        end = time.monotonic() + 5.0
        while (time.monotonic() < end and ctl.poll() is None
               and any(str(v["episode"]) not in statuses for v in finished)):
            rclpy.spin_once(node, timeout_sec=0.05)
        for v in finished:
            merge_controller_status(v, statuses)
        if status == 0 and sim.returncode not in (0, None):
            print(f"simulator exited with {sim.returncode} (log {out / 'simulator.log'})", file=sys.stderr)
            status = 4
    finally:
        stack.stop()
        node.destroy_node()
        rclpy.try_shutdown()
        for s, h in old.items():
            signal.signal(s, h)
    ok = sum(v["status"] == "success" for v in finished)
    print(f"{len(finished)} episode(s), {ok} success(es); wall {time.monotonic() - t0:.1f} s; logs in {out}")
    summary = {"controller": args.controller, "scenario": args.scenario, "seed": args.seed, "mode": args.mode,
               "realtime_factor": args.realtime_factor,
               "planner": "node" if args.planner else "inprocess",
               "episodes": finished, "bag": str(args.record) if args.record else None}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    if args.png:
        _pictures(args, finished, traces, out)
    if status == 0 and len(finished) < args.episodes:
        print(f"the simulator exited (exit {sim.returncode if sim is not None else '-'}) after {len(finished)} of "
              f"{args.episodes} episode(s) (log {out / 'simulator.log'})", file=sys.stderr, flush=True)
        status = 5
    return status


def _pictures(args, finished, traces, out: Path) -> None:
    from herd_sim.plot import plot_run
    from herd_sim.scenarios import make_scene

    for v in finished:
        ep = int(v["episode"])
        tr = traces.get(ep)
        if not tr or not tr["shepherd"]:
            continue
        world = make_scene(args.scenario, int(v["seed"])).world
        plot_run(world, out / f"episode_{ep + 1:03d}.png", np.array(tr["shepherd"]), np.array(tr["centre"]),
                 tr["sheep"], title=f"{args.controller} on {args.scenario} seed {v['seed']}: {v['status']} "
                                    f"in {v['steps']} steps")


def controller_parameters(args) -> dict:
    """The controller node's ROS parameters from the command line: ``--model``, ``--fallback``
    and every ``--param NAME:=VALUE`` (a node refuses a parameter it does not declare)."""
    params: dict = {"use_sim_time": False, "planner": "node" if getattr(args, "planner", False) else "inprocess"}
    if args.model:
        params["model"] = str(Path(args.model).resolve())
    if args.fallback:
        params["fallback"] = args.fallback
    for item in args.param:
        name, sep, value = item.partition(":=")
        if not sep or not name:
            raise BringupError(f"--param takes NAME:=VALUE, got {item!r}")
        params[name] = value
    return params


def _named_values(items, flag: str) -> dict:
    """``NAME:=VALUE`` items of a repeatable option as a dict (a later NAME wins)."""
    params: dict = {}
    for item in items:
        name, sep, value = item.partition(":=")
        if not sep or not name:
            raise BringupError(f"{flag} takes NAME:=VALUE, got {item!r}")
        params[name] = value
    return params


def planner_parameters(args) -> dict:
    """The planner node's ROS parameters: every ``--planner-param NAME:=VALUE``."""
    return _named_values(getattr(args, "planner_param", []), "--planner-param")


def simulator_parameters(args) -> dict:
    """The simulator node's ROS parameters given with ``--sim-param NAME:=VALUE`` (e.g. its
    lockstep ``decision_timeout_s``); they override the bring-up's own choices. The node refuses
    a name it does not declare."""
    return _named_values(getattr(args, "sim_param", []), "--sim-param")


def _wait_for_publisher(node, stack: Stack, topic: str, timeout_s: float) -> bool:
    import rclpy

    end = time.monotonic() + timeout_s
    while node.count_publishers(topic) == 0:
        if time.monotonic() > end or stack.failed():
            return False
        rclpy.spin_once(node, timeout_sec=0.05)
    return True


def main(argv=None) -> int:
    from herd_sim.controllers import DEFAULT_CONTROLLER, available

    installed = available()
    default = DEFAULT_CONTROLLER if DEFAULT_CONTROLLER in installed else None
    ap = argparse.ArgumentParser(prog="bringup", description=__doc__.split("\n\n")[0])
    ap.add_argument("--controller", choices=installed, default=default, required=default is None,
                    help=f"an installed controller (default: {DEFAULT_CONTROLLER}, where installed)")
    ap.add_argument("--model", default=None,
                    help="the controller node's model parameter (the policy node's default: its shipped model)")
    ap.add_argument("--fallback", default="", metavar="RULE",
                    help="the policy node's fallback parameter: a rule (e.g. simple) that takes over past a "
                         "termination limit (default: none)")
    ap.add_argument("--param", action="append", default=[], metavar="NAME:=VALUE",
                    help="any other parameter of the controller node (repeatable)")
    ap.add_argument("--scenario", default="filter-1")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--episodes", type=int, default=1)
    ap.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    ap.add_argument("--realtime-factor", type=float, default=None, metavar="F",
                    help="realtime mode: simulated seconds per wall second, 0.01..100 (default: the "
                         "simulator's, 1)")
    ap.add_argument("--max-steps", type=int, default=None, help="episode step limit (default: the sim config's)")
    ap.add_argument("--n-sheep", type=int, default=None, help="sheep per episode (default: the sim config's)")
    ap.add_argument("--fear", type=float, default=None, help="fear coefficient, fixed (default: the sim config's)")
    ap.add_argument("--sim-config", default=None, help="herd_sim YAML of the simulator (default: its defaults)")
    ap.add_argument("--record", default=None, help="record every herd topic to this .mcap file")
    ap.add_argument("--planner", action=argparse.BooleanOptionalAction, default=True,
                    help="start the planner node; the controller takes its geodesic field (planner:=node). "
                         "--no-planner: no planner node, the controller plans in-process (planner:=inprocess)")
    ap.add_argument("--planner-param", action="append", default=[], metavar="NAME:=VALUE",
                    help="a parameter of the planner node (repeatable), e.g. n_nodes:=400")
    ap.add_argument("--sim-param", action="append", default=[], metavar="NAME:=VALUE",
                    help="a parameter of the simulator node (repeatable), e.g. decision_timeout_s:=15.0")
    ap.add_argument("--viz", type=int, nargs="?", const=8765, default=None, metavar="PORT",
                    help="also serve the herd topics live to Foxglove on ws://ADDRESS:PORT (default port 8765)")
    ap.add_argument("--viz-address", default="127.0.0.1", help="with --viz: the address to listen on")
    ap.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID for the stack (default: inherited)")
    ap.add_argument("--out", default="out/bringup", help="directory for logs, summary.json and pictures")
    ap.add_argument("--png", action="store_true", help="write one trajectory picture per episode")
    ap.add_argument("--timeout", type=float, default=1800.0, help="wall seconds before everything is stopped")
    args = ap.parse_args(argv)
    if args.episodes < 1:
        ap.error("--episodes must be >= 1")
    if args.realtime_factor is not None:
        if args.mode != "realtime":
            ap.error("--realtime-factor needs --mode realtime")
        if not 0.01 <= args.realtime_factor <= 100.0:  # also refuses NaN
            ap.error(f"--realtime-factor must be in [0.01, 100], got {args.realtime_factor}")
    try:
        return run(args)
    except BringupError as err:
        print(f"bringup: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
