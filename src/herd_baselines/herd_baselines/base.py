"""What the three rule controllers share: parameters, observation checks, navigation, steering.

A subclass implements :meth:`RuleController.plan`, which turns a valid observation into a
:class:`Plan` (where the shepherd wants to be, optionally a circle it must not cross). The base
class then

1. checks the observation: no sheep, or a non-finite position (sheep, shepherd, goal) -> zero
   force and a ``logging`` warning, never an exception; non-finite velocities are zeroed (warning);
2. routes around the flock (the complex rule's safe zone, :func:`safe_zone_waypoint`);
3. goes straight when the segment to the target is free, else along the roadmap path
   (:class:`~herd_baselines.navigation.RoadmapQuery`), to the farthest path node in sight;
4. converts the waypoint into a force (:class:`~herd_baselines.steering.Steering`).

Implements the ``herd_sim.control.Controller`` protocol (``name``, ``reset``, ``act``,
``subgoal``) and ``herd_sim.planning.PlannerFieldUser``: in the node stack the milestones M1/M2
come from the planner node's field (when its parameters are herd_planner's planner.yaml ones, the
rule's own), the shepherd's point-to-point routing from the local lattice. Diagnostics: ``mode``
(what the last decision did) and ``mode_counts``.
"""

from __future__ import annotations

import dataclasses
import logging
from collections import Counter
from dataclasses import dataclass

import numpy as np

from herd_sim.control import Observation
from herd_sim.params import SimConfig
from herd_sim.world import World
from herd_baselines import group_kernel
from herd_baselines.navigation import PlannerRoadmap, RoadmapQuery, roadmap_for
from herd_baselines.params import NavigationParams
from herd_baselines.steering import Steering, unit
from herd_sim.worldmodel import free_space_of

log = logging.getLogger(__name__)


@dataclass
class Plan:
    """One decision's intent.

    target: ``(2,)`` px where the shepherd should go; hold: stand still instead;
    avoid_centre / avoid_radius: a disc (px) the straight route must not cross (safe zone);
    speed: average speed cap px/s (None = the shepherd's full speed); mode: a label.
    """

    target: np.ndarray
    mode: str
    hold: bool = False
    avoid_centre: np.ndarray | None = None
    avoid_radius: float = 0.0
    inner_radius: float = 0.0  # px: the flock disc a target inside the safe zone is reached around
    speed: float | None = None
    noise: np.ndarray | None = None  # (2,) added to the unit heading (Strombom's e term)


def _segment_hits_disc(p0: np.ndarray, p1: np.ndarray, centre: np.ndarray, radius: float) -> bool:
    """Whether the segment p0 -> p1 comes closer than ``radius`` to ``centre`` (all px)."""
    seg = p1 - p0
    L2 = float(np.dot(seg, seg))
    t = 0.0 if L2 < 1e-12 else float(np.clip(np.dot(centre - p0, seg) / L2, 0.0, 1.0))
    return float(np.hypot(*(p0 + t * seg - centre))) < radius


def safe_zone_waypoint(pos: np.ndarray, target: np.ndarray, centre: np.ndarray, radius: float,
                       inner_radius: float = 0.0, step_deg: float = 45.0, out: float = 1.1) -> np.ndarray:
    """Next point for going from ``pos`` to ``target`` without crossing the flock.

    The safe zone is the disc (``centre``, ``radius``). A target outside it is reached straight
    when the segment misses the disc, else via the tangent point on the side that turns towards
    the target (pushed out to ``out x radius``). A target inside it (the steering point on the
    flock's circle) is reached straight when the segment misses the flock itself (the disc of
    ``inner_radius``), else by first going round the safe circle to the target's side. On or
    inside the safe circle, the next point lies ``step_deg`` further round it, at
    ``out x radius``. All ``(2,)`` px.
    """
    if radius <= 0.0:
        return target
    tgt = target - centre
    r_t = float(np.hypot(*tgt))
    if r_t < radius:
        if not _segment_hits_disc(pos, target, centre, inner_radius):
            return target
    elif not _segment_hits_disc(pos, target, centre, radius):
        return target
    rel = pos - centre
    d = float(np.hypot(*rel))
    th_d = np.arctan2(rel[1], rel[0])
    th_t = np.arctan2(tgt[1], tgt[0])
    delta = (th_t - th_d + np.pi) % (2.0 * np.pi) - np.pi
    side = 1.0 if delta >= 0.0 else -1.0
    step = np.radians(step_deg)
    if d > out * radius:
        lead = float(np.arccos(radius / d))  # the tangent point
        if r_t < radius:
            lead = min(lead, abs(delta))
    else:
        lead = min(step, abs(delta))
    a = th_d + side * lead
    return centre + out * radius * np.array([np.cos(a), np.sin(a)])


class RuleController:
    """Base of the rule controllers (see the module docstring)."""

    name = "rule"
    Params: type = NavigationParams

    def __init__(self, params: NavigationParams | None = None, **overrides):
        base = params if params is not None else self.Params()
        if not isinstance(base, self.Params):
            raise ValueError(f"{self.name}: params must be {self.Params.__name__}, got {type(base).__name__}")
        if overrides:
            names = {f.name for f in dataclasses.fields(self.Params)}
            unknown = sorted(set(overrides) - names)
            if unknown:
                raise ValueError(f"unknown parameter(s) for {self.name}: {unknown}; allowed: {sorted(names)}")
            base = dataclasses.replace(base, **overrides)
        self.params = base
        self.cfg = SimConfig()
        self.steering = Steering(self.cfg)
        self.space = None
        self.roadmap: RoadmapQuery | None = None
        self.goal = np.zeros(2)
        self.goal_radius = World.goal_radius  # the default goal, until an episode names its own
        self.rng = np.random.default_rng(0)
        self.mode = "idle"
        self.mode_counts: Counter = Counter()
        self._subgoal: np.ndarray | None = None
        self.target: np.ndarray | None = None  # the last plan's target (steering point), px
        self._field_roadmap: RoadmapQuery | None = None  # the next reset's, from the planner node's field

    # -- herd_sim.planning.PlannerFieldUser ------------------------------------------------
    uses_milestones = True
    """Whether :meth:`plan` asks the roadmap for milestones (the field's only use here)."""

    @property
    def needs_planner_field(self) -> bool:
        return self.params.roadmap == "planner" and bool(self.uses_milestones)

    def use_planner_field(self, field, world) -> str:
        """Take the milestones of the next episode (in ``world``) from the planner node's
        ``field`` (None: from the in-process planner); '' when taken, else why not."""
        self._field_roadmap = None
        if field is None or not self.needs_planner_field:
            return ""
        base = roadmap_for(free_space_of(world), self.params)
        if not isinstance(base, PlannerRoadmap):
            return ""
        try:
            self._field_roadmap = base.with_field(field)
        except ValueError as err:
            return str(err)
        return ""

    # -- Controller protocol ---------------------------------------------------------------
    @staticmethod
    def warm_up() -> None:
        """Compile the rules' kernels now (once per process; herd_sim.control's optional hook,
        which a controller node calls at start-up; ``reset`` calls it too)."""
        group_kernel.warm_up()

    def reset(self, world, cfg: SimConfig | None, seed: int, roadmap: RoadmapQuery | None = None) -> None:
        """Take the world model (a ``World`` or a ``MapWorld``), config and seed of an episode.

        ``roadmap``: an external RoadmapQuery; default ``roadmap_for(raster, params)`` (the
        ``roadmap`` parameter: herd_planner's milestones or the lattice roadmap; cached across
        episodes with the same geometry).
        """
        self.warm_up()  # compiled before the first decision, not during it
        self.cfg = cfg or SimConfig()
        self.steering = Steering(self.cfg)
        self.space = free_space_of(world)
        given, self._field_roadmap = self._field_roadmap, None
        if roadmap is None and given is not None and given.space is self.space:
            roadmap = given
        self.roadmap = roadmap if roadmap is not None else roadmap_for(self.space, self.params)
        self.goal = np.asarray(world.goal, dtype=np.float64).copy()
        self.goal_radius = float(world.goal_radius)
        self.rng = np.random.default_rng(np.random.SeedSequence([int(seed), 4242]))
        self.mode = "idle"
        self.mode_counts = Counter()
        self._subgoal = None
        self.target = None
        self._reset_memory()

    @property
    def subgoal(self) -> np.ndarray | None:
        """The waypoint the shepherd is being steered to (px), None before the first decision."""
        return None if self._subgoal is None else self._subgoal.copy()

    def act(self, obs: Observation) -> np.ndarray:
        """Force ``(2,)`` for the next decision (zero + warning for an unusable observation)."""
        obs = self._checked(obs)
        if obs is None:
            self.mode = "invalid"
            self.mode_counts["invalid"] += 1
            self._subgoal = None
            return np.zeros(2)
        if self.space is None:
            log.warning("%s: act() before reset(); assuming an open %s x %s world",
                        self.name, self.cfg.world.size, self.cfg.world.size)
            self.reset(World(self.cfg.world.size, self.cfg.world.size, (), obs.goal, obs.goal_radius), self.cfg, 0)
        plan = self.plan(obs)
        self.target = np.asarray(plan.target, dtype=np.float64).copy()
        self.mode = plan.mode
        self.mode_counts[plan.mode] += 1
        return self._execute(obs, plan)

    # -- for subclasses --------------------------------------------------------------------
    def _reset_memory(self) -> None:
        """Clear per-episode memory (subclasses extend)."""

    def plan(self, obs: Observation) -> Plan:  # pragma: no cover - abstract
        raise NotImplementedError

    @property
    def link_radius(self) -> float:
        r = getattr(self.params, "link_radius", 0.0)
        return r if r > 0 else self.cfg.sheep.view_radius

    # -- internals -------------------------------------------------------------------------
    def _checked(self, obs: Observation) -> Observation | None:
        try:
            sheep = np.asarray(obs.sheep_pos, dtype=np.float64).reshape(-1, 2)
            shepherd = np.asarray(obs.shepherd_pos, dtype=np.float64).reshape(2)
            goal = np.asarray(obs.goal, dtype=np.float64).reshape(2)
        except (TypeError, ValueError) as err:
            log.warning("%s: malformed observation (%s); zero force", self.name, err)
            return None
        if sheep.shape[0] == 0:
            log.warning("%s: observation without sheep; zero force", self.name)
            return None
        if not (np.isfinite(sheep).all() and np.isfinite(shepherd).all() and np.isfinite(goal).all()):
            log.warning("%s: non-finite position in observation (step %s); zero force", self.name, obs.step)
            return None
        vel = self._finite_or_zero(obs.sheep_vel, sheep.shape, "sheep_vel")
        dog_vel = self._finite_or_zero(obs.shepherd_vel, (2,), "shepherd_vel")
        radius = float(obs.goal_radius) if np.isfinite(obs.goal_radius) else self.goal_radius
        return Observation(sheep, vel, shepherd, dog_vel, goal, radius, int(obs.step))

    def _finite_or_zero(self, value, shape, what: str) -> np.ndarray:
        try:
            arr = np.asarray(value, dtype=np.float64).reshape(shape)
        except (TypeError, ValueError):
            log.warning("%s: %s has the wrong shape; using zeros", self.name, what)
            return np.zeros(shape)
        if not np.isfinite(arr).all():
            log.warning("%s: non-finite %s; using zeros", self.name, what)
            return np.where(np.isfinite(arr), arr, 0.0)
        return arr

    def _execute(self, obs: Observation, plan: Plan) -> np.ndarray:
        pos, vel = obs.shepherd_pos, obs.shepherd_vel
        p = self.params
        if plan.hold:
            self._subgoal = pos.copy()
            return self.steering.displace(vel, np.zeros(2))
        target = np.asarray(plan.target, dtype=np.float64)
        if plan.avoid_centre is not None and plan.avoid_radius > 0.0:
            target = safe_zone_waypoint(pos, target, plan.avoid_centre, plan.avoid_radius,
                                        plan.inner_radius, getattr(p, "safe_step_deg", 45.0))
            target = self.space.pull_free(target, pos, p.edge_clearance)
        waypoint, remaining = self._route(pos, target)
        self._subgoal = waypoint
        if p.steering == "direct":
            heading = unit(waypoint - pos)
            if plan.noise is not None:
                heading = unit(heading + plan.noise, heading)
            return self.steering.direct(pos, pos + heading, plan.speed)
        if plan.noise is not None:
            heading = unit(unit(waypoint - pos) + plan.noise)
            waypoint = pos + heading * float(np.hypot(*(waypoint - pos)))
        return self.steering.arrive(pos, vel, waypoint, p.arrive_gain, remaining, plan.speed)

    def _route(self, pos: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, float]:
        """Waypoint ``(2,)`` towards ``target`` and the remaining route length in px."""
        clear = min(self.params.edge_clearance, max(float(self.space.clearance(pos)[0]) - 0.05, 0.0))
        if self.space.segment_free(pos, target, clear)[0]:
            return target, float(np.hypot(*(target - pos)))
        path = self.roadmap.path(pos, target)
        if path is None or len(path) < 2:
            return target, float(np.hypot(*(target - pos)))
        ahead = path[1:]
        seen = self.space.segment_free(pos, ahead[:16], clear)
        k = int(np.argmin(seen)) - 1 if not np.all(seen) else len(seen) - 1
        k = max(k, 0)
        waypoint = ahead[k]
        rest = np.sum(np.hypot(*np.diff(ahead[k:], axis=0).T)) if len(ahead) > k + 1 else 0.0
        return waypoint, float(np.hypot(*(waypoint - pos)) + rest)
