"""The herd graph's topic names and QoS profiles: one home for every node of every package.

Names are relative (a node's namespace, default ``/herd``, is prepended), except ``/clock``.
Three QoS profiles cover every herd topic:

- ``latched()``: reliable, transient-local, depth 1: what a late subscriber must still get
  (map, goal, markers, the planner's path, roadmap and geodesic field);
- ``events()``: reliable, transient-local, depth 100: per-episode announcements (``episode``),
  so a controller or recorder that starts late still sees every episode begin and end;
- ``stream()``: reliable, volatile, depth 10: per-decision data (states, forces, views).

The profile functions import rclpy when called, so this module imports without it.
"""

from __future__ import annotations

NAMESPACE = "herd"
"""Default namespace of every herd node (``--ros-args -r __ns:=/other`` moves one)."""

# simulator -> all
SHEEP = "sheep"                      # geometry_msgs/PoseArray
SHEEP_STATE = "sheep/state"          # sensor_msgs/PointCloud2 (x, y, vx, vy): exact velocities
SHEEP_TRAJECTORY = "sheep/trajectory"
SHEPHERD = "shepherd"                # geometry_msgs/PoseStamped
SHEPHERD_ODOM = "shepherd/odom"      # nav_msgs/Odometry: exact velocity
MAP = "map"                          # nav_msgs/OccupancyGrid (latched)
GOAL = "goal"                        # geometry_msgs/PointStamped (latched)
MARKERS = "markers"                  # visualization_msgs/MarkerArray (latched)
EPISODE = "episode"                  # diagnostic_msgs/DiagnosticStatus (events)
CLOCK = "/clock"                     # rosgraph_msgs/Clock
RESET_SERVICE = "reset"              # std_srvs/srv/Trigger: restart the current episode
# controller -> simulator and the record
FORCE = "shepherd/force"             # geometry_msgs/WrenchStamped, stamp = the state answered
SUBGOAL = "subgoal"                  # geometry_msgs/PointStamped
LOCAL_VIEW = "local_view"            # sensor_msgs/Image mono8 (the DQN's input frame)
POLICY_MODE = "policy/mode"          # diagnostic_msgs/DiagnosticStatus (who decided, with a fallback)
CONTROLLER_STATUS = "controller/status"  # diagnostic_msgs/DiagnosticStatus per episode (events): planner source, waits, fallbacks
# planner
PLAN_SERVICE = "plan"                # nav_msgs/srv/GetPlan
PLAN_PATH = "plan_path"              # nav_msgs/Path (latched)
ROADMAP_MARKERS = "markers/roadmap"  # visualization_msgs/MarkerArray (latched)
# the planner's geodesic field of the current (map, goal), latched (herd_sim.planning: the format)
PLANNER_FIELD = "planner/field"              # sensor_msgs/PointCloud2, rows x cols lattice (indices)
PLANNER_FIELD_CHAIN = "planner/field/chain"  # sensor_msgs/PointCloud2, the roadmap chain
PLANNER_FIELD_EXPLICIT = "planner/field/explicit"  # sensor_msgs/PointCloud2, lattice rows by value
PLANNER_FIELD_INFO = "planner/field/info"    # diagnostic_msgs/DiagnosticStatus: key, raster, goal, parameters


def absolute(name: str, namespace: str = NAMESPACE) -> str:
    """A topic's full name under ``namespace`` (how a bag records it); absolute names unchanged."""
    return name if name.startswith("/") else f"/{namespace.strip('/')}/{name}"


def latched():
    """Reliable, transient-local, keep last 1."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def events():
    """Reliable, transient-local, keep last 100."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=100, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def stream():
    """Reliable, volatile, keep last 10."""
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)
