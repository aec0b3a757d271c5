"""The complex rule split at its plan: a steering target in, a force out (issue 22, arm 2).

A steering-point policy (a learned one chooses where to stand relative to the flock)
needs the low-level half of the complex rule to turn its chosen point into a force: approach
round the flock's safe zone, pull the waypoint out of obstacles, route along the roadmap when
the straight line is blocked, and the ``arrive`` law over the decision period.
:class:`ComplexSteering` is that half, reusing :class:`~herd_baselines.complex_rule.ComplexRule`
(nothing is re-implemented here):

- :meth:`ComplexSteering.track` ``(obs, target) -> force``: the plan the complex rule would make
  this decision (the safe zone about the group it pushes: centre C, radius ``R + safe_margin``,
  inner radius ``exact R + 2``) with ``target`` in place of the rule's steering point, executed
  by ``RuleController._execute``. A target inside an obstacle is first pulled towards C until
  free, as the rule pulls its own steering point (a free target is unchanged). For the rule's own
  target of a ``drive`` or ``collect`` decision the force is exactly the rule's (tested); a
  ``stop_turn`` plan shrinks its zone by 0.1 % (its front point lies on the safe circle), which
  ``track`` does not copy.
- :meth:`ComplexSteering.steering_target` ``(obs) -> target | None``: the rule's plan only (its
  memory advances: stop-turn state, last push direction), no force; None for an unusable
  observation.
- ``act`` is the complex rule's, unchanged, so the object is a ``herd_sim.control.Controller``
  that herds exactly as ``complex``. Registered as ``complex-steering`` (``herd.controllers``).

``track`` keeps no memory of its own: the group it avoids is the one the rule's
``herding_target`` picks for this observation (its only side effect is the rule's fallback
push direction, which is the same value a plan of this observation stores).
"""

from __future__ import annotations

import numpy as np

from herd_baselines.base import Plan, log
from herd_baselines.complex_rule import ComplexRule
from herd_sim.control import Observation


class ComplexSteering(ComplexRule):
    """The complex rule with its execution exposed as a tracker (see the module docstring)."""

    name = "complex-steering"

    def steering_target(self, obs: Observation) -> np.ndarray | None:
        """The complex rule's steering target ``(2,)`` px for ``obs`` (its plan, not executed);
        None (and mode ``invalid``) for an unusable observation. Also sets ``target``, ``mode``."""
        checked = self._ready(obs)
        if checked is None:
            return None
        plan = self.plan(checked)
        self.target = np.asarray(plan.target, dtype=np.float64).copy()
        self.mode = plan.mode
        self.mode_counts[plan.mode] += 1
        return self.target.copy()

    def safe_zone(self, obs: Observation) -> tuple[np.ndarray, float, float]:
        """``(centre (2,), radius, inner_radius)`` px of the zone :meth:`track` goes round: the
        group the rule pushes for ``obs`` (a checked observation), ``R + safe_margin`` (0 without
        the safe zone) and the exact group radius + 2."""
        group = self.herding_target(obs)[0]
        p = self.params
        radius = group.radius + p.safe_margin if p.safe_zone else 0.0
        return group.centre.copy(), float(radius), float(group.exact_radius + 2.0)

    def track(self, obs: Observation, target) -> np.ndarray:
        """Force ``(2,)`` that steers towards ``target (2,)`` px as the complex rule steers towards
        its own steering point (zero force for an unusable observation or a non-finite target)."""
        checked = self._ready(obs)
        target = np.asarray(target, dtype=np.float64).reshape(2)
        if checked is None or not np.all(np.isfinite(target)):
            self._subgoal = None
            return np.zeros(2)
        centre, radius, inner = self.safe_zone(checked)
        target = self.space.pull_free(target, centre, self.params.edge_clearance)
        plan = Plan(target, "track", avoid_centre=centre if self.params.safe_zone else None,
                    avoid_radius=radius, inner_radius=inner)
        return self._execute(checked, plan)

    def _ready(self, obs: Observation) -> Observation | None:
        """The checked observation (None + mode ``invalid`` when unusable); resets on an open
        world first when called before ``reset`` (as ``act`` does)."""
        checked = self._checked(obs)
        if checked is None:
            self.mode = "invalid"
            self.mode_counts["invalid"] += 1
            return None
        if self.space is None:
            from herd_sim.world import World

            log.warning("%s: called before reset(); assuming an open %s x %s world",
                        self.name, self.cfg.world.size, self.cfg.world.size)
            self.reset(World(self.cfg.world.size, self.cfg.world.size, (), checked.goal, checked.goal_radius),
                       self.cfg, 0)
        return checked
