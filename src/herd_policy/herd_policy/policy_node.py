"""``ros2 run herd_policy policy``: the trained DQN behind the herd topics.

The same node shell as every controller (``herd_sim.controller_node``: map, goal,
episode and state in; ``shepherd/force`` and ``subgoal`` out, answering each state stamp once),
driving a :class:`herd_policy.controller.DQNController`, plus the DQN's input frame on
``local_view`` (sensor_msgs/Image, mono8, 84 x 84, row 0 = the top of the view).

Parameters (read-only): ``model`` (model file; empty = the shipped
``share/herd_policy/models/filter-dqfd-patience-ensemble.pt``, five snapshots averaged), ``epsilon`` (random-action probability, default 0),
``threads`` (torch threads, default 1), ``ensemble_workers`` (threads an ensemble model's members are
shared out over, each member on one: default 2, bit-identical Q-values for any value;
:class:`herd_policy.network.QEnsemble`), ``fallback`` (a rule controller, e.g. ``simple``, that
takes over from a crossed termination limit until the flock is back inside the penalty
thresholds or on a stall in geodesic progress: :class:`herd_policy.fallback.DQNWithFallback`;
default '' = the DQN alone), ``fallback_params`` (its YAML; '' = the shipped
``share/herd_policy/config/fallback.yaml``; with a fallback the node also publishes who made
each decision on ``policy/mode``, diagnostic_msgs/DiagnosticStatus: message "dqn" or "fallback",
values ``stamp_ns`` (the state answered), ``reason`` ("limit" | "stall" | ""), and the episode's
``dqn_decisions`` and ``fallback_decisions`` so far),
and those of the shell (``sim_config``, ``seed``, ``velocity_source``). A missing or corrupt
model stops the node at start-up with a message naming the file. Registered as the node of the
``dqn`` and ``dqn-fallback`` controllers (``herd.controller_nodes``), so ``ros2 run herd_sim
controller dqn`` is this node too; for ``dqn-fallback`` an empty ``fallback`` means the rule of
the fallback YAML.
"""

from __future__ import annotations

import sys
from pathlib import Path

import torch
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from sensor_msgs.msg import Image

from herd_policy.controller import DQNController
from herd_policy.fallback import DQNWithFallback, FallbackParams
from herd_policy.model import ModelError, shipped_model_path
from herd_policy.network import QEnsemble
from herd_sim import topics
from herd_sim.controller_node import ControllerNode, run
from herd_sim.controllers import load_params


def shipped_model() -> Path:
    """The default model file (``herd_policy.model.DEFAULT_MODEL``, installed)."""
    return shipped_model_path()


class PolicyNode(ControllerNode):
    def build_controller(self, name, params_file):
        self.declare_parameter("model", "", ParameterDescriptor(
            description="DQN model file ('' = the shipped model)", read_only=True))
        self.declare_parameter("threads", 1, ParameterDescriptor(
            description="torch threads for inference (batch 1 gains nothing from more)", read_only=True))
        torch.set_num_threads(max(1, int(self.get_parameter("threads").value)))
        self.declare_parameter("ensemble_workers", 2, ParameterDescriptor(
            description="threads an ensemble's members are shared out over (1 = one after another; "
                        "the Q-values are the same)", read_only=True,
            integer_range=[IntegerRange(from_value=1, to_value=16, step=1)]))
        self.declare_parameter("epsilon", 0.0, ParameterDescriptor(
            description="probability of a random action", read_only=True,
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=1.0)]))
        self.declare_parameter("fallback", "", ParameterDescriptor(
            description="rule controller that takes over past a termination limit ('' = none, e.g. simple)",
            read_only=True))
        model = self.get_parameter("model").value or str(shipped_model())
        try:
            ctrl = DQNController(model, epsilon=float(self.get_parameter("epsilon").value))
        except ModelError as err:
            raise ValueError(str(err)) from err
        if isinstance(ctrl.net, QEnsemble):
            # Lockstep leaves the simulator idle while the policy decides: a second core reads
            # half of the members' weights (a decision's largest cost, memory-bound at batch 1).
            ctrl.net.workers = int(self.get_parameter("ensemble_workers").value)
        self.declare_parameter("fallback_params", "", ParameterDescriptor(
            description="YAML of the fallback's thresholds ('' = share/herd_policy/config/fallback.yaml)",
            read_only=True))
        rule = str(self.get_parameter("fallback").value)
        if rule or name == "dqn-fallback":
            from ament_index_python.packages import get_package_share_directory

            path = self.get_parameter("fallback_params").value or str(
                Path(get_package_share_directory("herd_policy")) / "config" / "fallback.yaml")
            # ValueError (the node stops, saying why) for a bad file or an unknown rule.
            params = load_params(FallbackParams, path)
            ctrl = DQNWithFallback(params, dqn=ctrl, **({"rule": rule} if rule else {}))
            rule = ctrl.params.rule
            self.pub_mode = self.create_publisher(DiagnosticStatus, topics.POLICY_MODE, topics.stream())
        self.pub_view = self.create_publisher(Image, topics.LOCAL_VIEW, topics.stream())
        return ctrl, f"{model}, fallback {rule}" if rule else model

    def _answer(self, decision) -> None:
        super()._answer(decision)
        frame = getattr(self.shell.controller, "last_frame", None)
        if decision is not None and frame is not None:
            ns = decision.stamp_ns
            msg = Image(height=frame.shape[0], width=frame.shape[1], encoding="mono8", is_bigendian=0,
                        step=frame.shape[1], data=frame.tobytes())
            msg.header.stamp.sec, msg.header.stamp.nanosec = ns // 1_000_000_000, ns % 1_000_000_000
            msg.header.frame_id = "shepherd"
            self.pub_view.publish(msg)
        ctrl = self.shell.controller
        if decision is not None and isinstance(ctrl, DQNWithFallback):
            self.pub_mode.publish(DiagnosticStatus(name="herd/policy/mode", message=ctrl.mode, hardware_id="herd_policy",
                                                   values=[KeyValue(key=k, value=str(v)) for k, v in (
                                                       ("stamp_ns", decision.stamp_ns), ("reason", ctrl.reason),
                                                       ("dqn_decisions", ctrl.mode_counts["dqn"]),
                                                       ("fallback_decisions", ctrl.fallback_decisions))]))


def main(args=None) -> None:
    sys.exit(run("dqn", "policy", args, node_class=PolicyNode))


if __name__ == "__main__":
    main()
