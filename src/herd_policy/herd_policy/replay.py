"""Prioritized experience replay (Schaul et al. 2016, proportional variant) over frame stacks.

Memory layout (why: a 20,000-transition buffer of ``(4, 84, 84)`` obs + next_obs stacks would be
2 x 565 MB; storing each frame once is ~176 MB):

- A ring of single frames ``frames (F, 84, 84)`` uint8 with ``F = capacity + frame_reserve``.
  Every frame ever written gets a serial number ``s`` (0, 1, 2, ...) and lives in slot
  ``s % F`` until ``F`` newer frames overwrite it: frame ``s`` is alive iff
  ``s >= frames_written - F``.
- A ring of ``capacity`` transitions: ``obs_serial (capacity, 4)`` and ``next_serial
  (capacity, 4)`` (frame serials, oldest first), ``action``, ``reward``, ``terminated``, an optional
  expert ``label`` (the action an expert would take there; -1 = none) and the
  sum-tree priority. Sampling gathers the stacks from the frame ring.
- Episode-aware de-duplication per environment stream: ``add`` remembers each stream's last
  ``next_obs`` serials. When the next ``obs`` of that stream equals them (the normal case) no
  frame is written for it, and ``next_obs[:-1]`` equal to ``obs[1:]`` (frame-stack shift)
  reuses those serials, so a transition writes exactly one frame (its newest). At an episode
  start (or whenever frames differ) the stack is written, with repeated consecutive frames (the
  reset stack of 4 copies) stored once. Equality is checked on the pixels, so any input is
  stored correctly; de-duplication only saves memory.
- Frames referenced by a live transition are at most ``stack - 1`` decisions of its stream older
  than it. Should episode starts write so many extra frames that a live transition's oldest
  frame is overwritten anyway, that transition is evicted (priority 0) at that moment: nothing
  is ever sampled with a stale frame. ``frame_reserve`` (default ``capacity // 4 + 256``)
  makes that rare (it needs an average episode shorter than ~4 decisions).

Priorities: the tree holds ``p_i = (|td_i| + eps) ** alpha``; a new transition gets the largest
``|td| + eps`` seen so far (1 at the start) to the power alpha. Sampling is proportional with
stratified segments: the total is cut into ``batch`` equal segments and one value is drawn
uniformly in each. Importance weights ``w_i = (n P(i)) ** -beta`` are divided by the batch
maximum (max = 1); ``n`` is the number of live transitions and ``beta`` anneals linearly from
``beta_start`` to ``beta_end`` over ``beta_steps`` (the caller's step, e.g. decisions).
The buffer owns its ``np.random.Generator``; ``state_dict``/``save`` capture everything
(frames, transitions, tree leaves, streams, counters, the Generator state).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np


class SumTree:
    """A complete binary sum-tree over ``capacity`` leaves, vectorized with numpy.

    ``tree[1]`` is the total, node ``i`` has children ``2i`` and ``2i + 1``, leaf ``j`` is at
    ``size + j`` (``size`` = ``capacity`` rounded up to a power of two; padding leaves are 0).
    """

    def __init__(self, capacity: int):
        if not isinstance(capacity, (int, np.integer)) or capacity < 1:
            raise ValueError(f"SumTree capacity must be a positive integer, got {capacity!r}")
        self.capacity = int(capacity)
        self.size = 1 << max(0, (self.capacity - 1).bit_length())
        self.tree = np.zeros(2 * self.size, dtype=np.float64)

    @property
    def total(self) -> float:
        return float(self.tree[1])

    def get(self, idx) -> np.ndarray:
        """Leaf values ``(M,)`` at leaf indices ``idx (M,)``."""
        return self.tree[self.size + np.asarray(idx, dtype=np.int64)]

    def leaves(self) -> np.ndarray:
        """All ``capacity`` leaf values (a view)."""
        return self.tree[self.size:self.size + self.capacity]

    def set(self, idx, values) -> None:
        """Set leaves ``idx (M,)`` to ``values (M,)`` (>= 0, finite) and refresh their ancestors.

        Repeated indices: the last value wins. Each ancestor is recomputed as the sum of its two
        children (no incremental drift)."""
        idx = np.asarray(idx, dtype=np.int64).reshape(-1)
        values = np.asarray(values, dtype=np.float64).reshape(-1)
        if idx.shape != values.shape:
            raise ValueError(f"idx and values must have the same length, got {idx.shape} and {values.shape}")
        if idx.size == 0:
            return
        if idx.min() < 0 or idx.max() >= self.capacity:
            raise ValueError(f"leaf index out of range 0..{self.capacity - 1}: {idx.min()}..{idx.max()}")
        if not np.all(np.isfinite(values)) or values.min() < 0:
            raise ValueError(f"priorities must be finite and >= 0, got min {values.min()}")
        node = idx + self.size
        self.tree[node] = values
        node = node // 2
        while node[0] >= 1:
            self.tree[node] = self.tree[2 * node] + self.tree[2 * node + 1]
            node = node // 2

    def rebuild(self) -> None:
        """Recompute every internal node from the leaves."""
        lo = self.size
        while lo > 1:
            parents = np.arange(lo // 2, lo)
            self.tree[parents] = self.tree[2 * parents] + self.tree[2 * parents + 1]
            lo //= 2

    def find(self, values) -> np.ndarray:
        """Leaf indices ``(M,)`` for prefix-sum values ``(M,)`` in ``[0, total)``: leaf ``j`` is
        returned for values in ``[sum(leaves[:j]), sum(leaves[:j + 1]))``."""
        v = np.array(values, dtype=np.float64).reshape(-1)
        node = np.ones(v.shape, dtype=np.int64)
        if v.size == 0:
            return node
        while node[0] < self.size:
            left = 2 * node
            left_sum = self.tree[left]
            right = v >= left_sum
            v = np.where(right, v - left_sum, v)
            node = left + right
        return node - self.size


def linear_schedule(step, start: float, end: float, steps: int) -> float:
    """``start`` at step 0 moving linearly to ``end`` at ``steps``, constant afterwards."""
    if steps <= 0:
        return float(end)
    frac = min(max(float(step) / steps, 0.0), 1.0)
    return float(start + frac * (end - start))


@dataclass(frozen=True)
class ReplayConfig:
    """Size and prioritization of the buffer."""

    capacity: int = 20_000
    """Transitions kept (the paper: 20,000)."""
    stack: int = 4
    """Frames per observation."""
    frame_shape: tuple = (84, 84)
    """Shape of one frame (uint8)."""
    frame_reserve: int | None = None
    """Extra frame slots beyond ``capacity`` (None = ``capacity // 4 + 256``)."""
    alpha: float = 0.6
    """Priority exponent (0 = uniform)."""
    beta_start: float = 0.4
    """Importance-sampling exponent at step 0."""
    beta_end: float = 1.0
    """Importance-sampling exponent from ``beta_steps`` on."""
    beta_steps: int = 200_000
    """Steps (the caller's unit, e.g. decisions) over which beta anneals linearly."""
    priority_eps: float = 1e-6
    """Added to |td| so no transition gets priority 0."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "frame_shape", tuple(int(s) for s in self.frame_shape))
        if not isinstance(self.capacity, int) or self.capacity < 1:
            raise ValueError(f"capacity must be a positive integer, got {self.capacity!r}")
        if not isinstance(self.stack, int) or self.stack < 1:
            raise ValueError(f"stack must be a positive integer, got {self.stack!r}")
        if self.frame_reserve is not None and (not isinstance(self.frame_reserve, int) or self.frame_reserve < self.stack + 1):
            raise ValueError(f"frame_reserve must be an integer >= stack + 1 = {self.stack + 1}, got {self.frame_reserve!r}")
        if not 0.0 <= self.alpha <= 1.0:
            raise ValueError(f"alpha must be in [0, 1], got {self.alpha}")
        for name in ("beta_start", "beta_end"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if not isinstance(self.beta_steps, int) or self.beta_steps < 0:
            raise ValueError(f"beta_steps must be a non-negative integer, got {self.beta_steps!r}")
        if not self.priority_eps > 0:
            raise ValueError(f"priority_eps must be > 0, got {self.priority_eps}")

    @property
    def frame_slots(self) -> int:
        """F, the number of frames the ring holds."""
        reserve = self.capacity // 4 + 256 if self.frame_reserve is None else self.frame_reserve
        return self.capacity + reserve

    def memory_bytes(self) -> int:
        """Approximate bytes the buffer allocates."""
        frames = self.frame_slots * int(np.prod(self.frame_shape))
        per_transition = 2 * self.stack * 8 + 8 + 8 + 4 + 1 + 1 + 8
        return frames + self.capacity * per_transition + 2 * (1 << max(0, (self.capacity - 1).bit_length())) * 8


class ReplayBatch(NamedTuple):
    """A sampled minibatch (numpy)."""

    obs: np.ndarray  # (B, stack, H, W) uint8
    action: np.ndarray  # (B,) int64
    reward: np.ndarray  # (B,) float32
    next_obs: np.ndarray  # (B, stack, H, W) uint8
    terminated: np.ndarray  # (B,) float32: 1 = no bootstrap (true termination, not a time limit)
    weights: np.ndarray  # (B,) float32 importance weights, max 1
    indices: np.ndarray  # (B,) int64 slots, for update_priorities
    beta: float
    label: np.ndarray | None = None  # (B,) int64 expert action labels, -1 = none (None = no labels)


def _config_fields(saved: dict) -> dict:
    """ReplayConfig keyword arguments from a saved config (JSON lists become tuples). Files
    written up to commit d7f5dfe carry ``n_step`` (n-step returns, removed since): 1, the
    one-step returns this buffer samples, is dropped; anything else is refused."""
    cfg = dict(saved)
    cfg["frame_shape"] = tuple(cfg["frame_shape"])
    n_step = cfg.pop("n_step", 1)
    if n_step != 1:
        raise ValueError(f"replay file of an n_step={n_step} buffer: n-step returns were removed after commit d7f5dfe")
    return cfg


class PrioritizedReplay:
    """Proportional prioritized replay of frame-stack transitions (see the module docstring).

    Args:
        config: :class:`ReplayConfig`.
        rng: seed (int) or ``np.random.Generator``; the buffer owns and checkpoints it.
    """

    def __init__(self, config: ReplayConfig = ReplayConfig(), rng: int | np.random.Generator = 0):
        self.config = config
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        c = config
        self._f = c.frame_slots
        self.frames = np.zeros((self._f,) + c.frame_shape, dtype=np.uint8)
        self.obs_serial = np.full((c.capacity, c.stack), -1, dtype=np.int64)
        self.next_serial = np.full((c.capacity, c.stack), -1, dtype=np.int64)
        self.min_serial = np.full(c.capacity, -1, dtype=np.int64)
        self.action = np.zeros(c.capacity, dtype=np.int64)
        self.reward = np.zeros(c.capacity, dtype=np.float32)
        self.terminated = np.zeros(c.capacity, dtype=bool)
        self.label = np.full(c.capacity, -1, dtype=np.int64)
        self.alive = np.zeros(c.capacity, dtype=bool)
        self.tree = SumTree(c.capacity)
        self.frames_written = 0
        self.added = 0  # transitions ever added; the next slot is added % capacity
        self.evicted = 0  # transitions dropped because a frame they needed was overwritten
        self.max_priority = 1.0
        self._streams: dict[int, np.ndarray] = {}  # env id -> serials of its last next_obs

    # -- bookkeeping ---------------------------------------------------------------------
    def __len__(self) -> int:
        return int(np.count_nonzero(self.alive))

    def beta(self, step) -> float:
        """Importance-sampling exponent at ``step``."""
        c = self.config
        return linear_schedule(step, c.beta_start, c.beta_end, c.beta_steps)

    def _frame_alive(self, serial: int) -> bool:
        return 0 <= serial and serial >= self.frames_written - self._f

    def _write_frame(self, frame: np.ndarray) -> int:
        serial = self.frames_written
        self.frames[serial % self._f] = frame
        self.frames_written += 1
        return serial

    def _intern(self, stack: np.ndarray, hint: np.ndarray) -> np.ndarray:
        """Serials ``(stack,)`` of the frames ``stack (S, H, W)``, reusing ``hint`` serials whose
        pixels match and repeating a frame written in this call when consecutive frames match."""
        out = np.empty(len(stack), dtype=np.int64)
        fresh = np.zeros(len(stack), dtype=bool)
        for k in range(len(stack)):
            h = int(hint[k])
            if self._frame_alive(h) and np.array_equal(self.frames[h % self._f], stack[k]):
                out[k] = h
            elif k > 0 and fresh[k - 1] and np.array_equal(stack[k], stack[k - 1]):
                out[k], fresh[k] = out[k - 1], True
            else:
                out[k], fresh[k] = self._write_frame(stack[k]), True
        return out

    def add(self, obs, action, reward, next_obs, terminated, truncated=None, env_ids=None, labels=None) -> np.ndarray:
        """Store B transitions; returns their slots ``(B,)``.

        Args:
            obs, next_obs: ``(B, stack, H, W)`` uint8 (oldest frame first).
            action: ``(B,)`` int; reward: ``(B,)`` float.
            terminated: ``(B,)`` bool, the episode ended for real (no bootstrap).
            truncated: ``(B,)`` bool or None, the episode was cut (time limit): bootstrapped,
                but the stream ends, like ``terminated``.
            env_ids: ``(B,)`` int stream ids (default ``0..B-1``): consecutive transitions of
                one environment must use the same id.
            labels: ``(B,)`` int expert actions for ``obs`` (-1 = none; default none).

        The ``next_obs`` of an episode's last transition is that episode's final observation
        (not the next episode's reset stack); the stream's next ``obs`` then starts afresh.
        """
        c = self.config
        obs = np.asarray(obs)
        next_obs = np.asarray(next_obs)
        b = obs.shape[0] if obs.ndim == 2 + len(c.frame_shape) else -1
        shape = (b, c.stack) + c.frame_shape
        if b < 1 or obs.shape != shape or next_obs.shape != shape or obs.dtype != np.uint8 or next_obs.dtype != np.uint8:
            raise ValueError(f"obs and next_obs must be uint8 (B, {c.stack}, {', '.join(map(str, c.frame_shape))}), "
                             f"got {obs.dtype} {obs.shape} and {next_obs.dtype} {next_obs.shape}")
        action = np.asarray(action, dtype=np.int64).reshape(-1)
        reward = np.asarray(reward, dtype=np.float32).reshape(-1)
        terminated = np.asarray(terminated, dtype=bool).reshape(-1)
        truncated = np.zeros(b, dtype=bool) if truncated is None else np.asarray(truncated, dtype=bool).reshape(-1)
        env_ids = np.arange(b) if env_ids is None else np.asarray(env_ids, dtype=np.int64).reshape(-1)
        labels = np.full(b, -1, dtype=np.int64) if labels is None else np.asarray(labels, dtype=np.int64).reshape(-1)
        for name, arr in (("action", action), ("reward", reward), ("terminated", terminated),
                          ("truncated", truncated), ("env_ids", env_ids), ("labels", labels)):
            if arr.shape != (b,):
                raise ValueError(f"{name} must have shape ({b},), got {arr.shape}")
        if not np.all(np.isfinite(reward)):
            raise ValueError(f"rewards must be finite, got {reward.tolist()}")
        if len(np.unique(env_ids)) != b:
            raise ValueError(f"env_ids must be distinct within one add, got {env_ids.tolist()}")

        none = np.full(c.stack, -1, dtype=np.int64)
        slots = np.empty(b, dtype=np.int64)
        new_priority = self.max_priority ** c.alpha
        for k in range(b):
            e = int(env_ids[k])
            o = self._intern(obs[k], self._streams.get(e, none))
            hint = np.concatenate([o[1:], none[:1]])
            n = self._intern(next_obs[k], hint)
            slot = self.added % c.capacity
            self.obs_serial[slot], self.next_serial[slot] = o, n
            self.min_serial[slot] = min(o.min(), n.min())
            self.action[slot], self.reward[slot], self.terminated[slot] = action[k], reward[k], terminated[k]
            self.label[slot] = labels[k]
            self.alive[slot] = True
            slots[k] = slot
            self.added += 1
            if terminated[k] or truncated[k]:
                self._streams.pop(e, None)
            else:
                self._streams[e] = n
        self.tree.set(slots, np.full(b, new_priority))
        self._evict_stale()
        return slots

    def _evict_stale(self) -> None:
        """Drop live transitions that reference an overwritten frame."""
        oldest = self.frames_written - self._f
        if oldest <= 0:
            return
        stale = np.flatnonzero(self.alive & (self.min_serial < oldest))
        if stale.size:
            self.alive[stale] = False
            self.tree.set(stale, np.zeros(stale.size))
            self.evicted += int(stale.size)

    # -- sampling ------------------------------------------------------------------------
    def sample(self, batch_size: int, step: int = 0, beta: float | None = None) -> ReplayBatch:
        """A proportional, stratified minibatch of ``batch_size`` transitions.

        ``beta`` defaults to :meth:`beta` at ``step``. Raises ``ValueError`` when empty."""
        n = len(self)
        if n == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        if not isinstance(batch_size, (int, np.integer)) or batch_size < 1:
            raise ValueError(f"batch_size must be a positive integer, got {batch_size!r}")
        beta = self.beta(step) if beta is None else float(beta)
        total = self.tree.total
        seg = total / batch_size
        values = (np.arange(batch_size) + self.rng.random(batch_size)) * seg
        idx = self.tree.find(np.minimum(values, np.nextafter(total, 0.0)))
        idx = np.minimum(idx, self.config.capacity - 1)
        prio = self.tree.get(idx)
        bad = prio <= 0  # only possible through rounding at a segment edge: redraw those
        for _ in range(8):
            if not bad.any():
                break
            idx[bad] = self.tree.find(self.rng.random(int(bad.sum())) * total)
            idx = np.minimum(idx, self.config.capacity - 1)
            prio = self.tree.get(idx)
            bad = prio <= 0
        if bad.any():
            live = np.flatnonzero(self.alive)
            idx[bad] = live[self.rng.integers(live.size, size=int(bad.sum()))]
            prio = self.tree.get(idx)
        probs = prio / total
        weights = (n * probs) ** (-beta)
        weights = (weights / weights.max()).astype(np.float32)
        fo = self.obs_serial[idx] % self._f
        fn = self.next_serial[idx] % self._f
        return ReplayBatch(self.frames[fo], self.action[idx].copy(), self.reward[idx].copy(),
                           self.frames[fn], self.terminated[idx].astype(np.float32), weights,
                           idx.astype(np.int64), beta, self.label[idx].copy())

    def update_priorities(self, idx, td_errors) -> None:
        """Set priorities ``(|td| + eps) ** alpha`` for slots ``idx (M,)`` (evicted slots are skipped).

        Call it before the next :meth:`add`, so each slot still holds the sampled transition."""
        idx = np.asarray(idx, dtype=np.int64).reshape(-1)
        td = np.asarray(td_errors, dtype=np.float64).reshape(-1)
        if idx.shape != td.shape:
            raise ValueError(f"idx and td_errors must have the same length, got {idx.shape} and {td.shape}")
        if not np.all(np.isfinite(td)):
            raise ValueError("td_errors must be finite")
        keep = self.alive[idx]
        raw = np.abs(td[keep]) + self.config.priority_eps
        if raw.size:
            self.max_priority = max(self.max_priority, float(raw.max()))
            self.tree.set(idx[keep], raw ** self.config.alpha)

    # -- checkpointing -------------------------------------------------------------------
    def state_dict(self) -> dict:
        """Everything needed to resume: numpy arrays (references, not copies) and a JSON-able
        ``meta`` dict (config, counters, Generator state)."""
        streams = sorted(self._streams)
        used = min(self.frames_written, self._f)
        return {
            "frames": self.frames[:used],
            "obs_serial": self.obs_serial, "next_serial": self.next_serial, "min_serial": self.min_serial,
            "action": self.action, "reward": self.reward, "terminated": self.terminated, "alive": self.alive,
            "label": self.label,
            "priorities": self.tree.leaves(),
            "stream_ids": np.array(streams, dtype=np.int64),
            "stream_serials": np.array([self._streams[e] for e in streams], dtype=np.int64).reshape(len(streams), self.config.stack),
            "meta": {
                "config": dataclasses.asdict(self.config),
                "frames_written": self.frames_written, "added": self.added, "evicted": self.evicted,
                "max_priority": self.max_priority,
                "rng": {"bit_generator": type(self.rng.bit_generator).__name__, "state": self.rng.bit_generator.state},
            },
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore from :meth:`state_dict` (the config must match this buffer's)."""
        meta = state["meta"]
        cfg = _config_fields(meta["config"])
        if ReplayConfig(**cfg) != self.config:
            raise ValueError(f"replay config mismatch: checkpoint {cfg} vs buffer {dataclasses.asdict(self.config)}")
        if meta["rng"]["bit_generator"] != type(self.rng.bit_generator).__name__:
            raise ValueError(f"checkpoint Generator is {meta['rng']['bit_generator']}, "
                             f"this buffer's is {type(self.rng.bit_generator).__name__}")
        frames = np.asarray(state["frames"])
        self.frames[:len(frames)] = frames
        self.frames[len(frames):] = 0
        for name in ("obs_serial", "next_serial", "min_serial", "action", "reward", "terminated", "alive"):
            getattr(self, name)[...] = state[name]
        self.label[...] = state["label"] if "label" in state else -1  # files from before labels existed
        self.tree.tree[:] = 0.0
        self.tree.leaves()[:] = state["priorities"]
        self.tree.rebuild()
        self._streams = {int(e): np.array(s, dtype=np.int64)
                         for e, s in zip(state["stream_ids"], state["stream_serials"])}
        self.frames_written = int(meta["frames_written"])
        self.added = int(meta["added"])
        self.evicted = int(meta["evicted"])
        self.max_priority = float(meta["max_priority"])
        self.rng.bit_generator.state = meta["rng"]["state"]

    def save(self, path: str | Path) -> None:
        """Write :meth:`state_dict` to one uncompressed ``.npz`` (meta as a JSON string)."""
        state = self.state_dict()
        meta = json.dumps(state.pop("meta"))
        with open(path, "wb") as fh:
            np.savez(fh, meta=np.array(meta), **state)

    @classmethod
    def load(cls, path: str | Path) -> "PrioritizedReplay":
        """A buffer rebuilt from :meth:`save`'s file (config and Generator included)."""
        with np.load(path, allow_pickle=False) as data:
            state = {k: data[k] for k in data.files}
        state["meta"] = json.loads(str(state.pop("meta")))
        cfg = _config_fields(state["meta"]["config"])
        buf = cls(ReplayConfig(**cfg), np.random.Generator(getattr(np.random, state["meta"]["rng"]["bit_generator"])()))
        buf.load_state_dict(state)
        return buf
