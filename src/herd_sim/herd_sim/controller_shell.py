"""The ROS controller node's logic without rclpy: from message contents to a decision.

:class:`ControllerShell` collects what the topics say (map, goal, episode, and per state stamp
the sheep and the shepherd), and when both halves of a state with the same stamp are in, asks
the wrapped controller for a force. It rebuilds the controller's world (a
:class:`~herd_sim.worldmodel.MapWorld` from the OccupancyGrid raster) and resets the
controller whenever the map, the goal or the episode changes.

Velocities: PoseArray and PoseStamped carry no velocities. With ``velocity_source="state"``
(the default) the shell takes them from the simulator's exact-state topics (``sheep/state``
PointCloud2 x, y, vx, vy and ``shepherd/odom`` Odometry), which makes a run through ROS
bit-identical to the in-process one. With ``"estimate"`` it uses only ``sheep`` / ``shepherd``
and estimates velocities by finite differences of consecutive states over their stamps (zero
for the first state of an episode, or when the sheep count changes or the stamps do not
increase); these are the mean velocities over the last decision (0.25 s), so the stop-turn sees
the flock's heading about half a decision late.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from herd_sim.control import Observation
from herd_sim.params import SimConfig
from herd_sim.worldmodel import FreeSpace, MapWorld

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


class ControllerShell:
    """State collector + controller driver (see the module docstring).

    controller: any ``herd_sim.control.Controller``; cfg: the SimConfig the controller assumes
    (``dt`` and ``frame_skip`` are updated from the ``episode`` values when present); seed: used
    for ``reset`` unless the episode names its own seed.
    """

    def __init__(self, controller, cfg: SimConfig | None = None, seed: int = 0, velocity_source: str = "state"):
        if velocity_source not in VELOCITY_SOURCES:
            raise ValueError(f"velocity_source = {velocity_source!r} is not allowed: choose one of {', '.join(VELOCITY_SOURCES)}")
        self.controller = controller
        self.cfg = cfg or SimConfig()
        self.seed = int(seed)
        self.velocity_source = velocity_source
        self.space: FreeSpace | None = None
        self.goal: np.ndarray | None = None
        self.goal_radius = 25.0
        self.episode_key: tuple | None = None
        self.episode_seed: int | None = None
        self._needs_reset = True
        self._sheep: dict[int, tuple[np.ndarray, np.ndarray | None]] = {}
        self._shepherd: dict[int, tuple[np.ndarray, np.ndarray | None]] = {}
        self._answered: set[int] = set()
        self._sheep_vel = VelocityEstimator()
        self._dog_vel = VelocityEstimator()
        self._decisions = 0
        self._warned: set[str] = set()
        self.resets = 0

    # -- inputs ----------------------------------------------------------------------------
    def set_map(self, space: FreeSpace) -> None:
        self.space = space
        self._needs_reset = True

    def set_goal(self, goal) -> None:
        g = np.asarray(goal, dtype=np.float64).reshape(2)
        if not np.all(np.isfinite(g)):
            self._warn_once("goal", f"ignoring a non-finite goal {g.tolist()}")
            return
        self.goal = g
        self._needs_reset = True

    def set_episode(self, values: dict) -> None:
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
        key = (values.get("scenario"), values.get("seed"), values.get("episode"))
        if key != (None, None, None) and key != self.episode_key:
            self.episode_key = key
            seed = _number(values.get("seed"))
            self.episode_seed = int(seed) if seed is not None and seed >= 0 else None
            self._needs_reset = True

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

    def _reset(self) -> None:
        space = self.space
        if space is None:
            self._warn_once("map", "no map received yet: assuming a world without obstacles")
            size = self.cfg.world.size
            space = FreeSpace(np.zeros((int(np.ceil(size)), int(np.ceil(size))), dtype=bool), 1.0, np.zeros(2))
            self.space = space
        world = MapWorld(space, self.goal, self.goal_radius)
        seed = self.episode_seed if self.episode_seed is not None else self.seed
        self.controller.reset(world, self.cfg, seed)
        self._sheep_vel.clear()
        self._dog_vel.clear()
        self._decisions = 0
        self._needs_reset = False
        self.resets += 1

    def _try(self, stamp: int) -> Decision | None:
        if stamp in self._answered or stamp not in self._sheep or stamp not in self._shepherd:
            return None
        if self.goal is None:
            self._warn_once("no-goal", "state received before any goal: not answering yet")
            return None
        if self._needs_reset:
            self._reset()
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

