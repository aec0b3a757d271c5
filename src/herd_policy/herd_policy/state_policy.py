"""``state-mlp``: a steering-point policy acting on the compact state (issue 22).

The controller of a clone file written by ``state_realizability`` (``clone_round<r>.pt``: the
MLP, its input size and its frame). Each decision it computes the frame and the compact state
(``herd_policy.state_view``) from the observation, the world's free space and the roadmap of
its tracker, takes the greedy action of the MLP, and executes that steering point through the
complex rule's tracker (``complex-steering``'s ``track``, the action angles turned by the
frame's heading) exactly as the measurement's closed loop does, so ``evaluate --controller
state-mlp --model CLONE`` reproduces ``state_realizability --evaluate CLONE`` episode for episode.
Given no model it loads the shipped clone :data:`SHIPPED_CLONE` (share/herd_policy/models/, with
its card); a bare file name is looked up among the shipped models.
Registered in ``herd.controllers``; it runs in herd_sim's controller node like a rule
(``bringup --controller state-mlp --model CLONE``), planner field included (forwarded to the
tracker, whose roadmap then gives the milestones).
"""

from __future__ import annotations

import numpy as np

from herd_policy.expert import SnappedTargetRule
from herd_policy.model import resolve_model_path
from herd_policy.state_view import StateViewParams, state_vector
from herd_policy.steering_actions import target_of


SHIPPED_CLONE = "state-mlp-milestone-r12.pt"
"""The clone ``state-mlp`` loads when given none: 12 DAgger rounds in the milestone frame."""
SHIPPED_DQN = "state-dqn-filter.pt"
"""The policy ``state-dqn`` loads when given none: double DQN with that clone as prior (session 22)."""


class StateMLPController(SnappedTargetRule):
    """An MLP clone on the compact state behind the complex rule's tracker (see the module)."""

    name = "state-mlp"
    default_model: str = SHIPPED_CLONE

    @staticmethod
    def load(path):
        """(scores callable on state batches, frame) of a model file."""
        from herd_policy.state_realizability import load_student

        return load_student(path)

    def __init__(self, model: str | None = None, **rule_params):
        self.model_path = resolve_model_path(model or self.default_model)  # ModelError (a ValueError): not found
        self.net, frame = self.load(self.model_path)
        name = type(self).name
        super().__init__("complex-steering", frame=frame, **rule_params)
        self.name = name
        self.view = StateViewParams(frame=frame)
        self.last_state: np.ndarray | None = None

    def act(self, obs) -> np.ndarray:
        import torch

        checked = self.rule._ready(obs)  # None (mode invalid) for an unusable observation
        if checked is None:
            self.last_action = None
            return np.zeros(2)
        frame = self.frame_for(checked)
        x = state_vector(checked, frame, self.rule.space, self.actions, self.view)
        with torch.inference_mode():
            action = int(self.net(torch.from_numpy(x[None])).argmax(dim=1)[0])
        if self.last_action is not None and action != self.last_action:
            self.label_changes += 1
        self.decisions += 1
        self.last_action, self.last_state = action, x
        return self.rule.track(checked, target_of(action, checked.sheep_pos, self.actions, frame.heading))


class StateDQNController(StateMLPController):
    """``state-dqn``: a policy file of ``state_dqn`` (Q + tau log pi0 of its clone prior, greedy),
    acting exactly as :class:`StateMLPController` does with a clone; by default the shipped
    :data:`SHIPPED_DQN`, the project's best learned shepherd (docs/results/state_dqn.md)."""

    name = "state-dqn"
    default_model = SHIPPED_DQN

    @staticmethod
    def load(path):
        from herd_policy.state_dqn import load_policy

        return load_policy(path)
