"""The DQN with a rule-based recovery: a learned driver, a rule where the learned one is blind.

The DQN is trained in episodes that a violation ends (a flock spread over 30 px, a shepherd more
than 60 px from it), so it never learns to regroup a split flock or to come back to a left one,
and in evaluation it rarely does (docs/results/dqn_filter_ensemble.md, "Where the ensemble
loses"). :class:`DQNWithFallback` lets the DQN act while the state is one its training saw and
hands the decision to a rule controller (the simple rule by default)

- **limit**: from the moment a termination limit is crossed until the flock is back inside the
  penalty thresholds (25 px, 50 px: a hysteresis, so that the two do not alternate every decision);
- **stall** (``stall_decisions`` > 0; 0 turns it off): when the flock centre's geodesic distance to the
  goal has not fallen ``stall_progress`` px below its best for ``stall_decisions`` DQN decisions
  (the DQN dithering beside a compact flock), until the rule has brought it ``stall_progress`` px
  below that best.

The DQN still sees every frame, so its frame stack is current when it takes over again.
Implements the ``herd_sim.control.Controller`` protocol; ``mode`` is who acted last ("dqn" or
"fallback"), ``mode_counts`` counts the decisions per mode and hand-over reason ("dqn",
"fallback", "limit", "stall"; evaluate records it) and ``fallback_decisions`` is the rule's count.
Parameters: :class:`FallbackParams`, shipped as ``share/herd_policy/config/fallback.yaml``.
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from herd_policy.controller import DQNController
from herd_policy.render import flock_circle
from herd_sim.control import Observation
from herd_sim.params import EpisodeParams

_EP = EpisodeParams()


@dataclass(frozen=True)
class FallbackParams:
    """When the rule takes over and hands back (px, decisions; defaults: herd_sim's violation thresholds)."""

    rule: str = "simple"
    """Registered rule controller that recovers (``herd_baselines.registry``)."""
    enter_radius: float = _EP.flock_radius_limit
    """Flock radius above which the rule takes over, px (30: training's termination limit)."""
    enter_distance: float = _EP.shepherd_distance_limit
    """Shepherd distance to the flock centre above which the rule takes over, px (60)."""
    exit_radius: float = _EP.flock_radius_penalty
    """The DQN takes over again once the radius is at most this ... px (25) ..."""
    exit_distance: float = _EP.shepherd_distance_penalty
    """... and the shepherd distance at most this, px (50)."""
    stall_decisions: int = 50
    """DQN decisions without ``stall_progress`` of geodesic progress before the rule takes over
    (0: never; 50 = 250 steps chosen over 0 and 100 on the validation seeds:
    docs/results/dqn_filter_fallback.md)."""
    stall_progress: float = 5.0
    """px of geodesic progress (flock centre to goal) that counts as progress (1 m)."""

    def __post_init__(self) -> None:
        for name in ("enter_radius", "enter_distance", "exit_radius", "exit_distance", "stall_progress"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"{name} must be a positive finite number of px, got {v!r}")
        if self.exit_radius > self.enter_radius or self.exit_distance > self.enter_distance:
            raise ValueError("the exit thresholds must not exceed the enter thresholds "
                             f"(radius {self.exit_radius} > {self.enter_radius} or distance "
                             f"{self.exit_distance} > {self.enter_distance})")
        if isinstance(self.stall_decisions, bool) or not isinstance(self.stall_decisions, int) or self.stall_decisions < 0:
            raise ValueError(f"stall_decisions must be an integer >= 0 (0: off), got {self.stall_decisions!r}")
        if not isinstance(self.rule, str) or not self.rule or self.rule.startswith("dqn"):
            raise ValueError(f"rule must name a rule controller, got {self.rule!r}")


class DQNWithFallback:
    """:class:`~herd_policy.controller.DQNController` that a rule relieves outside its training states."""

    name = "dqn-fallback"
    Params = FallbackParams

    def __init__(self, params: FallbackParams | None = None, model: str | None = None, epsilon: float = 0.0,
                 dqn: DQNController | None = None, **overrides):
        from herd_baselines.registry import make_controller  # the rules live in herd_baselines

        base = params or FallbackParams()
        unknown = set(overrides) - {f.name for f in dataclasses.fields(FallbackParams)}
        if unknown:
            raise ValueError(f"unknown fallback parameter(s) {sorted(unknown)}; "
                             f"known: {[f.name for f in dataclasses.fields(FallbackParams)]}")
        self.params = dataclasses.replace(base, **overrides) if overrides else base
        self.dqn = dqn if dqn is not None else DQNController(model=model, epsilon=epsilon)
        self.rule = make_controller(self.params.rule)
        self._clear()

    def _clear(self) -> None:
        self.mode = "dqn"
        self.reason = ""  # why the rule acts: "limit" or "stall"
        self.mode_counts: Counter = Counter()
        self._best = math.inf  # px: lowest geodesic distance of the current DQN spell
        self._since_best = 0  # DQN decisions since _best last fell by stall_progress
        self._stall_best = math.inf  # px: _best when a stall handed over

    @property
    def fallback_decisions(self) -> int:
        return self.mode_counts["fallback"]

    @property
    def subgoal(self):
        return self.rule.subgoal if self.mode == "fallback" else self.dqn.subgoal

    @property
    def last_frame(self):
        """The DQN's latest input frame (it renders one at every decision, the rule's too)."""
        return self.dqn.last_frame

    def reset(self, world, cfg, seed: int) -> None:
        self.dqn.reset(world, cfg, seed)
        self.rule.reset(world, cfg, seed)
        self._clear()

    def _update_mode(self, obs: Observation, geodesic: float) -> None:
        centre, radius = flock_circle(obs.sheep_pos)
        distance = float(np.hypot(*(np.asarray(obs.shepherd_pos, dtype=np.float64) - centre)))
        p = self.params
        if self.mode == "fallback":
            inside = radius <= p.exit_radius and distance <= p.exit_distance
            recovered = self.reason == "limit" or geodesic < self._stall_best - p.stall_progress
            if inside and recovered:
                self.mode, self.reason = "dqn", ""
                self._best, self._since_best = geodesic, 0
            return
        if radius > p.enter_radius or distance > p.enter_distance:
            self.mode, self.reason = "fallback", "limit"
            return
        if not math.isfinite(geodesic):
            return  # a centre inside an obstacle: no progress measure this decision
        if geodesic < self._best - p.stall_progress:
            self._best, self._since_best = geodesic, 0
            return
        self._since_best += 1
        if p.stall_decisions and self._since_best >= p.stall_decisions:
            self.mode, self.reason = "fallback", "stall"
            self._stall_best = self._best

    def act(self, obs: Observation) -> np.ndarray:
        if not (np.all(np.isfinite(obs.sheep_pos)) and np.all(np.isfinite(obs.shepherd_pos))) or len(obs.sheep_pos) == 0:
            return self.rule.act(obs)  # the rule's checks answer a broken observation with zero force
        force = self.dqn.act(obs)  # always: keeps the DQN's frame stack current
        self._update_mode(obs, float(getattr(self.dqn, "last_geodesic", math.inf)))
        self.mode_counts[self.mode] += 1
        if self.mode == "fallback":
            self.mode_counts[self.reason] += 1
            force = self.rule.act(obs)
        return force
