"""A rule-based controller restricted to the DQN's action space: the expert of demonstrations.

:class:`SnappedRule` asks a rule controller (found by name, ``herd_sim.controllers``) for its
force, takes the nearest of the 8 action directions (``herd_policy.actions``) and applies that
action exactly as the DQN would (fixed magnitude, clipped Gaussian angle noise). The DQN has no
"stand still" action, so the snapped rule always pushes at full force: how well it still herds
measures how much of the rule survives the paper's action space, and its decisions are the
demonstrations that ``herd_policy.demos`` records for pre-training.

:class:`SnappedTargetRule` (``snapped-target-complex``, ``snapped-target-complex-group``) is the
teacher of the steering-point actions (``herd_policy.steering_actions``, issue 22): the rule's
steering target snapped to the nearest action point, executed by the rule's own tracker;
``snapped-target-complex-milestone`` measures the action angles from the roadmap milestone's
direction instead of the world's x axis (``herd_policy.state_view``, the milestone frame).
"""

from __future__ import annotations

import numpy as np

from herd_policy import steering_actions
from herd_policy.actions import DIRECTIONS, ActionParams, action_to_force
from herd_sim.controllers import make_controller


def nearest_action(force: np.ndarray) -> np.ndarray:
    """Index ``(B,)`` of the action direction nearest to each force ``(B, 2)`` (0 for a zero force)."""
    f = np.asarray(force, dtype=np.float64).reshape(-1, 2)
    return np.argmax(f @ DIRECTIONS.T, axis=1)


class _ForwardsPlannerField:
    """``herd_sim.planning.PlannerFieldUser``, forwarded to the wrapped ``self.rule``."""

    @property
    def needs_planner_field(self) -> bool:
        return bool(getattr(self.rule, "needs_planner_field", False))

    def use_planner_field(self, field, world) -> str:
        return self.rule.use_planner_field(field, world) if hasattr(self.rule, "use_planner_field") else ""


class SnappedRule(_ForwardsPlannerField):
    """``herd_sim.control.Controller``: a rule's force snapped to the nearest action direction."""

    def __init__(self, rule: str = "complex", actions: ActionParams | None = None, **rule_params):
        self.rule = make_controller(rule, **rule_params)
        self.name = f"snapped-{rule}"
        self.actions = actions or ActionParams()
        self.last_action: int | None = None

    @property
    def subgoal(self):
        return self.rule.subgoal

    def reset(self, world, cfg, seed: int) -> None:
        self.rule.reset(world, cfg, seed)
        self.rng = np.random.default_rng(np.random.SeedSequence([int(seed), 23]))
        self.last_action = None

    def rule_action(self, obs) -> int:
        """The action index nearest to the rule's force for ``obs`` (no noise drawn)."""
        self.last_action = int(nearest_action(self.rule.act(obs))[0])
        return self.last_action

    def act(self, obs) -> np.ndarray:
        """The force of :meth:`rule_action`, with the action noise, as the DQN applies it."""
        return action_to_force(np.array([self.rule_action(obs)]), self.rng, self.actions)[0]


def snapped_simple(**rule_params) -> SnappedRule:
    """Registry factory ``snapped-simple``: the simple rule in the DQN's action space."""
    return SnappedRule("simple", **rule_params)


def snapped_complex(**rule_params) -> SnappedRule:
    """Registry factory ``snapped-complex``: the complex rule in the DQN's action space (the
    demonstrator of the ``filter-dqfd`` regime)."""
    return SnappedRule("complex", **rule_params)


class SnappedTargetRule(_ForwardsPlannerField):
    """``herd_sim.control.Controller``: the teacher of steering-point actions (issue 22).

    Each decision the rule (``complex-steering``, found by name: the complex rule with
    ``steering_target`` and ``track``) plans its steering target; the target is snapped to the
    nearest steering-point action (``herd_policy.steering_actions``, default 16 world angles x
    rings at the flock radius + 2.5 / 6 / 12 / 20 px) and that action's point is executed by the
    rule's own tracker: safe zone, pull-free, roadmap routing, arrive law, exactly as the rule
    executes its own target. ``last_action`` is the label (None before the first decision or
    after an unusable observation, which gets zero force); ``decisions`` and ``label_changes``
    count this episode's labelled decisions and those whose label differs from the previous one.

    ``anchor``: the sheep whose circle the rings are about: ``flock`` (all sheep: the circle the
    default view draws) or ``group`` (the group the rule pushes this decision, its grouping being
    a function of the observation: in collect mode a sub-group of a split flock).

    ``frame``: ``world`` (angles from the world's +x) or ``milestone`` (from the direction of the
    rule's roadmap milestone M1 seen from the anchor's centre: ``herd_policy.state_view.frame_of``
    on the rule's own roadmap and milestone distance; :meth:`heading_of`).
    """

    ANCHORS = ("flock", "group")

    def __init__(self, rule: str = "complex-steering", actions=None, anchor: str = "flock", frame: str = "world",
                 **rule_params):
        from herd_policy.state_view import FRAMES

        if anchor not in self.ANCHORS:
            raise ValueError(f"anchor must be one of {self.ANCHORS}, got {anchor!r}")
        if frame not in FRAMES:
            raise ValueError(f"frame must be one of {FRAMES}, got {frame!r}")
        self.anchor = anchor
        self.frame = frame
        self.rule = make_controller(rule, **rule_params)
        if not (callable(getattr(self.rule, "steering_target", None)) and callable(getattr(self.rule, "track", None))):
            raise ValueError(f"controller {rule!r} has no steering_target(obs) and track(obs, target)")
        if isinstance(actions, dict):
            actions = steering_actions.SteeringActionParams(**actions)
        self.actions = actions or steering_actions.SteeringActionParams()
        self.name = (f"snapped-target-{rule.removesuffix('-steering')}" + ("-group" if anchor == "group" else "")
                     + ("-milestone" if frame == "milestone" else ""))
        self.last_action: int | None = None
        self.anchor_sheep: np.ndarray | None = None
        self._frame: tuple | None = None  # (observation, its Frame): one roadmap query a decision
        self.decisions = 0
        self.label_changes = 0

    @property
    def subgoal(self):
        return self.rule.subgoal

    @property
    def mode_counts(self):
        return self.rule.mode_counts

    @property
    def stop_turns(self) -> int:
        return int(getattr(self.rule, "stop_turns", 0))

    def warm_up(self) -> None:
        """The rule's start-up work (herd_sim.control's optional hook: its compiled kernels)."""
        self.rule.warm_up()

    def reset(self, world, cfg, seed: int) -> None:
        self.rule.reset(world, cfg, seed)
        self.last_action = None
        self.anchor_sheep = None
        self._frame = None
        self.decisions = 0
        self.label_changes = 0

    def rule_action(self, obs) -> int | None:
        """The steering-point action nearest to the rule's target for ``obs`` (advances the rule's
        memory); None for an unusable observation."""
        target = self.rule.steering_target(obs)
        if target is None:
            self.last_action = None
            return None
        self.anchor_sheep = self.anchor_of(obs)
        action = steering_actions.nearest_action(target, self.anchor_sheep, self.actions, self.heading_of(obs))
        if self.last_action is not None and action != self.last_action:
            self.label_changes += 1
        self.decisions += 1
        self.last_action = action
        return action

    def anchor_of(self, obs) -> np.ndarray:
        """The anchor sheep ``(M, 2)`` for ``obs``: all of them, or the group of the rule's last
        plan (``anchor: group``; plan first, e.g. by :meth:`rule_action`)."""
        sheep = np.asarray(obs.sheep_pos, dtype=np.float64).reshape(-1, 2)
        return sheep if self.anchor == "flock" else sheep[self.rule.group.members]

    def frame_for(self, obs):
        """The ``herd_policy.state_view.Frame`` of ``obs`` in this teacher's frame: the anchor's
        circle, the heading and the milestones (from the rule's roadmap and milestone distance).
        Kept for the observation object it was made for, so that labelling, tracking and the
        student's state of one decision share one roadmap query."""
        if self._frame is not None and self._frame[0] is obs:
            return self._frame[1]
        from herd_policy.state_view import frame_of

        frame = frame_of(self.anchor_of(obs), obs.goal, self.rule.roadmap, self.rule.params.milestone_distance,
                         self.frame)
        self._frame = (obs, frame)
        return frame

    def heading_of(self, obs) -> float | None:
        """The frame's heading (rad) for ``obs``: None in the world frame; in the milestone frame
        the direction of M1 from the anchor's centre (0 when M1 is there)."""
        return None if self.frame == "world" else self.frame_for(obs).heading

    def track(self, obs, action: int) -> np.ndarray:
        """The force of steering-point ``action`` for ``obs`` (the rule's tracker), the rings
        about :meth:`anchor_of` ``obs``, the angles in the frame of :meth:`heading_of`."""
        return self.rule.track(obs, steering_actions.target_of(int(action), self.anchor_of(obs), self.actions,
                                                               self.heading_of(obs)))

    def act(self, obs) -> np.ndarray:
        action = self.rule_action(obs)
        return np.zeros(2) if action is None else self.track(obs, action)


def snapped_target_complex(**params) -> SnappedTargetRule:
    """Registry factory ``snapped-target-complex``: the complex rule's steering target snapped to
    the 64 steering-point actions, executed through its tracker (the teacher of issue 22)."""
    return SnappedTargetRule("complex-steering", **params)


def snapped_target_complex_milestone(**params) -> SnappedTargetRule:
    """Registry factory ``snapped-target-complex-milestone``: as ``snapped-target-complex`` with
    the action angles measured from the roadmap milestone's direction (the milestone frame)."""
    return SnappedTargetRule("complex-steering", frame="milestone", **params)


def snapped_target_complex_group(**params) -> SnappedTargetRule:
    """Registry factory ``snapped-target-complex-group``: as ``snapped-target-complex`` with the
    rings about the group the rule pushes (a sub-group of a split flock when collecting)."""
    return SnappedTargetRule("complex-steering", anchor="group", **params)
