"""Demonstrations for deep Q-learning from demonstrations (DQfD, Hester et al. 2018).

Why: the paper trained 15-20 h on a GPU; on 2 CPU cores plain double DQN learns to follow the
sub-goals but not to deliver the flock (the first model: 0 successes after 300 k decisions).
DQfD bootstraps the same Q-network from an expert's decisions and keeps learning by double DQN:

1. :func:`collect_demos` runs the training environment (:class:`~herd_policy.env.HerdVecEnv`,
   the same scenes, randomization, violations, rewards and observations the learner gets) with
   a rule-based expert snapped to the 8 actions (:class:`~herd_policy.expert.SnappedRule`) and
   stores its transitions in a prioritized replay buffer of their own (never overwritten);
2. pre-training: updates on demonstration batches only, with the double-DQN TD loss plus the
   supervised loss :func:`herd_policy.dqn.softmax_loss` toward the expert's action;
3. fine-tuning: the learner acts (epsilon-greedy) and each update batch mixes
   ``batch_fraction`` demonstrations with its own experience; the supervised loss applies to
   the demonstration rows and, with ``label_agent`` (DAgger's labels, Ross et al. 2011), to the
   learner's own transitions too, each labelled with the action the expert would have taken
   in the state the learner visited (the expert is run alongside, on the same observations).

:class:`DemoConfig` holds every setting (``expert: null`` = plain double DQN, the paper's method).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from herd_policy.expert import SnappedRule, SnappedTargetRule, nearest_action
from herd_policy.replay import PrioritizedReplay, ReplayBatch
from herd_sim.control import observe
from herd_sim.controllers import make_controller


@dataclass(frozen=True)
class DemoConfig:
    """Demonstration settings of a training regime (units: decisions, learner updates)."""

    expert: str | None = None
    """Rule controller whose snapped decisions are the demonstrations ("complex", "simple"; with
    steering-point actions a rule with a steering target, "complex-steering"); None = none."""
    expert_params: dict = field(default_factory=dict)
    """Parameters of the expert's rule (``{stop_turn: false}``: the memoryless complex rule that a
    clone can copy, docs/results/realizability_steering.md)."""
    decisions: int = 50_000
    """Demonstration transitions collected once, at the start of the run."""
    pretrain_updates: int = 20_000
    """Learner updates on demonstrations only, before the learner acts."""
    batch_fraction: float = 0.25
    """Share of every fine-tuning batch drawn from the demonstrations."""
    label_agent: bool = False
    """Label the learner's own transitions with the expert's action there (DAgger): the
    remedy for the compounding errors of imitating from the expert's states only."""
    seed_offset: int = 104_729
    """Demonstration episodes use seed stream ``seed + seed_offset`` (apart from training's)."""

    def __post_init__(self) -> None:
        if self.expert is not None and not isinstance(self.expert, str):
            raise ValueError(f"demos.expert must be a rule name or null, got {self.expert!r}")
        for name in ("decisions", "pretrain_updates", "seed_offset"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                raise ValueError(f"demos.{name} must be a non-negative integer, got {v!r}")
        if not isinstance(self.expert_params, dict):
            raise ValueError(f"demos.expert_params must be a mapping, got {self.expert_params!r}")
        if self.expert is not None:
            try:
                make_controller(self.expert, **self.expert_params)
            except (KeyError, TypeError, ValueError) as err:
                raise ValueError(f"demos.expert {self.expert!r}: {err}") from err
        if self.expert is not None and self.decisions < 1:
            raise ValueError("demos.decisions must be >= 1 when an expert is set")
        if not 0.0 <= self.batch_fraction < 1.0:
            raise ValueError(f"demos.batch_fraction must be in [0, 1), got {self.batch_fraction}")

    @property
    def enabled(self) -> bool:
        return self.expert is not None


class ExpertLabeller:
    """One snapped expert per environment of a HerdVecEnv, following the learner's episodes: the
    rule snapped to the 8 force directions (:class:`~herd_policy.expert.SnappedRule`), or, in an
    environment of steering-point actions, its steering target snapped to the nearest point
    (:class:`~herd_policy.expert.SnappedTargetRule`, the env's action set)."""

    def __init__(self, env, expert: str, expert_params: dict | None = None):
        self.env = env
        params = dict(expert_params or {})
        if getattr(env.cfg, "action_space", "force") == "steering":
            from herd_policy.steering_executor import check_plan_only

            check_plan_only(params, f"expert {expert!r}")
            self.experts = [SnappedTargetRule(expert, actions=env.cfg.steering, **params) for _ in range(env.n)]
        else:
            self.experts = [SnappedRule(expert, **params) for _ in range(env.n)]
        for i in range(env.n):
            self.start(i)

    def start(self, i: int) -> None:
        """Reset expert ``i`` on its environment's current episode (call when one begins)."""
        spec = self.env.sim.episodes[i]
        self.experts[i].reset(spec.scene.world, self.env.sim_cfg, spec.seed)

    def labels(self) -> np.ndarray:
        """The experts' actions ``(B,)`` for the environments' current states (-1 where an
        expert has none: an unusable observation)."""
        out = [e.rule_action(observe(self.env.sim, i)) for i, e in enumerate(self.experts)]
        return np.array([-1 if a is None else a for a in out], dtype=np.int64)


def collect_demos(env, expert: str, decisions: int, replay: PrioritizedReplay, log=print,
                  expert_params: dict | None = None) -> dict:
    """Run ``env`` (a HerdVecEnv) with one snapped ``expert`` per environment until ``decisions``
    transitions are stored in ``replay``; returns counts of the finished episodes' statuses.

    Each expert is reset on its environment's episode (world, config, seed) whenever it starts.
    """
    experts = ExpertLabeller(env, expert, expert_params)
    obs = env.observation()
    statuses: dict[str, int] = {}
    stored = 0
    next_log = 10_000
    while stored < decisions:
        actions = np.maximum(experts.labels(), 0)  # no label (unusable observation): action 0
        next_obs, reward, terminated, truncated, infos = env.step(actions)
        stored_next = next_obs.copy()
        for i, info in enumerate(infos):
            if info:
                stored_next[i] = info["final_observation"]
                status = info["episode"]["status"]
                statuses[status] = statuses.get(status, 0) + 1
                experts.start(i)
        take = min(env.n, decisions - stored)
        replay.add(obs[:take], actions[:take], reward[:take], stored_next[:take], terminated[:take],
                   truncated[:take], env_ids=np.arange(take), labels=actions[:take])
        stored += take
        obs = next_obs
        if stored >= next_log:
            log(f"  demonstrations: {stored:,} / {decisions:,}  episodes {statuses}")
            next_log += 10_000
    return statuses


class MixedBatch(NamedTuple):
    """A learner batch of agent and demonstration transitions (numpy).

    ``label`` is the expert's action per row (-1 = none): the demonstrations' own actions, and
    on agent rows the expert's label of the state the learner visited (DAgger, when the run
    labels its transitions). Rows with a label get the supervised loss."""

    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    weights: np.ndarray
    label: np.ndarray  # (B,) int64, -1 = no expert label
    n_agent: int  # the first n_agent rows come from the agent's replay


def _labels(batch: ReplayBatch, is_demo: bool) -> np.ndarray:
    """Stored labels; a demonstration row without one is labelled with its own action."""
    n = len(batch.action)
    label = np.full(n, -1, np.int64) if batch.label is None else np.asarray(batch.label, dtype=np.int64)
    return np.where(label < 0, np.asarray(batch.action, dtype=np.int64), label) if is_demo else label


def mix(agent: ReplayBatch | None, demo: ReplayBatch | None) -> MixedBatch:
    """Concatenate an agent batch and a demonstration batch (either may be None); demonstration
    rows without stored labels are labelled with their own actions."""
    parts = [b for b in (agent, demo) if b is not None]
    if not parts:
        raise ValueError("mix needs at least one batch")
    cat = lambda name: np.concatenate([getattr(b, name) for b in parts])  # noqa: E731
    n_agent = 0 if agent is None else len(agent.action)
    labels = np.concatenate([_labels(b, b is demo) for b in parts])
    return MixedBatch(cat("obs"), cat("action"), cat("reward"), cat("next_obs"), cat("terminated"),
                      cat("weights"), labels, n_agent)


def expert_agreement(q_values: np.ndarray, expert_actions: np.ndarray) -> float:
    """Share of rows whose greedy action is the expert's."""
    return float(np.mean(np.argmax(q_values, axis=1) == np.asarray(expert_actions)))


__all__ = ["DemoConfig", "ExpertLabeller", "collect_demos", "MixedBatch", "mix", "expert_agreement", "nearest_action"]
