"""Steering-point actions executed as forces: one complex-rule tracker per environment.

A steering-point action (``herd_policy.steering_actions``: a point on a ring about the flock
circle the view draws) says where the shepherd should stand; :class:`SteeringExecutor` turns it
into the force of this decision with the complex rule's own tracker (the controller
``complex-steering``'s ``track(obs, target)``: safe zone round the flock, the point
pulled out of obstacles, roadmap routing, the ``arrive`` law), found by name through
``herd_sim.controllers``. So a learned steering policy and its teacher
(``herd_policy.expert.SnappedTargetRule``) execute a chosen point identically, and the policy
node still publishes forces.

The training environment (``HerdVecEnv`` with ``EnvConfig.action_space = "steering"``) and the
deployed DQN controller both execute through this class; each environment's tracker is reset on
its episode's world (its roadmap for routing) like any rule controller.
"""

from __future__ import annotations

import numpy as np

from herd_policy.steering_actions import SteeringActionParams, target_of
from herd_sim.controllers import make_controller

TRACKER = "complex-steering"
"""The controller whose ``track(obs, target)`` executes the points (its default parameters)."""

PLAN_ONLY_PREFIX = "stop_turn"
"""Teacher parameters that only change the rule's plan, never how ``track`` executes a point
(the stop-turn settings: ``track`` builds its own plan). A teacher with any other parameter
executes its points differently from the default tracker, so its labels are not what the
learner's actions would do."""


def check_plan_only(params: dict, where: str) -> None:
    """ValueError naming the parameters of ``params`` that the tracker would use."""
    other = sorted(k for k in params if not str(k).startswith(PLAN_ONLY_PREFIX))
    if other:
        raise ValueError(f"{where}: {other} change how the tracker executes a point; a steering-point teacher may "
                         f"only set the plan's {PLAN_ONLY_PREFIX}* parameters (the learner's points are executed "
                         f"by the default {TRACKER} tracker)")


class SteeringExecutor:
    """``n`` trackers; :meth:`forces` maps actions of ``n`` observations to forces ``(n, 2)``."""

    def __init__(self, n: int, params: SteeringActionParams | None = None, tracker: str = TRACKER):
        if not isinstance(n, int) or n < 1:
            raise ValueError(f"n must be a positive integer, got {n!r}")
        self.params = params or SteeringActionParams()
        self.trackers = [make_controller(tracker) for _ in range(n)]
        if not callable(getattr(self.trackers[0], "track", None)):
            raise ValueError(f"controller {tracker!r} has no track(obs, target)")
        self.targets = np.full((n, 2), np.nan)
        """The last point each environment was steered to (px; NaN before the first)."""

    @property
    def n_actions(self) -> int:
        return self.params.n_actions

    def reset(self, i: int, world, cfg, seed: int) -> None:
        """Start environment ``i``'s tracker on an episode (its world, config and seed)."""
        self.trackers[i].reset(world, cfg, seed)
        self.targets[i] = np.nan

    def force(self, i: int, obs, action: int) -> np.ndarray:
        """The force ``(2,)`` of steering-point ``action`` for environment ``i``'s observation."""
        target = target_of(int(action), np.asarray(obs.sheep_pos, dtype=np.float64), self.params)
        self.targets[i] = target
        return np.asarray(self.trackers[i].track(obs, target), dtype=np.float64)

    def forces(self, observations, actions, envs=None) -> np.ndarray:
        """Forces ``(B, 2)`` of ``actions (B,)`` for ``observations`` (one per environment of
        ``envs``, default all, in order)."""
        actions = np.asarray(actions)
        self.params.split(actions)  # validates the range
        envs = range(len(self.trackers)) if envs is None else envs
        return np.stack([self.force(int(i), o, int(a)) for i, o, a in zip(envs, observations, actions)])

    # the node stack hands a rule the planner node's field for its roadmap routing
    def use_planner_field(self, i: int, field, world) -> str:
        t = self.trackers[i]
        return t.use_planner_field(field, world) if hasattr(t, "use_planner_field") else ""
