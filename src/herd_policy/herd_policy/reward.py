"""The paper's reward: moving reward (Algorithm 1), violation reward and goal reward.

All functions are pure and vectorized over B environments; lengths are px, one call = one
decision (``frame_skip`` simulation steps).

Moving reward, circle representation (Algorithm 1, verbatim; ``P`` = sheep centre):

- ``u = P_sub - P_old``, ``v = P_new - P_old``, ``D_proj = v . u / |u|``, ``D_diff = |v|``.
- ``D_diff < d_min``: ``r1 = -2`` (the flock stood still), nothing else.
- otherwise the projection reward ``r2 = 2 D_proj`` if ``D_proj > d_min``, ``4 D_proj`` if
  ``D_proj < -d_min``, else ``-4 d_min``; and, only when both geodesic distances exceed the goal
  radius, the path reward on ``d = D_old - D_new``: ``r3 = 2 d`` if ``d > d_min``, ``4 d`` if
  ``d < -d_min``, else ``-4 d_min``.
- ``r_move = r1 + r2 + r3``.
  (When ``|u| = 0``, i.e. the centre is on the sub-goal, ``D_proj`` is taken as 0.)

Pixel representation: the moving reward is the sum over sheep of each sheep's projection part
(``r1`` or ``r2`` with that sheep's own positions and the sub-goal); there is no path reward.

Violation reward (magnitudes are not in the paper; chosen here, see :class:`RewardParams`):
``violation_penalty`` for each of "flock radius > ``flock_radius_penalty``" and "shepherd farther
than ``shepherd_distance_penalty`` from the sheep centre", per decision; ``termination_penalty``
instead when the flock radius exceeds ``flock_radius_limit`` or the shepherd distance
``shepherd_distance_limit`` (the episode then ends as a violation: the simulator ends it,
:func:`violation` reports it). The four thresholds (25 / 50 / 30 / 60 px by default) are the
simulator's :class:`herd_sim.params.EpisodeParams`, their one home: the functions here take the
episode parameters, so the reward and the simulator's termination never disagree.
Goal reward: ``goal_reward`` when every sheep is inside the goal.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from herd_sim.episode import all_in_goal

from herd_policy.render import flock_circle
from herd_sim.params import EpisodeParams

# Branch codes returned for tests and logs.
PROJ_STILL, PROJ_FORWARD, PROJ_BACKWARD, PROJ_SMALL = 0, 1, 2, 3
"""Projection branch: D_diff < d_min (r1); D_proj > d_min; D_proj < -d_min; |D_proj| <= d_min."""
PATH_SKIPPED, PATH_CLOSER, PATH_FARTHER, PATH_SMALL = 0, 1, 2, 3
"""Path branch: not evaluated (still, or a distance within the goal radius); d > d_min;
d < -d_min; |d| <= d_min."""


@dataclass(frozen=True)
class RewardParams:
    """Every constant of the reward but the violation thresholds (``EpisodeParams``'). Lengths in
    px, rewards per decision."""

    d_min: float = 1.0
    """Minimum move / projection / path-difference threshold (Algorithm 1's d_min), px."""
    still_reward: float = -2.0
    """r1: the sheep centre moved less than d_min."""
    forward_scale: float = 2.0
    """Positive scale of projection and path progress (Algorithm 1: 2)."""
    backward_scale: float = 4.0
    """Scale of regress (Algorithm 1: 4; must exceed forward_scale to avoid circling)."""
    small_scale: float = 4.0
    """A projection / path difference within +-d_min gives ``-small_scale * d_min`` (Algorithm 1: 4)."""
    violation_penalty: float = -10.0
    """Per decision and per exceeded penalty threshold (not in the paper: chosen, about 2-3x the
    largest per-decision moving reward, which is ~6-12 with sheep at <= 12.5 px/s)."""
    termination_penalty: float = -50.0
    """Replaces the violation penalties on the decision that crosses a termination limit (chosen)."""
    goal_reward: float = 100.0
    """Every sheep inside the goal circle: the episode ends in success (chosen)."""

    def __post_init__(self) -> None:
        for name in ("d_min", "forward_scale", "backward_scale", "small_scale"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"RewardParams.{name} must be positive and finite, got {value}")


class MoveReward(NamedTuple):
    """Moving reward and its parts, each ``(B,)``."""

    r_move: np.ndarray
    r_still: np.ndarray  # r1
    r_proj: np.ndarray  # r2
    r_path: np.ndarray  # r3
    proj_branch: np.ndarray  # PROJ_* codes, int
    path_branch: np.ndarray  # PATH_* codes, int


def _graded(delta: np.ndarray, p: RewardParams) -> tuple[np.ndarray, np.ndarray]:
    """Algorithm 1's three-way grading of a progress ``delta``: (reward, branch 1/2/3)."""
    fwd = delta > p.d_min
    back = delta < -p.d_min
    reward = np.where(fwd, p.forward_scale * delta,
                      np.where(back, p.backward_scale * delta, -p.small_scale * p.d_min))
    branch = np.where(fwd, 1, np.where(back, 2, 3))
    return reward, branch


def _projection(old, new, subgoal, p: RewardParams) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """r1, r2, projection branch and the "moved" mask for positions ``(..., 2)``."""
    u = subgoal - old
    v = new - old
    norm_u = np.linalg.norm(u, axis=-1)
    d_proj = np.divide(np.sum(v * u, axis=-1), norm_u, out=np.zeros_like(norm_u), where=norm_u > 0)
    moved = np.linalg.norm(v, axis=-1) >= p.d_min
    r2, branch = _graded(d_proj, p)
    r1 = np.where(moved, 0.0, p.still_reward)
    r2 = np.where(moved, r2, 0.0)
    branch = np.where(moved, branch, PROJ_STILL)
    return r1, r2, branch, moved


def moving_reward(old_centre, new_centre, old_geodesic, new_geodesic, subgoal, goal_radius,
                  params: RewardParams = RewardParams()) -> MoveReward:
    """Algorithm 1 (circle representation).

    Args:
        old_centre, new_centre: ``(B, 2)`` sheep centre before / after the decision, px.
        old_geodesic, new_geodesic: ``(B,)`` geodesic distance centre -> final goal, px.
        subgoal: ``(B, 2)`` px, the sub-goal on the available path (from the old state).
        goal_radius: ``(B,)`` or scalar, px.
    """
    old = np.asarray(old_centre, dtype=np.float64)
    new = np.asarray(new_centre, dtype=np.float64)
    sub = np.asarray(subgoal, dtype=np.float64)
    d_old = np.asarray(old_geodesic, dtype=np.float64)
    d_new = np.asarray(new_geodesic, dtype=np.float64)
    if old.shape != new.shape or old.shape != sub.shape or old.ndim != 2 or old.shape[1] != 2:
        raise ValueError(f"centres and subgoal must all be (B, 2), got {old.shape}, {new.shape}, {sub.shape}")
    if d_old.shape != old.shape[:1] or d_new.shape != old.shape[:1]:
        raise ValueError(f"geodesic distances must be ({old.shape[0]},), got {d_old.shape}, {d_new.shape}")
    r1, r2, proj_branch, moved = _projection(old, new, sub, params)
    radius = np.broadcast_to(np.asarray(goal_radius, dtype=np.float64), d_old.shape)
    evaluate = moved & (d_old > radius) & (d_new > radius)
    r3, path_branch = _graded(d_old - d_new, params)
    r3 = np.where(evaluate, r3, 0.0)
    path_branch = np.where(evaluate, path_branch, PATH_SKIPPED)
    return MoveReward(r1 + r2 + r3, r1, r2, r3, proj_branch, path_branch)


def pixel_moving_reward(old_sheep, new_sheep, subgoal, params: RewardParams = RewardParams()) -> tuple[np.ndarray, np.ndarray]:
    """Pixel representation: sum over sheep of the projection part of Algorithm 1.

    Args:
        old_sheep, new_sheep: ``(B, N, 2)`` px.
        subgoal: ``(B, 2)`` (shared by the flock) or ``(B, N, 2)`` (one per sheep), px.
    Returns:
        ``r_move (B,)`` and the per-sheep projection branches ``(B, N)``.
    """
    old = np.asarray(old_sheep, dtype=np.float64)
    new = np.asarray(new_sheep, dtype=np.float64)
    sub = np.asarray(subgoal, dtype=np.float64)
    if old.shape != new.shape or old.ndim != 3 or old.shape[2] != 2:
        raise ValueError(f"sheep positions must be (B, N, 2) and equal, got {old.shape}, {new.shape}")
    if sub.shape == (old.shape[0], 2):
        sub = sub[:, None, :]
    elif sub.shape != old.shape:
        raise ValueError(f"subgoal must be ({old.shape[0]}, 2) or {old.shape}, got {sub.shape}")
    r1, r2, branch, _ = _projection(old, new, sub, params)
    return np.sum(r1 + r2, axis=-1), branch


class Violation(NamedTuple):
    """Violation checks, each ``(B,)``."""

    reward: np.ndarray  # penalties of this decision (<= 0)
    terminate: np.ndarray  # bool: a termination limit is exceeded
    radius_over: np.ndarray  # bool: flock radius > episode.flock_radius_penalty
    distance_over: np.ndarray  # bool: shepherd distance > episode.shepherd_distance_penalty


def violation(flock_radius, shepherd_distance, params: RewardParams = RewardParams(),
              episode: EpisodeParams = EpisodeParams()) -> Violation:
    """Violation reward from the flock radius ``(B,)`` and shepherd-centre distance ``(B,)``, px,
    against the thresholds of ``episode``."""
    radius = np.asarray(flock_radius, dtype=np.float64)
    dist = np.asarray(shepherd_distance, dtype=np.float64)
    radius_over = radius > episode.flock_radius_penalty
    distance_over = dist > episode.shepherd_distance_penalty
    terminate = (radius > episode.flock_radius_limit) | (dist > episode.shepherd_distance_limit)
    reward = np.where(terminate, params.termination_penalty, threshold_penalties(radius_over, distance_over, params))
    return Violation(reward, terminate, radius_over, distance_over)


def threshold_penalties(radius_over, distance_over, params: RewardParams = RewardParams()) -> np.ndarray:
    """``violation_penalty`` per exceeded penalty threshold, ``(B,)`` (no termination penalty)."""
    return params.violation_penalty * (np.asarray(radius_over, dtype=np.float64) + np.asarray(distance_over))


def flock_violation(sheep_pos, shepherd_pos, params: RewardParams = RewardParams(),
                    episode: EpisodeParams = EpisodeParams()) -> Violation:
    """:func:`violation` from positions: ``sheep_pos (B, N, 2)``, ``shepherd_pos (B, 2)``, px."""
    centre, radius = flock_circle(sheep_pos)
    return violation(radius, np.linalg.norm(np.asarray(shepherd_pos, dtype=np.float64) - centre, axis=-1), params,
                     episode)


def goal_reached(sheep_pos, goal, goal_radius) -> np.ndarray:
    """Bool ``(B,)``: every sheep of ``sheep_pos (B, N, 2)`` strictly inside the goal circle
    (``goal (B, 2)``, ``goal_radius (B,)`` or scalar, px)."""
    goal = np.asarray(goal, dtype=np.float64)
    r = np.broadcast_to(np.asarray(goal_radius, dtype=np.float64), goal.shape[:1])
    return all_in_goal(np.asarray(sheep_pos, dtype=np.float64), goal, r)


def goal_reward(reached, params: RewardParams = RewardParams()) -> np.ndarray:
    """``goal_reward`` where ``reached (B,)`` is true, else 0."""
    return np.where(np.asarray(reached, dtype=bool), params.goal_reward, 0.0)


class DecisionReward(NamedTuple):
    """Everything one decision's reward needs, each ``(B,)``."""

    reward: np.ndarray  # move + violation + goal
    move: MoveReward
    violation: Violation
    reached: np.ndarray  # bool
    terminated: np.ndarray  # bool: success or a violation termination


def decision_reward(move: MoveReward | np.ndarray, sheep_pos, shepherd_pos, goal, goal_radius,
                    params: RewardParams = RewardParams(),
                    episode: EpisodeParams = EpisodeParams()) -> DecisionReward:
    """Combine a moving reward (a :class:`MoveReward` or an ``r_move (B,)`` array, e.g. the
    pixel variant) with the violation (thresholds of ``episode``) and goal rewards of the new
    state (positions in px).

    Success takes precedence (as in ``herd_sim.episode``): when every sheep is in the goal the
    decision gets no violation reward and ``violation.terminate`` is cleared."""
    r_move = move.r_move if isinstance(move, MoveReward) else np.asarray(move, dtype=np.float64)
    reached = goal_reached(sheep_pos, goal, goal_radius)
    vio = flock_violation(sheep_pos, shepherd_pos, params, episode)
    vio = vio._replace(reward=np.where(reached, 0.0, vio.reward), terminate=vio.terminate & ~reached)
    total = r_move + vio.reward + goal_reward(reached, params)
    return DecisionReward(total, move, vio, reached, reached | vio.terminate)
