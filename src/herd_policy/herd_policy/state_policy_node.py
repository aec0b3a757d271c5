"""The ``state-mlp`` and ``state-dqn`` controllers' node: herd_sim's controller node plus a ``model`` parameter.

``ros2 run herd_sim controller state-mlp --ros-args -p model:=CLONE`` (or ``bringup --controller
state-mlp --model CLONE``): the same topics and lockstep answers as every controller node
(``herd_sim.controller_node``), driving a :class:`herd_policy.state_policy.StateMLPController` (a clone) or, as ``state-dqn``, a
:class:`~herd_policy.state_policy.StateDQNController` (a ``state_dqn`` policy file; by default the
shipped ``state-dqn-filter.pt``). A missing or corrupt file stops the node at start-up with a message naming the file.
"""

from __future__ import annotations

from rcl_interfaces.msg import ParameterDescriptor

from herd_policy.state_policy import StateDQNController, StateMLPController
from herd_sim.controller_node import ControllerNode

CONTROLLERS = {"state-mlp": StateMLPController, "state-dqn": StateDQNController}
MODEL_HELP = {"state-mlp": "state_realizability clone file ('' = the shipped state-mlp-milestone-r12.pt)",
              "state-dqn": "state_dqn policy file ('' = the shipped state-dqn-filter.pt)"}


class StatePolicyNode(ControllerNode):
    def build_controller(self, name, params_file):
        self.declare_parameter("model", "", ParameterDescriptor(description=MODEL_HELP[name], read_only=True))
        ctrl = CONTROLLERS[name](model=self.get_parameter("model").value or None)
        return ctrl, str(ctrl.model_path)
