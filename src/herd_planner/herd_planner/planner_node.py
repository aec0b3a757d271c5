"""ROS 2 shell of the planner: a map in, ``GetPlan`` served, the last plan and the roadmap out.

``ros2 run herd_planner planner`` (node ``planner``, default namespace ``/herd``; names below are
relative to it, so ``-r __ns:=/other`` moves them all):

- subscribes ``map`` (nav_msgs/OccupancyGrid, RELIABLE + TRANSIENT_LOCAL, depth 1). Every map
  rebuilds the roadmap; geodesic fields are built lazily, once per goal, on the first plan to it.
  Cells ``>= occupied_threshold`` or unknown (-1) are blocked; the map must not be rotated.
- serves ``plan`` (nav_msgs/srv/GetPlan): ``start`` = the flock centre, ``goal`` = the goal
  (``tolerance`` is ignored). The response's path runs start -> roadmap -> goal with each pose's
  yaw along its next leg. Bad input (no map yet, an invalid map, start/goal NaN, outside the
  map or inside an obstacle, an unreachable goal) gets an empty path and ONE warning
  ``plan rejected: reason=<code> start=(x, y) goal=(x, y) detail=<message>``; the node keeps serving.
- publishes ``plan_path`` (nav_msgs/Path, RELIABLE + TRANSIENT_LOCAL, depth 1): every plan it
  answers, empty ones included (a service and a topic may share the name ``plan`` in ROS 2; the
  topic is ``plan_path`` to keep the two apart in tools and bags).
- publishes ``markers/roadmap`` (visualization_msgs/MarkerArray, TRANSIENT_LOCAL): milestones
  (POINTS, medial-axis ones green, uniform ones blue) and edges (LINE_LIST), after a DELETEALL.

Units: world units (the paper's px) travel as the messages' metres, 1 px = 1 unit; the map's
``resolution`` is px per cell. Every frame_id is ``frame_id`` ("world").

Parameters: one per ``PlannerParams`` field (same name, range and meaning; see params.py and
config/planner.yaml), validated on start-up and on every change (a bad value is rejected with
the reason); an accepted change rebuilds the roadmap.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import rclpy
from geometry_msgs.msg import Point, PoseStamped
from nav_msgs.msg import OccupancyGrid, Path
from nav_msgs.srv import GetPlan
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from herd_planner.errors import InvalidMapError, PlannerError
from herd_planner.geodesic import Planner
from herd_planner.params import SPECS, PlannerParams, field_docs
from herd_planner.roadmap import free_space_from_grid
from herd_sim import topics


def _descriptor(name: str, docs: dict[str, str]) -> ParameterDescriptor:
    spec = SPECS[name]
    desc = ParameterDescriptor(name=name, description=docs.get(name, name))
    if spec.integer:
        desc.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=1)]
    else:
        desc.floating_point_range = [FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high),
                                                        step=0.0)]
    return desc


def path_to_msg(points: np.ndarray, header) -> Path:
    """nav_msgs/Path of ``(K, 2)`` world points; each pose's yaw along its next leg."""
    msg = Path()
    msg.header = header
    yaw = 0.0
    for k, (x, y) in enumerate(points.tolist()):
        if k + 1 < len(points):
            nx, ny = points[k + 1]
            yaw = math.atan2(ny - y, nx - x)
        pose = PoseStamped()
        pose.header = header
        pose.pose.position.x, pose.pose.position.y = float(x), float(y)
        pose.pose.orientation.z, pose.pose.orientation.w = math.sin(0.5 * yaw), math.cos(0.5 * yaw)
        msg.poses.append(pose)
    return msg


class PlannerNode(Node):
    """Converts map messages and GetPlan requests for the pure planner core (herd_planner.geodesic)."""

    def __init__(self, **kwargs):
        kwargs.setdefault("namespace", "/herd")
        super().__init__("planner", **kwargs)
        defaults, docs = PlannerParams(), field_docs()
        for f in dataclasses.fields(PlannerParams):
            self.declare_parameter(f.name, getattr(defaults, f.name), _descriptor(f.name, docs))
        self.declare_parameter("frame_id", "world", ParameterDescriptor(
            description="frame_id of every message", read_only=True))
        self.frame_id = self.get_parameter("frame_id").value
        self.params = self._params_from({})  # raises ValueError at start-up for a bad combination
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self._planner: Planner | None = None
        self._map_msg: OccupancyGrid | None = None
        self._map_error = "no map received yet"
        self._map_reason = "no_map"
        self.create_subscription(OccupancyGrid, topics.MAP, self._on_map, topics.latched())
        self._path_pub = self.create_publisher(Path, topics.PLAN_PATH, topics.latched())
        self._marker_pub = self.create_publisher(MarkerArray, topics.ROADMAP_MARKERS, topics.latched())
        self.create_service(GetPlan, topics.PLAN_SERVICE, self._on_plan)
        self.get_logger().info(f"planner ready: clearance={self.params.clearance} n_nodes={self.params.n_nodes} "
                               f"seed={self.params.seed}, waiting for {self.resolve_topic_name(topics.MAP)}")

    # -- parameters -----------------------------------------------------------------------
    def _params_from(self, changes: dict) -> PlannerParams:
        values = {f.name: self.get_parameter(f.name).value for f in dataclasses.fields(PlannerParams)}
        values.update(changes)
        return PlannerParams(**values)

    def _validate_parameters(self, parameters) -> SetParametersResult:
        changes = {p.name: p.value for p in parameters if p.name in SPECS}
        if not changes:
            return SetParametersResult(successful=True)
        try:
            self._params_from(changes)
        except (TypeError, ValueError) as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters) -> None:
        if not any(p.name in SPECS for p in parameters):
            return
        self.params = self._params_from({})
        self.get_logger().info(f"parameters changed: {', '.join(p.name for p in parameters)}; rebuilding")
        if self._map_msg is not None:
            self._on_map(self._map_msg)

    # -- map ------------------------------------------------------------------------------
    def _on_map(self, msg: OccupancyGrid) -> None:
        self._map_msg = msg
        info = msg.info
        q = info.origin.orientation
        try:
            if abs(q.x) > 1e-9 or abs(q.y) > 1e-9 or abs(q.z) > 1e-9:
                raise InvalidMapError("rotated maps are not supported (origin orientation must be identity)")
            free = free_space_from_grid(msg.data, info.width, info.height, info.resolution,
                                        (info.origin.position.x, info.origin.position.y),
                                        self.params.occupied_threshold)
            planner = Planner(free, self.params)
        except PlannerError as err:
            self._planner = None
            self._map_reason, self._map_error = err.reason, str(err)
            self.get_logger().warning(f"map rejected: reason={err.reason} size={info.width}x{info.height} "
                                      f"resolution={info.resolution} detail={err}")
            return
        self._planner = planner
        rm = planner.roadmap
        self.get_logger().info(f"roadmap built: nodes={rm.n_nodes} edges={rm.edges.shape[0]} "
                               f"components={int(rm.components.max()) + 1} time={rm.build_time_s:.3f}s "
                               f"map={info.width}x{info.height}@{info.resolution}")
        self._marker_pub.publish(self._roadmap_markers(rm))

    def _roadmap_markers(self, rm) -> MarkerArray:
        stamp = self.get_clock().now().to_msg()
        clear = Marker(action=Marker.DELETEALL)
        clear.header.frame_id = self.frame_id
        nodes = Marker(ns="roadmap/nodes", id=0, type=Marker.POINTS, action=Marker.ADD)
        edges = Marker(ns="roadmap/edges", id=1, type=Marker.LINE_LIST, action=Marker.ADD)
        for m in (nodes, edges):
            m.header.frame_id = self.frame_id
            m.header.stamp = stamp
            m.pose.orientation.w = 1.0
        nodes.scale.x = nodes.scale.y = 1.5
        edges.scale.x = 0.3
        edges.color = ColorRGBA(r=0.6, g=0.6, b=0.6, a=0.6)
        medial, uniform = ColorRGBA(r=0.1, g=0.7, b=0.2, a=1.0), ColorRGBA(r=0.2, g=0.3, b=0.9, a=1.0)
        nodes.points = [Point(x=x, y=y) for x, y in rm.points.tolist()]
        nodes.colors = [medial if m else uniform for m in rm.is_medial.tolist()]
        ends = rm.points[rm.edges.ravel()].tolist()
        edges.points = [Point(x=x, y=y) for x, y in ends]
        return MarkerArray(markers=[clear, nodes, edges])

    # -- plans ----------------------------------------------------------------------------
    def _on_plan(self, request: GetPlan.Request, response: GetPlan.Response) -> GetPlan.Response:
        header = response.plan.header
        header.frame_id = self.frame_id
        header.stamp = self.get_clock().now().to_msg()
        start = (request.start.pose.position.x, request.start.pose.position.y)
        goal = (request.goal.pose.position.x, request.goal.pose.position.y)
        reason = detail = None
        if self._planner is None:
            reason, detail = self._map_reason, self._map_error
        else:
            try:
                path = self._planner.plan(start, goal)
            except PlannerError as err:
                reason, detail = err.reason, str(err)
            else:
                response.plan = path_to_msg(path, header)
        if reason is not None:
            self.get_logger().warning(f"plan rejected: reason={reason} start=({start[0]:.3f}, {start[1]:.3f}) "
                                      f"goal=({goal[0]:.3f}, {goal[1]:.3f}) detail={detail}")
        self._path_pub.publish(response.plan)
        return response


def main(args=None) -> None:
    rclpy.init(args=args)
    node = None
    try:
        node = PlannerNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
