"""Double DQN: the pure loss, the epsilon schedule, epsilon-greedy acting and the Learner.

- :func:`double_dqn_target`: ``y = r + gamma (1 - terminated) Q_target(s', argmax_a Q_online(s', a))``
  (van Hasselt et al. 2016: the online net picks the action, the target net values it).
- :func:`double_dqn_loss`: Huber loss of ``Q_online(s, a)`` against ``y``, weighted by the
  importance weights and averaged over the batch; also returns the TD errors ``y - Q(s, a)``
  for the replay priorities.
- :func:`softmax_loss`: the supervised loss on labelled rows (demonstrations, expert labels),
  the cross-entropy of ``softmax(Q / temperature)`` against the expert's action. (DQfD's
  large-margin hinge stayed at chance level here: it moves only two Q-values per row and, from a
  fresh network, stays at its degenerate point where all actions tie; docs/results/dqn_filter_dqfd.md.)
- :class:`EpsilonSchedule`: 1.0 -> 0.5 -> 0.02 in two linear slopes, then constant.
- :class:`Learner`: online and target :class:`~herd_policy.network.QNetwork`, Adam, gradient
  clipping, periodic hard target sync; ``update(batch)`` does one step on a replay batch.
  ``torch.compile`` and bf16 autocast sit behind off-by-default flags.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from herd_policy.network import QNetwork


def double_dqn_target(online: nn.Module, target: nn.Module, reward: torch.Tensor, next_obs: torch.Tensor,
                      terminated: torch.Tensor, gamma: float) -> torch.Tensor:
    """Double-DQN targets ``(B,)`` float32 (no gradient).

    ``reward (B,)``, ``next_obs`` as the networks take it, ``terminated (B,)`` (1 = no bootstrap)."""
    with torch.no_grad():
        best = online(next_obs).argmax(dim=1, keepdim=True)
        q_next = target(next_obs).gather(1, best).squeeze(1).float()
        return reward.float() + gamma * (1.0 - terminated.float()) * q_next


def double_dqn_loss(online: nn.Module, target: nn.Module, obs: torch.Tensor, action: torch.Tensor,
                    reward: torch.Tensor, next_obs: torch.Tensor, terminated: torch.Tensor,
                    weights: torch.Tensor | None = None, gamma: float = 0.99,
                    huber_delta: float = 1.0) -> tuple[torch.Tensor, torch.Tensor]:
    """Importance-weighted Huber loss of double DQN.

    Args:
        online, target: Q-networks mapping observations to ``(B, A)``.
        obs, next_obs: ``(B, ...)`` observations; action ``(B,)`` int64; reward ``(B,)``;
            terminated ``(B,)`` (1 = the episode really ended: no bootstrap); weights ``(B,)``
            importance weights (None = 1).
    Returns:
        ``loss`` (scalar, with gradient into ``online``) and ``td (B,)`` = ``y - Q(s, a)``, detached.
    """
    loss, td, _ = _double_dqn_terms(online, target, obs, action, reward, next_obs, terminated, weights, gamma,
                                    huber_delta)
    return loss, td


def _double_dqn_terms(online, target, obs, action, reward, next_obs, terminated, weights, gamma, huber_delta):
    """(TD loss, td errors, all Q-values of ``obs``): the Q-values serve the supervised loss too."""
    y = double_dqn_target(online, target, reward, next_obs, terminated, gamma)
    q_all = online(obs).float()
    q = q_all.gather(1, action.long().unsqueeze(1)).squeeze(1)
    per_sample = F.huber_loss(q, y, reduction="none", delta=huber_delta)
    if weights is not None:
        per_sample = per_sample * weights.float()
    return per_sample.mean(), (y - q).detach(), q_all


def softmax_loss(q_values: torch.Tensor, expert_action: torch.Tensor, demo: torch.Tensor,
                 temperature: float = 1.0) -> torch.Tensor:
    """Cross-entropy of ``softmax(Q / temperature)`` against the expert's action, averaged over
    the rows with ``demo (B,)`` = 1 (0 when there are none). ``temperature`` is in Q units: the
    loss fades once the expert's action leads the others by a few temperatures."""
    per_row = F.cross_entropy(q_values.float() / float(temperature), expert_action.long(), reduction="none")
    d = demo.float()
    return (per_row * d).sum() / d.sum().clamp(min=1.0)


SUPERVISED_LOSSES = ("softmax",)


@dataclass(frozen=True)
class EpsilonSchedule:
    """Exploration rate per decision: ``start`` -> ``mid`` linearly over ``[0, mid_step]``, then
    ``mid`` -> ``end`` linearly over ``[mid_step, end_step]``, then ``end``.

    Steps are decisions (one action choice of one environment). The defaults put the end at
    200,000 decisions = 1 M frames at frame skip 5 (FACTS: "over the first 1 M frames") with a
    steeper first slope (0.5 in 50 k) than second (0.48 in 150 k), as the paper describes."""

    start: float = 1.0
    mid: float = 0.5
    end: float = 0.02
    mid_step: int = 50_000
    end_step: int = 200_000

    def __post_init__(self) -> None:
        for name in ("start", "mid", "end"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"epsilon {name} must be in [0, 1], got {getattr(self, name)}")
        if not (isinstance(self.mid_step, int) and isinstance(self.end_step, int) and 0 <= self.mid_step <= self.end_step):
            raise ValueError(f"need integers 0 <= mid_step <= end_step, got {self.mid_step}, {self.end_step}")

    def __call__(self, step) -> float:
        step = float(step)
        if step <= 0:
            return float(self.start)
        if step < self.mid_step:
            return float(self.start + (self.mid - self.start) * step / self.mid_step)
        if step < self.end_step:
            return float(self.mid + (self.end - self.mid) * (step - self.mid_step) / (self.end_step - self.mid_step))
        return float(self.end)


def epsilon_greedy(q_values: np.ndarray, epsilon: float, rng: np.random.Generator) -> np.ndarray:
    """Actions ``(B,)`` int64 from ``q_values (B, A)``: uniform with probability ``epsilon``,
    else the argmax. Always draws ``2 B`` numbers from ``rng`` (a stable stream)."""
    q = np.asarray(q_values)
    explore = rng.random(q.shape[0]) < epsilon
    random_actions = rng.integers(q.shape[1], size=q.shape[0])
    return np.where(explore, random_actions, np.argmax(q, axis=1)).astype(np.int64)


@dataclass(frozen=True)
class LearnerConfig:
    """Optimisation settings of the double-DQN learner."""

    lr: float = 1e-4
    """Adam learning rate (the paper: 0.0001)."""
    gamma: float = 0.99
    """Discount per decision (the paper: 0.99)."""
    adam_eps: float = 1.5e-4
    """Adam epsilon (Rainbow/Dopamine value; more stable than 1e-8 for Q-learning)."""
    huber_delta: float = 1.0
    """Huber loss threshold, in Q units."""
    grad_clip: float | None = 10.0
    """Max global gradient L2 norm (None = no clipping)."""
    target_sync: int = 2_000
    """Copy the online weights into the target net every this many updates."""
    fused_adam: bool = True
    """Use ``Adam(fused=True)`` (works on CPU in torch 2.13: ~1 ms vs ~6 ms a step)."""
    channels_last: bool = False
    """Run the convolutions in channels_last memory format (~25 % faster on this CPU)."""
    compile: bool = False
    """``torch.compile`` the whole update (first call compiles for ~30 s)."""
    bf16: bool = False
    """bf16 autocast for the update's forward passes (validate on a learning curve first)."""
    supervised: str = "softmax"
    """Supervised loss on labelled rows: "softmax" (:func:`softmax_loss`), the only one left
    (DQfD's hinge "margin" was removed after commit d7f5dfe; the field stays so that regime
    files name the loss they use)."""
    temperature: float = 1.0
    """Temperature of :func:`softmax_loss`, in Q units."""
    margin_weight: float = 1.0
    """Weight of the supervised loss on labelled rows (the name is DQfD's, whose supervised
    term was a margin loss; without labelled rows in the batch the term is 0)."""
    seed: int = 0
    """Seed of the network initialisation (a forked torch RNG: the global one is untouched)."""

    def __post_init__(self) -> None:
        if not self.lr > 0:
            raise ValueError(f"lr must be > 0, got {self.lr}")
        if not 0.0 <= self.gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {self.gamma}")
        if self.grad_clip is not None and not self.grad_clip > 0:
            raise ValueError(f"grad_clip must be > 0 or None, got {self.grad_clip}")
        if not isinstance(self.target_sync, int) or self.target_sync < 1:
            raise ValueError(f"target_sync must be a positive integer, got {self.target_sync!r}")
        if not self.huber_delta > 0:
            raise ValueError(f"huber_delta must be > 0, got {self.huber_delta}")
        if not self.margin_weight >= 0:
            raise ValueError(f"margin_weight must be >= 0, got {self.margin_weight}")
        if self.supervised not in SUPERVISED_LOSSES:
            raise ValueError(f"supervised must be one of {SUPERVISED_LOSSES}, got {self.supervised!r}")
        if not self.temperature > 0:
            raise ValueError(f"temperature must be > 0, got {self.temperature}")


def _adam(params, cfg: LearnerConfig) -> tuple[torch.optim.Adam, bool]:
    """Adam, fused when asked and supported; returns (optimizer, fused)."""
    params = list(params)
    if cfg.fused_adam:
        try:
            return torch.optim.Adam(params, lr=cfg.lr, eps=cfg.adam_eps, fused=True), True
        except (RuntimeError, TypeError, ValueError):
            pass
    return torch.optim.Adam(params, lr=cfg.lr, eps=cfg.adam_eps), False


class Learner:
    """Online + target Q-networks trained by double DQN with Adam.

    Args:
        network: QNetwork constructor kwargs (``QNetwork.config``), None = defaults.
        config: :class:`LearnerConfig`.
        device: torch device (``"cpu"``).
    """

    def __init__(self, network: dict | None = None, config: LearnerConfig = LearnerConfig(), device: str = "cpu"):
        self.config = config
        self.device = torch.device(device)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(config.seed)
            self.online = QNetwork.from_config(network or {}).to(self.device)
        self.target = copy.deepcopy(self.online)
        self.target.requires_grad_(False)
        self._memory_format = torch.channels_last if config.channels_last else torch.contiguous_format
        if config.channels_last:
            self.online.to(memory_format=torch.channels_last)
            self.target.to(memory_format=torch.channels_last)
        self.optimizer, self.fused = _adam(self.online.parameters(), config)
        self.updates = 0
        self._step = torch.compile(self._train_step) if config.compile else self._train_step

    # -- tensors ---------------------------------------------------------------------------
    def _obs(self, obs) -> torch.Tensor:
        t = torch.as_tensor(np.asarray(obs) if not isinstance(obs, torch.Tensor) else obs, device=self.device)
        return t.contiguous(memory_format=self._memory_format) if t.dim() == 4 else t

    def _vec(self, x, dtype) -> torch.Tensor:
        return torch.as_tensor(np.asarray(x) if not isinstance(x, torch.Tensor) else x, device=self.device).to(dtype)

    # -- learning --------------------------------------------------------------------------
    def _train_step(self, obs, action, reward, next_obs, terminated, weights, label):
        cfg = self.config
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=cfg.bf16):
            loss, td, q_all = _double_dqn_terms(self.online, self.target, obs, action, reward, next_obs,
                                                terminated, weights, cfg.gamma, cfg.huber_delta)
            supervised = softmax_loss(q_all, label.clamp(min=0), (label >= 0).float(), cfg.temperature)
            if cfg.margin_weight > 0:
                loss = loss + cfg.margin_weight * supervised
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.grad_clip is not None:
            grad_norm = torch.nn.utils.clip_grad_norm_(self.online.parameters(), cfg.grad_clip)
        else:
            grad_norm = torch.zeros(())
        self.optimizer.step()
        return loss.detach(), td, grad_norm.detach(), supervised.detach()

    def update(self, batch) -> dict:
        """One gradient step on ``batch`` (a ``ReplayBatch`` or anything with ``obs``,
        ``action``, ``reward``, ``next_obs``, ``terminated`` and ``weights``; numpy or torch;
        an optional ``label (B,)`` gives an expert's action per row, -1 = none: labelled rows
        get the supervised loss toward it).

        Returns ``{"loss": float, "td": (B,) float32 numpy, "grad_norm": float, "synced": bool,
        "supervised": float}`` (the supervised loss on the labelled rows, 0 without).
        """
        label = getattr(batch, "label", None)
        label = np.full(len(batch.action), -1, dtype=np.int64) if label is None else label
        loss, td, grad_norm, supervised = self._step(
            self._obs(batch.obs), self._vec(batch.action, torch.int64), self._vec(batch.reward, torch.float32),
            self._obs(batch.next_obs), self._vec(batch.terminated, torch.float32),
            self._vec(batch.weights, torch.float32), self._vec(label, torch.int64))
        self.updates += 1
        synced = self.updates % self.config.target_sync == 0
        if synced:
            self.sync_target()
        return {"loss": float(loss), "td": td.float().cpu().numpy(), "grad_norm": float(grad_norm), "synced": synced,
                "supervised": float(supervised)}

    def sync_target(self) -> None:
        """Hard copy online -> target."""
        self.target.load_state_dict(self.online.state_dict())

    # -- acting ----------------------------------------------------------------------------
    def q_values(self, obs) -> np.ndarray:
        """Q-values ``(B, A)`` float32 numpy of the online net for uint8 ``obs (B, 4, 84, 84)`` (fp32)."""
        with torch.no_grad():
            return self.online(self._obs(obs)).float().cpu().numpy()

    def act(self, obs, epsilon: float, rng: np.random.Generator) -> np.ndarray:
        """Epsilon-greedy actions ``(B,)`` for ``obs (B, 4, 84, 84)`` uint8."""
        return epsilon_greedy(self.q_values(obs), epsilon, rng)

    # -- checkpointing ---------------------------------------------------------------------
    def state_dict(self) -> dict:
        """Networks, optimizer, update count, the LearnerConfig and the network's constructor kwargs."""
        return {
            "online": self.online.state_dict(),
            "target": self.target.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "updates": self.updates,
            "config": dataclasses.asdict(self.config),
            "network": self.online.config,
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`; a different network architecture is refused."""
        if state["network"] != self.online.config:
            raise ValueError(f"checkpoint network {state['network']} differs from this learner's {self.online.config}")
        self.online.load_state_dict(state["online"])
        self.target.load_state_dict(state["target"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.updates = int(state["updates"])

    @classmethod
    def from_state_dict(cls, state: dict, device: str = "cpu", **overrides) -> "Learner":
        """A learner rebuilt from a checkpoint alone (config fields may be overridden)."""
        cfg = LearnerConfig(**{**state["config"], **overrides})
        learner = cls(state["network"], cfg, device)
        learner.load_state_dict(state)
        return learner
