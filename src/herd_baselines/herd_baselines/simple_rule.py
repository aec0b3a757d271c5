"""The simple rule (FACTS.md, "Rule-based baselines").

Per decision, with the sheep grouped into connected groups (linked within the view radius) and
each group summarised by its smallest enclosing circle (C, R >= min_radius):

- **drive** (one group): M1 = the first roadmap node more than ``milestone_distance`` from C on
  the path C -> goal (the goal when none); steering point ``S = C + R unit(C - M1)``, on the
  circle opposite the milestone;
- **collect** (several groups): the group nearest the shepherd, other than the largest one, is
  pushed towards the largest group's centre (M1 on the path between the two centres), with the
  same steering point formula. Ties for largest go to the group farthest from the shepherd.

The shepherd goes straight to S, or along the roadmap when the straight line hits an obstacle.
It makes no effort to go around the flock: arriving from the wrong side it runs through it.
A steering point inside an obstacle or a wall is pulled towards C until free.
"""

from __future__ import annotations

import numpy as np

from herd_sim.control import Observation
from herd_baselines.base import Plan, RuleController
from herd_baselines.grouping import Group, find_groups, largest_group, nearest_group
from herd_baselines.navigation import milestones_on_path
from herd_baselines.params import SimpleRuleParams
from herd_baselines.steering import unit


class SimpleRule(RuleController):
    """The simple-rule shepherd; parameters :class:`~herd_baselines.params.SimpleRuleParams`."""

    name = "simple"
    Params = SimpleRuleParams

    def _reset_memory(self) -> None:
        self._last_direction: np.ndarray | None = None
        self.group: Group | None = None
        self.direction = np.zeros(2)
        self.milestone = np.zeros(2)
        self.milestone2 = np.zeros(2)

    def herding_target(self, obs: Observation) -> tuple[Group, np.ndarray, np.ndarray, np.ndarray, str]:
        """Group to push, push direction (unit), M1, M2 and mode ("drive" or "collect")."""
        p = self.params
        groups = find_groups(obs.sheep_pos, self.link_radius, p.min_radius, obs.sheep_vel,
                             space=self.space if p.line_of_sight else None)
        if len(groups) > 1 and p.collect:
            big = largest_group(groups, obs.shepherd_pos)
            group = nearest_group(groups, obs.shepherd_pos, exclude=big)
            aim, mode = big.centre, "collect"
        else:
            group = groups[0] if len(groups) == 1 else largest_group(groups, obs.shepherd_pos)
            aim, mode = obs.goal, "drive"
        if mode == "drive":
            m1, m2 = self.roadmap.milestones(group.centre, aim, p.milestone_distance)
        else:  # a moving target: a point-to-point path, no per-goal field
            path = self.roadmap.path(group.centre, aim)
            m1, m2 = (aim.copy(), aim.copy()) if path is None else milestones_on_path(path, p.milestone_distance)
        fallback = self._last_direction if self._last_direction is not None else unit(obs.goal - group.centre, np.array([1.0, 0.0]))
        direction = unit(m1 - group.centre, fallback) if np.hypot(*(m1 - group.centre)) > 1.0 else fallback
        self._last_direction = direction
        return group, direction, m1, m2, mode

    def steering_point(self, group: Group, direction: np.ndarray) -> np.ndarray:
        """``C - R direction`` (px), pulled towards C out of obstacles."""
        s = group.centre - group.radius * direction
        return self.space.pull_free(s, group.centre, self.params.edge_clearance)

    def plan(self, obs: Observation) -> Plan:
        group, direction, m1, m2, mode = self.herding_target(obs)
        self.group, self.direction, self.milestone, self.milestone2 = group, direction, m1, m2
        return Plan(self.steering_point(group, direction), mode)
