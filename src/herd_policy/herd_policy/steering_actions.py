"""Steering-point actions: where to stand relative to the flock (issue 22, arm 2).

Instead of a force direction (``herd_policy.actions``), an action names a point on one of a few
rings about the flock, in world-frame angles: action ``a`` with ``ring = a // angles`` and
``k = a % angles`` is

    target = C + (R + radius_offsets[ring]) * (cos theta_k, sin theta_k),
    theta_k = angle_offset_deg + k * 360 / angles     (0 = +x, counter-clockwise)

(``heading`` = 0, the world frame; with a ``heading`` h every theta_k is turned by h: the
milestone frame of ``herd_policy.state_view`` measures the angles from the direction C -> M1 of
the roadmap milestone, so that "straight behind the flock" is one action wherever the path
goes) with C and R the flock circle the local view draws (``herd_policy.render.flock_circle``: the
sheep mean and the largest sheep distance to it), so every action point is defined by what the
view shows. A tracker (the controller ``complex-steering``, found by name) turns the point
into a force over the decision period, exactly as the complex rule steers to its own point.
The defaults are the issue's check: 16 angles x 4 rings at R + 2.5 / 6 / 12 / 20 px = 64 actions.

:func:`target_of` maps actions to points, :func:`nearest_action` snaps points to the nearest
action point (Euclidean; an action point snaps to its own action), :func:`grid_distance` says
how far apart two actions are on the (ring, angle) grid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from herd_policy.render import flock_circle


@dataclass(frozen=True)
class SteeringActionParams:
    """The steering-point action set (px, degrees)."""

    angles: int = 16
    """Directions per ring, evenly spaced in the world frame."""
    radius_offsets: tuple = (2.5, 6.0, 12.0, 20.0)
    """px beyond the flock radius R of each ring, strictly increasing, > 0."""
    angle_offset_deg: float = 0.0
    """World angle of direction 0 (0 = +x)."""

    def __post_init__(self) -> None:
        if not isinstance(self.angles, int) or isinstance(self.angles, bool) or not 1 <= self.angles <= 360:
            raise ValueError(f"angles must be an integer in [1, 360], got {self.angles!r}")
        offsets = self.radius_offsets
        if isinstance(offsets, (list, np.ndarray)):
            offsets = tuple(float(o) for o in offsets)
            object.__setattr__(self, "radius_offsets", offsets)
        if not isinstance(offsets, tuple) or not offsets:
            raise ValueError(f"radius_offsets must be a non-empty sequence of px, got {self.radius_offsets!r}")
        for o in offsets:
            if isinstance(o, bool) or not isinstance(o, (int, float)) or not math.isfinite(o) or o <= 0:
                raise ValueError(f"radius_offsets must be finite numbers > 0 px, got {offsets!r}")
        if any(b <= a for a, b in zip(offsets, offsets[1:])):
            raise ValueError(f"radius_offsets must be strictly increasing, got {offsets!r}")
        if isinstance(self.angle_offset_deg, bool) or not isinstance(self.angle_offset_deg, (int, float)) \
                or not math.isfinite(self.angle_offset_deg):
            raise ValueError(f"angle_offset_deg must be a finite number, got {self.angle_offset_deg!r}")

    @property
    def rings(self) -> int:
        return len(self.radius_offsets)

    @property
    def n_actions(self) -> int:
        return self.angles * self.rings

    def directions(self) -> np.ndarray:
        """``(angles, 2)`` unit vectors of the directions, index k."""
        th = np.deg2rad(self.angle_offset_deg) + np.arange(self.angles) * (2.0 * np.pi / self.angles)
        return np.stack([np.cos(th), np.sin(th)], axis=1)

    def split(self, action) -> tuple[np.ndarray, np.ndarray]:
        """``(ring, angle index)`` arrays of integer actions (ValueError when out of range)."""
        a = np.asarray(action)
        if a.size and (not np.issubdtype(a.dtype, np.integer) or a.min() < 0 or a.max() >= self.n_actions):
            raise ValueError(f"actions must be integers in 0..{self.n_actions - 1}, got {a.tolist()}")
        return a // self.angles, a % self.angles


def _turned(directions: np.ndarray, heading) -> np.ndarray:
    """``directions (angles, 2)`` turned counter-clockwise by ``heading`` rad (scalar or ``(...,)``):
    ``(..., angles, 2)``."""
    h = np.asarray(heading, dtype=np.float64)[..., None]
    c, s = np.cos(h), np.sin(h)
    x, y = directions[:, 0], directions[:, 1]
    return np.stack([c * x - s * y, s * x + c * y], axis=-1)


def action_points(sheep_pos, params: SteeringActionParams = SteeringActionParams(), heading=None) -> np.ndarray:
    """Every action's point: ``(..., n_actions, 2)`` px for sheep ``(..., N, 2)``; ``heading``
    (rad, scalar or ``(...,)``; None = 0, the world frame, with the world frame's arithmetic)
    turns every direction."""
    centre, radius = flock_circle(sheep_pos)  # (..., 2), (...)
    dist = radius[..., None] + np.asarray(params.radius_offsets, dtype=np.float64)  # (..., rings)
    directions = params.directions() if heading is None else _turned(params.directions(), heading)[..., None, :, :]
    pts = centre[..., None, None, :] + dist[..., :, None, None] * directions  # (..., rings, angles, 2)
    return pts.reshape(pts.shape[:-3] + (params.n_actions, 2))


def target_of(action, sheep_pos, params: SteeringActionParams = SteeringActionParams(), heading=None) -> np.ndarray:
    """The point of ``action`` (an int, or ``(B,)`` with sheep ``(B, N, 2)``): ``(2,)`` / ``(B, 2)`` px."""
    a = np.asarray(action)
    params.split(a)  # validates
    pts = action_points(sheep_pos, params, heading)
    if a.ndim == 0:
        return pts[..., int(a), :].copy()
    return np.take_along_axis(pts, a.reshape(a.shape + (1, 1)).astype(np.int64), axis=-2)[..., 0, :]


def nearest_action(target, sheep_pos, params: SteeringActionParams = SteeringActionParams(), heading=None):
    """Index of the action point nearest to ``target``: an int for ``(2,)`` with sheep ``(N, 2)``,
    ``(B,)`` for ``(B, 2)`` with ``(B, N, 2)``. A target that is an action point gives that action."""
    t = np.asarray(target, dtype=np.float64)
    pts = action_points(sheep_pos, params, heading)
    d2 = np.sum((pts - t[..., None, :]) ** 2, axis=-1)
    best = np.argmin(d2, axis=-1)
    return int(best) if best.ndim == 0 else best


def grid_distance(a, b, params: SteeringActionParams = SteeringActionParams()) -> tuple[np.ndarray, np.ndarray]:
    """``(ring steps, angle steps)`` between actions ``a`` and ``b`` (angle steps circular, in
    0..angles // 2). "Within one neighbour" = both <= 1."""
    ra, ka = params.split(a)
    rb, kb = params.split(b)
    dk = np.abs(ka - kb) % params.angles
    return np.abs(ra - rb), np.minimum(dk, params.angles - dk)
