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
- subscribes ``goal`` (geometry_msgs/PointStamped, latched) and publishes, for every new
  (map, goal), the geodesic field of that goal: ``planner/field`` (PointCloud2, the lattice
  tables as chain indices), ``planner/field/chain`` (PointCloud2, the roadmap chain),
  ``planner/field/explicit`` (PointCloud2, the lattice rows sent by value) and
  ``planner/field/info`` (DiagnosticStatus: key, raster, goal, parameters, timings; last), all
  RELIABLE + TRANSIENT_LOCAL, depth 1 (format: herd_sim.planning, herd_planner.field_io).
  Controllers query it locally.
  A map and a goal with the same stamp (the simulator's, per episode) make one field at once;
  otherwise the field follows ``pair_wait_s`` after the last of them. The roadmap of a raster is
  built once (the last ``roadmap_cache`` rasters are kept), a goal's field once per roadmap.
  A goal the field cannot be built for (inside an obstacle, outside the map) gets an info with
  level ERROR and ``error`` saying why (and one warning), so a controller need not wait for it.

Units: world units (the paper's px) travel as the messages' metres, 1 px = 1 unit; the map's
``resolution`` is px per cell. Every frame_id is ``frame_id`` ("world").

Parameters: one per ``PlannerParams`` field (same name, range and meaning; see params.py;
defaults = the installed config/planner.yaml), validated on start-up and on every change (a bad
value is rejected with the reason); an accepted change rebuilds the roadmap and the field.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections import OrderedDict

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import Point, PointStamped, PoseStamped
from nav_msgs.msg import OccupancyGrid, Path
from nav_msgs.srv import GetPlan
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from herd_planner.errors import InvalidMapError, PlannerError
from herd_planner.field_io import field_key, field_messages
from herd_planner.geodesic import Planner
from herd_planner.params import SPECS, PlannerParams, field_docs, load_params
from herd_planner.roadmap import free_space_from_grid
from herd_sim import topics
from herd_sim.messages import time_ns
from herd_sim.planning import info_message, raster_key

ROADMAP_CACHE = 4
"""Rasters whose roadmap (and fields) the node keeps."""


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
        defaults, docs = load_params(), field_docs()  # the installed config/planner.yaml
        for f in dataclasses.fields(PlannerParams):
            self.declare_parameter(f.name, getattr(defaults, f.name), _descriptor(f.name, docs))
        self.declare_parameter("frame_id", "world", ParameterDescriptor(
            description="frame_id of every message", read_only=True))
        self.declare_parameter("pair_wait_s", 0.25, ParameterDescriptor(
            description="a map and a goal with different stamps: build the field this long after the last",
            read_only=True, floating_point_range=[FloatingPointRange(from_value=0.0, to_value=10.0, step=0.0)]))
        self.frame_id = self.get_parameter("frame_id").value
        self.pair_wait_s = float(self.get_parameter("pair_wait_s").value)
        self.params = self._params_from({})  # raises ValueError at start-up for a bad combination
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self._planner: Planner | None = None
        self._planners: OrderedDict[str, Planner] = OrderedDict()  # raster key -> planner (roadmap built once)
        self._raster: str | None = None  # key of the current map's raster
        self._map_msg: OccupancyGrid | None = None
        self._map_error = "no map received yet"
        self._map_reason = "no_map"
        self._goal_msg: PointStamped | None = None
        self._received = 0.0  # time.monotonic() of the last map / goal
        self._published_key: str | None = None
        self._pair_timer = None
        self.fields_published = 0
        self.create_subscription(OccupancyGrid, topics.MAP, self._on_map, topics.latched())
        self.create_subscription(PointStamped, topics.GOAL, self._on_goal, topics.latched())
        self._path_pub = self.create_publisher(Path, topics.PLAN_PATH, topics.latched())
        self._marker_pub = self.create_publisher(MarkerArray, topics.ROADMAP_MARKERS, topics.latched())
        self._field_pub = self.create_publisher(PointCloud2, topics.PLANNER_FIELD, topics.latched())
        self._chain_pub = self.create_publisher(PointCloud2, topics.PLANNER_FIELD_CHAIN, topics.latched())
        self._explicit_pub = self.create_publisher(PointCloud2, topics.PLANNER_FIELD_EXPLICIT, topics.latched())
        self._info_pub = self.create_publisher(DiagnosticStatus, topics.PLANNER_FIELD_INFO, topics.latched())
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
        self._planners.clear()
        self._published_key = None
        if self._map_msg is not None:
            self._on_map(self._map_msg)

    # -- map ------------------------------------------------------------------------------
    def _on_map(self, msg: OccupancyGrid) -> None:
        self._map_msg = msg
        self._received = time.monotonic()
        info = msg.info
        q = info.origin.orientation
        origin = (info.origin.position.x, info.origin.position.y)
        self._raster = None
        try:
            if abs(q.x) > 1e-9 or abs(q.y) > 1e-9 or abs(q.z) > 1e-9:
                raise InvalidMapError("rotated maps are not supported (origin orientation must be identity)")
            grid = np.asarray(msg.data, dtype=np.int16)
            if grid.size != int(info.width) * int(info.height):
                raise InvalidMapError(f"map data has {grid.size} cells, expected width x height = "
                                      f"{int(info.width) * int(info.height)}")
            blocked = (grid < 0) | (grid >= self.params.occupied_threshold)
            raster = raster_key(blocked.reshape(int(info.height), int(info.width)), float(info.resolution), origin)
            planner = self._planners.get(raster)
            fresh = planner is None
            if fresh:
                free = free_space_from_grid(grid, info.width, info.height, info.resolution, origin,
                                            self.params.occupied_threshold)
                planner = Planner(free, self.params)
                self._planners[raster] = planner
                while len(self._planners) > ROADMAP_CACHE:
                    self._planners.popitem(last=False)
            else:
                self._planners.move_to_end(raster)
        except PlannerError as err:
            self._planner = None
            self._map_reason, self._map_error = err.reason, str(err)
            self.get_logger().warning(f"map rejected: reason={err.reason} size={info.width}x{info.height} "
                                      f"resolution={info.resolution} detail={err}")
            return
        self._planner = planner
        self._raster = raster
        if fresh:
            rm = planner.roadmap
            self.get_logger().info(f"roadmap built: nodes={rm.n_nodes} edges={rm.edges.shape[0]} "
                                   f"components={int(rm.components.max()) + 1} time={rm.build_time_s:.3f}s "
                                   f"map={info.width}x{info.height}@{info.resolution}")
            self._marker_pub.publish(self._roadmap_markers(rm))
        self._pair()

    # -- the geodesic field of (map, goal) --------------------------------------------------
    def _on_goal(self, msg: PointStamped) -> None:
        self._goal_msg = msg
        self._received = time.monotonic()
        self._pair()

    def _pair(self) -> None:
        """Build now when map and goal share a stamp, else ``pair_wait_s`` after the last of them."""
        if self._pair_timer is not None:
            self._pair_timer.cancel()
            self.destroy_timer(self._pair_timer)
            self._pair_timer = None
        if self._map_msg is None or self._goal_msg is None:
            return
        if time_ns(self._map_msg.header.stamp) == time_ns(self._goal_msg.header.stamp) or self.pair_wait_s <= 0:
            self._publish_field()
        else:
            self._pair_timer = self.create_timer(self.pair_wait_s, self._on_pair_timer)

    def _on_pair_timer(self) -> None:
        if self._pair_timer is not None:
            self._pair_timer.cancel()
            self.destroy_timer(self._pair_timer)
            self._pair_timer = None
        self._publish_field()

    def _publish_field(self) -> None:
        if self._planner is None or self._raster is None or self._goal_msg is None:
            return
        p = self._goal_msg.point
        goal = np.array([p.x, p.y], dtype=np.float64)
        key = field_key(self._raster, goal, self.params)
        if key == self._published_key:
            return
        t0 = time.monotonic()
        try:
            field = self._planner.field(goal)
        except PlannerError as err:
            self._published_key = key
            self.get_logger().warning(f"no field: reason={err.reason} goal=({goal[0]:.3f}, {goal[1]:.3f}) detail={err}")
            self._info_pub.publish(info_message({"key": key, "raster": self._raster, "goal_x": repr(float(goal[0])),
                                                 "goal_y": repr(float(goal[1]))}, error=f"{err.reason}: {err}"))
            return
        t1 = time.monotonic()
        stamp = self._goal_msg.header.stamp
        lattice, chain, explicit, info = field_messages(field, self._raster, stamp, {
            "field_s": f"{t1 - t0:.6f}", "sent_wall": repr(time.time()),
            "since_input_s": f"{t1 - self._received:.6f}"})
        self._field_pub.publish(lattice)
        self._chain_pub.publish(chain)
        self._explicit_pub.publish(explicit)
        self._info_pub.publish(info)
        t2 = time.monotonic()
        self._published_key = key
        self.fields_published += 1
        st = field.stats
        self.get_logger().info(
            f"field published: key={key[:12]} goal=({goal[0]:.3f}, {goal[1]:.3f}) lattice={field.shape[0]}x"
            f"{field.shape[1]} ({(len(lattice.data) + len(chain.data) + len(explicit.data)) / 1e6:.2f} MB, "
            f"{explicit.width} rows by value) field={t1 - t0:.3f}s "
            f"publish={t2 - t1:.3f}s since map/goal={t2 - self._received:.3f}s unreachable={st.get('unreachable', 0)}")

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
    except Exception:
        # SIGINT shuts the context down from rclpy's signal handler; when that lands while spin
        # takes a message or builds its wait set, rclpy raises (RuntimeError, RCLError) instead
        # of ExternalShutdownException: a requested stop too (as the simulator and controllers).
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
