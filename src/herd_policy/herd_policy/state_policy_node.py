"""The ``state-mlp`` controller's node: herd_sim's controller node plus its ``model`` parameter.

``ros2 run herd_sim controller state-mlp --ros-args -p model:=CLONE`` (or ``bringup --controller
state-mlp --model CLONE``): the same topics and lockstep answers as every controller node
(``herd_sim.controller_node``), driving a :class:`herd_policy.state_policy.StateMLPController`.
A missing or corrupt clone file stops the node at start-up with a message naming the file.
"""

from __future__ import annotations

from rcl_interfaces.msg import ParameterDescriptor

from herd_policy.state_policy import StateMLPController
from herd_sim.controller_node import ControllerNode


class StatePolicyNode(ControllerNode):
    def build_controller(self, name, params_file):
        self.declare_parameter("model", "", ParameterDescriptor(
            description="state_realizability clone file ('' = the shipped state-mlp-milestone-r12.pt)", read_only=True))
        ctrl = StateMLPController(model=self.get_parameter("model").value or None)
        return ctrl, str(ctrl.model_path)
