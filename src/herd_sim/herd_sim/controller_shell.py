"""The ROS controller node's logic without rclpy: from message contents to a decision.

:class:`ControllerShell` collects what the topics say (map, goal, episode, and per state stamp
the sheep and the shepherd), and when both halves of a state with the same stamp are in, asks
the wrapped controller for a force. It rebuilds the controller's world (a
:class:`~herd_sim.worldmodel.MapWorld` from the OccupancyGrid raster) and resets the
controller whenever the map, the goal or the episode changes. A map with the raster of the
current one (a fixed scene's next episode) keeps the current raster model, and with it what the
controllers derived from it (their roadmaps: ``FreeSpace.derived``), as in-process runs do.

Episode boundaries by stamp: the simulator stamps an episode's ``map`` and ``goal`` (and puts
``first_state_ns`` in its ``episode`` statuses) with the stamp of the episode's first state.
A state stamped earlier than the newest such stamp belongs to an episode that is over (the
previous episode's final state, which asks for no answer, arriving after the next episode's map
or goal): it is not answered and never starts an episode. And an episode starts only once each
of its stamped inputs is the episode's own: a first state that comes while the map, the goal or
the episode status is still the previous episode's (the topics are not ordered among
themselves) is held, and answered as soon as the last of them arrives (``set_map``,
``set_goal`` and ``set_episode`` then return the decision), at most ``INPUT_WAIT_S`` later
(then with what there is, one warning). So the controller is never reset, nor an episode's
``episode_status`` made, with half of the next episode's inputs.

Velocities: PoseArray and PoseStamped carry no velocities. With ``velocity_source="state"``
(the default) the shell takes them from the simulator's exact-state topics (``sheep/state``
PointCloud2 x, y, vx, vy and ``shepherd/odom`` Odometry), which makes a run through ROS
bit-identical to the in-process one. With ``"estimate"`` it uses only ``sheep`` / ``shepherd``
and estimates velocities by finite differences of consecutive states over their stamps (zero
for the first state of an episode, or when the sheep count changes or the stamps do not
increase); these are the mean velocities over the last decision (0.25 s), so the stop-turn sees
the flock's heading about half a decision late.

Planner (``planner="node"``, the node's default; :mod:`herd_sim.planning`): the planner node's
geodesic fields come in through :meth:`ControllerShell.set_field` (the last few are kept, each
for its raster and goal). When an episode starts (the first state after a new map, goal or
episode) and the controller is a :class:`~herd_sim.planning.PlannerFieldUser` that needs a
field, the shell hands it the field matching the episode's raster and goal before ``reset``; if
there is none yet it holds the state unanswered and waits, at most ``planner_timeout_s`` from
that state's arrival (:meth:`ControllerShell.poll` checks the time; a matching field arriving
answers at once). After the timeout the episode is planned in-process: one warning, counted.
A field arriving later is kept for later episodes but never handed to a running one. A
controller that refuses the field (``use_planner_field`` returns a reason, e.g. other planner
parameters) plans in-process too, counted as a fallback. ``episode_status`` holds the episode's
planner values (source node | inprocess | fallback, reason, wait, the run's counts).
"""

from __future__ import annotations

import logging
import time
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from herd_sim.control import Observation
from herd_sim.params import SimConfig
from herd_sim.planning import PLANNER_MODES, PlannerField, PlannerFieldUser, goal_key, raster_key
from herd_sim.world import World
from herd_sim.worldmodel import FreeSpace, MapWorld

FIELD_CACHE = 4
"""Planner fields the shell keeps (each for its raster and goal)."""
INPUT_WAIT_S = 1.0
"""Longest hold of an episode's first state for a map, goal or episode status of that episode."""

log = logging.getLogger(__name__)
VELOCITY_SOURCES = ("state", "estimate")


@dataclass
class Decision:
    """The answer to the state stamped ``stamp_ns``: force ``(2,)`` and the subgoal ``(2,)`` px."""

    stamp_ns: int
    force: np.ndarray
    subgoal: np.ndarray | None


class VelocityEstimator:
    """Finite-difference velocities of a sequence of positions ``(N, 2)`` px stamped in ns."""

    def __init__(self):
        self.clear()

    def clear(self) -> None:
        self._last: tuple[int, np.ndarray] | None = None

    def update(self, stamp_ns: int, pos: np.ndarray) -> np.ndarray:
        """Velocity ``(N, 2)`` px/s at ``stamp_ns`` from the previous sample (zeros without one)."""
        pos = np.asarray(pos, dtype=np.float64)
        vel = np.zeros_like(pos)
        if self._last is not None:
            t0, p0 = self._last
            dt = (stamp_ns - t0) * 1e-9
            if dt > 0.0 and p0.shape == pos.shape:
                vel = (pos - p0) / dt
        self._last = (int(stamp_ns), pos.copy())
        return vel



PLANNER_TIMEOUT_S = 1.5
"""Default wait (s) at an episode start for the planner node's field (``planner="node"``); the
controller node's ``planner_timeout_s`` parameter defaults to it."""

class ControllerShell:
    """State collector + controller driver (see the module docstring).

    controller: any ``herd_sim.control.Controller``; cfg: the SimConfig the controller assumes
    (``dt`` and ``frame_skip`` are updated from the ``episode`` values when present); seed: used
    for ``reset`` unless the episode names its own seed.
    """

    def __init__(self, controller, cfg: SimConfig | None = None, seed: int = 0, velocity_source: str = "state",
                 planner: str = "inprocess", planner_timeout_s: float = PLANNER_TIMEOUT_S, clock=time.monotonic):
        if velocity_source not in VELOCITY_SOURCES:
            raise ValueError(f"velocity_source = {velocity_source!r} is not allowed: choose one of {', '.join(VELOCITY_SOURCES)}")
        if planner not in PLANNER_MODES:
            raise ValueError(f"planner = {planner!r} is not allowed: choose one of {', '.join(PLANNER_MODES)}")
        if not (planner_timeout_s >= 0 and np.isfinite(planner_timeout_s)):
            raise ValueError(f"planner_timeout_s must be a finite number of seconds >= 0, got {planner_timeout_s}")
        self.controller = controller
        self.planner = planner
        self.planner_timeout_s = float(planner_timeout_s)
        self._clock = clock
        self._fields: OrderedDict[tuple, PlannerField] = OrderedDict()
        self._raster: str | None = None  # raster_key of the current map
        self._parked: int | None = None  # stamp of the state held while waiting for a field
        self._wait: tuple | None = None  # (field key wanted, time the wait began)
        self.planner_counts = {"node": 0, "inprocess": 0, "fallback": 0}  # episodes by planner source
        self.planner_timeouts = 0  # episodes whose field did not come within planner_timeout_s
        self.planner_waits = 0  # episodes that waited for their field
        self.episode_status: dict | None = None  # the planner values of the running episode
        self.cfg = cfg or SimConfig()
        self.seed = int(seed)
        self.velocity_source = velocity_source
        self.space: FreeSpace | None = None
        self.goal: np.ndarray | None = None
        self.goal_radius = World.goal_radius  # the default goal, until an episode names its own
        self.episode_key: tuple | None = None
        self.episode_seed: int | None = None
        self._needs_reset = True
        self._sheep: dict[int, tuple[np.ndarray, np.ndarray | None]] = {}
        self._shepherd: dict[int, tuple[np.ndarray, np.ndarray | None]] = {}
        self._answered: set[int] = set()
        self.episode_from_ns = 0  # the newest episode start announced (stamp of its first state)
        self._input_stamps: dict[str, int | None] = {"map": None, "goal": None, "episode": None}
        self._input_wait: float | None = None  # when a first state began to wait for its inputs
        self._sheep_vel = VelocityEstimator()
        self._dog_vel = VelocityEstimator()
        self._decisions = 0
        self._warned: set[str] = set()
        self.resets = 0

    # -- inputs ----------------------------------------------------------------------------
    def set_map(self, space: FreeSpace, stamp_ns: int | None = None) -> Decision | None:
        """A map (its raster model); ``stamp_ns``: its header stamp (an episode's first state).
        Returns the answer to a first state held for it, if any (as :meth:`set_goal` and
        :meth:`set_episode`)."""
        key = raster_key(space.blocked, space.resolution, space.origin)
        if self.space is None or key != self._raster:
            if self.space is not None and self.space is not space:
                self.space.release_derived()  # the old raster's roadmaps go with its last user
            self.space = space
            self._raster = key
        self._episode_starts(stamp_ns, "map")
        self._needs_reset = True
        return self.poll()

    def _episode_starts(self, stamp_ns, source: str) -> None:
        if stamp_ns is None:
            return
        self._input_stamps[source] = int(stamp_ns)
        if int(stamp_ns) > self.episode_from_ns:
            self.episode_from_ns = int(stamp_ns)

    def _inputs_ready(self) -> bool:
        """The stamped inputs (map, goal, episode status) are those of the newest episode, or
        a first state has waited ``INPUT_WAIT_S`` for them (then: one warning)."""
        stale = sorted(n for n, st in self._input_stamps.items() if st is not None and st < self.episode_from_ns)
        if not stale:
            self._input_wait = None
            return True
        now = self._clock()
        if self._input_wait is None:
            self._input_wait = now
        if now - self._input_wait < INPUT_WAIT_S:
            return False
        self._input_wait = None
        self._warn_once("stale:" + ",".join(stale), f"starting an episode with the previous episode's "
                        f"{', '.join(stale)}: this episode's did not come within {INPUT_WAIT_S} s")
        return True

    def set_field(self, field: PlannerField) -> Decision | None:
        """A field the planner node published; answers a state held for it (else None)."""
        self._fields[(field.raster, goal_key(field.goal))] = field
        self._fields.move_to_end((field.raster, goal_key(field.goal)))
        while len(self._fields) > FIELD_CACHE:
            self._fields.popitem(last=False)
        return self.poll()

    def poll(self) -> Decision | None:
        """Answer the state held for a field once it is in or the wait has timed out (the node
        calls this from a timer); None otherwise."""
        if self._parked is None:
            return None
        return self._try(self._parked)

    @property
    def waiting(self) -> bool:
        """A state is held unanswered until the planner's field (or the rest of its episode's
        inputs) arrives or the timeout."""
        return self._parked is not None

    def _wants_field(self) -> bool:
        ctrl = self.controller
        return (self.planner == "node" and isinstance(ctrl, PlannerFieldUser)
                and bool(getattr(ctrl, "needs_planner_field", True)))

    def set_goal(self, goal, stamp_ns: int | None = None) -> Decision | None:
        """The goal centre (px); ``stamp_ns``: its header stamp (an episode's first state)."""
        g = np.asarray(goal, dtype=np.float64).reshape(2)
        if not np.all(np.isfinite(g)):
            self._warn_once("goal", f"ignoring a non-finite goal {g.tolist()}")
            return None
        self.goal = g
        self._episode_starts(stamp_ns, "goal")
        self._needs_reset = True
        return self.poll()

    def set_episode(self, values: dict) -> Decision | None:
        """Values of an ``episode`` DiagnosticStatus (strings)."""
        radius = _number(values.get("goal_radius"))
        if radius is not None and radius > 0:
            if radius != self.goal_radius:
                self._needs_reset = True
            self.goal_radius = radius
        dt, skip = _number(values.get("dt")), _number(values.get("frame_skip"))
        if dt is not None and dt > 0 and dt != self.cfg.world.dt:
            self.cfg = self.cfg.replace(world={"dt": dt})
            self._needs_reset = True
        if skip is not None and skip >= 1 and int(skip) != self.cfg.episode.frame_skip:
            self.cfg = self.cfg.replace(episode={"frame_skip": int(skip)})
            self._needs_reset = True
        first = _number(values.get("first_state_ns"))
        if first is not None and first >= 0:
            self._episode_starts(int(first), "episode")
        key = (values.get("scenario"), values.get("seed"), values.get("episode"))
        if key != (None, None, None) and key != self.episode_key:
            self.episode_key = key
            seed = _number(values.get("seed"))
            self.episode_seed = int(seed) if seed is not None and seed >= 0 else None
            self._needs_reset = True
        return self.poll()

    def sheep(self, stamp_ns: int, pos: np.ndarray, vel: np.ndarray | None = None) -> Decision | None:
        """A sheep state (positions ``(N, 2)`` px, velocities ``(N, 2)`` px/s or None)."""
        self._sheep[int(stamp_ns)] = (np.asarray(pos, dtype=np.float64).reshape(-1, 2),
                                      None if vel is None else np.asarray(vel, dtype=np.float64).reshape(-1, 2))
        return self._try(int(stamp_ns))

    def shepherd(self, stamp_ns: int, pos: np.ndarray, vel: np.ndarray | None = None) -> Decision | None:
        """A shepherd state (position ``(2,)`` px, velocity ``(2,)`` px/s or None)."""
        self._shepherd[int(stamp_ns)] = (np.asarray(pos, dtype=np.float64).reshape(2),
                                         None if vel is None else np.asarray(vel, dtype=np.float64).reshape(2))
        return self._try(int(stamp_ns))

    # -- internals -------------------------------------------------------------------------
    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            log.warning(text)

    def _begin(self, stamp: int) -> bool:
        """Episode start: hand the controller its planner field (or None), then ``reset``. False
        while the shell waits for the field (the state ``stamp`` is held)."""
        if self.space is None:
            self._warn_once("map", "no map received yet: assuming a world without obstacles")
            size = self.cfg.world.size
            self.space = FreeSpace(np.zeros((int(np.ceil(size)), int(np.ceil(size))), dtype=bool), 1.0, np.zeros(2))
            self._raster = raster_key(self.space.blocked, self.space.resolution, self.space.origin)
        world = MapWorld(self.space, self.goal, self.goal_radius)
        values = {"planner": self.planner, "planner_source": "inprocess", "planner_reason": "",
                  "planner_wait_s": "0.000", "planner_field": ""}
        if self._wants_field():
            want = (self._raster, goal_key(self.goal))
            field = self._fields.get(want)
            now = self._clock()
            if self._wait is None or self._wait[0] != want:
                self._wait = (want, now)
            waited = now - self._wait[1]
            if field is None and waited < self.planner_timeout_s:
                if self._parked is None:
                    log.info("waiting up to %.1f s for the planner's field of this map and goal", self.planner_timeout_s)
                self._parked = stamp
                return False
            self._parked = None
            self._wait = None
            values["planner_wait_s"] = f"{waited:.3f}"
            if waited > 0:
                self.planner_waits += 1
            if field is None:
                reason = f"no planner field for this map and goal within planner_timeout_s = {self.planner_timeout_s} s"
                self.planner_timeouts += 1
            elif field.error:
                reason = f"the planner has no field for this map and goal: {field.error}"
            else:
                reason = self.controller.use_planner_field(field, world)
            if reason:
                self.controller.use_planner_field(None, world)
                text = f"planning in-process for this episode (fallback {self.planner_counts['fallback'] + 1} of the run): {reason}"
                if field is not None and not field.error and reason in self._warned:
                    log.info(text)  # the same refusal again: said once as a warning
                else:
                    self._warned.add(reason)
                    log.warning(text)
                values.update(planner_source="fallback", planner_reason=reason)
            else:
                values.update(planner_source="node", planner_field=field.key)
        elif isinstance(self.controller, PlannerFieldUser):
            self.controller.use_planner_field(None, world)
        self.planner_counts[values["planner_source"]] += 1
        values.update(planner_fallbacks=self.planner_counts["fallback"], planner_timeouts=self.planner_timeouts,
                      planner_waits=self.planner_waits)
        self._reset(world)
        ep = self.episode_key or (None, None, None)
        self.episode_status = {"scenario": ep[0] or "", "seed": ep[1] if ep[1] is not None else "",
                               "episode": ep[2] if ep[2] is not None else "", **values}
        return True

    def _reset(self, world: MapWorld) -> None:
        seed = self.episode_seed if self.episode_seed is not None else self.seed
        self.controller.reset(world, self.cfg, seed)
        self._sheep_vel.clear()
        self._dog_vel.clear()
        self._decisions = 0
        self._needs_reset = False
        self.resets += 1

    def _try(self, stamp: int) -> Decision | None:
        if stamp < self.episode_from_ns:  # a state of an episode that is over: never answered
            self._sheep.pop(stamp, None)
            self._shepherd.pop(stamp, None)
            if self._parked == stamp:
                self._parked = None
            return None
        if stamp in self._answered or stamp not in self._sheep or stamp not in self._shepherd:
            return None
        if self.goal is None:
            self._warn_once("no-goal", "state received before any goal: not answering yet")
            return None
        if self._needs_reset:
            if self._parked is not None and stamp < self._parked:
                return None  # held for a field: a newer state is held already
            if not self._inputs_ready():
                self._parked = stamp  # held for the rest of its episode's inputs
                return None
            if not self._begin(stamp):
                return None
            self._parked = None
        elif self._parked is not None:
            self._parked = None
        sheep_pos, sheep_vel = self._sheep.pop(stamp)
        dog_pos, dog_vel = self._shepherd.pop(stamp)
        for old in [s for s in self._sheep if s < stamp]:
            del self._sheep[old]
        for old in [s for s in self._shepherd if s < stamp]:
            del self._shepherd[old]
        est_sheep = self._sheep_vel.update(stamp, sheep_pos)
        est_dog = self._dog_vel.update(stamp, dog_pos)
        if sheep_vel is None or self.velocity_source == "estimate":
            sheep_vel = est_sheep
        if dog_vel is None or self.velocity_source == "estimate":
            dog_vel = est_dog
        obs = Observation(sheep_pos, sheep_vel, dog_pos, dog_vel, self.goal.copy(), float(self.goal_radius),
                          self._decisions * self.cfg.episode.frame_skip)
        force = np.asarray(self.controller.act(obs), dtype=np.float64).reshape(2)
        self._decisions += 1
        self._answered.add(stamp)
        if len(self._answered) > 64:  # only recent stamps can be re-sent
            self._answered = set(sorted(self._answered)[-32:])
        sub = self.controller.subgoal
        return Decision(stamp, force, None if sub is None else np.asarray(sub, dtype=np.float64).reshape(2))


def _number(value) -> float | None:
    try:
        x = float(value)
    except (TypeError, ValueError):
        return None
    return x if np.isfinite(x) else None

