"""A rule-based controller restricted to the DQN's action space: the expert of demonstrations.

:class:`SnappedRule` asks a rule controller (found by name, ``herd_sim.controllers``) for its
force, takes the nearest of the 8 action directions (``herd_policy.actions``) and applies that
action exactly as the DQN would (fixed magnitude, clipped Gaussian angle noise). The DQN has no
"stand still" action, so the snapped rule always pushes at full force: how well it still herds
measures how much of the rule survives the paper's action space, and its decisions are the
demonstrations that ``herd_policy.demos`` records for pre-training.
"""

from __future__ import annotations

import numpy as np

from herd_policy.actions import DIRECTIONS, ActionParams, action_to_force
from herd_sim.controllers import make_controller


def nearest_action(force: np.ndarray) -> np.ndarray:
    """Index ``(B,)`` of the action direction nearest to each force ``(B, 2)`` (0 for a zero force)."""
    f = np.asarray(force, dtype=np.float64).reshape(-1, 2)
    return np.argmax(f @ DIRECTIONS.T, axis=1)


class SnappedRule:
    """``herd_sim.control.Controller``: a rule's force snapped to the nearest action direction."""

    def __init__(self, rule: str = "complex", actions: ActionParams | None = None, **rule_params):
        self.rule = make_controller(rule, **rule_params)
        self.name = f"snapped-{rule}"
        self.actions = actions or ActionParams()
        self.last_action: int | None = None

    @property
    def subgoal(self):
        return self.rule.subgoal

    def reset(self, world, cfg, seed: int) -> None:
        self.rule.reset(world, cfg, seed)
        self.rng = np.random.default_rng(np.random.SeedSequence([int(seed), 23]))
        self.last_action = None

    def rule_action(self, obs) -> int:
        """The action index nearest to the rule's force for ``obs`` (no noise drawn)."""
        self.last_action = int(nearest_action(self.rule.act(obs))[0])
        return self.last_action

    def act(self, obs) -> np.ndarray:
        """The force of :meth:`rule_action`, with the action noise, as the DQN applies it."""
        return action_to_force(np.array([self.rule_action(obs)]), self.rng, self.actions)[0]


def snapped_simple(**rule_params) -> SnappedRule:
    """Registry factory ``snapped-simple``: the simple rule in the DQN's action space."""
    return SnappedRule("simple", **rule_params)


def snapped_complex(**rule_params) -> SnappedRule:
    """Registry factory ``snapped-complex``: the complex rule in the DQN's action space (the
    demonstrator of the ``filter-dqfd`` regime)."""
    return SnappedRule("complex", **rule_params)
