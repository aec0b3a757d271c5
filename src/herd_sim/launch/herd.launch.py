"""Launch file for a stock ROS 2 Jazzy install (``ros2 launch herd_sim herd.launch.py``).

Not testable in this workspace (``launch`` is not installable from the PyPI wheels used here);
``ros2 run herd_sim bringup`` starts the same processes and is what the tests exercise.

Arguments: controller (any installed name, ``herd_sim.controllers.available()``; hosted by
``herd_sim controller NAME``), scenario, seed, episodes, mode (lockstep | realtime), model (the
controller node's model file, '' = its default), fallback (the policy node's rule that takes
over past a termination limit, '' = none), record ('' = off, else an .mcap path), planner
(true | false).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction, RegisterEventHandler, Shutdown
from launch.event_handlers import OnProcessExit
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from herd_sim.controller_node import host_node_name
from herd_sim.controllers import available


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
    if get("planner").lower() == "true":
        actions.append(Node(package="herd_planner", executable="planner", namespace="herd", output="screen"))
    # Only what was given: a controller node refuses parameters it does not declare.
    params = {k: get(k) for k in ("model", "fallback") if get(k)}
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
    args = [("controller", "dqn"), ("scenario", "filter-1"), ("seed", "0"), ("episodes", "1"),
            ("mode", "lockstep"), ("model", ""), ("fallback", ""), ("record", ""), ("planner", "false")]
    return LaunchDescription([DeclareLaunchArgument(n, default_value=v) for n, v in args] + [OpaqueFunction(function=_nodes)])
