"""A compact state for steering-point policies, in the world or the milestone frame (issue 22).

The local view (``herd_policy.render``) draws the flock, obstacles and sub-goal as pixels; this
module says the same things as one short vector, which a small fully connected network reads
and which costs microseconds instead of a CNN's milliseconds:

- the frame: the flock circle (C, R: ``herd_policy.render.flock_circle``) and a heading h. In
  the ``world`` frame h = 0; in the ``milestone`` frame h is the direction from C to the
  roadmap milestone M1 (the first roadmap point more than ``milestone_distance`` px along the
  path from C to the goal, as the rules compute it), so that "straight behind the flock on its
  path" is the same action and the same input wherever the path turns. The steering-point
  actions (``herd_policy.steering_actions``, ``heading=h``) and every vector below use it.
- the vector (:func:`state_vector`), every position relative to C and turned by -h:
  sheep positions and velocities, R, the shepherd's position and velocity, the flock's mean
  velocity, M1 and M2, the goal (clipped to ``goal_clip`` px), and the clearance (px to the
  nearest obstacle, clipped to [``clearance_floor``, ``clearance_cap``]) at every action point,
  at C and at the shepherd. Positions in units of ``position_scale`` px, velocities of
  ``velocity_scale`` px/s, clearances of ``clearance_cap``. Length :func:`state_dim`.

Everything here is a function of the observation, the world's free space and the roadmap that
the planner node publishes: a deployed policy computes the same vector.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from herd_policy.render import flock_circle
from herd_policy.steering_actions import SteeringActionParams, action_points

FRAMES = ("world", "milestone")


@dataclass(frozen=True)
class StateViewParams:
    """Units of the compact state (px, px/s)."""

    frame: str = "milestone"
    position_scale: float = 50.0
    velocity_scale: float = 10.0
    goal_clip: float = 300.0
    clearance_cap: float = 20.0
    clearance_floor: float = -5.0

    def __post_init__(self) -> None:
        if self.frame not in FRAMES:
            raise ValueError(f"frame must be one of {FRAMES}, got {self.frame!r}")
        for name in ("position_scale", "velocity_scale", "goal_clip", "clearance_cap"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        if not (math.isfinite(self.clearance_floor) and self.clearance_floor < self.clearance_cap):
            raise ValueError(f"clearance_floor must be finite and below clearance_cap, got {self.clearance_floor!r}")


@dataclass(frozen=True)
class Frame:
    """The flock circle and the frame's heading (rad) of one observation, with the milestones."""

    centre: np.ndarray  # (2,) px
    radius: float       # px
    heading: float      # rad; 0 in the world frame
    m1: np.ndarray      # (2,) px
    m2: np.ndarray      # (2,) px


def frame_of(sheep_pos, goal, roadmap, milestone_distance: float, frame: str = "milestone") -> Frame:
    """The frame of sheep ``(N, 2)`` heading for ``goal`` on ``roadmap`` (a RoadmapQuery:
    ``milestones(point, goal, distance)``). Heading 0 in the world frame, or when M1 is at C."""
    if frame not in FRAMES:
        raise ValueError(f"frame must be one of {FRAMES}, got {frame!r}")
    centre, radius = flock_circle(np.asarray(sheep_pos, dtype=np.float64))
    m1, m2 = roadmap.milestones(centre, np.asarray(goal, dtype=np.float64), float(milestone_distance))
    d = m1 - centre
    heading = math.atan2(d[1], d[0]) if frame == "milestone" and math.hypot(d[0], d[1]) > 1e-6 else 0.0
    return Frame(centre, float(radius), heading, np.asarray(m1, dtype=np.float64), np.asarray(m2, dtype=np.float64))


def state_dim(n_sheep: int, actions: SteeringActionParams = SteeringActionParams()) -> int:
    """Length of :func:`state_vector` for ``n_sheep`` sheep and the action set."""
    return 4 * n_sheep + 1 + 12 + actions.n_actions + 2


def state_vector(obs, frame: Frame, space, actions: SteeringActionParams = SteeringActionParams(),
                 params: StateViewParams = StateViewParams()) -> np.ndarray:
    """The compact state ``(state_dim,)`` float32 of an Observation ``obs`` in ``frame``
    (``space``: the world's FreeSpace, for the clearances)."""
    sheep = np.asarray(obs.sheep_pos, dtype=np.float64).reshape(-1, 2)
    vel = np.asarray(obs.sheep_vel, dtype=np.float64).reshape(-1, 2)
    c, s = math.cos(frame.heading), math.sin(frame.heading)
    to_frame = np.array([[c, s], [-s, c]])  # world -> frame (a turn by -heading)
    turn = lambda v: np.asarray(v, dtype=np.float64) @ to_frame.T  # noqa: E731
    goal = np.asarray(obs.goal, dtype=np.float64) - frame.centre
    reach = math.hypot(goal[0], goal[1])
    if reach > params.goal_clip:
        goal = goal * (params.goal_clip / reach)
    shepherd = np.asarray(obs.shepherd_pos, dtype=np.float64).reshape(2)
    points = action_points(sheep, actions, frame.heading)
    clear = space.clearance(np.vstack([points, frame.centre[None], shepherd[None]]))
    clear = np.clip(clear, params.clearance_floor, params.clearance_cap) / params.clearance_cap
    ps, vs = params.position_scale, params.velocity_scale
    return np.concatenate([
        (turn(sheep - frame.centre) / ps).ravel(), (turn(vel) / vs).ravel(), [frame.radius / ps],
        turn(shepherd - frame.centre) / ps, turn(np.asarray(obs.shepherd_vel, dtype=np.float64).reshape(2)) / vs,
        turn(vel.mean(axis=0)) / vs, turn(frame.m1 - frame.centre) / ps, turn(frame.m2 - frame.centre) / ps,
        turn(goal) / ps, clear]).astype(np.float32)
