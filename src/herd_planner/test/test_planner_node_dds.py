"""End to end over DDS: a real ``planner`` process, a map from a test node, GetPlan calls."""

from __future__ import annotations

import array
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from nav_msgs.msg import OccupancyGrid, Path as PathMsg  # noqa: E402
from nav_msgs.srv import GetPlan  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.parameter_client import AsyncParameterClient  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

from herd_sim.scenarios import make_scene  # noqa: E402

pytestmark = pytest.mark.ros
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _domain_id() -> int:
    """A ROS_DOMAIN_ID for this test process: HERD_TEST_DOMAIN_ID, else derived from the pid."""
    env = os.environ.get("HERD_TEST_DOMAIN_ID")
    return int(env) if env else 120 + os.getpid() % 90


def _planner_command() -> list[str]:
    """The installed ``planner`` executable (what ``ros2 run herd_planner planner`` runs)."""
    try:
        from ament_index_python.packages import get_package_prefix

        exe = Path(get_package_prefix("herd_planner")) / "lib" / "herd_planner" / "planner"
        if exe.is_file():
            return [str(exe)]
    except Exception:
        pass
    return [sys.executable, "-m", "herd_planner.planner_node"]


def _spin_until(executor, condition, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        executor.spin_once(timeout_sec=0.05)
    return condition()


def _map_msg(world) -> OccupancyGrid:
    blocked = world.occupancy(1.0, 0.0)
    msg = OccupancyGrid()
    msg.header.frame_id = "world"
    msg.info.resolution = 1.0
    msg.info.height, msg.info.width = blocked.shape
    msg.info.origin.orientation.w = 1.0
    msg.data = array.array("b", (blocked.astype(np.int8) * 100).ravel().tobytes())
    return msg


def _request(start, goal) -> GetPlan.Request:
    req = GetPlan.Request()
    for pose, (x, y) in ((req.start, start), (req.goal, goal)):
        pose.header.frame_id = "world"
        pose.pose.position.x, pose.pose.position.y = float(x), float(y)
        pose.pose.orientation.w = 1.0
    return req


def test_planner_process_answers_getplan_over_dds(tmp_path):
    domain = _domain_id()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED="1")
    log = open(tmp_path / "planner.log", "w+")
    proc = subprocess.Popen(_planner_command() + ["--ros-args", "-p", "n_nodes:=300"], env=env,
                            stdout=log, stderr=subprocess.STDOUT)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    try:
        node = rclpy.create_node("planner_test_client", namespace="/herd", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        client = node.create_client(GetPlan, "plan")
        markers, paths = [], []
        node.create_subscription(MarkerArray, "markers/roadmap", markers.append, LATCHED)
        node.create_subscription(PathMsg, "plan_path", paths.append, LATCHED)
        map_pub = node.create_publisher(OccupancyGrid, "map", LATCHED)

        def call(start, goal) -> PathMsg:
            # service_is_ready means the planner reads our requests, not that it has discovered
            # our response reader yet: a first answer can be lost (CI saw it). Re-ask, 3 x 10 s.
            for _ in range(3):
                future = client.call_async(_request(start, goal))
                if _spin_until(executor, future.done, 10.0):
                    return future.result().plan
                client.remove_pending_request(future)
            raise AssertionError("GetPlan timed out 3 times")

        assert _spin_until(executor, client.service_is_ready, 30.0), "planner service never appeared"
        scene = make_scene("filter-0", 0)
        world = scene.world
        assert call(scene.flock_start, world.goal).poses == []  # no map yet: empty, still alive

        map_pub.publish(_map_msg(world))
        assert _spin_until(executor, lambda: bool(markers), 30.0), "no roadmap markers"
        names = {m.ns for m in markers[-1].markers}
        assert {"roadmap/nodes", "roadmap/edges"} <= names
        nodes = next(m for m in markers[-1].markers if m.ns == "roadmap/nodes")
        assert len(nodes.points) == 300 and nodes.header.frame_id == "world"

        plan = call(scene.flock_start, world.goal)
        assert plan.header.frame_id == "world" and len(plan.poses) >= 2
        pts = np.array([[p.pose.position.x, p.pose.position.y] for p in plan.poses])
        assert np.allclose(pts[0], scene.flock_start) and np.allclose(pts[-1], world.goal)
        assert np.all(world.segment_free(pts[:-1], pts[1:]))
        assert _spin_until(executor, lambda: bool(paths) and len(paths[-1].poses) == len(pts), 10.0)

        inside = world.obstacles[0].mean(axis=0)
        assert call(inside, world.goal).poses == []  # start inside an obstacle
        assert call(scene.flock_start, (float("nan"), 10.0)).poses == []  # NaN goal
        assert call(scene.flock_start, (400.0, 10.0)).poses == []  # goal outside the map
        assert proc.poll() is None, "planner died"
        again = call(scene.flock_start, world.goal)  # still serving
        assert len(again.poses) == len(plan.poses)

        # parameters: out of range / inconsistent values are refused with a reason; an accepted
        # change rebuilds the roadmap (and republishes it)
        params = AsyncParameterClient(node, "/herd/planner")
        assert _spin_until(executor, lambda: params.services_are_ready(), 10.0)

        def set_param(name, value):
            future = params.set_parameters([Parameter(name, value=value)])
            assert _spin_until(executor, future.done, 20.0)
            return future.result().results[0]

        refused = set_param("n_nodes", 5)
        assert not refused.successful and "n_nodes" in refused.reason
        refused = set_param("lookahead", 80.0)
        assert not refused.successful and "lookahead" in refused.reason
        count = len(markers)
        assert set_param("n_nodes", 200).successful
        assert _spin_until(executor, lambda: len(markers) > count, 20.0)
        nodes = next(m for m in markers[-1].markers if m.ns == "roadmap/nodes")
        assert len(nodes.points) == 200
        assert len(call(scene.flock_start, world.goal).poses) >= 2
    finally:
        rclpy.shutdown(context=context)
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    log.seek(0)
    text = log.read()
    log.close()
    assert text.count("plan rejected: reason=start_in_obstacle") == 1, text
    assert text.count("reason=goal_not_finite") == 1, text
    assert text.count("reason=goal_outside_map") == 1, text
    assert text.count("reason=no_map") == 1, text
    assert "roadmap built: nodes=300" in text and "roadmap built: nodes=200" in text, text
