"""Parameters of the rule-based controllers: frozen dataclasses, validated, loadable from YAML.

Units: lengths in world px (1 m = 5 px), speeds in px/s, angles in degrees, durations in
shepherd decisions (one decision = ``frame_skip`` simulation steps = 0.25 s by default).

FACTS.md states the rules' constants without units (``R >= 2``, ``R + 2.5``, ``R <= 6``, "5 m"
for the milestones). The group's simulator works in metres (view range 5 m, goal radius 5 m),
so every one of them is read as metres and converted once here with 5 px/m:
``min_radius`` 2 m = 10 px, ``safe_margin`` 2.5 m = 12.5 px, ``stop_turn_max_radius`` 6 m = 30 px,
``milestone_distance`` 5 m = 25 px. (In px they would be meaningless here: three relaxed sheep
already span a circle of radius ~7 px, and a 2.5 px safety margin would run the shepherd through
the sheep.)

Every dataclass validates itself in ``__post_init__``; an invalid value raises ``ValueError``
naming the key and its allowed range. ``herd_sim.controllers.load_params`` reads them from a
YAML file and rejects unknown keys.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any



def check_number(name: str, value: Any, low: float | None = None, high: float | None = None,
                 low_open: bool = False, integer: bool = False) -> None:
    """Raise ``ValueError`` naming ``name`` unless ``value`` is a finite number in range."""
    ok_type = isinstance(value, int) if integer else isinstance(value, (int, float))
    if isinstance(value, bool) or not ok_type or not math.isfinite(value):
        kind = "an integer" if integer else "a finite number"
        raise ValueError(f"{name} must be {kind}, got {value!r}")
    lo_txt = "-inf" if low is None else f"{low}"
    hi_txt = "inf" if high is None else f"{high}"
    rng = f"{'(' if low_open else '['}{lo_txt}, {hi_txt}]"
    if low is not None and (value < low or (low_open and value == low)):
        raise ValueError(f"{name} = {value!r} is out of range: allowed {rng}")
    if high is not None and value > high:
        raise ValueError(f"{name} = {value!r} is out of range: allowed {rng}")


def check_bool(name: str, value: Any) -> None:
    if not isinstance(value, bool):
        raise ValueError(f"{name} must be true or false, got {value!r}")


def check_choice(name: str, value: Any, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{name} = {value!r} is not allowed: choose one of {', '.join(choices)}")


def _resolve_milestone_distance(params) -> None:
    """A rule's unset ``milestone_distance`` is the planner's: one value for the planner node's
    field and every rule (its home is herd_planner's PlannerParams / planner.yaml)."""
    if params.milestone_distance is None:
        from herd_planner.params import PlannerParams

        object.__setattr__(params, "milestone_distance", PlannerParams().milestone_distance)


STEERING_LAWS = ("arrive", "direct")


@dataclass(frozen=True)
class NavigationParams:
    """How every rule controller moves its shepherd and finds its way around obstacles."""

    steering: str = "arrive"
    """``arrive``: the force that moves the shepherd ``arrive_gain`` of the way to its target
    within one decision (exact for the simulator's damped point mass, clipped to max force), so it
    stops at the target; ``direct``: the paper's ``max_force * unit(target - p)``, which at the
    5-step action hold overshoots a fixed target by ~8 px and oscillates around it."""
    arrive_gain: float = 0.85
    """Fraction (0, 1] of the remaining distance to cover per decision with ``arrive``."""
    roadmap: str = "planner"
    """Where the milestones M1/M2 come from: ``planner`` = herd_planner's OMPL PRM and geodesic
    field (the paper's roadmap), ``lattice`` = this package's lattice roadmap (navigation.py).
    The shepherd's own routing always uses the lattice roadmap."""
    roadmap_spacing: float = 5.0
    """px between the nodes of the lattice roadmap (navigation.py)."""
    node_clearance: float = 2.0
    """px: a roadmap node needs this much free space around it."""
    edge_clearance: float = 1.5
    """px: free space along roadmap edges and along straight shepherd moves."""
    preferred_clearance: float = 8.0
    """px: roadmap edges closer than this to an obstacle cost up to ``clearance_cost`` x more, so
    flock paths keep away from corners."""
    clearance_cost: float = 1.0
    """Extra relative edge cost at zero clearance (0 = shortest paths)."""

    def __post_init__(self) -> None:
        check_choice("steering", self.steering, STEERING_LAWS)
        check_choice("roadmap", self.roadmap, ("planner", "lattice"))
        check_number("arrive_gain", self.arrive_gain, 0.0, 1.0, low_open=True)
        check_number("roadmap_spacing", self.roadmap_spacing, 1.0, 50.0)
        check_number("node_clearance", self.node_clearance, 0.0, 20.0)
        check_number("edge_clearance", self.edge_clearance, 0.0, 20.0)
        check_number("preferred_clearance", self.preferred_clearance, 0.0, 100.0)
        check_number("clearance_cost", self.clearance_cost, 0.0, 100.0)


@dataclass(frozen=True)
class SimpleRuleParams(NavigationParams):
    """The simple rule (FACTS.md): push from ``C + R unit(C - M1)``; collect separated groups."""

    link_radius: float = 0.0
    """px: sheep closer than this are linked into one group; 0 = the sheep view radius of the
    SimConfig passed to ``reset`` (25 px by default)."""
    min_radius: float = 10.0
    """px: floor of the group radius R (FACTS ``R >= 2``, read as 2 m)."""
    milestone_distance: float | None = None
    """px: M1 is the first roadmap path node farther than this from C; M2 the next node farther
    than this beyond M1. None: the planner's (``herd_planner.params.PlannerParams``, 25 px = 5 m)."""
    collect: bool = True
    """With several groups, push the group nearest the shepherd to the largest group's centre."""
    line_of_sight: bool = True
    """Link two sheep only when the segment between them is free (a wall splits a group)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_number("link_radius", self.link_radius, 0.0, 250.0)
        check_number("min_radius", self.min_radius, 0.0, 100.0)
        _resolve_milestone_distance(self)
        check_number("milestone_distance", self.milestone_distance, 1.0, 250.0)
        check_bool("collect", self.collect)
        check_bool("line_of_sight", self.line_of_sight)


@dataclass(frozen=True)
class ComplexRuleParams(SimpleRuleParams):
    """The complex rule: the simple rule plus safe-zone approach, stop-turn, optional swings."""

    safe_zone: bool = True
    """Travel around the flock (along tangents of the circle of radius R + safe_margin) when the
    straight line to the target would cross it."""
    safe_margin: float = 12.5
    """px added to R for the safe zone and for the stop-turn point (FACTS 2.5, read as 2.5 m)."""
    safe_step_deg: float = 45.0
    """deg: how far around the safe circle one waypoint leads when the shepherd is on it."""
    stop_turn: bool = True
    """Stop a flock that runs the wrong way by going in front of it (FACTS (b))."""
    stop_turn_angle_deg: float = 45.0
    """deg: trigger when the flock's mean velocity is more than this off the push direction."""
    stop_turn_max_radius: float = 30.0
    """px: only for compact groups, R <= this (FACTS 6, read as 6 m)."""
    stop_turn_min_speed: float = 3.0
    """px/s: the flock counts as heading somewhere only above this mean speed (max 12.5)."""
    stop_turn_release_speed: float = 1.5
    """px/s: the stop-turn ends once the flock's mean speed falls below this (stopped)."""
    stop_turn_max_decisions: int = 40
    """Longest stop-turn in decisions (10 s), then normal steering resumes."""
    stop_turn_cooldown: int = 8
    """Decisions after a stop-turn during which none starts (steer from the new side first)."""
    stop_turn_memory: bool = True
    """False: a memoryless stop-turn, decided afresh at every decision from what it sees (the
    trigger's test: compact, faster than ``stop_turn_min_speed``, more than the angle off), with
    no duration, release, cooldown or stored direction (a teacher a view can explain, issue 22)."""
    swing: bool = False
    """Optional (c): swing the steering point by +-swing_angle_deg about C."""
    swing_angle_deg: float = 60.0
    swing_period: int = 8
    """Decisions on each side of a swing."""
    preventive_turn: bool = False
    """Optional (c): close to M1, already aim part-way at M2 (turn the flock before the corner)."""
    preventive_distance: float = 40.0
    """px: start blending the push direction towards M2 when C is this close to M1."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_bool("safe_zone", self.safe_zone)
        check_number("safe_margin", self.safe_margin, 0.0, 100.0)
        check_number("safe_step_deg", self.safe_step_deg, 5.0, 90.0)
        check_bool("stop_turn", self.stop_turn)
        check_bool("stop_turn_memory", self.stop_turn_memory)
        check_number("stop_turn_angle_deg", self.stop_turn_angle_deg, 0.0, 180.0)
        check_number("stop_turn_max_radius", self.stop_turn_max_radius, 0.0, 250.0)
        check_number("stop_turn_min_speed", self.stop_turn_min_speed, 0.0, 100.0)
        check_number("stop_turn_release_speed", self.stop_turn_release_speed, 0.0, 100.0)
        check_number("stop_turn_max_decisions", self.stop_turn_max_decisions, 1, 10000, integer=True)
        check_number("stop_turn_cooldown", self.stop_turn_cooldown, 0, 10000, integer=True)
        check_bool("swing", self.swing)
        check_number("swing_angle_deg", self.swing_angle_deg, 0.0, 90.0)
        check_number("swing_period", self.swing_period, 1, 10000, integer=True)
        check_bool("preventive_turn", self.preventive_turn)
        check_number("preventive_distance", self.preventive_distance, 0.0, 250.0)


@dataclass(frozen=True)
class StrombomParams(NavigationParams):
    """Strombom et al. 2014 driving/collecting shepherd, its published defaults in our units.

    Published defaults (Strombom units): r_s 65, r_a 2, rho_a 2, c 1.05, rho_s 1, h 0.5, e 0.3,
    delta 1, delta_s 1.5. Only r_a, e and delta_s / delta describe the shepherd; r_s, rho_a, c,
    rho_s, h and delta are the agents' model, which here is the simulator's boids (fear radius
    25 px), so they have no counterpart. The published ratio r_s / r_a = 32.5 cannot be kept
    (here fear radius / rest spacing = 2.5), so lengths about the flock's own geometry scale with
    the agent spacing (r_a = 2 -> 10 px) and the shepherd's distance to the agents scales with the
    detection range (3 r_a / r_s = 6 / 65 -> 2.3 px of the 25 px fear radius; the literal
    3 r_a = 30 px would freeze the shepherd where no sheep feels it). Speed: delta_s / delta =
    1.5 x the sheep speed cap. See strombom.py.
    """

    r_a: float = 10.0
    """px: agent interaction distance, mapped to the boids' rest spacing (10-13 px); gives the
    drive offset r_a sqrt(N), the collect offset r_a and the flock-spread threshold
    f(N) = r_a N^(2/3)."""
    standstill_distance: float = 2.3
    """px: the shepherd stands still this close to any sheep. Published 3 r_a = 6, i.e. 6/65 of
    the agents' shepherd-detection range r_s; scaled to the 25 px fear radius: 2.3 px."""
    speed_ratio: float = 1.5
    """delta_s / delta: shepherd speed as a multiple of the sheep speed cap (published 1.5)."""
    noise: float = 0.3
    """e: weight of a random unit vector added to the shepherd's heading (published 0.3)."""
    use_milestones: bool = False
    """Drive towards the roadmap milestone M1 instead of straight at the goal (not in the
    original, which has no obstacles); the shepherd itself always routes around obstacles."""
    milestone_distance: float | None = None
    """px, as for the rules (only with use_milestones); None: the planner's."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_number("r_a", self.r_a, 0.0, 100.0, low_open=True)
        check_number("standstill_distance", self.standstill_distance, 0.0, 250.0)
        check_number("speed_ratio", self.speed_ratio, 0.0, 100.0, low_open=True)
        check_number("noise", self.noise, 0.0, 10.0)
        check_bool("use_milestones", self.use_milestones)
        _resolve_milestone_distance(self)
        check_number("milestone_distance", self.milestone_distance, 1.0, 250.0)
