"""The viz node end to end: a real Foxglove WebSocket client during a lockstep episode.

Simulator, a rule controller and ``herd_sim viz`` run as separate processes (no bring-up); an
in-test ROS listener records what the simulator publishes; the client (``websockets``) connects
after the map went out, completes the handshake, subscribes to ``/herd/sheep`` and ``/herd/map``
and decodes the CDR payloads into the messages the simulator published.

ROS domains 14-15 (Fast DDS refuses ids above 232; other test files use 20-230).
"""

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros

DOMAIN = 14
ROOT = Path(__file__).resolve().parents[1]


def _exe(pkg, name):
    from ament_index_python.packages import get_package_prefix

    return str(Path(get_package_prefix(pkg)) / "lib" / pkg / name)


class Proc:
    """A child in its own session, its output kept; stopped with its whole group."""

    def __init__(self, argv, env):
        self.p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
                                  start_new_session=True)
        self.lines = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.p.stdout:
            self.lines.append(line)

    def output(self):
        return "".join(self.lines)

    def stop(self):
        if self.p.poll() is None:
            os.killpg(self.p.pid, signal.SIGINT)
            try:
                self.p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(self.p.pid, signal.SIGKILL)
                self.p.wait(timeout=5)


class Listener:
    """What the simulator published, by stamp (its own rclpy context)."""

    def __init__(self, domain):
        import rclpy
        from geometry_msgs.msg import PoseArray, PoseStamped
        from nav_msgs.msg import OccupancyGrid
        from rclpy.executors import SingleThreadedExecutor

        from herd_sim import topics

        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("viz_test_listener", namespace="herd", context=self.ctx)
        self.sheep, self.shepherd, self.maps = {}, {}, []
        stamp = lambda m: m.header.stamp.sec * 10**9 + m.header.stamp.nanosec  # noqa: E731
        self.node.create_subscription(PoseArray, "sheep", lambda m: self.sheep.__setitem__(stamp(m), m),
                                      topics.stream())
        self.node.create_subscription(PoseStamped, "shepherd", lambda m: self.shepherd.__setitem__(stamp(m), m),
                                      topics.stream())
        self.node.create_subscription(OccupancyGrid, "map", self.maps.append, topics.latched())
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self._run = True
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        while self._run and self.ctx.ok():
            self.ex.spin_once(timeout_sec=0.05)

    def close(self):
        import rclpy

        self._run = False
        self.thread.join(timeout=5)
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


def _wait(predicate, timeout, what, procs=()):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        for p in procs:
            if p.p.poll() is not None:
                pytest.fail(f"a process died while waiting for {what}:\n{p.output()[-3000:]}")
        time.sleep(0.05)
    pytest.fail(f"timed out waiting for {what}:\n" + "\n---\n".join(p.output()[-2000:] for p in procs))


@pytest.fixture
def stack():
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN))
    listener = Listener(DOMAIN)
    procs = []
    try:
        # derived values at ~33 Hz (default 10 Hz): enough metrics within the short lockstep episode
        viz = Proc([_exe("herd_sim", "viz"), "--port", "0", "--ros-args", "-p", "derive_period:=0.03"], env)
        procs.append(viz)
        ctl = Proc([_exe("herd_sim", "controller"), "simple", "--ros-args", "-p", "planner:=inprocess"], env)
        procs.append(ctl)
        port = []

        def served():
            m = re.search(r"on ws://[0-9.]+:(\d+)", viz.output())
            if m:
                port.append(int(m.group(1)))
            return bool(port)

        _wait(served, 60, "the viz node's port", procs)
        # A long episode (the simple rule rarely solves the fixed fences), still running while the
        # client is connected.
        sim = Proc([_exe("herd_sim", "simulator"), "--ros-args", "-p", "scenario:=fences-4-fixed", "-p", "seed:=1",
                    "-p", "max_steps:=100000"], env)
        procs.append(sim)
        yield {"port": port[0], "listener": listener, "procs": procs}
    finally:
        for p in reversed(procs):
            p.stop()
        listener.close()


def test_a_late_websocket_client_gets_the_map_and_the_sheep_the_simulator_published(stack):
    from nav_msgs.msg import OccupancyGrid
    from geometry_msgs.msg import PoseArray
    from rclpy.serialization import deserialize_message

    from herd_sim import viz
    from herd_sim.bag.schema import ros2msg_schema
    from herd_sim.foxglove_client import FoxgloveClient

    listener, procs = stack["listener"], stack["procs"]
    # The episode runs and its map went out before the client connects: the client is late.
    _wait(lambda: listener.maps and len(listener.sheep) >= 20, 90, "the episode's map and states", procs)
    with FoxgloveClient(f"ws://127.0.0.1:{stack['port']}") as client:
        assert client.subprotocol == "foxglove.sdk.v1"  # foxglove-sdk's name of the v1 protocol
        assert client.server_info["op"] == "serverInfo" and client.server_info["name"] == "herd"
        _wait(lambda: {"/herd/sheep", "/herd/map"} <= set(client.channels), 30, "the channels' advertisement", procs)
        for topic, type_name in (("/herd/sheep", "geometry_msgs/msg/PoseArray"),
                                 ("/herd/map", "nav_msgs/msg/OccupancyGrid")):
            ch = client.channels[topic]
            assert (ch["encoding"], ch["schemaName"], ch["schemaEncoding"]) == ("cdr", type_name, "ros2msg")
            assert ch["schema"] == ros2msg_schema(type_name)  # as foxglove_bridge and the bags carry it
        client.subscribe("/herd/sheep", "/herd/map", "/herd/viz/metrics")
        _wait(lambda: client.messages.get("/herd/map") and len(client.messages.get("/herd/sheep", [])) >= 15
              and len(client.messages.get("/herd/viz/metrics", [])) >= 5, 60, "messages on the WebSocket", procs)

        # The map, as a late subscriber: the latched message, byte for byte the simulator's.
        (log_time, payload), *_ = client.messages["/herd/map"]
        grid = deserialize_message(payload, OccupancyGrid)
        assert grid == listener.maps[-1]
        assert grid.info.width == 250 and max(grid.data) == 100

        # The sheep: every decoded message is one the simulator published at that stamp.
        states = [deserialize_message(p, PoseArray) for _, p in client.messages["/herd/sheep"]]
        stamps = [s.header.stamp.sec * 10**9 + s.header.stamp.nanosec for s in states]
        _wait(lambda: all(t in listener.sheep for t in stamps), 10, "the listener to see the same states", procs)
        for s, t in zip(states, stamps):
            assert s == listener.sheep[t]
        assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)  # in order, none twice

        # The derived metrics are the episode's definitions at the same stamp.
        checked = 0
        for _, p in client.messages["/herd/viz/metrics"]:
            m = json.loads(p)
            t = m["header"]["stamp"]["sec"] * 10**9 + m["header"]["stamp"]["nsec"]
            if t in listener.sheep and t in listener.shepherd:
                sheep = [[q.position.x, q.position.y] for q in listener.sheep[t].poses]
                dog = listener.shepherd[t].pose.position
                ref = viz.flock_metrics(sheep, (dog.x, dog.y))
                assert m["flock_radius_px"] == pytest.approx(ref["flock_radius_px"])
                assert m["shepherd_flock_distance_px"] == pytest.approx(ref["shepherd_flock_distance_px"])
                assert m["geodesic_distance_px"] is None or m["geodesic_distance_px"] >= m["goal_distance_px"] - 2.0
                checked += 1
        assert checked >= 3

        # The layout names only what this stack (plus the planner and the DQN's node) publishes.
        layout = json.loads((ROOT / "src" / "herd_sim" / "foxglove" / "herd.json").read_text())
        others = {"/herd/local_view", "/herd/policy/mode", "/herd/plan_path", "/herd/markers/roadmap"}
        missing = viz.layout_topics(layout) - set(client.channels) - others
        assert not missing, f"the layout names topics nobody offered: {sorted(missing)}"

    # The lockstep went on with the client connected and after it left.
    n = len(listener.sheep)
    _wait(lambda: len(listener.sheep) > n + 10, 30, "more states after the client left", procs)


def test_bringup_with_viz_starts_the_view_and_stops_it_with_the_stack(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "herd_sim.bringup", "--controller", "simple", "--scenario", "open",
                           "--max-steps", "100", "--no-planner", "--viz", "0", "--out", str(out), "--domain-id", "15"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    log = (out / "viz.log").read_text()
    assert "serving" in log and "ws://" in log, log
    assert json.loads((out / "pids.json").read_text()).keys() >= {"viz", "controller", "simulator"}
