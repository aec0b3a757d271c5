"""The complex rule (FACTS.md): the simple rule's targets plus

(a) **safe-zone approach**: whenever the straight line to the target would cross the circle of
    radius ``R + safe_margin`` about C, the shepherd travels along that circle's tangent (and
    then round the circle) instead of running through the flock;
(b) **stop-turn**: when the group's mean velocity Vg is more than ``stop_turn_angle_deg`` off
    the desired push direction (towards M1, or towards the largest group when collecting), the
    group is compact (R <= ``stop_turn_max_radius``) and actually moving (|Vg| >
    ``stop_turn_min_speed``), the shepherd goes to ``C + unit(Vg)(R + safe_margin)``, in front
    of the flock, to stop it. The stop-turn ends when the flock has (nearly) stopped
    (|Vg| < ``stop_turn_release_speed``), already heads within the angle, breaks up, or after
    ``stop_turn_max_decisions``; then, for ``stop_turn_cooldown`` decisions, normal steering
    from the new side. While it lasts, the front point follows the current Vg (the stored
    direction of the trigger once the flock is slow). The counter ``stop_turns`` proves it fires
    (the group's public code silences it in single-shepherd mode; this one does not).
    ``stop_turn_memory`` false makes it memoryless: stopping at exactly the decisions whose
    trigger test holds, towards the current velocity (a teacher variant for issue 22).
(c) optional: **swings** of the steering point by +-``swing_angle_deg`` about C, alternating
    every ``swing_period`` decisions; **preventive turn**: within ``preventive_distance`` of
    M1, the push aims at a point sliding from M1 towards M2, turning the flock before the corner.
"""

from __future__ import annotations

import numpy as np

from herd_sim.control import Observation
from herd_baselines.base import Plan
from herd_baselines.params import ComplexRuleParams
from herd_baselines.simple_rule import SimpleRule
from herd_baselines.steering import angle_between, rotate, unit


class ComplexRule(SimpleRule):
    """The complex-rule shepherd; parameters :class:`~herd_baselines.params.ComplexRuleParams`."""

    name = "complex"
    Params = ComplexRuleParams

    def _reset_memory(self) -> None:
        super()._reset_memory()
        self.stop_turns = 0
        self._stopping = False
        self._stop_dir = np.zeros(2)
        self._stop_age = 0
        self._cooldown = 0
        self._swing_clock = 0

    def _update_stop_turn(self, speed: float, off: float, radius: float, velocity: np.ndarray) -> None:
        p = self.params
        if not p.stop_turn_memory:
            was = self._stopping
            self._stopping = bool(p.stop_turn and radius <= p.stop_turn_max_radius and speed > p.stop_turn_min_speed
                                  and off > p.stop_turn_angle_deg)
            if self._stopping:
                self._stop_dir = unit(velocity)
                self.stop_turns += not was
            return
        if self._stopping:
            self._stop_age += 1
            if (speed < p.stop_turn_release_speed or off <= p.stop_turn_angle_deg
                    or radius > p.stop_turn_max_radius or self._stop_age >= p.stop_turn_max_decisions):
                self._stopping = False
                self._cooldown = p.stop_turn_cooldown
            return
        if self._cooldown > 0:
            self._cooldown -= 1
            return
        if (p.stop_turn and radius <= p.stop_turn_max_radius and speed > p.stop_turn_min_speed
                and off > p.stop_turn_angle_deg):
            self._stopping = True
            self._stop_dir = unit(velocity)
            self._stop_age = 0
            self.stop_turns += 1

    def plan(self, obs: Observation) -> Plan:
        p = self.params
        group, direction, m1, m2, mode = self.herding_target(obs)
        if p.preventive_turn and mode == "drive":
            to_m1 = float(np.hypot(*(m1 - group.centre)))
            if to_m1 < p.preventive_distance and np.hypot(*(m2 - m1)) > 1.0:
                lam = 1.0 - to_m1 / max(p.preventive_distance, 1e-9)
                direction = unit(m1 + lam * (m2 - m1) - group.centre, direction)
        self.group, self.direction, self.milestone, self.milestone2 = group, direction, m1, m2

        velocity = group.velocity
        speed = float(np.hypot(*velocity))
        self._update_stop_turn(speed, angle_between(velocity, direction), group.radius, velocity)
        safe_radius = group.radius + p.safe_margin if p.safe_zone else 0.0
        if self._stopping:
            front = unit(velocity, self._stop_dir) if speed > p.stop_turn_release_speed else self._stop_dir
            target = group.centre + front * (group.radius + p.safe_margin)
            target = self.space.pull_free(target, group.centre, p.edge_clearance)
            # The front point lies on the safe circle: approach round it, never through the flock.
            return Plan(target, "stop_turn", avoid_centre=group.centre, avoid_radius=0.999 * safe_radius,
                        inner_radius=group.exact_radius + 2.0)
        if p.swing:
            side = 1.0 if (self._swing_clock // p.swing_period) % 2 == 0 else -1.0
            self._swing_clock += 1
            direction = rotate(direction, side * np.radians(p.swing_angle_deg))
        target = self.steering_point(group, direction)
        return Plan(target, mode, avoid_centre=group.centre if p.safe_zone else None, avoid_radius=safe_radius,
                    inner_radius=group.exact_radius + 2.0)
