"""When a rule should decide instead of the DQN: the hand-over watchdog of one episode.

The DQN is trained in episodes that a crossed termination limit ends, so it has seen neither a
split flock nor a left one; and it can dither beside a compact flock without progress. A
:class:`Handover` watches the flock decision by decision and says who should act:

- **limit**: from the decision a termination limit is crossed (flock radius ``enter_radius``,
  shepherd distance to the flock centre ``enter_distance``) until both are back within the
  penalty thresholds (``exit_radius``, ``exit_distance``: a hysteresis, so that the two do not
  alternate every decision);
- **stall** (``stall_decisions`` > 0): when the flock centre's geodesic distance to the goal has
  not fallen ``stall_progress`` px below its best for ``stall_decisions`` DQN decisions, until the
  rule has brought it ``stall_progress`` px below that best (and the flock is within the exit
  thresholds).

Used by :class:`herd_policy.fallback.DQNWithFallback` (evaluation, the policy node).
Parameters: :class:`FallbackParams` (``share/herd_policy/config/fallback.yaml``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from herd_sim.episode import flock_centre, flock_radius
from herd_sim.params import EpisodeParams


@dataclass(frozen=True)
class FallbackParams:
    """When the rule takes over and hands back (px, decisions). The four thresholds default to
    None: the episode's violation thresholds (``herd_sim.params.EpisodeParams``, their one home),
    resolved by :meth:`thresholds`."""

    rule: str = "simple"
    """Rule controller that recovers, by its registered name (``herd_sim.controllers``)."""
    enter_radius: float | None = None
    """Flock radius above which the rule takes over, px (None: ``flock_radius_limit``, 30, where
    training's episodes end)."""
    enter_distance: float | None = None
    """Shepherd distance to the flock centre above which the rule takes over, px (None:
    ``shepherd_distance_limit``, 60)."""
    exit_radius: float | None = None
    """The DQN takes over again once the radius is at most this ... px (None:
    ``flock_radius_penalty``, 25) ..."""
    exit_distance: float | None = None
    """... and the shepherd distance at most this, px (None: ``shepherd_distance_penalty``, 50)."""
    stall_decisions: int = 50
    """DQN decisions without ``stall_progress`` of geodesic progress before the rule takes over
    (0: never; 50 = 250 steps chosen over 0 and 100 on the validation seeds:
    docs/results/dqn_filter_fallback.md)."""
    stall_progress: float = 5.0
    """px of geodesic progress (flock centre to goal) that counts as progress (1 m)."""

    def __post_init__(self) -> None:
        for name in ("enter_radius", "enter_distance", "exit_radius", "exit_distance", "stall_progress"):
            v = getattr(self, name)
            if v is None and name != "stall_progress":
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"{name} must be a positive finite number of px (or null: the episode's), got {v!r}")
        self.thresholds(EpisodeParams())  # given thresholds must fit together with the defaults
        if isinstance(self.stall_decisions, bool) or not isinstance(self.stall_decisions, int) or self.stall_decisions < 0:
            raise ValueError(f"stall_decisions must be an integer >= 0 (0: off), got {self.stall_decisions!r}")
        if not isinstance(self.rule, str) or not self.rule or self.rule.startswith("dqn"):
            raise ValueError(f"rule must name a rule controller, got {self.rule!r}")


    def thresholds(self, episode: EpisodeParams) -> tuple[float, float, float, float]:
        """(enter_radius, enter_distance, exit_radius, exit_distance) px, the unset ones from
        ``episode``; ValueError when an exit threshold exceeds its enter threshold."""
        enter_r = episode.flock_radius_limit if self.enter_radius is None else float(self.enter_radius)
        enter_d = episode.shepherd_distance_limit if self.enter_distance is None else float(self.enter_distance)
        exit_r = episode.flock_radius_penalty if self.exit_radius is None else float(self.exit_radius)
        exit_d = episode.shepherd_distance_penalty if self.exit_distance is None else float(self.exit_distance)
        if exit_r > enter_r or exit_d > enter_d:
            raise ValueError("the exit thresholds must not exceed the enter thresholds "
                             f"(radius {exit_r} > {enter_r} or distance {exit_d} > {enter_d})")
        return enter_r, enter_d, exit_r, exit_d


class Handover:
    """Who acts in one episode, updated once per decision (see the module docstring)."""

    def __init__(self, params: FallbackParams | None = None, episode: EpisodeParams | None = None):
        self.params = params or FallbackParams()
        self.enter_radius, self.enter_distance, self.exit_radius, self.exit_distance = \
            self.params.thresholds(episode or EpisodeParams())
        self.reset()

    def reset(self) -> None:
        """A new episode: the DQN acts."""
        self.mode = "dqn"
        self.reason = ""  # why the rule acts: "limit" or "stall"
        self._best = math.inf  # px: lowest geodesic distance of the current DQN spell
        self._since_best = 0  # DQN decisions since _best last fell by stall_progress
        self._stall_best = math.inf  # px: _best when a stall handed over

    def observe(self, sheep_pos, shepherd_pos, geodesic: float) -> str:
        """:meth:`update` from positions: sheep ``(N, 2)`` and shepherd ``(2,)`` px."""
        sheep_pos = np.asarray(sheep_pos, dtype=np.float64)
        centre = flock_centre(sheep_pos)
        distance = float(np.hypot(*(np.asarray(shepherd_pos, dtype=np.float64) - centre)))
        return self.update(float(flock_radius(sheep_pos)), distance, geodesic)

    def update(self, radius: float, distance: float, geodesic: float) -> str:
        """Take this decision's flock radius, shepherd distance to the flock centre and geodesic
        distance of the centre to the goal (px; inf when unknown); return who acts now,
        "dqn" or "fallback"."""
        p = self.params
        if self.mode == "fallback":
            inside = radius <= self.exit_radius and distance <= self.exit_distance
            recovered = self.reason == "limit" or geodesic < self._stall_best - p.stall_progress
            if inside and recovered:
                self.mode, self.reason = "dqn", ""
                self._best, self._since_best = geodesic, 0
            return self.mode
        if radius > self.enter_radius or distance > self.enter_distance:
            self.mode, self.reason = "fallback", "limit"
            return self.mode
        if not math.isfinite(geodesic):
            return self.mode  # a centre inside an obstacle: no progress measure this decision
        if geodesic < self._best - p.stall_progress:
            self._best, self._since_best = geodesic, 0
            return self.mode
        self._since_best += 1
        if p.stall_decisions and self._since_best >= p.stall_decisions:
            self.mode, self.reason = "fallback", "stall"
            self._stall_best = self._best
        return self.mode
