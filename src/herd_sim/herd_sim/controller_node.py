"""A controller as a ROS 2 node: the shell that hosts any registered controller.

``ros2 run herd_sim controller NAME`` hosts controller ``NAME`` (any name installed in the
``herd.controllers`` entry-point group, :mod:`herd_sim.controllers`); a package may register its
own node class for a name (``herd.controller_nodes``: a subclass that adds topics of its own),
else :class:`ControllerNode` hosts it. Packages also ship named executables that call
:func:`run` (``ros2 run <pkg> <exe>``: the same node under the package's own name).
The logic lives in :class:`herd_sim.controller_shell.ControllerShell`. Relative names, default
namespace ``/herd`` (``--ros-args -r __ns:=/other`` moves it); topic names and QoS profiles:
:mod:`herd_sim.topics`.

Subscribes: ``map`` (nav_msgs/OccupancyGrid, transient_local: the world model is rebuilt from
it), ``goal`` (geometry_msgs/PointStamped, transient_local), ``episode``
(diagnostic_msgs/DiagnosticStatus: goal_radius, seed, dt, frame_skip, scenario/episode),
and the state: with ``velocity_source:=state`` (default) ``sheep/state`` (sensor_msgs/PointCloud2
x, y, vx, vy) and ``shepherd/odom`` (nav_msgs/Odometry); with ``velocity_source:=estimate``
``sheep`` (geometry_msgs/PoseArray) and ``shepherd`` (geometry_msgs/PoseStamped), velocities by
finite differences over the stamps (see controller_shell).
Publishes: ``shepherd/force`` (geometry_msgs/WrenchStamped, force.x/y, header.stamp = the stamp
of the state answered) and ``subgoal`` (geometry_msgs/PointStamped, same stamp), and per episode
``controller/status`` (diagnostic_msgs/DiagnosticStatus, transient-local depth 100: scenario,
seed, episode, ``planner`` (mode), ``planner_source`` (node | inprocess | fallback),
``planner_reason``, ``planner_wait_s``, ``planner_field`` (the key used), and the run's
``planner_fallbacks``, ``planner_timeouts``, ``planner_waits``), at the episode's first decision.

Planner (``planner:=node``, default): the node also subscribes the planner node's field
(``planner/field``, ``planner/field/chain``, ``planner/field/explicit``, ``planner/field/info``,
latched; herd_sim.planning) and, at each episode start, hands the controller the field of the
episode's map and goal, waiting
for it at most ``planner_timeout_s`` (the state stays unanswered meanwhile), else the controller
plans in-process for that episode (one warning, counted). ``planner:=inprocess``: no planner
topics, the controller plans from its own roadmap as in training and evaluation. Keep
``planner_timeout_s`` plus the in-process planning time (~0.5 s) below the simulator's
``decision_timeout_s`` (2 s), or a fallback episode's first decision counts as missed.

Parameters (all read-only, checked at start-up; a bad value stops the node with an error):
``controller`` (registered name), ``params_file`` (controller YAML; empty = the providing
package's config/<controller>.yaml), ``sim_config`` (herd_sim YAML; empty = defaults), ``seed``
(used when the episode names none), ``velocity_source`` (state | estimate), ``planner`` (node |
inprocess), ``planner_timeout_s`` (default ``controller_shell.PLANNER_TIMEOUT_S``, 1.5 s). A parameter given on
the command line that the node does not declare is refused too (a typo never goes unnoticed).
"""

from __future__ import annotations

import logging
import sys

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PointStamped, PoseArray, PoseStamped, WrenchStamped
from nav_msgs.msg import OccupancyGrid, Odometry
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2

from herd_sim import messages as m
from herd_sim import topics
from herd_sim import planning
from herd_sim.ros_params import refuse_undeclared
from herd_sim.controller_shell import PLANNER_TIMEOUT_S, VELOCITY_SOURCES, ControllerShell, Decision
from herd_sim.controllers import available, default_params_file, make_controller, node_class
from herd_sim.params import load_config
from herd_sim.ros_stop import quiet_half_built_tasks
from herd_sim.worldmodel import FreeSpace


class _RosLog(logging.Handler):
    """The shell's Python logging (its waits and fallbacks) into the node's ROS logger."""

    def __init__(self, logger):
        super().__init__(logging.INFO)
        self.ros = logger

    def emit(self, record):
        text = record.getMessage()
        # one call site per severity: rclpy refuses a severity change at the same call site
        if record.levelno >= logging.WARNING:
            self.ros.warning(text)
        else:
            self.ros.info(text)


def poses_to_array(msg: PoseArray) -> np.ndarray:
    """Positions ``(N, 2)`` px of a PoseArray."""
    return np.array([[p.position.x, p.position.y] for p in msg.poses], dtype=np.float64).reshape(-1, 2)


class ControllerNode(Node):
    """One controller behind the herd topics (see the module docstring)."""

    def __init__(self, controller: str, node_name: str | None = None, **kwargs):
        kwargs.setdefault("namespace", topics.NAMESPACE)
        super().__init__(node_name or f"{controller}_controller", **kwargs)
        ro = dict(read_only=True)
        self.declare_parameter("controller", controller, ParameterDescriptor(
            description=f"registered controller: {', '.join(available())}", **ro))
        self.declare_parameter("params_file", "", ParameterDescriptor(
            description="controller parameter YAML; empty = the package's config/<controller>.yaml", **ro))
        self.declare_parameter("sim_config", "", ParameterDescriptor(
            description="herd_sim YAML the controller assumes (dynamics, frame_skip); empty = defaults", **ro))
        self.declare_parameter("seed", 0, ParameterDescriptor(
            description="controller seed when the episode names none", **ro,
            integer_range=[IntegerRange(from_value=0, to_value=2**31 - 1, step=1)]))
        self.declare_parameter("velocity_source", "state", ParameterDescriptor(
            description="state: sheep/state + shepherd/odom (exact); estimate: sheep + shepherd, finite differences", **ro))
        self.declare_parameter("planner", "node", ParameterDescriptor(
            description="node: the planner node's geodesic field (waited for per episode); inprocess: own roadmap", **ro))
        self.declare_parameter("planner_timeout_s", PLANNER_TIMEOUT_S, ParameterDescriptor(
            description="planner:=node: wait this long (s, 0..60) at an episode start for the field, then plan "
                        "in-process", dynamic_typing=True, **ro))
        name = self.get_parameter("controller").value
        params_file = self.get_parameter("params_file").value
        sim_config = self.get_parameter("sim_config").value
        source = self.get_parameter("velocity_source").value
        planner = self.get_parameter("planner").value
        if name not in available():
            raise ValueError(f"controller = {name!r} is not registered; choose one of {', '.join(available())}")
        if source not in VELOCITY_SOURCES:
            raise ValueError(f"velocity_source = {source!r} is not allowed: choose one of {', '.join(VELOCITY_SOURCES)}")
        if planner not in planning.PLANNER_MODES:
            raise ValueError(f"planner = {planner!r} is not allowed: choose one of {', '.join(planning.PLANNER_MODES)}")
        timeout = self.get_parameter("planner_timeout_s").value
        if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or not 0.0 <= timeout <= 60.0:
            raise ValueError(f"planner_timeout_s must be a number of seconds in [0, 60], got {timeout!r}")
        ctrl, described = self.build_controller(name, params_file)
        # One-off start-up work before the force publisher exists: the simulator waits for that
        # publisher, but not for a decision (2 s); a cold numba compile alone takes ~2 s.
        warm_up = getattr(ctrl, "warm_up", None)
        if callable(warm_up):
            warm_up()
        self.shell = ControllerShell(ctrl, load_config(sim_config or None), self.get_parameter("seed").value, source,
                                     planner=planner, planner_timeout_s=float(timeout))

        self._refuse_undeclared()
        self._log_handler = _RosLog(self.get_logger())  # the shell's waits and fallbacks in the node's log
        shell_log = logging.getLogger("herd_sim.controller_shell")
        shell_log.addHandler(self._log_handler)
        if shell_log.level == logging.NOTSET or shell_log.level > logging.INFO:
            shell_log.setLevel(logging.INFO)
        self.pub_status = self.create_publisher(DiagnosticStatus, topics.CONTROLLER_STATUS, topics.events())
        self._status_sent = None
        if planner == "node":
            self._fields = planning.FieldAssembler()
            for part, topic in zip(planning.FIELD_CLOUDS, (topics.PLANNER_FIELD, topics.PLANNER_FIELD_CHAIN,
                                                           topics.PLANNER_FIELD_EXPLICIT)):
                self.create_subscription(PointCloud2, topic, lambda msg, part=part: self._on_field_part(
                    lambda mm: self._fields.add_cloud(part, mm), msg), topics.latched())
            self.create_subscription(DiagnosticStatus, topics.PLANNER_FIELD_INFO, self._on_field_info, topics.latched())
            self.create_timer(0.02, self._poll)
        self.pub_force = self.create_publisher(WrenchStamped, topics.FORCE, topics.stream())
        self.pub_subgoal = self.create_publisher(PointStamped, topics.SUBGOAL, topics.stream())
        self.create_subscription(OccupancyGrid, topics.MAP, self._on_map, topics.latched())
        self.create_subscription(PointStamped, topics.GOAL, self._on_goal, topics.latched())
        self.create_subscription(DiagnosticStatus, topics.EPISODE, self._on_episode, topics.events())
        if source == "state":
            self.create_subscription(PointCloud2, topics.SHEEP_STATE, self._on_sheep_state, topics.stream())
            self.create_subscription(Odometry, topics.SHEPHERD_ODOM, self._on_odom, topics.stream())
        else:
            self.create_subscription(PoseArray, topics.SHEEP, self._on_sheep, topics.stream())
            self.create_subscription(PoseStamped, topics.SHEPHERD, self._on_shepherd, topics.stream())
        self.get_logger().info(f"controller {name} ({described}), velocities from {source}, planner {planner}"
                               + (f" (timeout {self.shell.planner_timeout_s} s)" if planner == "node" else ""))

    def destroy_node(self):
        if hasattr(self, "_log_handler"):
            logging.getLogger("herd_sim.controller_shell").removeHandler(self._log_handler)
        return super().destroy_node()

    def _refuse_undeclared(self) -> None:
        """ValueError for a parameter the node never declared (a typo, or a parameter of another
        controller's node)."""
        refuse_undeclared(self, f"the {self.get_parameter('controller').value} controller node")

    def build_controller(self, name: str, params_file: str):
        """The controller this node drives and a description for the log (override to build
        one that needs its own parameters, as the DQN policy node does)."""
        if not params_file:
            default = default_params_file(name)
            params_file = str(default) if default else ""
        ctrl = make_controller(name, params_file=params_file) if params_file else make_controller(name)
        return ctrl, params_file or "defaults"

    # -- callbacks -------------------------------------------------------------------------
    def _on_map(self, msg: OccupancyGrid) -> None:
        # (each input may complete an episode's first state held for it: then it is answered)
        try:
            blocked, resolution, origin = m.grid_to_array(msg)
            space = FreeSpace(blocked.astype(bool), resolution, origin)
        except ValueError as err:
            self.get_logger().error(f"ignoring map: {err}")
            return
        self._answer(self.shell.set_map(space, m.time_ns(msg.header.stamp)))

    def _on_goal(self, msg: PointStamped) -> None:
        self._answer(self.shell.set_goal((msg.point.x, msg.point.y), m.time_ns(msg.header.stamp)))

    def _on_episode(self, msg: DiagnosticStatus) -> None:
        self._answer(self.shell.set_episode(m.status_values(msg)))

    def _on_field_part(self, add, msg) -> None:
        try:
            field = add(msg)
        except ValueError as err:
            self.get_logger().error(f"ignoring a planner field message: {err}")
            return
        if field is not None:
            self.get_logger().info(f"planner field {field.key[:12]} received"
                                   + (f" (error: {field.error})" if field.error else ""))
            self._answer(self.shell.set_field(field))

    def _on_field_info(self, msg: DiagnosticStatus) -> None:
        self._on_field_part(lambda mm: self._fields.add_info(m.status_values(mm)), msg)

    def _poll(self) -> None:
        if self.shell.waiting:
            self._answer(self.shell.poll())

    def _on_sheep_state(self, msg: PointCloud2) -> None:
        try:
            pos, vel = m.sheep_from_cloud(msg)
        except ValueError as err:
            self.get_logger().error(f"ignoring sheep/state: {err}")
            return
        self._answer(self.shell.sheep(m.time_ns(msg.header.stamp), pos, vel))

    def _on_odom(self, msg: Odometry) -> None:
        p, v = msg.pose.pose.position, msg.twist.twist.linear
        self._answer(self.shell.shepherd(m.time_ns(msg.header.stamp), (p.x, p.y), (v.x, v.y)))

    def _on_sheep(self, msg: PoseArray) -> None:
        self._answer(self.shell.sheep(m.time_ns(msg.header.stamp), poses_to_array(msg)))

    def _on_shepherd(self, msg: PoseStamped) -> None:
        p = msg.pose.position
        self._answer(self.shell.shepherd(m.time_ns(msg.header.stamp), (p.x, p.y)))

    def _answer(self, decision: Decision | None) -> None:
        if decision is None:
            return
        status = self.shell.episode_status
        if status is not None and status is not self._status_sent:
            self._status_sent = status
            self.pub_status.publish(planning.controller_status(status))
        ns = decision.stamp_ns
        stamp = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        self.pub_force.publish(m.force_message(decision.force, stamp))
        if decision.subgoal is not None:
            self.pub_subgoal.publish(m.point_stamped(decision.subgoal, stamp))


def run(controller: str, node_name: str, args=None, node_class=None) -> int:
    """The Jazzy main loop for one controller; returns the exit code."""
    quiet_half_built_tasks()
    rclpy.init(args=args)
    node = None
    try:
        node = (node_class or ControllerNode)(controller, node_name)
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as err:  # a bad parameter: fail at start-up with the reason
        print(f"{node_name}: error: {err}", file=sys.stderr)
        return 1
    except Exception:
        # SIGINT shuts the context down from rclpy's signal handler; when that lands while spin
        # builds its wait set, rclpy raises RCLError ("the given context is not valid") instead
        # of ExternalShutdownException (seen in tests/test_faults.py in CI): a requested stop too.
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def host_node_name(controller: str) -> str:
    """``complex`` -> ``complex_controller`` (node names allow no '-')."""
    return controller.replace("-", "_") + "_controller"


def main(args=None) -> None:
    """``ros2 run herd_sim controller NAME [--ros-args ...]``: host the installed controller NAME."""
    from rclpy.utilities import remove_ros_args

    argv = remove_ros_args(sys.argv if args is None else args)[1:]
    names = available()
    if len(argv) != 1 or argv[0] in ("-h", "--help"):
        print(f"usage: controller NAME [--ros-args ...]\ninstalled controllers: {', '.join(names) or 'none'}",
              file=sys.stderr)
        sys.exit(0 if argv[:1] in (["-h"], ["--help"]) else 2)
    name = argv[0]
    if name not in names:
        print(f"controller: error: unknown controller {name!r}; installed: {', '.join(names) or 'none'}", file=sys.stderr)
        sys.exit(2)
    try:
        cls = node_class(name)
    except (ImportError, AttributeError) as err:
        print(f"controller: error: the node class registered for {name!r} cannot be loaded: {err}", file=sys.stderr)
        sys.exit(1)
    sys.exit(run(name, host_node_name(name), args, node_class=cls))


if __name__ == "__main__":
    main()
