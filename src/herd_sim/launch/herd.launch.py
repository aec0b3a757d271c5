"""Launch file for a stock ROS 2 Jazzy install (``ros2 launch herd_sim herd.launch.py``).

Not testable in this workspace (``launch`` is not installable from the PyPI wheels used here);
``ros2 run herd_sim bringup`` starts the same processes and is what the tests exercise.

Arguments: controller (dqn | simple | complex | strombom), scenario, seed, episodes, mode
(lockstep | realtime), model (dqn model file, '' = shipped), fallback (dqn: a rule that takes
over past a termination limit, '' = none), record ('' = off, else an .mcap path), planner
(true | false).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction, RegisterEventHandler, Shutdown
from launch.event_handlers import OnProcessExit
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

CONTROLLERS = {
    "dqn": ("herd_policy", "policy"),
    "simple": ("herd_baselines", "simple_rule"),
    "complex": ("herd_baselines", "complex_rule"),
    "strombom": ("herd_baselines", "strombom"),
}


def _nodes(context):
    get = lambda name: LaunchConfiguration(name).perform(context)  # noqa: E731
    controller = get("controller")
    if controller not in CONTROLLERS:
        raise RuntimeError(f"controller must be one of {sorted(CONTROLLERS)}, got {controller!r}")
    pkg, exe = CONTROLLERS[controller]
    record = get("record")
    actions = []
    if record:
        actions.append(ExecuteProcess(cmd=["ros2", "run", "herd_sim", "record", "-o", record, "--overwrite"],
                                      output="screen"))
    if get("planner").lower() == "true":
        actions.append(Node(package="herd_planner", executable="planner", namespace="herd", output="screen"))
    params = {"model": get("model"), "fallback": get("fallback")} if controller == "dqn" else {}
    actions.append(Node(package=pkg, executable=exe, namespace="herd", output="screen", parameters=[params]))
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
