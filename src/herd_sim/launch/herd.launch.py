"""Launch file for a stock ROS 2 Jazzy install (``ros2 launch herd_sim herd.launch.py``).

Not testable in this workspace (``launch`` is not installable from the PyPI wheels used here);
``ros2 run herd_sim bringup`` starts the same processes and is what the tests exercise.

Arguments: viz (true: also start the live Foxglove view, ``herd_sim viz``, on viz_address:viz_port,
default 127.0.0.1:8765), controller (any installed name, ``herd_sim.controllers.available()``; hosted by
``herd_sim controller NAME``), scenario, seed, episodes, mode (lockstep | realtime), model (the
controller node's model file, '' = its default), fallback (the policy node's rule that takes
over past a termination limit, '' = none), record ('' = off, else an .mcap path), planner
(``node``, default: start the planner node and have the controller take its geodesic field,
controller parameter ``planner:=node``; ``inprocess``: no planner node, the controller plans
in-process; ``true``/``false`` are read as node/inprocess), planner_timeout_s (the controller's
wait for the field at an episode start, default 1.5).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction, RegisterEventHandler, Shutdown
from launch.event_handlers import OnProcessExit
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from herd_sim.controller_node import host_node_name
from herd_sim.controllers import DEFAULT_CONTROLLER, available


def _nodes(context):
    get = lambda name: LaunchConfiguration(name).perform(context)  # noqa: E731
    controller = get("controller")
    if controller not in available():
        raise RuntimeError(f"controller must be one of the installed {available()}, got {controller!r}")
    record = get("record")
    actions = []
    if record:
        actions.append(ExecuteProcess(cmd=["ros2", "run", "herd_sim", "record", "-o", record, "--overwrite"],
                                      output="screen"))
    if get("viz").lower() not in ("", "false", "0"):  # the live Foxglove view (port: viz_port)
        actions.append(Node(package="herd_sim", executable="viz", name="viz", namespace="herd", output="screen",
                            parameters=[{"port": int(get("viz_port")), "address": get("viz_address")}]))
    planner = {"true": "node", "false": "inprocess"}.get(get("planner").lower(), get("planner").lower())
    if planner not in ("node", "inprocess"):
        raise RuntimeError(f"planner must be node or inprocess, got {get('planner')!r}")
    if planner == "node":
        actions.append(Node(package="herd_planner", executable="planner", namespace="herd", output="screen"))
    # Only what was given: a controller node refuses parameters it does not declare.
    params = {k: get(k) for k in ("model", "fallback") if get(k)}
    params["planner"] = planner
    if planner == "node" and get("planner_timeout_s"):
        params["planner_timeout_s"] = float(get("planner_timeout_s"))
    actions.append(Node(package="herd_sim", executable="controller", name=host_node_name(controller),
                        arguments=[controller], namespace="herd", output="screen", parameters=[params]))
    sim = Node(package="herd_sim", executable="simulator", namespace="herd", output="screen", parameters=[{
        "scenario": get("scenario"), "seed": int(get("seed")), "episodes": int(get("episodes")),
        "mode": get("mode"), "min_subscribers": 2 if record else 1}])
    actions.append(sim)
    # When the simulator has run its episodes, stop everything (the recorder finalizes on SIGINT).
    actions.append(RegisterEventHandler(OnProcessExit(target_action=sim, on_exit=[Shutdown()])))
    return actions


def generate_launch_description():
    args = [("controller", DEFAULT_CONTROLLER), ("scenario", "filter-1"), ("seed", "0"), ("episodes", "1"),
            ("mode", "lockstep"), ("model", ""), ("fallback", ""), ("record", ""), ("planner", "node"),
            ("planner_timeout_s", ""), ("viz", "false"), ("viz_port", "8765"), ("viz_address", "127.0.0.1")]
    return LaunchDescription([DeclareLaunchArgument(n, default_value=v) for n, v in args] + [OpaqueFunction(function=_nodes)])
