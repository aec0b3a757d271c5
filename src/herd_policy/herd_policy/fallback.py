"""The DQN with a rule-based recovery: a learned driver, a rule where the learned one is blind.

The DQN is trained in episodes that a violation ends (a flock spread over 30 px, a shepherd more
than 60 px from it), so it never learns to regroup a split flock or to come back to a left one,
and in evaluation it rarely does (docs/results/dqn_filter_ensemble.md, "Where the ensemble
loses"). :class:`DQNWithFallback` lets the DQN act while the state is one its training saw and
hands the decision to a rule controller (the simple rule by default) where
:class:`herd_policy.handover.Handover` says: past a termination limit until the flock is back
inside the penalty thresholds (**limit**), and after ``stall_decisions`` DQN decisions without
geodesic progress until the rule has made some (**stall**).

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

import numpy as np

from herd_policy.controller import DQNController
from herd_policy.handover import FallbackParams, Handover
from herd_sim.control import Observation
from herd_sim.controllers import make_controller

__all__ = ["DQNWithFallback", "FallbackParams"]


class DQNWithFallback:
    """:class:`~herd_policy.controller.DQNController` that a rule relieves outside its training states."""

    name = "dqn-fallback"
    Params = FallbackParams

    def __init__(self, params: FallbackParams | None = None, model: str | None = None, epsilon: float = 0.0,
                 dqn: DQNController | None = None, **overrides):
        base = params or FallbackParams()
        unknown = set(overrides) - {f.name for f in dataclasses.fields(FallbackParams)}
        if unknown:
            raise ValueError(f"unknown fallback parameter(s) {sorted(unknown)}; "
                             f"known: {[f.name for f in dataclasses.fields(FallbackParams)]}")
        self.params = dataclasses.replace(base, **overrides) if overrides else base
        self.dqn = dqn if dqn is not None else DQNController(model=model, epsilon=epsilon)
        self.rule = make_controller(self.params.rule)
        self._clear()

    def _clear(self, episode=None) -> None:
        self.handover = Handover(self.params, episode)
        self.mode_counts: Counter = Counter()

    @property
    def mode(self) -> str:
        """Who acted last: "dqn" or "fallback"."""
        return self.handover.mode

    @property
    def reason(self) -> str:
        """Why the rule acts: "limit", "stall", or "" while the DQN does."""
        return self.handover.reason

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

    # herd_sim.planning.PlannerFieldUser: the planner node's field for both (each checks it)
    @property
    def needs_planner_field(self) -> bool:
        return any(bool(getattr(c, "needs_planner_field", False)) for c in (self.dqn, self.rule))

    def use_planner_field(self, field, world) -> str:
        reasons = [f"{c.name}: {r}" for c in (self.dqn, self.rule) if hasattr(c, "use_planner_field")
                   and (r := c.use_planner_field(field, world))]
        if reasons:  # all or nothing: the episode plans in-process
            for c in (self.dqn, self.rule):
                if hasattr(c, "use_planner_field"):
                    c.use_planner_field(None, world)
        return "; ".join(reasons)

    def warm_up(self) -> None:
        """Both controllers' start-up work (herd_sim.control's optional hook)."""
        for c in (self.dqn, self.rule):
            if callable(getattr(c, "warm_up", None)):
                c.warm_up()

    def reset(self, world, cfg, seed: int) -> None:
        self.dqn.reset(world, cfg, seed)
        self.rule.reset(world, cfg, seed)
        self._clear(cfg.episode if cfg is not None else None)  # the hand-over's default thresholds

    @staticmethod
    def _broken(obs: Observation) -> bool:
        return not (np.all(np.isfinite(obs.sheep_pos)) and np.all(np.isfinite(obs.shepherd_pos))) \
            or len(obs.sheep_pos) == 0

    def act(self, obs: Observation) -> np.ndarray:
        if self._broken(obs):
            return self.rule.act(obs)  # the rule's checks answer a broken observation with zero force
        return self._after_dqn(obs, self.dqn.act(obs))  # always: keeps the DQN's frame stack current

    def _after_dqn(self, obs: Observation, force: np.ndarray) -> np.ndarray:
        self.handover.observe(obs.sheep_pos, obs.shepherd_pos, float(getattr(self.dqn, "last_geodesic", math.inf)))
        self.mode_counts[self.mode] += 1
        if self.mode == "fallback":
            self.mode_counts[self.reason] += 1
            force = self.rule.act(obs)
        return force

    # -- herd_sim.control batch protocol: the DQNs of a group act as DQNController.act_batch ------
    @property
    def batch_group(self):
        group = self.dqn.batch_group if isinstance(self.dqn, DQNController) else None
        return None if group is None else (type(self.dqn), group)

    @classmethod
    def act_batch(cls, controllers, observations) -> np.ndarray:
        """Each controller's :meth:`act`, its DQN's decisions made in one batch."""
        force = np.zeros((len(controllers), 2))
        rows = [k for k, o in enumerate(observations) if not controllers[k]._broken(o)]
        for k in sorted(set(range(len(controllers))) - set(rows)):
            force[k] = controllers[k].rule.act(observations[k])
        if rows:
            dqns = [controllers[k].dqn for k in rows]
            dqn_force = type(dqns[0]).act_batch(dqns, [observations[k] for k in rows]) if len(rows) > 1 \
                else [dqns[0].act(observations[rows[0]])]
            for k, f in zip(rows, dqn_force):
                force[k] = controllers[k]._after_dqn(observations[k], f)
        return force
